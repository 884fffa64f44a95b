"""The generator's output is pinned to its version (the data identity is config + GENERATOR_VERSION).

Reusing a teacher across machines rests on "same config and version → same data". An edit of the
generator that changes its output without bumping GENERATOR_VERSION would silently break that —
it did once: the models shipped before 2026-12-15 were trained on a cache written by in-progress
generator code. This test pins summary statistics of a small generated set to the version:
per-channel mean and sd of the IMU cycles, of the moments, and the mean cycle duration.

Tolerances: the arrays are float32 and may differ between CPUs in their last bits (libm, SIMD),
so sds are compared with rtol 1e-5 and means with atol 1e-5 × that channel's sd (a mean near zero
has no meaningful relative error); any real change of the generator moves them by far more.

After a deliberate change: bump GENERATOR_VERSION, then ``python tests/data/test_synthetic_golden.py --write``.
"""

import json
import sys
from pathlib import Path

import numpy as np

from pdckd.data import synthetic as S

GOLDEN = Path(__file__).with_name("golden") / "synthetic_golden.json"
CFG = S.SynthConfig(n_subjects=3, cycles_per_trial=2, activities=("level_walk", "stair_ascent"))


def _stats() -> dict:
    c = S.generate(CFG, progress=False).cycles
    x, y = c.x.astype(np.float64), c.y.astype(np.float64)
    return {"generator_version": S.GENERATOR_VERSION, "n_cycles": len(c),
            "x_mean": x.mean((0, 1)).tolist(), "x_sd": x.std((0, 1)).tolist(),
            "y_mean": y.mean((0, 1)).tolist(), "y_sd": y.std((0, 1)).tolist(),
            "duration_mean": float(c.duration.astype(np.float64).mean())}


def test_generated_values_match_the_version_they_claim():
    want = json.loads(GOLDEN.read_text())
    assert want["generator_version"] == S.GENERATOR_VERSION, (
        "GENERATOR_VERSION changed: regenerate the golden file (module docstring)")
    got = _stats()
    assert got["n_cycles"] == want["n_cycles"]
    for k in ("x", "y"):
        sd = np.array(want[f"{k}_sd"])
        np.testing.assert_allclose(got[f"{k}_sd"], sd, rtol=1e-5, atol=0)
        np.testing.assert_allclose(np.abs(np.array(got[f"{k}_mean"]) - want[f"{k}_mean"]) / sd, 0.0, rtol=0, atol=1e-5)
    np.testing.assert_allclose(got["duration_mean"], want["duration_mean"], rtol=1e-6, atol=0)


if __name__ == "__main__" and "--write" in sys.argv:
    GOLDEN.write_text(json.dumps(_stats(), indent=1) + "\n")
    print(f"wrote {GOLDEN}")
