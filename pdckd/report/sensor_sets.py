"""Accuracy of a student on a sensor subset against the four-IMU one, paired by seed.

    python -m pdckd.report.sensor_sets --out runs/sensor_sets [--seeds 3] [--sensors pelvis,thigh,shank]
        [--preset quick] [--data-size default] [--teacher-epochs E] [--student-epochs E]

For each seed, the same recipe (preset, epochs, variant M3) is trained twice on the same synthetic
set: once on all four IMUs (24 channels) and once on the subset (Dataset B has no foot IMU: 18
channels, no physics term for the ankle). Both are scored on the test split (unseen subjects). The
table gives per joint the mean test R² of each, and the paired difference (subset − full) with a
95 % t-interval over seeds (pdckd.report.stats.paired). Finished runs are reused (``DIR/<set>/seed<k>/metrics.json``).
Writes ``DIR/sensor_sets.json`` and ``DIR/sensor_sets.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pdckd.io import atomic_write_json, atomic_write_text
from pdckd.schema import JOINTS, SEGMENTS
from pdckd.sensors import parse_sensors

from .stats import paired

def _run(cfg, data, desc, out: Path) -> dict:
    from pdckd.core.train import run

    if (out / "metrics.json").is_file():
        return json.loads((out / "metrics.json").read_text())
    return run(cfg, data, out, data_desc=desc, progress=False)


def measure(out: Path, seeds: int, sensors: tuple[str, ...], preset: str, data_size: str,
            teacher_epochs: int | None, student_epochs: int | None, echo=print) -> dict:
    """Train and score both sets for every seed; returns the JSON document (also written)."""
    from pdckd.core.config import make_config
    from pdckd.data.source import load_cycles

    full, fdesc = load_cycles("synthetic", size=data_size)
    sub, sdesc = load_cycles("synthetic", size=data_size, sensors=sensors)
    rows = {"full": [], "subset": []}
    t0 = time.perf_counter()
    for seed in range(seeds):
        cfg = make_config(preset, seed=seed, student_epochs=student_epochs, teacher_epochs=teacher_epochs)
        cfg = replace(cfg, data_size=data_size)
        for name, data, desc in (("full", full, fdesc), ("subset", sub, sdesc)):
            ts = time.perf_counter()
            m = _run(cfg, data, desc, out / name / f"seed{seed}")
            rows[name].append(m)
            echo(f"seed {seed} {name}: student test R² {np.round(m['test']['student']['r2'], 3).tolist()} "
                 f"({time.perf_counter() - ts:.0f} s)")
    r2 = {k: np.array([m["test"]["student"]["r2"] for m in v]) for k, v in rows.items()}  # (seeds, J)
    per_joint = {}
    for j, joint in enumerate(JOINTS):
        pd = paired(dict(enumerate(r2["subset"][:, j])), dict(enumerate(r2["full"][:, j])))  # subset − full
        mean = pd["delta"]
        lo, hi = (math.nan, math.nan) if pd["ci95"] is None else (mean - pd["ci95"], mean + pd["ci95"])
        per_joint[joint] = {"full_r2": r2["full"][:, j].tolist(), "subset_r2": r2["subset"][:, j].tolist(),
                            "full_mean": float(r2["full"][:, j].mean()), "subset_mean": float(r2["subset"][:, j].mean()),
                            "diff_mean": mean, "diff_ci95": [lo, hi]}
    sub_m = rows["subset"][0]
    doc = {"what": "student test R² (unseen subjects), subset vs all four IMUs, paired by seed",
           "sensors": {"full": list(SEGMENTS), "subset": list(sensors)},
           "physics": sub_m.get("sensors", {}), "preset": preset, "data_size": data_size,
           "epochs": {"teacher": rows["full"][0]["config"]["teacher_epochs"],
                      "student": rows["full"][0]["config"]["student_epochs"]},
           "seeds": list(range(seeds)), "n_test_cycles": rows["full"][0]["n_cycles"]["test"],
           "per_joint": per_joint, "wall_seconds": time.perf_counter() - t0}
    atomic_write_json(out / "sensor_sets.json", doc)
    atomic_write_text(out / "sensor_sets.md", table(doc))
    return doc


def table(doc: dict) -> str:
    n = len(doc["seeds"])
    lines = [f"| joint | R² 4 IMUs (mean of {n}) | R² {'+'.join(doc['sensors']['subset'])} (mean of {n}) | "
             "paired Δ (subset − 4 IMUs) | 95 % CI of Δ |", "|---|---:|---:|---:|---|"]
    for joint, r in doc["per_joint"].items():
        lo, hi = r["diff_ci95"]
        ci = "n/a (1 seed)" if math.isnan(lo) else f"[{lo:+.3f}, {hi:+.3f}]"
        lines.append(f"| {joint} | {r['full_mean']:.3f} | {r['subset_mean']:.3f} | {r['diff_mean']:+.3f} | {ci} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pdckd.report.sensor_sets", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--sensors", default="pelvis,thigh,shank")
    p.add_argument("--preset", default="quick", choices=("quick", "default"))
    p.add_argument("--data-size", default="default", choices=("quick", "default"))
    p.add_argument("--teacher-epochs", type=int, default=None)
    p.add_argument("--student-epochs", type=int, default=None)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    import torch

    from pdckd.errors import PdckdError

    torch.set_num_threads(a.threads)
    try:
        doc = measure(a.out, a.seeds, parse_sensors(a.sensors), a.preset, a.data_size, a.teacher_epochs,
                      a.student_epochs)
    except PdckdError as e:
        print(f"sensor_sets: error: {e}", file=sys.stderr)
        return 2
    print(table(doc))
    print(f"wrote {a.out / 'sensor_sets.json'} and {a.out / 'sensor_sets.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
