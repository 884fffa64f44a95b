"""Tables of ``pdckd-report``: our numbers (mean ± sd over seeds) beside the paper's, the paired
differences that the paper's claims rest on, and a verdict for each claim.

Each table function takes the collected report data ``R`` (pdckd.report.cli) and a :class:`Claims`
collector, and returns ``(numbers for report.json, markdown)``; the claims it checks go into the
collector. The statistics and verdict rules are pdckd.report.stats', the quoted values
pdckd.report.paper's; criteria of threshold claims are stated beside them.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable

import numpy as np

from pdckd.schema import JOINTS

from .format import f, fd, fp, fs, md_table, short
from .paper import (
    ACTIVITY_LABEL,
    FIG7_FINAL_PCE,
    FIG10_RMSE_CV_PCT,
    TABLE1,
    TABLE2,
    TABLE3,
    TABLE4,
    TABLE6_HIP,
    TABLEA3,
    TABLEA4,
)
from .protocol import size_group
from .stats import (
    cv_pct,
    paired,
    stat,
    verdict_better,
    verdict_marginal,
    verdict_no_gain,
    verdict_not_worse,
)

# ================================================================================= data access

#: equivalence margin of R² claims ("marginal", "keeps accuracy", "no gain"): the size of the
#: paper's own R² differences between its variants (|ΔR²| ≤ 0.004 in Table 3, 0.004 in Table 6)
R2_MARGIN = 0.005

METRIC_DIGITS = {"r2": 4, "rmse": 3, "nrmse": 2, "pcc": 3, "pce": 3, "peak_error_mean": 3, "peak_error_max": 3}
GROUP_LABEL = {"M0": "M0: labels only", "M1": "M1: + output KD", "M2": "M2: + Fisher/Gram + subspace",
               "M3": "M3: + physics (PDC-Full)", "M3-naive": "M3, naïve physics", "larger": "Larger Student",
               "fitnets": "FitNets"}


def ok_runs(R: dict, group: str) -> dict[int, dict]:
    return {r["seed"]: r for r in R["runs"].values() if r["group"] == group and r["status"] == "ok"}


def by_seed(recs: dict[int, dict], get: Callable[[dict], float | None]) -> dict[int, float]:
    out = {}
    for s, r in recs.items():
        try:
            v = get(r)
        except (KeyError, IndexError, TypeError):
            v = None
        if v is not None and np.isfinite(v):
            out[s] = float(v)
    return out


def student_metric(key: str, j: int, activity: str | None = None) -> Callable[[dict], float]:
    if activity is None:
        return lambda r: r["test"]["student"][key][j]
    return lambda r: r["extras"]["per_activity"][activity][key][j]


def teacher_metric(key: str, j: int, activity: str | None = None) -> Callable[[dict], float]:
    if activity is None:
        return lambda t: t["test"][key][j]
    return lambda t: t["per_activity"][activity][key][j]


def ok_teachers(R: dict) -> dict[int, dict]:
    return {int(s): t for s, t in R["teachers"].items() if t.get("status") == "ok"}


class Claims:
    """Collects the checked claims: one list, rendered in the reading section and in JSON."""

    def __init__(self) -> None:
        self.items: list[dict] = []

    def add(self, table: str, claim: str, verdict: str, *, ours: Any = None, paper: Any = None,
            criterion: str | None = None, joint: str | None = None, metric: str | None = None) -> dict:
        item = {"table": table, "claim": claim, "joint": joint, "metric": metric, "paper": paper,
                "ours": ours, "criterion": criterion, "verdict": verdict}
        self.items.append(item)
        return item


def verdict_threshold(value: float | None, ok: bool | None, n: int, need_seeds: int = 1) -> str:
    if n == 0:
        return "no data (runs missing or failed)"
    if n < need_seeds:
        return f"not testable (needs ≥ {need_seeds} seeds)"
    if value is None or ok is None:
        return "no data (the quantity is undefined for these runs)"
    return "supported" if ok else "not supported"


# ================================================================================= Table 1


def table1(R: dict, C: Claims) -> tuple[dict, str]:
    students, teachers = ok_runs(R, "M3"), ok_teachers(R)
    present = [a for a in ACTIVITY_LABEL
               if any(a in (r.get("extras") or {}).get("per_activity", {}) for r in students.values())]
    rows, md_rows = [], []
    for act in ["all", *present]:
        a = None if act == "all" else act
        if a is None:
            n_cyc = R.get("n_cycles", {}).get("test")
        else:
            n_cyc = next((r["extras"]["per_activity"][a]["n_cycles"] for r in students.values()
                          if a in r["extras"]["per_activity"]), None)
        for j, jn in enumerate(JOINTS):
            e = {"activity": act, "joint": jn, "n_test_cycles": n_cyc, "paper": TABLE1.get(act, {}).get(jn)}
            for key in ("r2", "rmse", "nrmse", "pcc"):
                t, s = by_seed(teachers, teacher_metric(key, j, a)), by_seed(students, student_metric(key, j, a))
                e[key] = {"teacher": stat(t.values()), "student": stat(s.values()), "student_minus_teacher": paired(s, t)}
            rows.append(e)
            pp = e["paper"] or {}
            pair = lambda k, d: "—" if k not in pp else f"{pp[k][0]:.{d}f} / {pp[k][1]:.{d}f}"
            label = f"{ACTIVITY_LABEL.get(act, 'all activities')} (n={n_cyc})" if n_cyc is not None else ACTIVITY_LABEL.get(act, "all activities")
            md_rows.append([label if j == 0 else "", jn,
                            fs(e["r2"]["teacher"], 3), fs(e["r2"]["student"], 3), fd(e["r2"]["student_minus_teacher"], 3),
                            fs(e["rmse"]["teacher"]), fs(e["rmse"]["student"]),
                            fs(e["nrmse"]["teacher"], 2), fs(e["nrmse"]["student"], 2),
                            fs(e["pcc"]["teacher"]), fs(e["pcc"]["student"]),
                            pair("r2", 3), pair("rmse", 3), pair("nrmse", 2), f(pp.get("pcc_s"))])
            if act == "all":
                pw = TABLE1["level_walk"][jn]["r2"]
                C.add("Table 1", "the teacher is more accurate than the student (R²)",
                      verdict_better(e["r2"]["student_minus_teacher"], -1), joint=jn, metric="r2",
                      ours=e["r2"]["student_minus_teacher"], paper={"delta_student_minus_teacher_walk": pw[1] - pw[0]},
                      criterion="paired ΔR² (student − teacher) over seeds, 95 % CI excludes 0, negative")
    headers = ["task", "joint", "R² T", "R² S", "ΔR² S−T", "RMSE T", "RMSE S", "NRMSE % T", "NRMSE % S",
               "PCC T", "PCC S", "paper R² T / S", "paper RMSE T / S", "paper NRMSE T / S", "paper PCC S"]
    md = (f"Teacher (T) and full PDC-KD student M3 (S) on the test split, overall and per activity; "
          f"mean ± sd over {len(students)} student / {len(teachers)} teacher seeds (one teacher per seed). "
          "ΔR² is paired by seed, ± its 95 % CI, * where the CI excludes 0. Paper: Table 1 (Walk), Table A1 "
          "(RA, RD, SA, SD, TM); the paper gives no teacher spread.\n\n" + md_table(headers, md_rows))
    return {"rows": rows}, md


# ================================================================================= Table 2


def table2(R: dict, C: Claims) -> tuple[dict, str]:
    c = R.get("costs")
    if not c or c.get("status") != "ok":
        why = (c or {}).get("error") or "the M3 run or its teacher is missing"
        return {"status": "failed", "error": why}, f"Not measured: {why}."
    cost, lat = c["cost"], c.get("latency", {})
    sizes = []
    for name in ("teacher", "student"):
        m, p = cost[name], TABLE2[name]
        sizes.append([name, f"{m['params'] / 1e6:.4f}", "yes" if m["params"] == m["params_analytic"] else "NO",
                      f"{m['network_macs'] / 1e6:.2f}", f"{m['flops'] / 1e6:.2f}",
                      "yes" if m["flops"] == m["flops_analytic"] else "NO", f"{m.get('cwt_flops', 0) / 1e6:.2f}",
                      f(p["params_m"], 2), f(p["flops_m"], 2)])
    md = [md_table(["model", "params (M)", "2 methods agree", "MMACs (paper's 'FLOPs')", "MFLOPs counted (2×MAC, incl. CWT)",
                    "2 methods agree", "CWT MFLOPs", "paper params (M)", "paper FLOPs (M)"], sizes)]
    lrows = []
    for name, e in sorted(lat.items()):
        if e["status"] != "ok" or e.get("p50_us") is None:
            lrows.append([name, e["unit"], "—", "—", "—", "—", e.get("reason") or e["status"]])
            continue
        lrows.append([name, e["unit"], f(e["p50_us"] / 1e3, 3), f(e["p99_us"] / 1e3, 3), f(1e6 / e["p50_us"], 0),
                      f(e.get("throughput_items_per_s"), 0), f"n={e['n']}"])
    settings = c.get("bench_settings") or {}
    md.append(f"Latency: pdckd.bench (interleaved batch-1 calls, {settings.get('threads', '?')} thread(s), mode "
              f"{settings.get('mode', '?')}); FPS = 1 / p50. 'sample' rows are the streaming step model (one 200 Hz "
              f"sample per call). Paper: teacher {TABLE2['teacher']['latency_ms']} ms ({TABLE2['teacher']['fps']} FPS), "
              f"student {TABLE2['student']['latency_ms']} ms ({TABLE2['student']['fps']} FPS) on their hardware.")
    if c.get("export_note"):
        md.append(f"Note: {c['export_note']}")
    if c.get("export_error"):
        md.append(f"Student export failed, so no ONNX student rows: {c['export_error']}")
    if c.get("bench_error"):
        md.append(f"Bench failed: {c['bench_error']}")
    if lrows:
        md.append(md_table(["backend", "unit", "p50 (ms)", "p99 (ms)", "FPS (1/p50)", "batch-32 items/s", "samples"], lrows))
    t, s = cost["teacher"], cost["student"]
    ratios = {"params": t["params"] / s["params"], "macs": t["network_macs"] / max(1, s["network_macs"])}
    pr = {"params": TABLE2["teacher"]["params_m"] / TABLE2["student"]["params_m"],
          "macs": TABLE2["teacher"]["flops_m"] / TABLE2["student"]["flops_m"],
          "latency": TABLE2["teacher"]["latency_ms"] / TABLE2["student"]["latency_ms"]}
    C.add("Table 2", "the student has fewer parameters than the teacher", "supported" if ratios["params"] > 1 else "contradicted",
          ours={"ratio_teacher_over_student": ratios["params"]}, paper={"ratio": pr["params"]}, metric="params")
    C.add("Table 2", "the student needs fewer FLOPs (MACs) than the teacher", "supported" if ratios["macs"] > 1 else "contradicted",
          ours={"ratio_teacher_over_student": ratios["macs"]}, paper={"ratio": pr["macs"]}, metric="macs")
    pairs = [("teacher.ort_fp32", "student.ort_fp32"), ("teacher.torch_eager", "student.torch_eager")]
    for tn, sn in pairs:
        te, se = lat.get(tn, {}), lat.get(sn, {})
        if te.get("status") == "ok" and se.get("status") == "ok" and te.get("p50_us") and se.get("p50_us"):
            if se["p90_us"] < te["p10_us"]:
                v = "supported"
            elif se["p10_us"] > te["p90_us"]:
                v = "contradicted"
            else:
                v = "not supported (latency distributions overlap)"
            ratios[f"latency_{tn.split('.')[1]}"] = te["p50_us"] / se["p50_us"]
            C.add("Table 2", f"the student is faster than the teacher ({tn.split('.')[1]}, batch 1)", v, metric="latency",
                  ours={"teacher_p50_ms": te["p50_us"] / 1e3, "student_p50_ms": se["p50_us"] / 1e3,
                        "ratio": te["p50_us"] / se["p50_us"]}, paper={"ratio": pr["latency"]},
                  criterion="student p90 < teacher p10 (same engine, interleaved)")
    md.append("Ratios teacher / student: " + ", ".join(f"{k} {v:.1f}×" for k, v in ratios.items())
              + f" (paper: params {pr['params']:.0f}×, FLOPs {pr['macs']:.0f}×, latency {pr['latency']:.2f}×).")
    return {"status": "ok", "cost": cost, "latency": lat, "ratios": ratios, "paper_ratios": pr,
            "bench_settings": settings}, "\n\n".join(md)


# ================================================================================= Table 3

T3_GROUPS = ("M0", "M1", "M2", "M3")
T3_METRICS = ("r2", "rmse", "nrmse", "pce")
T3_COMPARISONS = (("M1", "M0"), ("M2", "M1"), ("M3", "M2"), ("M3", "M0"))


def _group_stats(R: dict, groups, metrics) -> dict:
    out = {}
    for g in groups:
        runs = ok_runs(R, g)
        out[g] = {"n_seeds": len(runs), "joints": {}}
        for j, jn in enumerate(JOINTS):
            out[g]["joints"][jn] = {k: {**stat(by_seed(runs, student_metric(k, j)).values()),
                                        "by_seed": by_seed(runs, student_metric(k, j))} for k in metrics}
    return out


def _delta(R: dict, a: str, b: str, key: str, j: int) -> dict:
    return paired(by_seed(ok_runs(R, a), student_metric(key, j)), by_seed(ok_runs(R, b), student_metric(key, j)))


def table3(R: dict, C: Claims) -> tuple[dict, str]:
    gs = _group_stats(R, T3_GROUPS, T3_METRICS)
    rows = []
    for g in T3_GROUPS:
        for jn in JOINTS:
            m, p = gs[g]["joints"][jn], TABLE3[g][jn]
            rows.append([GROUP_LABEL[g] if jn == "hip" else "", jn, *(fs(m[k], METRIC_DIGITS[k]) for k in T3_METRICS),
                         *(fp(p[k], METRIC_DIGITS[k]) for k in T3_METRICS)])
    floor = {jn: stat(by_seed(ok_runs(R, "M0") or ok_runs(R, "M3"), lambda r, j=j: r["test"]["student"]["pce_target"][j]).values())
             for j, jn in enumerate(JOINTS)}
    rows.append(["true torques (labels)", "", "", "", "", ", ".join(f"{jn} {f(floor[jn]['mean'])}" for jn in JOINTS),
                 "", "", "", ""])
    md = ["Test split, all activities pooled; mean ± sd over seeds (n per group: "
          + ", ".join(f"{g} {gs[g]['n_seeds']}" for g in T3_GROUPS) + "). Paper: Table 3 (level walk, 10 runs).",
          md_table(["method", "joint", "R²", "RMSE", "NRMSE %", "PCE", "paper R²", "paper RMSE", "paper NRMSE %", "paper PCE"], rows),
          "PCE is the part of a prediction no rigid body of the distal segment explains (pdckd.core.metrics); the last row "
          "is the same quantity for the true torques, the reference level the data set. A PCE below it means a prediction "
          "smoother than the truth (e.g. an underfit one), not a better one: read PCE together with R²/RMSE."]
    effects, erows = {}, []
    for a, b in T3_COMPARISONS:
        for j, jn in enumerate(JOINTS):
            cell = {k: _delta(R, a, b, k, j) for k in T3_METRICS}
            pap = {k: TABLE3[a][jn][k][0] - TABLE3[b][jn][k][0] for k in T3_METRICS}
            effects[f"{a}-{b}/{jn}"] = {"ours": cell, "paper": pap}
            erows.append([f"{a} − {b}" if j == 0 else "", jn, *(fd(cell[k], METRIC_DIGITS[k]) for k in T3_METRICS),
                          *(f(pap[k], METRIC_DIGITS[k], sign=True) for k in T3_METRICS)])
    md.append("Paired differences (± 95 % CI over seeds, * = CI excludes 0):")
    md.append(md_table(["comparison", "joint", "ΔR²", "ΔRMSE", "ΔNRMSE", "ΔPCE", "paper ΔR²", "paper ΔRMSE",
                        "paper ΔNRMSE", "paper ΔPCE"], erows))
    for j, jn in enumerate(JOINTS):
        e = effects[f"M1-M0/{jn}"]
        C.add("Table 3", "output KD alone (M1 vs M0) changes R² only marginally", verdict_marginal(e["ours"]["r2"], R2_MARGIN),
              joint=jn, metric="r2", ours=e["ours"]["r2"], paper={"delta": e["paper"]["r2"]},
              criterion=f"95 % CI of ΔR² within ±{R2_MARGIN}")
    for j, jn in enumerate(JOINTS[1:], start=1):
        e = effects[f"M2-M1/{jn}"]
        C.add("Table 3", "parameter-geometry alignment (M2 vs M1) raises R² of knee and ankle",
              verdict_better(e["ours"]["r2"], +1), joint=jn, metric="r2", ours=e["ours"]["r2"],
              paper={"delta": e["paper"]["r2"]}, criterion="paired ΔR² > 0, CI excludes 0")
    for j, jn in enumerate(JOINTS):
        e = effects[f"M3-M0/{jn}"]
        C.add("Table 3", "full PDC-KD (M3 vs M0) lowers PCE (paper text; its own table shows this for the hip only)",
              verdict_better(e["ours"]["pce"], -1), joint=jn, metric="pce", ours=e["ours"]["pce"],
              paper={"delta": e["paper"]["pce"]}, criterion="paired ΔPCE < 0, CI excludes 0")
        C.add("Table 3", "full PDC-KD (M3 vs M0) keeps accuracy (R² not worse)", verdict_not_worse(e["ours"]["r2"], +1, R2_MARGIN),
              joint=jn, metric="r2", ours=e["ours"]["r2"], paper={"delta": e["paper"]["r2"]},
              criterion=f"95 % CI of ΔR² above −{R2_MARGIN}")
    return {"groups": gs, "effects": effects, "pce_of_labels": floor}, "\n\n".join(md)


# ================================================================================= Table 4


def table4(R: dict, C: Claims) -> tuple[dict, str]:
    out, rows = {}, []
    for phys, group in (("naive", "M3-naive"), ("robust", "M3")):
        runs = ok_runs(R, group)
        out[phys] = {"group": group, "n_seeds": len(runs), "joints": {}}
        for j, jn in enumerate(JOINTS):
            v = {k: by_seed(runs, student_metric(k, j)) for k in ("pce", "peak_error_mean", "peak_error_max", "rmse")}
            e = {k: {**stat(x.values()), "by_seed": x} for k, x in v.items()}
            e.update(cv_pce_pct=cv_pct(v["pce"].values()), cv_rmse_pct=cv_pct(v["rmse"].values()),
                     cv_peak_pct=cv_pct(v["peak_error_mean"].values()))
            out[phys]["joints"][jn] = e
            p = TABLE4[phys][jn]
            rows.append([("Naïve physics (unconstrained I)" if phys == "naive" else "Robust physics (Cholesky SPD)") if j == 0 else "",
                         jn, fs(e["pce"]), fs(e["peak_error_mean"]), fs(e["peak_error_max"]), f(e["cv_pce_pct"], 2),
                         f(e["cv_rmse_pct"], 2), fp(p["pce"]), f(p["peak"]), f(p["cv_pct"], 2)])
    md = [f"Full student M3 with the two physics formulations, same protocol otherwise; test split, all activities; "
          f"n seeds: naïve {out['naive']['n_seeds']}, robust {out['robust']['n_seeds']}. Peak Error = |error| at each cycle's "
          "true torque extremum (mean and max over cycles). CV across seeds in %. Paper: Table 4 (level walk); its "
          "'Stability (CV)' matches the CV of PCE implied by its ± values.",
          md_table(["physics", "joint", "PCE", "Peak Error mean", "Peak Error max", "CV PCE %", "CV RMSE %",
                    "paper PCE", "paper Peak Error", "paper CV %"], rows)]
    deltas, drows = {}, []
    for j, jn in enumerate(JOINTS):
        d = {k: _delta(R, "M3", "M3-naive", k, j) for k in ("pce", "peak_error_mean", "peak_error_max", "rmse")}
        deltas[jn] = d
        drows.append([jn, fd(d["pce"]), fd(d["peak_error_mean"]), fd(d["peak_error_max"]), fd(d["rmse"]),
                      f(TABLE4["robust"][jn]["pce"][0] - TABLE4["naive"][jn]["pce"][0], 3, True),
                      f(TABLE4["robust"][jn]["peak"] - TABLE4["naive"][jn]["peak"], 3, True)])
        C.add("Table 4", "robust (SPD) physics lowers Peak Error vs naïve", verdict_better(d["peak_error_mean"], -1),
              joint=jn, metric="peak_error_mean", ours=d["peak_error_mean"],
              paper={"delta": TABLE4["robust"][jn]["peak"] - TABLE4["naive"][jn]["peak"]},
              criterion="paired ΔPeak (robust − naïve) < 0, CI excludes 0")
    md.append("Robust − naïve, paired by seed (± 95 % CI, * = resolved):")
    md.append(md_table(["joint", "ΔPCE", "ΔPeak mean", "ΔPeak max", "ΔRMSE", "paper ΔPCE", "paper ΔPeak"], drows))
    for phys in ("naive", "robust"):
        cvs = [out[phys]["joints"][jn]["cv_pce_pct"] for jn in JOINTS]
        worst = None if any(c is None for c in cvs) else max(cvs)
        C.add("Table 4", f"{phys} physics is stable across seeds (CV of PCE < 1 %)",
              verdict_threshold(worst, None if worst is None else worst < 1.0, out[phys]["n_seeds"], 2),
              metric="cv_pce_pct", ours={"cv_pce_pct": dict(zip(JOINTS, cvs))},
              paper={"cv_pct": {jn: TABLE4[phys][jn]["cv_pct"] for jn in JOINTS}}, criterion="max over joints < 1 %")
    out["robust_minus_naive"] = deltas
    return out, "\n\n".join(md)


# ================================================================================= Table 6

T6_METHODS = (("teacher", "Teacher"), ("M0", "Student (no KD) = M0"), ("larger", "Larger Student"),
              ("fitnets", "FitNets"), ("M3", "PDC-KD (M3)"))
T6_METRICS = ("r2", "rmse", "pce", "peak_error_mean")


def table6(R: dict, C: Claims) -> tuple[dict, str]:
    out, rows = {}, []
    teachers = ok_teachers(R)
    for key, label in T6_METHODS:
        runs = teachers if key == "teacher" else ok_runs(R, key)
        get = teacher_metric if key == "teacher" else student_metric
        out[key] = {"label": label, "n_seeds": len(runs), "params": R.get("params", {}).get(key), "joints": {}}
        for j, jn in enumerate(JOINTS):
            e = {k: stat(by_seed(runs, get(k, j)).values()) for k in T6_METRICS}
            out[key]["joints"][jn] = e
            p = TABLE6_HIP[key] if jn == "hip" else {}
            prm = out[key]["params"]
            rows.append([label if j == 0 else "", f"{prm / 1e6:.3f}" if (prm and j == 0) else "", jn,
                         *(fs(e[k], METRIC_DIGITS[k]) for k in T6_METRICS),
                         *(fp(p.get(k if k != "peak_error_mean" else "peak"), METRIC_DIGITS[k]) if p else "" for k in T6_METRICS)])
    md = ["Baselines under the same protocol (data, epochs, seeds, optimiser); test split, all activities, all joints "
          "(the paper shows the hip only, level walk). Params in millions (student models as trained, adapter included).",
          md_table(["method", "params (M)", "joint", "R²", "RMSE", "PCE", "Peak Error", "paper R² (hip)", "paper RMSE (hip)",
                    "paper PCE (hip)", "paper Peak Error (hip)"], rows)]
    deltas, drows = {}, []
    for other in ("larger", "fitnets", "M3"):
        for j, jn in enumerate(JOINTS):
            d = {k: _delta(R, other, "M0", k, j) for k in T6_METRICS}
            deltas[f"{other}-M0/{jn}"] = d
            drows.append([f"{other} − M0" if j == 0 else "", jn, *(fd(d[k], METRIC_DIGITS[k]) for k in T6_METRICS)])
    md.append("Differences to Student (no KD), paired by seed (± 95 % CI, * = resolved):")
    md.append(md_table(["comparison", "joint", "ΔR²", "ΔRMSE", "ΔPCE", "ΔPeak Error"], drows))
    ph = TABLE6_HIP
    for j, jn in enumerate(JOINTS):
        d = deltas[f"M3-M0/{jn}"]
        C.add("Table 6", "PDC-KD lowers Peak Error vs Student (no KD) (paper, hip: −63 %)",
              verdict_better(d["peak_error_mean"], -1), joint=jn, metric="peak_error_mean", ours=d["peak_error_mean"],
              paper={"delta_hip": ph["M3"]["peak"] - ph["M0"]["peak"]}, criterion="paired ΔPeak < 0, CI excludes 0")
        C.add("Table 6", "larger student gives no R² gain over Student (no KD)", verdict_no_gain(deltas[f"larger-M0/{jn}"]["r2"], +1, R2_MARGIN),
              joint=jn, metric="r2", ours=deltas[f"larger-M0/{jn}"]["r2"],
              paper={"delta_hip": ph["larger"]["r2"][0] - ph["M0"]["r2"][0]}, criterion=f"95 % CI of ΔR² below +{R2_MARGIN}")
        C.add("Table 6", "FitNets gives no R² gain over Student (no KD)", verdict_no_gain(deltas[f"fitnets-M0/{jn}"]["r2"], +1, R2_MARGIN),
              joint=jn, metric="r2", ours=deltas[f"fitnets-M0/{jn}"]["r2"],
              paper={"delta_hip": ph["fitnets"]["r2"][0] - ph["M0"]["r2"][0]}, criterion=f"95 % CI of ΔR² below +{R2_MARGIN}")
    out["deltas"] = deltas
    return out, "\n\n".join(md)


# ================================================================================= Table A3


def tableA3(R: dict, C: Claims) -> tuple[dict, str]:
    out, rows = {}, []
    for g in R["groups"]:
        runs = ok_runs(R, g)
        get = lambda key: stat(by_seed(runs, lambda r: r["timing"].get(key)).values())
        res = lambda key: stat(by_seed(runs, lambda r: (r.get("resources") or {}).get(key)).values())
        e = {"n_seeds": len(runs), "fisher_seconds": get("fisher_seconds"), "svd_seconds": get("svd_seconds"),
             "train_seconds": get("train_seconds"), "total_seconds": get("total_seconds"),
             "peak_rss_mb": res("peak_rss_mb"), "start_rss_mb": res("start_rss_mb")}
        out[g] = e
        rows.append([GROUP_LABEL[g], f(e["fisher_seconds"]["mean"], 3), f(e["svd_seconds"]["mean"], 4),
                     fs(e["train_seconds"], 1), fs(e["total_seconds"], 1), fs(e["peak_rss_mb"], 0), fs(e["start_rss_mb"], 0)])
    teachers = ok_teachers(R)
    tt = stat(by_seed(teachers, lambda t: t.get("train_seconds")).values())
    trss = stat(by_seed(teachers, lambda t: t.get("peak_rss_mb")).values())
    out["teacher"] = {"train_seconds": tt, "peak_rss_mb": trss, "n_seeds": len(teachers)}
    rows.append(["Teacher (once per seed)", "", "", fs(tt, 1), "", fs(trss, 0), ""])
    out["report_wall_seconds"] = R.get("wall_seconds")
    p = TABLEA3
    md = [f"Wall-clock seconds on this machine ({R.get('machine', {}).get('threads_per_worker', '?')} torch thread(s) per run, "
          f"{R.get('machine', {}).get('workers', '?')} run(s) in parallel), {R['epochs']['student']} student / "
          f"{R['epochs']['teacher']} teacher epochs; mean (± sd) over seeds. Peak memory = peak RSS of the run's own "
          "process (CPU; includes the ~torch runtime shown as start RSS). One student predicts all three joints here; "
          "the paper trains one per joint (its figures are per joint, on a GPU).",
          md_table(["run", "Fisher precompute (s)", "SVD (s)", "student training (s)", "whole run (s)", "peak RSS (MB)",
                    "RSS at start (MB)"], rows),
          f"Paper (Table A3): Fisher {fp(p['fisher_s_per_joint'], 2)} s per joint, SVD {fp(p['svd_s_per_joint'], 2)} s, "
          f"student training {fp(p['student_train_s_per_joint_200_epochs'], 1)} s per joint (200 epochs), peak GPU memory "
          f"{p['peak_gpu_mem_mb']} MB (max {p['peak_gpu_mem_mb_max']}), ≈{p['total_offline_min_10runs_3joints']} min for "
          "10 runs × 3 joints."]
    m3 = out.get("M3", {})
    if m3 and m3.get("n_seeds"):
        over = (m3["fisher_seconds"]["mean"] or 0) + (m3["svd_seconds"]["mean"] or 0)
        frac = 100 * over / m3["train_seconds"]["mean"] if m3["train_seconds"]["mean"] else None
        C.add("Table A3", "the offline overhead of Fisher + SVD is small next to training (paper: 0.3 %)",
              verdict_threshold(frac, None if frac is None else frac < 10.0, m3["n_seeds"]), metric="overhead_pct",
              ours={"fisher_plus_svd_pct_of_training": frac}, paper={"pct": 100 * 0.52 / 166.1},
              criterion="(Fisher + SVD) < 10 % of the student's training time")
    return out, "\n\n".join(md)


# ================================================================================= KD gain vs student size

KD_SIZE_METRICS = (("r2", "ΔR²", +1), ("rmse", "ΔRMSE", -1), ("pce", "ΔPCE", -1), ("peak_error_mean", "ΔPeak Error", -1))
KD_SIZE_TITLE = "KD gain vs student size"


def kd_size_cells(R: dict, sizes: Iterable[int], base_hidden: int) -> dict[int, dict[str, dict[int, dict]]]:
    """{hidden: {"M0"|"M3": {seed: test metrics of the student}}} from a report's runs; the preset's
    own size is the protocol's M0/M3 groups, the others the ``M0-h<H>``/``M3-h<H>`` groups."""
    cells = {}
    for h in sizes:
        cells[int(h)] = {v: {s: r["test"]["student"] for s, r in ok_runs(R, v if h == base_hidden else size_group(v, h)).items()}
                         for v in ("M0", "M3")}
    return cells


def kd_gain_by_size(cells: dict[int, dict[str, dict[int, dict]]], C: Claims | None = None) -> tuple[dict, str]:
    """The table "KD gain vs student size": PDC-KD (M3) minus labels only (M0), paired by seed, per
    student size and joint, for R², RMSE, PCE and the mean peak error (± 95 % CI, * = excludes 0).

    Args:
        cells: {hidden: {"M0": {seed: test metrics}, "M3": {seed: test metrics}}}; metrics as
            pdckd.core.metrics.evaluate returns them (per-joint lists).
        C: if given, one claim per size and joint ("PDC-KD raises R² over labels only").
    """
    out, rows = {}, []
    for h in sorted(cells):
        m0, m3 = cells[h].get("M0", {}), cells[h].get("M3", {})
        for j, jn in enumerate(JOINTS):
            get = lambda key: (lambda t: t[key][j])
            cell = {key: paired(by_seed(m3, get(key)), by_seed(m0, get(key))) for key, _, _ in KD_SIZE_METRICS}
            r2m0, r2m3 = (stat(by_seed(x, get("r2")).values()) for x in (m0, m3))
            out[f"h{h}/{jn}"] = {"hidden": h, "joint": jn, "M0_r2": r2m0, "M3_r2": r2m3, **cell}
            rows.append([str(h) if j == 0 else "", jn, fs(r2m0, 4), fs(r2m3, 4),
                         *(fd(cell[key], METRIC_DIGITS[key]) for key, _, _ in KD_SIZE_METRICS)])
            if C is not None:
                C.add(KD_SIZE_TITLE, f"PDC-KD (M3) raises R² over labels only (M0) at hidden {h}",
                      verdict_better(cell["r2"], +1), joint=jn, metric="r2", ours=cell["r2"],
                      criterion="paired ΔR² > 0, CI excludes 0")
    n = sorted({len(c.get(v, {})) for c in cells.values() for v in ("M0", "M3")})
    md = [f"Test split; M3 − M0 paired by seed (same seed ⇒ same teacher and data order), ± = 95 % CI half-width "
          f"(t, n − 1 d.o.f.), * = CI excludes 0; seeds per cell: {', '.join(map(str, n)) or '0'}. Better is "
          "ΔR² > 0 and ΔRMSE, ΔPCE, ΔPeak Error < 0.",
          md_table(["hidden", "joint", "M0 R²", "M3 R²", *(lab for _, lab, _ in KD_SIZE_METRICS)], rows)]
    return out, "\n\n".join(md)


TEACHER_GAIN_METRICS = (("r2", "ΔR²", +1), ("rmse", "ΔRMSE", -1))
TEACHER_GAIN_TITLE = "Teacher vs labels-only student"


def teacher_gain_by_size(teachers: dict[int, dict], m0: dict[int, dict[int, dict]]) -> tuple[dict, str]:
    """The table "Teacher vs labels-only student": teacher minus M0, paired by seed, per student size
    and joint, for R² and RMSE (issue 11: the teacher earns its place only where it beats the
    labels-only student on both, every joint, with a 95 % CI that excludes 0).

    Args:
        teachers: {seed: the seed's teacher test metrics} (one teacher per seed, every size shares it).
        m0: {hidden: {seed: the M0 student's test metrics}}, same test split as the teachers'.

    Returns ``({"h<H>/<joint>": {"r2": paired, "rmse": paired, "teacher_better": bool}}, markdown)``;
    ``teacher_better`` is True only when both intervals exclude 0 on the teacher's side.
    """
    out, rows = {}, []
    for h in sorted(m0):
        for j, jn in enumerate(JOINTS):
            get = lambda key: (lambda t: t[key][j])
            cell = {key: paired(by_seed(teachers, get(key)), by_seed(m0[h], get(key))) for key, _, _ in TEACHER_GAIN_METRICS}
            better = all(verdict_better(cell[key], sign) == "supported" for key, _, sign in TEACHER_GAIN_METRICS)
            out[f"h{h}/{jn}"] = {"hidden": h, "joint": jn, **cell, "teacher_better": better}
            rows.append([str(h) if j == 0 else "", jn, f(cell["r2"]["a_mean"], 4), f(cell["r2"]["b_mean"], 4),
                         *(fd(cell[key], METRIC_DIGITS[key]) for key, _, _ in TEACHER_GAIN_METRICS),
                         "yes" if better else "no"])
    n = sorted({c["r2"]["n"] for c in out.values()})
    md = [f"Test split; teacher − M0 paired by seed, ± = 95 % CI half-width (t, n − 1 d.o.f.), * = CI excludes 0; "
          f"seeds per cell: {', '.join(map(str, n)) or '0'}. \"beats\" = ΔR² > 0 and ΔRMSE < 0, both resolved.",
          md_table(["M0 hidden", "joint", "teacher R²", "M0 R²", *(lab for _, lab, _ in TEACHER_GAIN_METRICS), "beats"],
                   rows)]
    return out, "\n\n".join(md)


# ================================================================================= Table A4


def tableA4(R: dict, C: Claims) -> tuple[dict, str]:
    runs = {s: r for s, r in ok_runs(R, "M3").items() if (r.get("extras") or {}).get("noise")}
    if not runs:
        return {"n_seeds": 0}, "No M3 run finished: nothing to show."
    sigmas = next(iter(runs.values()))["extras"]["noise"]["sigmas"]
    out, rows = {"n_seeds": len(runs), "sigmas": sigmas, "rows": []}, []
    for i, s in enumerate(sigmas):
        e = {"sigma": s, "joints": {}}
        cells = []
        for j, jn in enumerate(JOINTS):
            rm = by_seed(runs, lambda r: r["extras"]["noise"]["rows"][i]["rmse"][j])
            pc = by_seed(runs, lambda r: r["extras"]["noise"]["rows"][i]["pce"][j])
            rm0 = by_seed(runs, lambda r: r["extras"]["noise"]["rows"][0]["rmse"][j])
            pc0 = by_seed(runs, lambda r: r["extras"]["noise"]["rows"][0]["pce"][j])
            rel_r = {k: 100 * (rm[k] / rm0[k] - 1) for k in rm if k in rm0 and rm0[k] > 0}
            rel_p = {k: 100 * (pc[k] / pc0[k] - 1) for k in pc if k in pc0 and pc0[k] > 0}
            e["joints"][jn] = {"rmse": stat(rm.values()), "pce": stat(pc.values()), "rmse_change_pct": stat(rel_r.values()),
                               "pce_change_pct": stat(rel_p.values()), "rmse_by_seed": rm}
            pr = TABLEA4.get(s, {}).get(jn)
            cells += [fs(e["joints"][jn]["rmse"]), f(e["joints"][jn]["rmse_change_pct"]["mean"], 1, True),
                      fs(e["joints"][jn]["pce"]), f(pr[0]) if pr else "—", f(pr[1]) if pr else "—"]
        out["rows"].append(e)
        rows.append([f"{s:g}", *cells])
    hdr = ["σ"] + [f"{jn} {c}" for jn in JOINTS for c in ("RMSE", "ΔRMSE %", "PCE", "paper RMSE", "paper PCE")]
    md = [f"M3 student, Gaussian noise added to the raw IMU at inference, σ × each channel's training-split std "
          f"(normalised units); one fixed noise draw for all runs; test split, all activities; {len(runs)} seeds. "
          "PCE is checked against the clean IMU's kinematics, so it moves only through the prediction. "
          "Paper: Table A4 (ramp ascent).", md_table(hdr, rows)]
    i02 = sigmas.index(0.2) if 0.2 in sigmas else None
    if i02 is not None:
        worst = max(out["rows"][i02]["joints"][jn]["rmse_change_pct"]["mean"] or 0 for jn in JOINTS)
        C.add("Table A4", "RMSE degrades by < 7 % for σ ≤ 0.2", verdict_threshold(worst, worst < 7.0, len(runs)),
              metric="rmse_change_pct", ours={"worst_joint_rmse_change_pct_at_0.2": worst},
              paper={"rmse_change_pct_at_0.2": {jn: 100 * (TABLEA4[0.2][jn][0] / TABLEA4[0.0][jn][0] - 1) for jn in JOINTS}},
              criterion="mean over seeds, worst joint, σ = 0.2")
    worst_p = max(abs(e["joints"][jn]["pce_change_pct"]["mean"] or 0) for e in out["rows"] for jn in JOINTS)
    C.add("Table A4", "PCE changes by < 1 % across noise levels", verdict_threshold(worst_p, worst_p < 1.0, len(runs)),
          metric="pce_change_pct", ours={"max_abs_pce_change_pct": worst_p},
          paper={"max_abs_pce_change_pct": max(abs(100 * (TABLEA4[s][jn][1] / TABLEA4[0.0][jn][1] - 1))
                                               for s in TABLEA4 for jn in JOINTS)},
          criterion="max over σ and joints of |mean relative change|")
    if 1.0 in sigmas and i02 is not None:
        i1 = sigmas.index(1.0)
        for j, jn in enumerate(JOINTS):
            p = paired(by_seed(runs, lambda r: r["extras"]["noise"]["rows"][i1]["rmse"][j]),
                       by_seed(runs, lambda r: r["extras"]["noise"]["rows"][i02]["rmse"][j]))
            C.add("Table A4", "performance degrades substantially at σ = 1.0 (RMSE above σ = 0.2)", verdict_better(p, +1),
                  joint=jn, metric="rmse", ours=p,
                  paper={"delta": TABLEA4[1.0][jn][0] - TABLEA4[0.2][jn][0]}, criterion="paired ΔRMSE > 0, CI excludes 0")
    return out, "\n\n".join(md)


# ================================================================================= figure claims


def figure_claims(R: dict, C: Claims) -> dict:
    """Numbers behind Figs 7, 8, 10 and the paper's statements about them."""
    out: dict[str, Any] = {}
    m3 = ok_runs(R, "M3")
    # Fig. 7: val PCE, first vs last epoch
    first = {j: by_seed(m3, lambda r: r["history"][0]["val"]["pce"][j]) for j in range(len(JOINTS))}
    last = {j: by_seed(m3, lambda r: r["history"][-1]["val"]["pce"][j]) for j in range(len(JOINTS))}
    out["fig7"] = {}
    for j, jn in enumerate(JOINTS):
        p = paired(last[j], first[j])
        out["fig7"][jn] = {"first": stat(first[j].values()), "last": stat(last[j].values()), "last_minus_first": p}
        C.add("Fig. 7", "PCE decreases during training", verdict_better(p, -1), joint=jn, metric="val_pce", ours=p,
              paper={"final_pce_ramp_ascent": FIG7_FINAL_PCE[jn]}, criterion="paired (last − first epoch) < 0, CI excludes 0")
    # Fig. 8: learned inertia of the robust M3 runs
    out["fig8"] = {}
    phys = [r["extras"]["physics"] for r in m3.values() if (r.get("extras") or {}).get("physics", {}).get("I") is not None]
    if phys:
        A = np.stack([np.asarray(p["I"], dtype=np.float64) for p in phys])  # (S, J, 3, 3)
        mean, sd = A.mean(0), (A.std(0, ddof=1) if len(A) > 1 else None)
        # the initial value (pdckd.core.physics: L = identity, I = scale·(L Lᵀ + eps·1)): the matrices are
        # compared with it, since an inertia that never moved is "consistent across seeds" trivially
        p0 = phys[0]
        scale, eps = p0.get("inertia_scale"), p0.get("eps") or 0.0
        I0 = None if scale is None else scale * (1.0 + (eps if p0.get("variant") == "robust" else 0.0)) * np.eye(3)
        for j, jn in enumerate(JOINTS):
            M = mean[j]
            diag, off = np.abs(np.diag(M)), np.abs(M - np.diag(np.diag(M))).sum(1)
            dominant = bool(np.all(diag > off))
            rel_sd = None if sd is None else float(np.max(sd[j].diagonal() / np.maximum(diag, 1e-12)))
            moved = None if I0 is None else float(np.abs(A[:, j] - I0).max() / np.abs(I0).max())
            out["fig8"][jn] = {"mean": M.tolist(), "sd": None if sd is None else sd[j].tolist(), "initial": I0,
                               "row_diagonally_dominant": dominant, "max_rel_sd_diagonal": rel_sd,
                               "max_rel_change_from_initial": moved}
            still = moved is not None and moved < 0.01
            C.add("Fig. 8", "the learned inertia's diagonal dominates",
                  "not testable (the inertia stayed within 1 % of its diagonal initial value)" if still
                  else ("supported" if dominant else "not supported"),
                  joint=jn, metric="inertia", ours={"row_diagonally_dominant": dominant, "max_rel_change_from_initial": moved,
                                                    "n_seeds": len(A)},
                  criterion="mean over seeds is strictly row diagonally dominant, and moved ≥ 1 % from its initial value")
            C.add("Fig. 8", "the learned inertia varies little across seeds",
                  "not testable (the inertia stayed within 1 % of its initial value)" if still and len(A) > 1 else
                  verdict_threshold(rel_sd, None if rel_sd is None else rel_sd < 0.10, len(A), 2), joint=jn,
                  metric="inertia_sd", ours={"max_rel_sd_diagonal": rel_sd, "max_rel_change_from_initial": moved},
                  criterion="sd < 10 % of |mean| on the diagonal, and moved ≥ 1 % from its initial value")
    # Fig. 10: RMSE CV across seeds
    out["fig10"] = {}
    for j, jn in enumerate(JOINTS):
        rm = by_seed(m3, student_metric("rmse", j))
        pk = by_seed(m3, student_metric("peak_error_mean", j))
        cv = cv_pct(rm.values())
        out["fig10"][jn] = {"rmse": rm, "peak_error_mean": pk, "rmse_cv_pct": cv, "peak_cv_pct": cv_pct(pk.values())}
        C.add("Fig. 10", "RMSE varies little across seeds (paper CV 2–5 %)",
              verdict_threshold(cv, None if cv is None else cv < 5.0, len(rm), 2), joint=jn, metric="rmse_cv_pct",
              ours={"rmse_cv_pct": cv}, paper={"rmse_cv_pct": FIG10_RMSE_CV_PCT[jn]}, criterion="CV of RMSE < 5 %")
    return out


def claims_markdown(C: Claims) -> str:
    rows = []
    for c in C.items:
        o = c["ours"] or {}
        if isinstance(o, dict) and "delta" in o:
            ours = fd(o, 4)
        elif isinstance(o, dict):
            ours = ", ".join(f"{k}={short(v)}" for k, v in o.items())
        else:
            ours = short(o)
        paper = ", ".join(f"{k}={short(v)}" for k, v in (c["paper"] or {}).items())
        rows.append([c["table"], c["claim"], c["joint"] or "", ours, paper or "—", c["verdict"]])
    return md_table(["source", "paper's claim", "joint", "ours", "paper", "verdict on our data"], rows)


def tally(C: Claims) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in C.items:
        k = c["verdict"].split(" (")[0]
        out[k] = out.get(k, 0) + 1
    return out
