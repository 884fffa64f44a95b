"""The report's cross-dataset section (pdckd.report.cross_dataset) on hand-made results, and its input check."""

from __future__ import annotations

import numpy as np
import pytest

from pdckd.data.dataset import GaitCycles
from pdckd.errors import DataError
from pdckd.report.cross_dataset import cross_dataset_section, load_test_data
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
    md = cross_dataset_section(E)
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
        load_test_data(str(tmp_path / "B.npz"), c)
    ext, _ = load_test_data(str(tmp_path / "B.npz"), c.with_sensors("thigh,shank"))
    assert ext.sensors == ("thigh", "shank") and np.array_equal(ext.x[0, 0], np.arange(6, 18, dtype=np.float32))


@pytest.mark.slow
def test_report_on_a_sensor_subset_with_external_test_data(tmp_path):
    """pdckd-report --sensors pelvis,thigh,shank --test-data B.npz: every run trains on 18 channels,
    the section 'Cross-dataset' is built and every table and figure renders (PCE gaps for the ankle)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
    from release_layouts import generator_trial, write_dataset_b_trial

    from pdckd.data.source import import_directory
    from pdckd.report.cli import main

    for i, a in enumerate(("treadmill", "stair_descent")):
        write_dataset_b_trial(tmp_path / "tree", generator_trial(a, subject=i), a)
    import_directory("scherpereel2023", tmp_path / "tree", progress=False)[0].save(tmp_path / "B.npz")
    rc = main(["--preset", "quick", "--seeds", "1", "--student-epochs", "1", "--teacher-epochs", "1", "--bench", "off",
               "--sensors", "pelvis,thigh,shank", "--test-data", str(tmp_path / "B.npz"), "--out", str(tmp_path / "rep"),
               "--no-progress"])
    md = (tmp_path / "rep" / "report.md").read_text()
    assert rc == 0 and "## Cross-dataset" in md and "inputs 18 channels" in md
    assert "Not drawn" not in md and "**Not built**" not in md
