"""The report's table "External population": every configuration on the subjects it never saw.

The internal test split is 2 subjects (288 cycles, default preset): too few to resolve a 0.01 R²
difference over 3 seeds. With synthetic data every run also records the external population
(pdckd.data.population: 24 new subjects, all six activities, never trained or selected on;
``metrics.json["external"]``). This table puts its R² beside the test split's for every group, with
the subject-bootstrap interval of one run (the resolution the population gives a single model), and
the PDC-KD − labels-only difference on it, paired by seed (pdckd.report.tables.kd_gain_by_size).
Runs recorded before the population existed have no ``external`` and are shown as "—".
"""

from __future__ import annotations

import numpy as np

from pdckd.schema import JOINTS

from .format import f, md_table
from .stats import stat

TITLE = "External population"


def external_table(R: dict) -> tuple[dict, str]:
    from .tables import kd_gain_by_size, ok_runs

    groups = sorted({r["group"] for r in R["runs"].values()})
    out, rows = {}, []
    for g in groups:
        runs = ok_runs(R, g)
        ext = {s: r["external"] for s, r in runs.items() if r.get("external")}
        cell = {"seeds": sorted(runs), "seeds_with_external": sorted(ext)}
        for j, jn in enumerate(JOINTS):
            t = stat([r["test"]["student"]["r2"][j] for r in runs.values()])
            e = stat([x["student"]["r2"][j] for x in ext.values()])
            w = [x["r2_ci95"]["student"]["width"][j] for x in ext.values() if x.get("r2_ci95")]
            cell[jn] = {"test_r2": t, "external_r2": e, "external_ci95_width": float(np.mean(w)) if w else None}
            rows.append([g if j == 0 else "", jn, str(len(runs)), f(t.get("mean"), 4), f(e.get("mean"), 4),
                         f(cell[jn]["external_ci95_width"], 4)])
        out[g] = cell
    pops = {str(x["population"]["fingerprint"]): x["population"] for r in R["runs"].values()
            if r.get("external") for x in [r["external"]]}
    head = ("Student R², mean over seeds: the internal test split beside the external population "
            + (", ".join(f"{p['subjects']} subjects, {p['cycles']} cycles (`{k}`)" for k, p in pops.items())
               or "(no run recorded one)")
            + "; CI width: the 95 % subject-bootstrap interval of one run's external R², mean over seeds.")
    md = [head, md_table(["group", "joint", "seeds", "test R²", "external R²", "external 95 % CI width"], rows)]
    m0 = {s: r["external"]["student"] for s, r in ok_runs(R, "M0").items() if r.get("external")}
    m3 = {s: r["external"]["student"] for s, r in ok_runs(R, "M3").items() if r.get("external")}
    if m0 and m3:
        kd, kd_md = kd_gain_by_size({int(R.get("base_hidden") or 0): {"M0": m0, "M3": m3}})
        out["kd_gain"] = kd
        md += ["PDC-KD (M3) − labels only (M0) on the external population, paired by seed (the table below says "
               "'Test split': read external population):", kd_md]
    return out, "\n\n".join(md)
