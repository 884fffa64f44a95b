"""The report's cross-dataset section (pdckd.report.external) on hand-made results, and its input check."""

from __future__ import annotations

import numpy as np
import pytest

from pdckd.data.dataset import GaitCycles
from pdckd.errors import DataError
from pdckd.report.external import external_section, load_external
from pdckd.schema import SEQ_LEN


def _run(group, seed, r2):
    return {"status": "ok", "group": group, "seed": seed, "all": {"n_cycles": 10, "r2": r2},
            "treadmill": {"n_cycles": 10, "r2": r2}}


def test_section_gives_mean_and_interval_over_seeds():
    E = {"data": {"source": "npz", "path": "B.npz"}, "channels": ["c"] * 18, "n_cycles": 10, "n_subjects": 2,
         "activities": {"treadmill": 10},
         "runs": {"M3/seed0": _run("M3", 0, [0.5, 0.6, 0.7]), "M3/seed1": _run("M3", 1, [0.7, 0.6, 0.5]),
                  "M0/seed0": {"status": "no checkpoint (run failed or not run)"}},
         "teachers": {"0": {"status": "ok", "all": {"r2": [0.9, 0.9, 0.9]}, "treadmill": {"r2": [0.8, 0.8, 0.8]}}}}
    md = external_section(E)
    # mean 0.6 at every joint; hip: sd of (0.5, 0.7) = 0.1414, t(0.975, 1) = 12.706 -> 95 % CI ± 1.271
    assert "| M3 | 2 | 0.600 ± 1.271 | 0.600 ± 0.000 | 0.600 ± 1.271 |" in md
    assert "| teacher | 1 | 0.900 | 0.900 | 0.900 |" in md and "M0" not in md
    assert "| M3 | treadmill | 10 |" in md and "2 subjects, none seen in training" in md


def test_test_data_must_have_the_training_sensors(tmp_path):
    n = 4
    c = GaitCycles(x=np.zeros((n, SEQ_LEN, 24), np.float32) + np.arange(24, dtype=np.float32),
                   y=np.zeros((n, SEQ_LEN, 3), np.float32), duration=np.ones(n, np.float32),
                   subject=np.arange(n, dtype=np.int32), activity=np.zeros(n, np.int32),
                   mass=np.full(n, 70, np.float32), split=np.zeros(n, np.int8))
    c.with_sensors("pelvis,thigh,shank").save(tmp_path / "B.npz")
    with pytest.raises(DataError, match=r"has sensors \['pelvis', 'thigh', 'shank'\], not \['foot'\].*--sensors pelvis,thigh,shank"):
        load_external(str(tmp_path / "B.npz"), c)
    ext, _ = load_external(str(tmp_path / "B.npz"), c.with_sensors("thigh,shank"))
    assert ext.sensors == ("thigh", "shank") and np.array_equal(ext.x[0, 0], np.arange(6, 18, dtype=np.float32))
