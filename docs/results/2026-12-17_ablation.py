"""Ablation at hidden 128, paired by seed: M0 (labels) → M1 (+ output KD) → M2 (+ Fisher-Gram and
subspace) → M3 (+ physics), from the runs `pdckd-bench pareto` leaves in its --out folder.

    pdckd-bench pareto --hidden 128 --variants M0 M1 M2 M3 --seeds 3 --epochs 40 --out runs/pareto
    python docs/results/2026-12-17_ablation.py runs/pareto > docs/results/2026-12-17_ablation.json

Prints a markdown table on stderr; the JSON (every paired cell) on stdout.
"""
import json
import sys
from pathlib import Path

from pdckd.report.format import fd, fs, md_table
from pdckd.report.stats import paired, stat
from pdckd.schema import JOINTS

root = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/pareto")
VARIANTS = ("M0", "M1", "M2", "M3")
STEPS = (("M1", "M0"), ("M2", "M1"), ("M3", "M2"), ("M3", "M0"))
METRICS = (("r2", 4), ("rmse", 3), ("pce", 3))
tests = {v: {} for v in VARIANTS}
for v in VARIANTS:
    for d in sorted(root.glob(f"seed*/{v}/h128")):
        m = json.loads((d / "metrics.json").read_text())
        assert m["config"]["variant"] == v and m["config"]["student"]["hidden"] == 128, d
        tests[v][int(m["config"]["seed"])] = m["test"]["student"]
out, rows = {}, []
for j, jn in enumerate(JOINTS):
    for key, dig in METRICS:
        cell = {"mean": {v: stat(t[key][j] for t in tests[v].values()) for v in VARIANTS}}
        for a, b in STEPS:
            cell[f"{a}-{b}"] = paired({s: t[key][j] for s, t in tests[a].items()}, {s: t[key][j] for s, t in tests[b].items()})
        out[f"{jn}/{key}"] = cell
        rows.append([jn if key == "r2" else "", key, *(fs(cell["mean"][v], dig) for v in VARIANTS),
                     *(fd(cell[f"{a}-{b}"], dig) for a, b in STEPS)])
seeds = {v: sorted(tests[v]) for v in VARIANTS}
print(md_table(["joint", "metric", *VARIANTS, *(f"{a} − {b}" for a, b in STEPS)], rows), file=sys.stderr)
print(json.dumps({"seeds": seeds, "cells": out}, indent=1))
