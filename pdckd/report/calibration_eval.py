"""Measure sensor-to-segment calibration on synthetic test-split streams re-mounted by up to 45 deg.

    python -m pdckd.report.calibration_eval --model models/ --out docs/results/2026-12-15_calibration.json

For each test-split subject of the synthetic preset (the shipped model's training data; same
generator and seed, so the same subjects and streams), every sensor is re-mounted by an extra
rotation of a fixed angle about a random axis (one draw per subject, sensor and repeat). The
model (pdckd.runtime.TorqueEstimator) then predicts the subject's cycles, cut at the true heel
strikes, without and with a Calibration fitted on the subject's re-mounted level-walk stream
(quiet standing before walking + its steady strides) and applied to all six activities. Reported:
test R^2 per joint (pdckd.core.metrics.r2, all cycles pooled) and the angle between the recovered
rotation and the true sensor-to-segment rotation (generator misalignment composed with the re-mount).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pdckd.core.metrics import r2
from pdckd.data.dataset import SPLITS
from pdckd.data.synthetic import (
    SIZES,
    resample_cycles,
    sample_subject,
    simulate_trial,
    split_subjects,
)
from pdckd.runtime.calibration import Calibration, rotation_angle_deg
from pdckd.schema import ACTIVITIES, JOINTS, SAMPLE_RATE_HZ, SEGMENTS


def _remount(imu: np.ndarray, rots: np.ndarray) -> np.ndarray:
    """Sensor readings after re-mounting sensor i by rots[i] (sensor' = sensor . R): v' = R^T v."""
    out = imu.astype(np.float64).copy()
    for i in range(4):
        for k in (0, 3):
            sl = slice(6 * i + k, 6 * i + k + 3)
            out[:, sl] = imu[:, sl] @ rots[i]  # row-wise R^T v
    return out


def _axis_rotation(rng: np.random.Generator, deg: float) -> np.ndarray:
    """A rotation by exactly ``deg`` about a uniformly random axis (Rodrigues)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.deg2rad(deg)
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def evaluate(model: str, angles=(0.0, 15.0, 30.0, 45.0), repeats: int = 3, size: str = "default", seed: int = 0,
             progress: bool = True, split: str = "test") -> dict:
    """Rows of (angle, repeat, R^2 per joint raw and calibrated, recovered-rotation error per sensor)."""
    from tqdm import tqdm

    from pdckd.runtime import TorqueEstimator

    est = TorqueEstimator(model)
    cfg = replace(SIZES[size], seed=seed)
    test = [s for s, sp in enumerate(split_subjects(cfg.n_subjects, cfg.seed)) if sp == SPLITS.index(split)]
    acts = [ACTIVITIES.index(a) for a in cfg.activities]
    trials = {(s, a): simulate_trial(cfg, sample_subject(cfg, s), a) for s in test for a in acts}
    rows = []
    jobs = [(ang, r) for ang in angles for r in range(repeats)]
    for ang, rep in tqdm(jobs, desc="re-mounts", disable=not progress):
        rng = np.random.default_rng([seed, 17, int(ang * 10), rep])
        pred_raw, pred_cal, target, errs = [], [], [], []
        for s in test:
            rots = np.stack([_axis_rotation(rng, ang) for _ in SEGMENTS])
            st, tr, hs = trials[(s, ACTIVITIES.index("level_walk"))]
            imu = _remount(st.imu, rots)
            stand = (st.t >= 0.2) & (st.t < tr.walk_start - 0.1)  # quiet standing before gait initiation
            cal = Calibration.fit(imu[stand], imu[st.t >= hs[0]], rate_hz=SAMPLE_RATE_HZ)
            truth = [tr.misalign[i] @ rots[i] for i in range(4)]  # v_seg = R_mis R_extra v_sensor'
            errs.append([rotation_angle_deg(cal.rotations[seg] @ truth[i].T) for i, seg in enumerate(SEGMENTS)])
            for a in acts:
                st, tr, hs = trials[(s, a)]
                imu = _remount(st.imu, rots)
                x = resample_cycles(st.t, imu, hs).astype(np.float32)  # (K, 101, 24)
                target.append(resample_cycles(st.t, st.torque, hs))
                pred_raw.append(est.predict(x))
                pred_cal.append(est.predict(cal.apply(x).astype(np.float32)))
        y = np.concatenate(target)
        rows.append({"angle_deg": ang, "repeat": rep, "r2_raw": r2(np.concatenate(pred_raw), y).tolist(),
                     "r2_cal": r2(np.concatenate(pred_cal), y).tolist(), "angle_err_deg": np.array(errs).tolist()})
    return {"model": model, "size": size, "seed": seed, "split": split, "subjects": test, "repeats": repeats,
            "n_cycles": int(y.shape[0]), "rows": rows}


def _table(res: dict) -> str:
    lines = ["| re-mount | " + " | ".join(f"{j} R² raw / calibrated" for j in JOINTS) +
             " | recovered-rotation error, deg: median / max (per sensor: " + ", ".join(SEGMENTS) + ") |",
             "|---|" + "---|" * len(JOINTS) + "---|"]
    for ang in sorted({r["angle_deg"] for r in res["rows"]}):
        rs = [r for r in res["rows"] if r["angle_deg"] == ang]
        raw = np.mean([r["r2_raw"] for r in rs], axis=0)
        cal = np.mean([r["r2_cal"] for r in rs], axis=0)
        e = np.array([r["angle_err_deg"] for r in rs]).reshape(-1, len(SEGMENTS))  # (repeats*subjects, 4)
        per = ", ".join(f"{np.max(e[:, i]):.1f}" for i in range(len(SEGMENTS)))
        lines.append(f"| {ang:.0f}° | " + " | ".join(f"{a:.3f} / {b:.3f}" for a, b in zip(raw, cal)) +
                     f" | {np.median(e):.1f} / {np.max(e):.1f} (max {per}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pdckd.report.calibration_eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="models/")
    p.add_argument("--size", choices=sorted(SIZES), default="default")
    p.add_argument("--repeats", type=int, default=5, help="re-mount draws per angle")
    p.add_argument("--split", choices=SPLITS, default="test", help="whose streams (the model never saw test)")
    p.add_argument("--angles", type=float, nargs="+", default=[0.0, 15.0, 30.0, 45.0])
    p.add_argument("--out", type=Path, default=None, help="write the raw rows here (.json)")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    res = evaluate(a.model, tuple(a.angles), a.repeats, a.size, split=a.split)
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    table = _table(res)
    print(f"{a.split} subjects {res['subjects']}, {res['n_cycles']} cycles per re-mount, {a.repeats} draws per angle")
    print(table)
    if a.out:
        from pdckd.io import atomic_write_json

        a.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(a.out, res)
        print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
