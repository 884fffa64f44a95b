"""Teacher (large) vs labels-only student (M0, H128), paired by seed, on the committed generator's data."""
import json
import sys
from pdckd.report.stats import paired
from pdckd.schema import JOINTS

seeds = [int(s) for s in sys.argv[1:]] or [0, 1, 2]
T, S = {}, {}
for s in seeds:
    m = json.load(open(f"runs/m0_s{s}/metrics.json"))
    assert m["config"]["variant"] == "M0" and m["config"]["seed"] == s and m["config"]["teacher_preset"] == "large"
    T[s], S[s] = m["test"]["teacher"], m["test"]["student"]
rows = ["| metric | joint | teacher mean | M0 mean | Δ teacher − M0 | 95 % CI | excludes 0 |", "|---|---|---|---|---|---|---|"]
out = {}
for metric in ("r2", "rmse"):
    for j, joint in enumerate(JOINTS):
        p = paired({s: T[s][metric][j] for s in seeds}, {s: S[s][metric][j] for s in seeds})
        lo, hi = p["delta"] - p["ci95"], p["delta"] + p["ci95"]
        ok = (lo > 0) if metric == "r2" else (hi < 0)
        out[f"{metric}_{joint}"] = {**p, "ci": [lo, hi], "teacher_better_ci": ok}
        rows.append(f"| {metric} | {joint} | {p['a_mean']:.4f} | {p['b_mean']:.4f} | {p['delta']:+.4f} | [{lo:+.4f}, {hi:+.4f}] | {'yes' if ok else 'no'} |")
print("\n".join(rows))
json.dump(out, open("runs/paired_teacher_vs_m0.json", "w"), indent=1)
