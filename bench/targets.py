"""The issue's latency targets, evaluated on one bench document (reported, never asserted in tests).

Each target is measured, not assumed: where a backend did not run, the target's ``met`` is None and
the note says why. Ratios compare p50s measured interleaved in the same run.
"""

from __future__ import annotations

import math
import statistics


def _p50(doc: dict, backend: str) -> float | None:
    e = doc["latency"].get(backend)
    return e["batch1"]["p50_us"] if e and e.get("status") == "ok" and "batch1" in e else None


def _why(doc: dict, *backends: str) -> str:
    for b in backends:
        e = doc["latency"].get(b)
        if not e or e.get("status") != "ok":
            return f"{b}: {e.get('status') if e else 'absent'} ({e.get('reason') if e else 'not in run'})"
    return ""


def _target(name: str, goal: str, measured: float | None, unit: str, met: bool | None, note: str) -> dict:
    return {"name": name, "target": goal, "measured": measured, "unit": unit, "met": met, "note": note}


def evaluate(doc: dict) -> list[dict]:
    out = []
    fp32 = _p50(doc, "student.ort_fp32")
    out.append(_target("student ort fp32 p50", "<= 500 us per cycle", fp32, "us",
                       None if fp32 is None else fp32 <= 500.0,
                       _why(doc, "student.ort_fp32") if fp32 is None else f"{fp32 / 500.0:.2f}x the target"))
    ov = _p50(doc, "student.openvino_f32")
    r = None if fp32 is None or ov is None else ov / fp32
    out.append(_target("ort fp32 faster than OpenVINO f32", "openvino p50 / ort p50 > 1", r, "x",
                       None if r is None else r > 1.0, _why(doc, "student.ort_fp32", "student.openvino_f32")))
    eager = _p50(doc, "student.torch_eager")
    r = None if fp32 is None or eager is None else eager / fp32
    out.append(_target("ort fp32 vs PyTorch eager", "eager p50 / ort p50 >= 4", r, "x",
                       None if r is None else r >= 4.0, _why(doc, "student.ort_fp32", "student.torch_eager")))
    out += _reduction_targets(doc, fp32, eager)
    out.append(_accuracy_target(doc.get("accuracy")))
    step = _p50(doc, "student.ort_step")
    out.append(_target("step model p50", "<= 30 us per sample", step, "us", None if step is None else step <= 30.0,
                       _why(doc, "student.ort_step") if step is None else f"{step / 30.0:.2f}x the target"))
    ps = doc.get("per_sample")
    if ps is not None:
        new = ps["phase_grid"]["new_us_per_sample"]["p50_us"]
        out.append(_target("per-sample path p50 (one wearer)", "<= 10 us per 200 Hz sample", new, "us", new <= 10.0,
                           f"old path {ps['phase_grid']['old_us_per_sample']['p50_us']:.1f} us in the same run; "
                           f"{ps['tick_samples']}-sample packets"))
    out += evaluate_gateway(doc)
    cold_b = next((b for b in ("student.runtime", "student.ort_fp32")
                   if doc["latency"].get(b, {}).get("status") == "ok"), None)
    cold = doc["latency"][cold_b]["cold_start"]["total_ms"] if cold_b else None
    out.append(_target("cold start", "<= 100 ms (session creation + first call)", cold, "ms",
                       None if cold is None else cold <= 100.0,
                       f"{cold_b}, median of {doc['latency'][cold_b]['cold_start']['repeats']}" if cold_b
                       else _why(doc, "student.ort_fp32")))
    return out


def evaluate_gateway(doc: dict) -> list[dict]:
    """The gateway sections' targets (issues 14 and 22), all ratios inside one run."""
    out = []
    mw = doc.get("multi_wearer")
    if mw is not None and "32" in mw["model_calls"]:
        r = mw["model_calls"]["32"]["tick_model_speedup"]
        out.append(_target("N=32 wearers: batched vs separate calls", ">= 3x throughput", r, "x", r >= 3.0,
                           "a tick's model work (steps + 1/22 of a cycle per wearer), batched vs the old separate calls"))
    e2e = (mw or {}).get("end_to_end", {})
    if "32" in e2e:
        r = e2e["32"].get("speedup_cpu", e2e["32"]["speedup"])
        out.append(_target("N=32 end to end vs separate estimators", ">= 3x", r, "x", r >= 3.0,
                           f"CPU time, same run, interleaved tick by tick (wall clock {e2e['32']['speedup']:.2f}x)"))
    if "1" in e2e:
        out.append(_not_slower_target(e2e["1"]))
    if e2e:
        big = max(e2e, key=int)
        w = e2e[big]["batched"].get("wearers_per_core")
        if w is not None:
            out.append(_target("wearers per core at 200 Hz", ">= 1000", w, "wearers", w >= 1000.0,
                               f"end to end at N={big}, per-sample mode: wearer-seconds per CPU-second"))
    ps = doc.get("per_sample")
    if ps is not None and "one_step_call_us" in ps:
        c = ps["one_step_call_us"]
        new, old = c["new_one_step"]["p50_us"], c["old_session_run"]["p50_us"]
        out.append(_target("one-sample packet (one grid step) vs the old step call", "<= old p50", new / old, "x",
                           new <= old, f"new {new:.1f} us vs old {old:.1f} us p50, same run"))
    svc = doc.get("service")
    if svc is not None:
        for p, n in svc["capacity"].items():
            out.append(_target(f"service capacity, {p} gateway process(es)", "largest N with p99 <= 50 ms, no loss",
                               n, "wearers", None, "loopback, measured with the load generator in the same run"))
    return out


#: one-sided sign-test level at which "slower" counts as resolved
SLOWER_ALPHA = 0.05


def sign_test_slower(batched: list[float], separate: list[float]) -> tuple[int, float]:
    """(k, p): in how many of the paired passes the batched path took more CPU than the separate one,
    and P(X >= k) for X ~ Binomial(n, 1/2), the chance of that many or more if neither is slower.

    Raises:
        ValueError: lists of different lengths, or empty.
    """
    if len(batched) != len(separate) or not batched:
        raise ValueError(f"need paired passes, got {len(batched)} batched and {len(separate)} separate")
    n = len(batched)
    k = sum(b > s for b, s in zip(batched, separate))
    return k, sum(math.comb(n, i) for i in range(k, n + 1)) / 2 ** n


def _not_slower_target(rec: dict) -> dict:
    """N = 1: "not slower" is a claim about two paths that run the same code (one dict lookup apart),
    so a single ratio's last digit is noise (measured 0.98-1.02 over bench runs, 0.9999 in one marked
    "no"). With the passes' paired CPU times it is met unless slower is resolved: the batched path
    slower in so many of the interleaved passes that a sign test gives p < SLOWER_ALPHA. The value
    shown is the median of the per-pass ratios. Without per-pass data: the single ratio >= 1.0."""
    name, goal = "N=1: MultiStreamEstimator vs StreamingEstimator", ">= 1.0x (not slower)"
    b, s = rec["batched"].get("cpu_s_all_passes"), rec["separate"].get("cpu_s_all_passes")
    if not b or not s or len(b) != len(s) or len(b) < 2:
        r = rec.get("speedup_cpu", rec["speedup"])
        return _target(name, goal, r, "x", r >= 1.0, f"CPU time, one pass (wall clock {rec['speedup']:.2f}x)")
    med = statistics.median(si / bi for bi, si in zip(b, s))
    k, p = sign_test_slower(b, s)
    return _target(name, goal, med, "x", p >= SLOWER_ALPHA,
                   f"CPU time, median of {len(b)} paired interleaved passes; batched slower in {k} of {len(b)} "
                   f"(sign test p = {p:.3f}; slower if p < {SLOWER_ALPHA}); wall clock {rec['speedup']:.2f}x")


def _reduction_targets(doc: dict, fp32: float | None, eager: float | None) -> list[dict]:
    """Distillation's claim (issue 11): ≥ 10× fewer parameters, ≥ 5× fewer FLOPs and ≥ 3× faster in
    the same engine, PyTorch eager and onnxruntime both (a ratio across engines would credit the engine)."""
    out = []
    c = doc.get("costs", {})
    t, s = c.get("teacher", {}), c.get("student", {})
    ok = c.get("status") == "ok" and t.get("status") == "ok" and s.get("status") == "ok"
    for name, key, goal in (("params", "params", 10.0), ("FLOPs", "flops", 5.0)):
        if ok:
            tv = t[key] if key == "params" else t[key]["flop_counter"]
            sv = s[key] if key == "params" else s[key]["flop_counter"]
            out.append(_target(f"teacher / student {name}", f">= {goal:g}x fewer", tv / sv, "x", tv / sv >= goal,
                               f"teacher {tv:,.0f}, student {sv:,.0f} (before the adapter fold)"))
        else:
            out.append(_target(f"teacher / student {name}", f">= {goal:g}x fewer", None, "x", None,
                               f"costs not measured ({c.get('reason') or t.get('reason') or 'no teacher checkpoint'})"))
    for engine, stu, teach in (("PyTorch eager", eager, "teacher.torch_eager"), ("onnxruntime fp32", fp32, "teacher.ort_fp32")):
        tp = _p50(doc, teach)
        r = None if stu is None or tp is None else tp / stu
        out.append(_target(f"student vs teacher, both {engine}", "teacher p50 / student p50 >= 3", r, "x",
                           None if r is None else r >= 3.0,
                           "same engine on both sides: the architecture alone" if r is not None
                           else _why(doc, teach)))
    return out


def _accuracy_target(acc: dict | None) -> dict:
    """The teacher earns its place (issue 11): more accurate than the student it distils, test R²
    higher and RMSE lower on every joint. Measured is the smallest per-joint R² margin; the record
    is the student's own (one seed); the paired 3-seed interval against the labels-only student is
    ``pdckd-bench pareto``'s table "Teacher vs labels-only student"."""
    name, goal = "teacher more accurate than student", "R² higher and RMSE lower, every joint (test split)"
    if not acc or acc.get("status") != "ok":
        return _target(name, goal, None, "ΔR²", None, f"not evaluated: {(acc or {}).get('reason', 'no record')}")
    t, s, joints = acc["teacher"], acc["student"], acc["joints"]
    dr2 = [a - b for a, b in zip(t["r2"], s["r2"])]
    drmse = [a - b for a, b in zip(t["rmse"], s["rmse"])]
    met = all(d > 0 for d in dr2) and all(d < 0 for d in drmse)
    note = "; ".join(f"{j} ΔR² {a:+.4f}, ΔRMSE {b:+.4f}" for j, a, b in zip(joints, dr2, drmse))
    ext = acc.get("external")
    if ext:  # the external population's own margins, beside the internal split's (not part of `met`)
        note += "; external population: " + "; ".join(
            f"{j} ΔR² {a - b:+.4f}" for j, a, b in zip(joints, ext["teacher"]["r2"], ext["student"]["r2"]))
    return _target(name, goal, min(dr2), "ΔR²", met, f"teacher − student, stored test metrics (one seed): {note}")
