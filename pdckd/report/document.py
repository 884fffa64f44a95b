"""``report.md`` of ``pdckd-report``: every table, figure and checked claim of the collected report
data ``R``, in reading order.

:func:`build_report` also records the tables, figure numbers, claims and quoted paper values in
``R`` (report.json carries them). A table or figure that cannot be built is reported in place,
never silently dropped: one broken table does not cost the report.
"""

from __future__ import annotations

import logging
from pathlib import Path

from .format import f, fd, md_table, short
from .paper import (
    DIFFERENT_DATA,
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
from .tables import (
    KD_SIZE_TITLE,
    Claims,
    claims_markdown,
    figure_claims,
    kd_gain_by_size,
    kd_size_cells,
    table1,
    table2,
    table3,
    table4,
    table6,
    tableA3,
    tableA4,
    tally,
)

log = logging.getLogger(__name__)


def _external(R: dict, C: Claims) -> tuple[dict, str]:
    from .external import external_table

    return external_table(R)


def build_report(R: dict, out: Path, test) -> str:
    from .figures import make_figures

    C = Claims()
    tables = {}
    kd_size = lambda R, C: kd_gain_by_size(kd_size_cells(R, R["sizes"], R["base_hidden"]), C)
    for key, fn in (("table1", table1), ("table2", table2), ("table3", table3), ("table4", table4),
                    ("table6", table6), ("tableA3", tableA3), ("tableA4", tableA4),
                    *((("kd_size", kd_size),) if R.get("sizes") else ()), ("external", _external)):
        try:
            tables[key] = fn(R, C)
        except Exception as e:  # a table that cannot be built is reported, never silently dropped
            log.exception("%s failed", key)
            tables[key] = ({"error": f"{type(e).__name__}: {e}"}, f"**Not built**: {type(e).__name__}: {e}")
    try:
        fig_numbers = figure_claims(R, C)
    except Exception as e:
        log.exception("figure numbers failed")
        fig_numbers = {"error": f"{type(e).__name__}: {e}"}
    figs = make_figures(R, out / "figures", test)
    R["tables"] = {k: v[0] for k, v in tables.items()}
    R["figures"] = {"numbers": fig_numbers, "files": figs}
    R["claims"] = C.items
    R["claims_tally"] = tally(C)
    R["paper"] = {"table1": TABLE1, "table2": TABLE2, "table3": TABLE3, "table4": TABLE4,
                  "table6_hip": TABLE6_HIP, "tableA3": TABLEA3,
                  "tableA4": {str(k): v for k, v in TABLEA4.items()},
                  "fig7_final_pce": FIG7_FINAL_PCE, "fig10_rmse_cv_pct": FIG10_RMSE_CV_PCT}

    runs = R["runs"]
    n_ok = sum(r["status"] == "ok" for r in runs.values())
    failed = [r for r in runs.values() if r["status"] != "ok"]
    counts = R["claims_tally"]
    s = [f"# PDC-KD experiments reproduced on our data ({R['preset']} preset)", "",
         f"> {DIFFERENT_DATA}. Every table puts our measurement beside the paper's figure; read directions "
         "and sizes of effects, not equality of numbers.", "",
         "## Summary", "",
         f"- Data: {R['data'].get('source')} {R['data'].get('size', R['data'].get('path', ''))}, fingerprint "
         f"`{R['data']['fingerprint']}`; cycles train/val/test = {R['n_cycles']['train']}/{R['n_cycles']['val']}/"
         f"{R['n_cycles']['test']} (split by subject).",
         f"- Protocol: seeds {R['seeds']}; {R['epochs']['student']} student and {R['epochs']['teacher']} teacher epochs "
         "for every configuration; loss weights, optimiser and data identical across configurations (never tuned per "
         "variant); one teacher per seed, shared by that seed's runs.",
         f"- Runs: {n_ok}/{len(runs)} finished" + (f"; **{len(failed)} failed** (see Runs)" if failed else "") +
         f"; this invocation ran {len(R['jobs_run_now'])} job(s) in {R['wall_seconds']:.0f} s "
         f"({R['machine']['workers']} worker(s) × {R['machine']['threads_per_worker']} thread(s)).",
         "- Claims checked: " + ", ".join(f"{v} {k}" for k, v in counts.items()) + " (details at the end).",
         ""]
    if len(R["seeds"]) < 3:
        s += [f"> Only {len(R['seeds'])} seed(s): confidence intervals over seeds are wide (t(0.975, 1) = 12.7 for two "
              "seeds), so most differences cannot be resolved. Use `--seeds 3` or more for conclusions.", ""]
    s += _supported_lists(C)
    s += ["## Runs", "", _runs_table(R), ""]
    titles = {"table1": "Table 1 — teacher vs student per joint and activity",
              "table2": "Table 2 — parameters, FLOPs, latency, FPS",
              "table3": "Table 3 — ablation M0 / M1 / M2 / M3",
              "table4": "Table 4 — naïve vs robust physics",
              "table6": "Table 6 — baselines",
              "tableA3": "Table A3 — offline overhead",
              "tableA4": "Table A4 — noise sensitivity"}
    if "kd_size" in tables:
        titles["kd_size"] = f"{KD_SIZE_TITLE} — PDC-KD (M3) minus labels only (M0)"
    titles["external"] = "External population — every configuration on subjects never trained or selected on"
    for key, title in titles.items():
        s += [f"## {title}", "", f"_{DIFFERENT_DATA}._", "", tables[key][1], "", _claims_for(C, title.split(" — ")[0]), ""]
    if R.get("cross_dataset"):
        from .cross_dataset import cross_dataset_section

        try:
            sec = cross_dataset_section(R["cross_dataset"])
        except Exception as e:  # reported in place, never silently dropped
            log.exception("cross-dataset section failed")
            sec = f"**Not built**: {type(e).__name__}: {e}"
        s += ["## Cross-dataset — trained on one dataset, tested on another", "", sec, ""]
    s += ["## Figures", "", f"_{DIFFERENT_DATA}._", ""]
    fig_titles = {"fig7": "Fig. 7 — PCE during training", "fig8": "Fig. 8 — learned inertia (robust physics)",
                  "fig8_naive": "Fig. 8 (naïve physics) — learned inertia, unconstrained",
                  "fig10": "Fig. 10 — spread across seeds", "curves": "Predicted vs true torque curves",
                  "noise": "Table A4 as a plot — noise sensitivity"}
    for name, title in fig_titles.items():
        fi = figs.get(name, {})
        s += [f"### {title}", ""]
        if fi.get("file"):
            s += [f"![{title}](figures/{fi['file']})", "", fi["caption"], ""]
        else:
            s += [f"Not drawn: {fi.get('error', 'unknown')}", ""]
        src = {"fig7": "Fig. 7", "fig8": "Fig. 8", "fig10": "Fig. 10"}.get(name)
        if src:
            s += [_claims_for(C, src), ""]
    s += ["## What our data supports", "",
          "Every claim checked, with the criterion applied. Differences are paired by seed; ± is the 95 % CI "
          "half-width of the mean difference (t distribution, n − 1 degrees of freedom); * marks a CI that excludes 0.",
          "", claims_markdown(C), "",
          "## Files", "",
          "- `report.json`: every number above and the raw ones behind it — `runs[name]` (config, test metrics of student "
          "and teacher, timing, resources, per-activity metrics, noise sensitivity, learned physics, per-epoch history, "
          "curves), `teachers[seed]`, `costs` (params/FLOPs/latency), `tables`, `figures`, `claims`, `paper` (quoted "
          "values).",
          "- `runs/<run_key>/`: each run's checkpoint, metrics, history and log; `teachers/<key>/`; `costs/<key>/` "
          "(exported student, bench document); `figures/`.", ""]
    return "\n".join(s)


def _claims_for(C: Claims, source: str) -> str:
    items = [c for c in C.items if c["table"] == source]
    if not items:
        return ""
    lines = ["**Reading.**"]
    for c in items:
        o = c["ours"] or {}
        val = fd(o, 4) if isinstance(o, dict) and "delta" in o else short(o)
        lines.append(f"- {c['claim']}{' — ' + c['joint'] if c['joint'] else ''}: ours {val} → **{c['verdict']}**"
                     + (f" (criterion: {c['criterion']})" if c["criterion"] else ""))
    return "\n".join(lines)


def _supported_lists(C: Claims) -> list[str]:
    out = []
    for head, key in (("Supported by our data", "supported"), ("Contradicted by our data", "contradicted"),
                      ("Not supported (within seed noise or below the stated criterion)", "not supported")):
        items = [c for c in C.items if c["verdict"].startswith(key)]
        if items:
            out += [f"**{head}:**", ""]
            out += [f"- {c['table']}: {c['claim']}{' (' + c['joint'] + ')' if c['joint'] else ''}" for c in items]
            out += [""]
    return out


def _runs_table(R: dict) -> str:
    rows = []
    for name, r in R["runs"].items():
        wall = (r.get("resources") or {}).get("wall_seconds") if r["status"] == "ok" else None
        state = "cached" if r.get("cached") else ("trained now" if r["status"] == "ok" else "")
        rows.append([name, f"`{r['run_key']}`", "ok" if r["status"] == "ok" else "**FAILED**", state,
                     f(wall, 1), (r.get("error") or "").replace("|", "\\|")])
    for s, t in R["teachers"].items():
        rows.append([f"teacher/seed{s}", "", "ok" if t["status"] == "ok" else "**FAILED**", "",
                     f(t.get("train_seconds"), 1), (t.get("error") or "").replace("|", "\\|")])
    c = R.get("costs") or {}
    rows.append(["costs (Table 2)", "", "ok" if c.get("status") == "ok" else "**FAILED**", "", "",
                 (c.get("error") or c.get("export_error") or c.get("bench_error") or "").replace("|", "\\|")])
    return md_table(["run", "config hash", "status", "", "train wall (s)", "error"], rows)
