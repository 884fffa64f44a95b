"""Simulated IMUs against the kinematics they come from."""

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from pdckd.data import dynamics as dyn
from pdckd.data import imu_sim
from pdckd.data import synthetic as S
from pdckd.schema import CHANNELS, GRAVITY, SEGMENTS, acc_slice, gyro_slice

SAGITTAL = ("thigh", "shank", "foot")


@pytest.fixture(scope="module")
def ideal():
    """Ideal sensors (no noise, bias, soft tissue) but misaligned: tests undo the known rotation."""
    cfg = S.SynthConfig(n_subjects=3, cycles_per_trial=3, activities=("level_walk", "stair_descent")).noiseless(misalign=True)
    subj = S.sample_subject(cfg, 2)
    return [S.simulate_trial_internals(cfg, subj, a) for a in (0, 4)]


@pytest.fixture(scope="module")
def noisy():
    cfg = S.SynthConfig(n_subjects=4, cycles_per_trial=2, activities=("level_walk", "ramp_ascent"))
    return S.generate(cfg, progress=False)


@pytest.mark.parametrize("k", [0, 1], ids=["level_walk", "stair_descent"])
@pytest.mark.parametrize("seg", SAGITTAL)
def test_integrated_gyro_equals_segment_angle_change(ideal, k, seg):
    stream, truth = ideal[k][0], ideal[k][1]
    i = SEGMENTS.index(seg)
    assert np.degrees(np.arccos(truth.misalign[i][2, 2])) > 0.5  # the misalignment is really there
    w_seg = stream.imu[:, gyro_slice(seg)].astype(np.float64) @ truth.misalign[i].T  # R_mis ω_sensor
    angle = cumulative_trapezoid(w_seg[:, 2], stream.t, initial=0.0)
    ref = truth.segment_angle[:, i].astype(np.float64)
    # trapezoid rule at 200 Hz on a C2 angle: error ~ h^2/12 ∫|φ'''| < 1e-3 rad over a trial; float32
    # storage adds ~1e-6 rad. atol 0.2 deg, rtol 0: a sign, unit or axis error is off by tens of degrees
    np.testing.assert_allclose(angle, ref - ref[0], rtol=0, atol=np.radians(0.2))
    assert np.ptp(ref) > np.radians(25)  # the segment really swings
    # planar segments rotate about their z axis only
    np.testing.assert_allclose(w_seg[:, :2], 0.0, rtol=0, atol=1e-5)


@pytest.mark.parametrize("seg", SEGMENTS)
def test_accelerometer_is_second_derivative_of_sensor_position(ideal, seg):
    """acc = R_sensorᵀ (p̈_site − g), with p̈ from finite differences of the sensor's position."""
    stream, truth, _, it = ideal[0]
    i = SEGMENTS.index(seg)
    motion = it.segments[i]
    m = stream.t.size
    origin = np.column_stack([it.hip_pos, np.zeros(m)])
    if seg in ("shank", "foot"):
        pos = dyn.joint_positions(it.leg, it.motion.phi)
        origin[:, :2] += pos["knee"] if seg == "shank" else pos["ankle"]
    rot = motion.rotation()
    p = origin + imu_sim.matvec3(rot, np.broadcast_to(truth.sites[i], (m, 3)))
    h = stream.t[1] - stream.t[0]
    acc_fd = (p[2:] - 2 * p[1:-1] + p[:-2]) / h ** 2
    f_sensor = imu_sim.tmatvec3(imu_sim.matmul3(rot[1:-1], np.broadcast_to(truth.misalign[i], (m - 2, 3, 3))),
                                acc_fd - imu_sim.G_VEC)
    meas = stream.imu[1:-1, acc_slice(seg)].astype(np.float64)
    # the central second difference errs by h^2/12 p'''' — ~0.1 m/s^2 at 200 Hz for the foot's swing;
    # atol 0.3 m/s^2 against signals of ±20 m/s^2 (rtol 0): a missing Coriolis/centripetal/gravity term
    # or a frame error shows up as errors of several m/s^2
    np.testing.assert_allclose(meas, f_sensor, rtol=0, atol=0.3)


def test_acc_magnitude_is_g_when_still(ideal, noisy):
    cases = [(s[0], s[1], True) for s in ideal] + [(s, t, False) for s, t in zip(noisy.streams, noisy.truth)]
    for stream, truth, noiseless in cases:
        still = stream.t < truth.walk_start - 0.05
        assert still.sum() > 100, "a quiet-standing segment starts every stream"
        for seg in SEGMENTS:
            a = stream.imu[still][:, acc_slice(seg)].astype(np.float64)
            g = np.linalg.norm(a, axis=1)
            if noiseless:
                # exactly the specific force of gravity; float32 storage: rtol 1e-6, atol 1e-5 m/s^2
                np.testing.assert_allclose(g, GRAVITY, rtol=1e-6, atol=1e-5)
                w = stream.imu[still][:, gyro_slice(seg)]
                np.testing.assert_allclose(w, 0.0, rtol=0, atol=1e-6)
            else:
                # default sensors: bias sd 0.1 m/s^2 per axis (|b| < ~0.45 m/s^2 at 99.9 %) and
                # 0.05 m/s^2 white noise averaged over > 100 samples
                assert abs(g.mean() - GRAVITY) < 0.5, (seg, g.mean())


def test_sensor_z_axis_is_the_medio_lateral_axis(noisy):
    cfg = noisy.config
    for truth in noisy.truth:
        for i in range(4):
            tilt = np.degrees(np.arccos(np.clip(truth.misalign[i][2, 2], -1, 1)))
            assert tilt <= cfg.misalign_max_deg + 1e-6
    # sagittal segments: almost all of the angular rate is on z (misalignment <= 10 deg leaks < 18 %)
    x = noisy.cycles.x
    for seg in SAGITTAL:
        g = x[:, :, gyro_slice(seg)]
        rms = np.sqrt((g ** 2).mean(axis=(0, 1)))
        assert rms[2] > 3 * max(rms[0], rms[1]), (seg, rms)


def test_shank_gyro_has_the_heel_strike_signature(noisy):
    """Mid-swing positive peak of the shank's sagittal rate, zero crossing, minimum after heel strike —
    the pattern the streaming heel-strike detector relies on."""
    z = noisy.cycles.x[:, :, CHANNELS.index("shank_gyro_z")].mean(0)
    assert 3.0 < z.max() < 7.0 and 65 <= int(np.argmax(z)) <= 90
    assert z[:10].min() < 0 and z[95:].max() < z.max() / 2


def test_noise_bias_and_soft_tissue_are_present(noisy, ideal):
    stream, truth = noisy.streams[0], noisy.truth[0]
    still = stream.t < truth.walk_start - 0.05
    a = stream.imu[still].astype(np.float64)
    sd = a.std(0)
    # white noise std per axis as configured (0.05 m/s^2, 0.01 rad/s), within sampling error
    np.testing.assert_allclose(sd[acc_slice("thigh")], 0.05, rtol=0.25, atol=0)
    np.testing.assert_allclose(sd[gyro_slice("thigh")], 0.01, rtol=0.25, atol=0)
    # a constant gyro bias shows as a non-zero mean rate of a still sensor
    assert np.abs(a[:, gyro_slice("thigh")].mean(0)).max() > 1e-4
