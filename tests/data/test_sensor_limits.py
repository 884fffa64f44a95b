"""Sensor limits of the synthetic IMUs: full-scale saturation (accepted by the runtime's full-scale
check) and sample-time jitter (C2 spline resampling), in the generator and on their own."""

import math
from dataclasses import replace

import numpy as np
import pytest

from pdckd.data import imu_sim as I
from pdckd.data import synthetic as S
from pdckd.errors import DataError
from pdckd.runtime import FullScale, InvalidInputError, TorqueEstimator
from pdckd.runtime.plausibility import DEFAULT_ACC_G, DEFAULT_GYRO_DPS, check_full_scale
from pdckd.schema import CHANNELS, SEQ_LEN

TINY = S.SynthConfig(n_subjects=3, cycles_per_trial=2, activities=("level_walk", "stair_ascent"))
UNITS = ["m/s^2" if "_acc_" in c else "rad/s" for c in CHANNELS]
ACC = np.array(["_acc_" in c for c in CHANNELS])


# --------------------------------------------------------------------------- saturation
def test_full_scale_is_the_runtimes_one_definition():
    assert S.SynthConfig().acc_range_g == DEFAULT_ACC_G == 16.0
    assert S.SynthConfig().gyro_range_dps == DEFAULT_GYRO_DPS == 2000.0
    a, g = I.full_scale_si()
    assert (a, g) == (FullScale().acc, FullScale().gyro)
    assert a == pytest.approx(16 * 9.80665, rel=1e-15) and g == pytest.approx(2000 * math.pi / 180, rel=1e-15)


def test_saturate_clips_at_full_scale_and_counts():
    a_lim, g_lim = I.full_scale_si(4.0, 500.0)
    acc = np.array([[0.0, 30.0, -50.0], [a_lim, -a_lim, 39.0]])  # 39 m/s^2 < 4 g = 39.23
    gyro = np.array([[9.0, -9.0, 1.0], [8.0, 0.0, -8.0]])  # 500 dps = 8.727 rad/s
    acc2, gyro2, n = I.saturate(acc, gyro, 4.0, 500.0)
    assert n == 1 + 2  # acc: only -50 is beyond 4 g = 39.2 (values at the limit are not); gyro: +-9
    np.testing.assert_array_equal(acc2, [[0.0, 30.0, -a_lim], [a_lim, -a_lim, 39.0]])
    np.testing.assert_array_equal(gyro2, [[g_lim, -g_lim, 1.0], [8.0, 0.0, -8.0]])
    with pytest.raises(DataError, match="acc_range_g"):
        I.saturate(acc, gyro, 0.0, 500.0)
    with pytest.raises(DataError, match="gyro_range_dps"):
        I.saturate(acc, gyro, 4.0, float("nan"))


def test_saturated_float32_values_pass_the_runtime_check_and_one_ulp_more_does_not():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 1, (2, SEQ_LEN, len(CHANNELS))) * np.where(ACC, 400.0, 80.0)  # far beyond +-16 g / 2000 dps
    acc, gyro, n = I.saturate(x[..., ACC].reshape(-1, 3), x[..., ~ACC].reshape(-1, 3))
    assert n > 0.5 * x.size
    xs = np.empty_like(x)
    xs[..., ACC], xs[..., ~ACC] = acc.reshape(2, SEQ_LEN, -1), gyro.reshape(2, SEQ_LEN, -1)
    x32 = xs.astype(np.float32)
    limits = FullScale().limits(CHANNELS)  # what TorqueEstimator.predict checks against
    assert (np.abs(x32) == limits).sum() == n
    check_full_scale(x32, limits, CHANNELS, UNITS)  # no error
    bad = x32.copy()
    b, t, c = (int(i) for i in np.argwhere(np.abs(x32) == limits)[0])
    bad[b, t, c] = np.nextafter(bad[b, t, c], np.sign(bad[b, t, c]) * np.inf, dtype=np.float32)
    with pytest.raises(InvalidInputError, match="beyond the sensor's full scale"):
        check_full_scale(bad, limits, CHANNELS, UNITS)


def test_generated_saturation_is_counted_and_accepted_by_torque_estimator(tiny_artifacts):
    """A narrow-range sensor (2 g, 250 dps) saturates in gait; the stream's clipped values sit
    exactly at full scale, their count is truth.n_saturated, and TorqueEstimator with that range
    accepts the cycles (while a value one ulp beyond is refused)."""
    data = S.generate(replace(TINY, acc_range_g=2.0, gyro_range_dps=250.0), progress=False)
    limits = FullScale.from_units(2.0, 250.0).limits(CHANNELS)
    total = 0
    for st, tr in zip(data.streams, data.truth):
        assert (np.abs(st.imu) <= limits).all()
        assert int((np.abs(st.imu) == limits).sum()) == tr.n_saturated
        total += tr.n_saturated
    assert total > 100
    est = TorqueEstimator(tiny_artifacts, full_scale=FullScale.from_units(2.0, 250.0))
    x = data.cycles.x
    assert (np.abs(x) == limits).any()
    assert np.isfinite(est.predict(x)).all()
    b, t, c = (int(i) for i in np.argwhere(np.abs(x) == limits)[0])
    bad = x[b:b + 1].copy()
    bad[0, t, c] = np.nextafter(bad[0, t, c], np.sign(bad[0, t, c]) * np.inf, dtype=np.float32)
    with pytest.raises(InvalidInputError, match="full scale"):
        est.predict(bad)


# --------------------------------------------------------------------------- jitter
def _gait_band(t, rng):
    """Sum of 1..10 Hz harmonics (amplitude 1/k): gait-band content; returns f and the spline bound."""
    k = np.arange(1, 11)
    amp, ph = 1.0 / k, rng.uniform(0, 2 * np.pi, k.size)
    f = lambda tt: (amp * np.sin(2 * np.pi * k * tt[:, None] + ph)).sum(1)  # noqa: E731
    h = t[1] - t[0]
    bound = 5 / 384 * h ** 4 * (amp * (2 * np.pi * k) ** 4).sum()  # cubic-spline error bound (de Boor 1978)
    return f, bound


@pytest.mark.parametrize("sd", [2e-4, 5e-4])
def test_spline_resampling_matches_the_analytic_signal_at_the_jittered_instants(sd):
    """Against f(t + e) evaluated analytically. atol = (5/384) h^4 max|f''''| (~3.8e-5 of a unit
    signal at h = 5 ms), the cubic-spline interpolation bound; rtol 0. The jitter itself moves the
    samples by ~|f'| sd, 400-2000x more, so the test would fail if the offsets were ignored."""
    rng = np.random.default_rng(1)
    t = np.arange(0, 5, 1 / 200)
    f, bound = _gait_band(t, rng)
    e = I.sample_offsets(rng, t.size, sd, 200.0)
    got = I.resample_at(t, np.column_stack([f(t), 2 * f(t)]), t + e)
    np.testing.assert_allclose(got[:, 0], f(t + e), rtol=0, atol=bound)
    np.testing.assert_allclose(got[:, 1], 2 * f(t + e), rtol=0, atol=2 * bound)
    assert np.abs(f(t + e) - f(t)).max() > 100 * bound


def test_offsets_have_the_stated_sd_and_keep_instants_increasing():
    rng = np.random.default_rng(2)
    e = I.sample_offsets(rng, 40000, 2e-4, 200.0)
    assert e.std() == pytest.approx(2e-4, rel=0.03)  # sd of a sample sd: 1/sqrt(2n) = 0.35 %
    e = I.sample_offsets(rng, 1000, 1.0, 200.0)  # absurd sd: clipped
    assert np.abs(e).max() <= I.MAX_JITTER_FRACTION / 200.0
    assert (np.diff(np.arange(1000) / 200.0 + e) > 0).all()
    acc, gyro = np.ones((5, 3)), np.zeros((5, 3))
    a2, g2 = I.jitter_samples(np.arange(5.0), acc, gyro, 0.0, 200.0, rng)
    assert a2 is acc and g2 is gyro


def test_generator_jitter_is_a_time_shift_of_the_ideal_signal():
    """Ideal sensors with and without jitter: the difference is x'(t) e (first-order Taylor, an
    independent formulation of "sampled at t + e"), x' by central differences of the jitter-free
    stream. Error budget, m/s^2 or rad/s: the central-difference error h^2/6 |x^(3)| |e| dominates
    (|x^(3)| up to ~4e6 m/s^5 in the whole-body force's double-support transients, |e| <= 0.9 ms:
    ~1.6e-2), then e^2/2 |x''| (~2e-3) and float32 rounding (~4e-6): atol 2.5e-2; and over the whole stream the first-order term must explain the
    change to an RMS residual < 10 % of the RMS change."""
    ideal = TINY.noiseless()
    assert ideal.sample_jitter_s == 0.0 and ideal.acc_range_g == 16.0 and ideal.gyro_range_dps == 2000.0
    jit = replace(ideal, sample_jitter_s=2e-4)
    subj = S.sample_subject(ideal, 0)
    s0, _, _ = S.simulate_trial(ideal, subj, 0)
    s1, _, _ = S.simulate_trial(jit, subj, 0)
    rng = np.random.default_rng([ideal.seed, 4, 0, 0])  # the generator's own jitter stream
    x0, x1 = s0.imu.astype(np.float64), s1.imu.astype(np.float64)
    dx = np.gradient(x0, s0.t, axis=0)  # (M, 24)
    pred = np.empty_like(x0)
    for i in range(4):
        e = I.sample_offsets(rng, s0.t.size, 2e-4, ideal.fs)
        sl = slice(6 * i, 6 * i + 6)
        pred[:, sl] = x0[:, sl] + dx[:, sl] * e[:, None]
    np.testing.assert_allclose(x1[2:-2], pred[2:-2], rtol=0, atol=2.5e-2)
    change, resid = x1[2:-2] - x0[2:-2], x1[2:-2] - pred[2:-2]
    assert np.sqrt((resid ** 2).mean()) < 0.1 * np.sqrt((change ** 2).mean())
    assert np.abs(change).max() > 0.05


def test_sensor_limit_config_is_validated():
    for kw, match in (({"acc_range_g": 0.0}, "acc_range_g"), ({"gyro_range_dps": -1.0}, "gyro_range_dps"),
                      ({"acc_range_g": float("inf")}, "acc_range_g"), ({"sample_jitter_s": -1e-4}, "sample_jitter_s"),
                      ({"sample_jitter_s": 1e-3}, "sample_jitter_s"), ({"sample_jitter_s": float("nan")}, "sample_jitter_s")):
        with pytest.raises(DataError, match=match):
            S.SynthConfig(**kw)
    assert S.SynthConfig(acc_range_g=8, gyro_range_dps=500, sample_jitter_s=5e-4).key() != S.SynthConfig().key()


def test_stream_condition_speed_is_the_measured_hip_progression():
    """speed = forward hip displacement / time between the first and last steady heel strikes
    (rtol 1e-4: float32 hip positions of ~10 m); level walking at ~1 m/s, stairs slower."""
    data = S.generate(TINY, progress=False)
    for st, tr in zip(data.streams, data.truth):
        i0, i1 = np.searchsorted(st.t, [st.heel_strikes[0], st.heel_strikes[-1]])
        want = (tr.hip_pos[i1, 0] - tr.hip_pos[i0, 0]) / (st.t[i1] - st.t[i0])
        assert tr.condition[0] == pytest.approx(float(want), rel=1e-4)
        name = S.ACTIVITIES[st.activity]
        rise = tr.hip_pos[i1, 1] - tr.hip_pos[i0, 1]
        want_incline = np.degrees(np.arctan(abs(rise) / (tr.hip_pos[i1, 0] - tr.hip_pos[i0, 0])))
        want_step = abs(rise) / (2 * (len(st.heel_strikes) - 1))
        assert tr.condition[1] == pytest.approx(want_incline if name.startswith("ramp") else 0.0, rel=1e-4, abs=1e-9)
        assert tr.condition[2] == pytest.approx(want_step if name.startswith("stair") else 0.0, rel=1e-4, abs=1e-9)
        lo, hi = (0.5, 2.0) if name == "level_walk" else (0.2, 1.4)
        assert lo < tr.condition[0] < hi
        assert tr.n_saturated == 0  # gait stays far inside +-16 g / 2000 dps
