"""IMU-only cycles and the --unlabelled SPEC resolver (pdckd.data.unlabelled)."""

import numpy as np
import pytest

from pdckd.data.cache import load_default
from pdckd.data.population import POOL_FIRST
from pdckd.data.pool import resolve_pool
from pdckd.data.unlabelled import NO_SPLIT, UnlabelledCycles, check_disjoint, pool_fingerprint
from pdckd.errors import DataError


@pytest.fixture(scope="module")
def cycles():
    return load_default("quick", progress=False).cycles


def test_synthetic_pool_has_new_subjects_and_no_moments():
    pool, desc = resolve_pool("synthetic:1", size="quick", progress=False)
    assert not hasattr(pool, "y")
    assert set(pool.subject.tolist()) == {POOL_FIRST} and (pool.split == NO_SPLIT).all()
    assert desc["cycles"] == len(pool) == 24 and desc["sources"][0]["fingerprint"].startswith("syn-pool-")
    assert desc["fingerprint"] == pool_fingerprint(pool)


def test_npz_pools_round_trip_and_a_labelled_file_gives_its_imu_only(cycles, tmp_path):
    tr = UnlabelledCycles.from_cycles(cycles.select("train").take(np.arange(10)))
    tr.save(tmp_path / "p.npz")
    back, desc = resolve_pool(str(tmp_path / "p.npz"), progress=False)
    np.testing.assert_array_equal(back.x, tr.x)
    assert back.split.tolist() == [0] * 10 and desc["sources"][0]["kind"] == "npz"
    cycles.take(np.arange(5)).save(tmp_path / "lab.npz")  # a GaitCycles file: moments not read
    lab, _ = resolve_pool(str(tmp_path / "lab.npz"), progress=False)
    assert len(lab) == 5 and (lab.split == NO_SPLIT).all()
    both, d2 = resolve_pool(f"{tmp_path / 'p.npz'},{tmp_path / 'lab.npz'}", progress=False)
    assert len(both) == 15 and [s["cycles"] for s in d2["sources"]] == [10, 5]


def test_bad_specs_and_bad_pools_are_typed_errors(cycles, tmp_path):
    for spec, msg in (("nonsense", "expected synthetic:N"), ("synthetic:x", "integer"), ("synthetic:0", "positive"),
                      (str(tmp_path / "missing.npz"), "not found"), ("map:onlymap", "map:MAP:ROOT"),
                      ("data", "no NaN-moment")):
        with pytest.raises(DataError, match=msg):
            resolve_pool(spec, size="quick", progress=False)
    x = cycles.x[:2].copy()
    x[1, 7, 3] = np.nan
    with pytest.raises(DataError, match="cycle 1, sample 7, channel 3"):
        UnlabelledCycles(x, cycles.duration[:2], cycles.subject[:2], cycles.activity[:2], cycles.mass[:2],
                         np.zeros(2, np.int8))


def test_data_pool_keeps_training_and_splitless_subjects_only(cycles):
    c = cycles.take(np.arange(len(cycles)))
    pool = UnlabelledCycles.from_cycles(c)
    pool = UnlabelledCycles(pool.x, pool.duration, pool.subject, pool.activity, pool.mass, c.split.copy())
    pool.split[:3] = NO_SPLIT
    got, desc = resolve_pool("data", data_pool=pool, progress=False)
    keep = (c.split == 0) | (np.arange(len(c)) < 3)
    assert len(got) == int(keep.sum()) and set(got.split.tolist()) <= {0, NO_SPLIT}
    assert desc["sources"][0]["excluded_held_out_cycles"] == int((~keep).sum()) > 0


def test_a_pool_cycle_equal_to_a_held_out_one_is_refused(cycles):
    te = cycles.select("test")
    pool = UnlabelledCycles.from_cycles(cycles.select("train").take(np.arange(4)))
    check_disjoint(pool, {"test": te.x})  # disjoint: fine
    leaked = UnlabelledCycles.concat([pool, UnlabelledCycles.from_cycles(te.take(np.array([2])))])
    with pytest.raises(DataError, match="cycle 4 .* is cycle 2 of the test set"):
        check_disjoint(leaked, {"validation": cycles.select("val").x, "test": te.x})
    # not a comparison of float bytes: a copy with float noise (a re-export) is still found ...
    noisy = UnlabelledCycles.concat([pool, UnlabelledCycles.from_cycles(te.take(np.array([2])))])
    noisy.x[-1] += np.random.default_rng(0).uniform(-5e-4, 5e-4, noisy.x[-1].shape).astype(np.float32)
    with pytest.raises(DataError, match="held-out"):
        check_disjoint(noisy, {"test": te.x})
    # ... while a cycle that differs by sensor-noise size in one value is another cycle
    other = UnlabelledCycles.from_cycles(te.take(np.array([2])))
    other.x[0, 50, 0] += 0.05
    check_disjoint(other, {"test": te.x})
