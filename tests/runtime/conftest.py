"""Fixtures of the runtime tests: a private copy of the session's tiny artifacts and the toy stream.

The artifacts themselves (``tiny_artifacts``: a tiny trained Student exported by the real
``pdckd.export`` pipeline, made once per session) come from ``tests/conftest.py``, since the data and
bench tests use them too. Imports here: the standard library and pytest only.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture
def copied_artifacts(tiny_artifacts, tmp_path) -> Path:
    """A private, writable copy of ``tiny_artifacts`` at ``tmp_path / "artifacts"``, for tests that
    edit or corrupt the files (the session's artifacts must stay untouched)."""
    return Path(shutil.copytree(tiny_artifacts, tmp_path / "artifacts"))


def _toy_stream(seconds: float = 20.0, cycle_s: float = 1.1, seed: int = 0, rate: float = 200.0):
    """A shaped, noisy 200 Hz stream for the fault-handling tests (not physics: the accuracy tests
    use pdckd's synthetic gait streams). Shank sagittal gyro: a mid-swing peak at 80 % of the
    cycle, a heel-strike trough at 0 %, a stance bump at 35 %; returns (t, x (M, 24), heel strikes)."""
    import numpy as np

    from pdckd.schema import CHANNELS, GRAVITY

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / rate)
    ph = (t % cycle_s) / cycle_s
    bump = lambda c, w: np.exp(-(((ph - c + 0.5) % 1.0 - 0.5) / w) ** 2)  # noqa: E731  periodic gaussian
    g = 4.0 * bump(0.80, 0.08) - 1.5 * bump(0.02, 0.03) + 0.8 * bump(0.35, 0.10)
    x = rng.normal(0.0, 0.05, (t.size, len(CHANNELS)))
    x[:, [i for i, c in enumerate(CHANNELS) if c.endswith("_acc_y")]] += GRAVITY
    x[:, CHANNELS.index("shank_gyro_z")] += g
    x[:, CHANNELS.index("thigh_gyro_z")] += 0.6 * g
    # reference heel strikes: where the noiseless signal falls through -0.1 x its swing peak after
    # mid-swing (what the detector time-stamps by default), linearly interpolated
    lv = -0.1 * 4.0
    i = np.flatnonzero((g[:-1] > lv) & (g[1:] <= lv))
    i = i[(ph[i] > 0.9) | (ph[i] < 0.1)]
    hs = t[i] + (t[i + 1] - t[i]) * (g[i] - lv) / (g[i] - g[i + 1])
    return t, x.astype(np.float32), hs


@pytest.fixture(scope="session")
def toy_stream():
    """``toy_stream(seconds=20.0, cycle_s=1.1, seed=0, rate=200.0) -> (t, x (M, 24) float32, heel
    strikes)``: a fresh array on every call, so callers may modify what they get."""
    return _toy_stream
