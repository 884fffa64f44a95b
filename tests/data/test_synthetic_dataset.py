"""The synthetic dataset's structure: shapes, streams vs cycles, smoothness, determinism, splits."""

from dataclasses import replace

import numpy as np
import pytest

from pdckd.data import synthetic as S
from pdckd.data.dataset import GaitCycles
from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, N_CHANNELS, SEQ_LEN

TINY = S.SynthConfig(n_subjects=4, cycles_per_trial=3, activities=("level_walk", "stair_ascent"))


@pytest.fixture(scope="module")
def quick():
    return S.generate(S.SIZES["quick"], progress=False)


def test_shapes_units_and_sizes(quick):
    c = quick.cycles
    cfg = quick.config
    n = cfg.n_subjects * len(cfg.activities) * cfg.cycles_per_trial
    assert isinstance(c, GaitCycles) and len(c) == n
    assert c.x.shape == (n, SEQ_LEN, N_CHANNELS) and c.x.dtype == np.float32
    assert c.y.shape == (n, SEQ_LEN, 3) and c.y.dtype == np.float32
    assert set(np.unique(c.activity)) == set(range(len(ACTIVITIES)))
    assert ((c.duration >= 0.6) & (c.duration <= 2.2)).all()  # strides of 0.5-1.85 m/s walking
    assert np.isfinite(c.x).all() and np.isfinite(c.y).all()
    # every subject's mass is the one of its streams
    for st in quick.streams:
        assert np.all(c.mass[c.subject == st.subject] == np.float32(st.mass))
    assert len(quick.streams) == cfg.n_subjects * len(cfg.activities)


def test_cycles_are_cut_from_the_streams(quick):
    c = quick.cycles
    for i in (0, 7, len(c) - 1):
        st = quick.streams[quick.cycle_stream[i]]
        k = int(np.flatnonzero(np.isclose(st.heel_strikes, quick.cycle_start[i]))[0])
        t0, t1 = st.heel_strikes[k], st.heel_strikes[k + 1]
        assert c.duration[i] == pytest.approx(t1 - t0, rel=1e-6)
        tq = np.linspace(t0, t1, SEQ_LEN)
        for ch in (0, 11, 23):
            # same linear interpolation on the same samples: float32 rounding only
            np.testing.assert_allclose(c.x[i, :, ch], np.interp(tq, st.t, st.imu[:, ch]), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(c.y[i, :, 2], np.interp(tq, st.t, st.torque[:, 2]), rtol=1e-5, atol=1e-5)
        assert c.subject[i] == st.subject and c.activity[i] == st.activity


def test_streams_have_standing_many_cycles_and_true_heel_strikes(quick):
    cfg = quick.config
    for st, tr in zip(quick.streams, quick.truth):
        dt = np.diff(st.t)
        np.testing.assert_allclose(dt, 1 / cfg.fs, rtol=1e-9, atol=1e-12)
        assert st.heel_strikes.size == cfg.cycles_per_trial + 1
        assert tr.walk_start >= 1.0 and st.heel_strikes[0] > tr.walk_start
        assert st.t[-1] > st.heel_strikes[-1]  # some signal after the last heel strike
        strides = np.diff(st.heel_strikes)
        assert strides.std() > 0  # stride durations vary
        # a heel strike is the start of stance: vertical GRF is zero just before and positive just after
        for hs in st.heel_strikes:
            i = np.searchsorted(st.t, hs)
            # (< 1e-3 N/kg before: the gait-initiation ramp's standing load fades out as (1 - u)^3)
            assert tr.grf[i - 2, 1] < 1e-3 and tr.grf[i + 3, 1] > 0.5


def test_joint_kinematics_are_c2_across_cycle_boundaries():
    cfg = TINY.noiseless()
    st, tr, hs, it = S.simulate_trial_internals(cfg, S.sample_subject(cfg, 0), 0)
    ja, h = it.joint_angles, st.t[1] - st.t[0]
    # (1) the analytic derivatives are those of the angle: central differences agree to O(h^2)
    fd1 = (ja.v[2:] - ja.v[:-2]) / (2 * h)
    fd2 = (ja.d[2:] - ja.d[:-2]) / (2 * h)
    # h^2/6 |θ'''| with |θ'''| < ~3e4 rad/s^3 for the knee: < 0.13 rad/s and rad/s^2 respectively;
    # rtol 1e-3 of the signal for the rest. A missing term of the chain rule would be off by O(1).
    np.testing.assert_allclose(fd1, ja.d[1:-1], rtol=1e-3, atol=0.15)
    np.testing.assert_allclose(fd2, ja.dd[1:-1], rtol=1e-3, atol=15.0)
    # (2) the second derivative has no jump at heel strikes: its sample-to-sample change there is no
    # larger than anywhere else in the stream
    step = np.abs(np.diff(ja.dd, axis=0)).max(1)
    at_hs = np.concatenate([np.arange(i - 2, i + 2) for i in np.searchsorted(st.t, hs)])
    assert step[at_hs].max() <= step.max() and step[at_hs].max() < 0.5 * np.abs(ja.dd).max()


def test_same_seed_same_arrays_different_seed_different():
    # one process or two: each trial is independent and deterministic, so the arrays are identical
    a, b = S.generate(TINY, progress=False, workers=1), S.generate(TINY, progress=False, workers=2)
    for f in ("x", "y", "duration", "subject", "activity", "mass", "split", "speed"):
        np.testing.assert_array_equal(getattr(a.cycles, f), getattr(b.cycles, f))
    np.testing.assert_array_equal(a.streams[3].imu, b.streams[3].imu)
    c = S.generate(replace(TINY, seed=1), progress=False)
    assert not np.array_equal(a.cycles.x, c.cycles.x)
    assert not np.array_equal(a.cycles.y, c.cycles.y)
    assert not np.array_equal(a.cycles.mass, c.cycles.mass)


@pytest.mark.parametrize("n,expected", [(10, (7, 2, 1)), (22, (16, 4, 2)), (3, (1, 1, 1)), (30, (21, 6, 3))])
def test_split_is_by_subject_7_2_1(n, expected):
    for seed in (0, 1):
        split = S.split_subjects(n, seed)
        assert tuple(int((split == k).sum()) for k in range(3)) == expected
    assert not np.array_equal(S.split_subjects(30, 0), S.split_subjects(30, 1))


def test_no_subject_in_two_splits(quick):
    c = quick.cycles
    owner = {}
    for s, sp in zip(c.subject, c.split):
        assert owner.setdefault(int(s), int(sp)) == int(sp)
    counts = [sum(1 for v in owner.values() if v == k) for k in range(3)]
    assert counts == [7, 2, 1]


def test_bad_configs_are_rejected():
    with pytest.raises(DataError, match="activities"):
        S.SynthConfig(activities=("jogging",))
    with pytest.raises(DataError, match="n_subjects"):
        S.SynthConfig(n_subjects=2)
    with pytest.raises(DataError, match="knobs"):
        S.SynthConfig(acc_noise_std=-1.0)
    with pytest.raises(DataError, match="heel strikes"):
        S.resample_cycles(np.arange(10.0), np.zeros((10, 2)), np.array([3.0, 2.0]))


def test_cycles_carry_the_walking_condition_of_their_stream(quick):
    c = quick.cycles
    for f in ("speed", "incline_deg", "step_height_m"):
        assert getattr(c, f).shape == (len(c),) and getattr(c, f).dtype == np.float32
    cond = np.array([quick.truth[i].condition for i in quick.cycle_stream], np.float32)  # (N, 3)
    np.testing.assert_array_equal(np.column_stack([c.speed, c.incline_deg, c.step_height_m]), cond)
    level = c.activity == ACTIVITIES.index("level_walk")
    assert 0.7 < c.speed[level].mean() < 1.6  # m/s; self-selected walking ~1.0-1.4 m/s


def test_take_select_save_load_keep_the_conditions(quick, tmp_path):
    c = quick.cycles
    idx = np.array([5, 0, 3])
    t = c.take(idx)
    np.testing.assert_array_equal(t.speed, c.speed[idx])
    te = c.select("test")
    np.testing.assert_array_equal(te.speed, c.speed[c.split == 2])
    np.testing.assert_array_equal(te.step_height_m, c.step_height_m[c.split == 2])
    back = GaitCycles.load(c.save(tmp_path / "c.npz"))
    for f in ("speed", "incline_deg", "step_height_m", "x"):
        np.testing.assert_array_equal(getattr(back, f), getattr(c, f))
    bare = replace(c, speed=None, incline_deg=None, step_height_m=None)  # e.g. an imported recording
    assert bare.take(idx).speed is None and bare.select("val").incline_deg is None
    back = GaitCycles.load(bare.save(tmp_path / "bare.npz"))
    assert back.speed is None and back.incline_deg is None and back.step_height_m is None
    mixed = replace(bare, incline_deg=np.zeros(len(c)))  # float64 given: stored as float32
    assert mixed.incline_deg.dtype == np.float32 and mixed.take(idx).incline_deg.shape == (3,)


# NaN is allowed (a cycle whose condition the source does not state: an overground cycle of a recording
# whose treadmill trials carry the belt speed); inf never is
@pytest.mark.parametrize("bad", [np.zeros(3, np.float32), np.full(1, np.inf), np.zeros((1, 1)), np.array(["a"])])
def test_bad_conditions_are_rejected(quick, bad):
    c = quick.cycles.take(np.arange(1 if bad.shape != (3,) else 2))
    with pytest.raises(DataError, match="speed"):
        replace(c, speed=bad)
