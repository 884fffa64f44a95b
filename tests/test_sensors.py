"""Sensor sets (pdckd.sensors) and GaitCycles carrying its channel list."""

from __future__ import annotations

import numpy as np
import pytest

from pdckd.data.dataset import GaitCycles
from pdckd.errors import DataError
from pdckd.schema import CHANNELS, SEQ_LEN
from pdckd.sensors import channels_of, is_full, parse_sensors, physics_joints, segments_of


def test_parse_and_channels():
    assert parse_sensors("shank, trunk,thigh") == ("pelvis", "thigh", "shank")  # SEGMENTS order, trunk = pelvis
    three = channels_of("pelvis,thigh,shank")
    assert len(three) == 18 and three == CHANNELS[:18] and not is_full(three)
    assert channels_of(("thigh", "foot")) == CHANNELS[6:12] + CHANNELS[18:]
    assert is_full(channels_of("pelvis,thigh,shank,foot"))
    assert segments_of(three) == ("pelvis", "thigh", "shank")
    assert physics_joints(("pelvis", "thigh", "shank")) == ("hip", "knee")  # no foot IMU: no ankle term
    assert physics_joints(("pelvis",)) == ()
    for bad, msg in (("pelvis,knee", "unknown sensor"), ("thigh,thigh", "twice"), ("", "empty sensor set")):
        with pytest.raises(DataError, match=msg):
            parse_sensors(bad)
    with pytest.raises(DataError, match="not whole IMUs"):
        segments_of(CHANNELS[:5])
    with pytest.raises(DataError, match="not whole IMUs"):
        segments_of(CHANNELS[6:12] + CHANNELS[:6])  # pdckd's order only


def _cycles(n=6):
    rng = np.random.default_rng(0)
    return GaitCycles(x=rng.normal(size=(n, SEQ_LEN, 24)).astype(np.float32),
                      y=rng.normal(size=(n, SEQ_LEN, 3)).astype(np.float32), duration=np.ones(n, np.float32),
                      subject=np.arange(n, dtype=np.int32), activity=np.zeros(n, np.int32),
                      mass=np.full(n, 70, np.float32), split=np.zeros(n, np.int8))


def test_gait_cycles_subset_round_trip(tmp_path):
    c = _cycles()
    sub = c.with_sensors("thigh,shank")
    assert sub.channels == CHANNELS[6:18] and sub.x.shape == (6, SEQ_LEN, 12)
    np.testing.assert_array_equal(sub.x, c.x[..., 6:18])
    assert c.with_sensors("pelvis,thigh,shank,foot") is c
    assert sub.take(np.array([0, 2])).channels == sub.channels and sub.select("train").channels == sub.channels
    sub.save(tmp_path / "s.npz")
    back = GaitCycles.load(tmp_path / "s.npz")
    assert back.channels == sub.channels and np.array_equal(back.x, sub.x)
    c.save(tmp_path / "c.npz")  # the 24-channel file is written as before: no channels array
    with np.load(tmp_path / "c.npz") as z:
        assert "channels" not in z.files
    assert GaitCycles.load(tmp_path / "c.npz").channels == CHANNELS
    with pytest.raises(DataError, match=r"cannot select \['foot'\]"):
        sub.with_sensors("foot")
    with pytest.raises(DataError, match=r"x must be \(N, 101, 12\)"):
        GaitCycles(**{**sub._arrays(), "x": c.x}, channels=sub.channels)
