"""The shipped demo walk through the runtime: a walker, not noise (issue 26 item 5)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdckd.errors import DataError
from pdckd.paths import SHIPPED_MODELS
from pdckd.runtime import StreamingEstimator, TorqueEstimator
from pdckd.runtime.demo import demo_stream, demo_walk
from pdckd.runtime.replay import write_demo


def test_demo_walk_streams_as_human_gait_with_ok_status():
    est = TorqueEstimator(SHIPPED_MODELS)
    t, x, meta = demo_walk()
    r = StreamingEstimator(est, body_mass=meta["mass_kg"]).push(t, x)
    steady = [c for c in r.cycles if c.start >= meta["heel_strikes_s"][0] - 0.05]  # after gait initiation
    assert len(steady) >= 12 and not r.events
    assert all(c.status.ok for c in steady), [str(c.status) for c in steady]
    peaks = np.array([[c.peaks()[j] for j in ("hip", "knee", "ankle")] for c in steady])  # (n, 3) N·m/kg
    assert np.abs(peaks[:, :2]).max() < 2.0 and 0.8 < np.abs(peaks[:, 2]).mean() < 2.0, peaks
    # the detector's heel strikes are the true ones, to a few samples (the stream's own ground truth)
    hs = np.asarray(meta["heel_strikes_s"])
    assert all(np.abs(hs - c.start).min() < 0.03 for c in steady)


def test_shaped_noise_is_not_what_the_demo_shows():
    """The gateway benches' shaped noise reads as implausible torque; the README no longer shows it."""
    est = TorqueEstimator(SHIPPED_MODELS)
    t, x = demo_stream(20.0)
    r = StreamingEstimator(est).push(t, x)
    assert r.cycles and not all(c.status.ok for c in r.cycles)


def test_demo_walk_refuses_files_that_are_not_one(tmp_path):
    with pytest.raises(DataError, match="not a pdckd demo walk"):
        demo_walk(tmp_path / "missing.npz")
    t, x, meta = demo_walk()
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=t, x=x[:, :23], meta=np.array(json.dumps(meta)))
    with pytest.raises(DataError, match=r"x \(M, 24\) float32"):
        demo_walk(bad)
    np.savez(bad, t=t * 2, x=x, meta=np.array(json.dumps(meta)))
    with pytest.raises(DataError, match="200 Hz"):
        demo_walk(bad)


def test_write_demo_cuts_the_stated_seconds(tmp_path):
    p = write_demo(tmp_path / "d.csv", 5.0)
    rows = p.read_text().splitlines()
    assert len(rows) == 1 + 1000 and rows[0].split(",")[0] == "t"
    with pytest.raises(DataError, match="> 0"):
        write_demo(tmp_path / "e.csv", 0.0)
