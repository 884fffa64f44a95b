"""The runtime's shipped demo walk is what the generator makes (pdckd.data.demo_walk, issue 26 item 5)."""

from __future__ import annotations

import json

import numpy as np

from pdckd.data.demo_walk import DEMO_ACTIVITY, DEMO_SECONDS, demo_walk_arrays
from pdckd.data.synthetic import SIZES, split_subjects
from pdckd.runtime.demo import DEMO_WALK, demo_walk


def test_shipped_demo_walk_equals_the_generator_bitwise():
    """Bitwise (rtol = atol = 0): the generator is deterministic, so any difference means the generator
    changed and the file is stale — regenerate it with ``pdckd-data demo-walk``."""
    t, x, meta = demo_walk_arrays()
    t_s, x_s, meta_s = demo_walk()
    assert meta_s["generator_key"] == SIZES["default"].key(), "stale runtime/demo_walk.npz: run pdckd-data demo-walk"
    assert np.array_equal(t, t_s) and np.array_equal(x, x_s)
    assert json.dumps(meta, sort_keys=True) == json.dumps(meta_s, sort_keys=True)


def test_demo_walker_is_a_test_subject_walking_level_for_the_stated_time():
    _, _, meta = demo_walk()
    split = split_subjects(SIZES["default"].n_subjects, SIZES["default"].seed)
    assert split[meta["subject"]] == 2  # SPLITS.index("test"): never trained or selected on
    assert meta["activity"] == DEMO_ACTIVITY and meta["seconds"] == DEMO_SECONDS
    hs = np.asarray(meta["heel_strikes_s"])
    assert hs.size >= 12 and np.all(np.diff(hs) > 0.8) and np.all(np.diff(hs) < 1.6)  # ~1.1 s strides
    assert DEMO_WALK.stat().st_size < 600_000  # a small shipped file
