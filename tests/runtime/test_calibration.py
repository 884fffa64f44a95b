"""Sensor-to-segment calibration against independent truth: the synthetic generator knows each
sensor's true mounting rotation (imu_sim: sensor = segment . R_mis), here with an extra re-mount."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pdckd.data.imu_sim import axis_rotation
from pdckd.data.synthetic import SynthConfig, sample_subject, simulate_trial
from pdckd.runtime import StreamingEstimator
from pdckd.runtime.calibration import Calibration, CalibrationError, rotation_angle_deg
from pdckd.schema import ACTIVITIES, SEGMENTS

# Stated bound: what standing cannot see is the segment's sagittal tilt in the standing posture
# (generator: thigh ~2 deg, shank ~1 deg), plus soft-tissue motion and noise; measured errors on
# these subjects are <= 3.7 deg (docs/results/2026-12-15_calibration.md). 5 deg leaves margin while a
# wrong sign (180 deg) or an axis mix-up (>= 45 deg here) fails by far.
MAX_ERR_DEG = 5.0


def _stream(subject: int, max_deg: float = 45.0):
    cfg = replace(SynthConfig(n_subjects=6, cycles_per_trial=6), misalign_max_deg=max_deg)
    st, tr, hs = simulate_trial(cfg, sample_subject(cfg, subject), ACTIVITIES.index("level_walk"))
    return st, tr, hs


@pytest.mark.parametrize("subject", [0, 1, 2, 3])
def test_recovered_rotation_matches_the_true_mounting(subject):
    st, tr, hs = _stream(subject)
    stand = (st.t >= 0.2) & (st.t < tr.walk_start - 0.1)
    cal = Calibration.fit(st.imu[stand], st.imu[st.t >= hs[0]])
    for i, seg in enumerate(SEGMENTS):
        err = rotation_angle_deg(cal.rotations[seg] @ tr.misalign[i].T)  # v_seg = R_mis v_sensor
        assert err < MAX_ERR_DEG, (seg, err, rotation_angle_deg(tr.misalign[i]))


def _rot(axis: str, deg: float) -> np.ndarray:
    return axis_rotation(axis, np.radians(deg))


@pytest.mark.parametrize("rate", [200.0, 100.0])  # 100 Hz: the stride search reads rate_hz, not 200 Hz
def test_pelvis_heading_comes_from_the_step_periodic_acceleration(rate):
    """A built walk whose pelvis sways more than it brakes: anterior-posterior acceleration at the step
    frequency (2nd and 4th stride harmonics), medio-lateral at the stride frequency (1st and 3rd), 1.5x
    larger. The principal axis of the whole horizontal acceleration is then the medio-lateral one (90 deg
    off: asserted, so the case discriminates); the step-periodic part gives the anterior axis. Error
    bound 0.5 deg: the signals are exact and periodic, but the stride period is found to a sample
    (5-10 ms of 1.1 s) and the average leaves that much of the odd harmonics."""
    stride = 1.1
    t = np.arange(int(9 * rate)) / rate
    w = 2 * np.pi / stride
    up = np.array([0.0, 9.80665, 0.0])
    ap = 1.0 * np.sin(2 * w * t) + 0.3 * np.sin(4 * w * t + 0.4)  # (m,) m/s^2, brakes and pushes every step
    ml = 1.5 * np.sin(w * t + 0.3) + 0.4 * np.sin(3 * w * t)  # sways once per stride
    pelvis = np.stack([ap, 9.80665 + 0.8 * np.sin(2 * w * t), ml], 1)  # segment frame: x anterior, y up, z right
    swing = np.exp(4 * np.cos(w * t)) / np.exp(4) * 6 - 1.0  # (m,) rad/s: a sharp forward swing, slow stance
    mounts = {"pelvis": _rot("y", 40) @ _rot("x", 10), "thigh": _rot("y", -30), "shank": _rot("z", 20) @ _rot("y", 25),
              "foot": _rot("y", 15)}
    seg_signals = {"pelvis": (pelvis, np.zeros((t.size, 3)))}
    for seg, gain in (("thigh", 0.6), ("shank", 1.0), ("foot", 1.2)):
        gyro = np.zeros((t.size, 3))
        gyro[:, 2] = gain * swing
        seg_signals[seg] = (np.tile(up, (t.size, 1)) + 0.3 * np.sin(2 * w * t)[:, None], gyro)
    walking, standing = [], []
    for seg in SEGMENTS:
        m = mounts[seg]  # v_seg = m @ v_sensor, so v_sensor = m.T @ v_seg
        acc, gyro = seg_signals[seg]
        walking += [acc @ m, gyro @ m]  # rows: (m.T @ v).T = v.T @ m
        standing += [np.tile(up @ m, (int(rate), 1)), np.zeros((int(rate), 3))]
    walking, standing = np.concatenate(walking, 1), np.concatenate(standing, 1)
    cal = Calibration.fit(standing, walking, rate_hz=rate)
    assert rotation_angle_deg(cal.rotations["pelvis"] @ mounts["pelvis"].T) < 0.5
    horiz = pelvis - np.outer(pelvis @ [0, 1, 0], [0, 1, 0])  # what the whole-signal principal axis sees
    axis = np.linalg.eigh(np.cov(horiz.T))[1][:, -1]
    assert abs(axis[2]) > 0.99  # medio-lateral: the old estimate would have been 90 deg off


def test_calibrated_signals_are_back_in_segment_axes():
    """After calibration the shank's sagittal rate is on z with forward swing positive (the
    detector's convention) and standing gravity is on +y, whatever the mounting was."""
    st, tr, hs = _stream(1)
    stand = (st.t >= 0.2) & (st.t < tr.walk_start - 0.1)
    cal = Calibration.fit(st.imu[stand], st.imu[st.t >= hs[0]])
    x = cal.apply(st.imu)
    shank_gyro = x[st.t >= hs[0], 15:18]
    assert np.argmax(shank_gyro.var(axis=0)) == 2 and np.percentile(shank_gyro[:, 2], 99) > 3.0
    for i in range(4):
        acc = x[stand, 6 * i: 6 * i + 3].mean(axis=0)
        assert acc[1] > 9.5 and np.hypot(acc[0], acc[2]) < 1.0  # within ~6 deg of +y


def test_json_round_trip_and_errors(tmp_path):
    st, tr, hs = _stream(2)
    stand = (st.t >= 0.2) & (st.t < tr.walk_start - 0.1)
    cal = Calibration.fit(st.imu[stand], st.imu[st.t >= hs[0]])
    back = Calibration.load(cal.save(tmp_path / "cal.json"))
    for s in SEGMENTS:
        np.testing.assert_array_equal(back.rotations[s], cal.rotations[s])  # JSON floats round-trip exactly
    with pytest.raises(CalibrationError, match="not still"):
        Calibration.fit(st.imu[st.t >= hs[0]][:400], st.imu[st.t >= hs[0]])
    with pytest.raises(CalibrationError, match="barely moves|no horizontal"):
        Calibration.fit(st.imu[stand], st.imu[stand])
    with pytest.raises(CalibrationError, match=r"\|g\|"):
        Calibration.fit(st.imu[stand] / 9.80665, st.imu[st.t >= hs[0]])
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(CalibrationError, match="not a pdckd calibration"):
        Calibration.load(tmp_path / "bad.json")


def test_streaming_estimator_calibrates_and_applies_it(tiny_artifacts):
    """calibrate() on the first seconds (standing + walking) is stored; later pushes are rotated,
    so a 45-deg re-mounted stream is segmented like the original."""
    st, tr, hs = _stream(3)
    art = tiny_artifacts
    stream = StreamingEstimator(art)
    first = st.t < hs[0] + 6.0
    cal = stream.calibrate(st.t[first], st.imu[first], standing_s=tr.walk_start - 0.1)
    assert stream.calibration is cal and max(cal.angles_deg().values()) > 5.0
    res = stream.push(st.t, st.imu)
    ref = StreamingEstimator(art)
    ref.calibrate(calibration=cal)
    again = ref.push(st.t, st.imu)
    np.testing.assert_array_equal(np.array(res.heel_strikes), np.array(again.heel_strikes))
    # heel strikes found on the calibrated shank rate match the truth within 50 ms
    found = np.array(res.heel_strikes)
    assert all(np.min(np.abs(found - h)) < 0.05 for h in hs[1:-1])
    # the model saw calibrated samples: the cycle's input is the calibrated stream resampled
    c = res.cycles[0]
    grid = np.linspace(c.start, c.end, c.imu.shape[0])
    xc = cal.apply(st.imu.astype(np.float64))
    want = np.stack([np.interp(grid, st.t, xc[:, k]) for k in range(xc.shape[1])], axis=1)
    np.testing.assert_allclose(c.imu, want, rtol=0, atol=1e-4)  # float32 buffer of values up to ~20


def test_fit_is_equivariant_under_remounting():
    """Re-mounting sensor i by Q_i (sensor' = sensor . Q_i, so v_sensor = Q_i v_sensor') must give
    the fitted rotation R_i Q_i: the same segment-frame signals whatever the mounting. Exact up to
    round-off (atol 1e-9 on unit-norm matrix entries, float64 throughout)."""
    from pdckd.report.calibration_eval import _axis_rotation, _remount

    st, tr, hs = _stream(0, max_deg=10.0)
    stand, walk = (st.t >= 0.2) & (st.t < tr.walk_start - 0.1), st.t >= hs[0]
    x = st.imu.astype(np.float64)
    base = Calibration.fit(x[stand], x[walk])
    rng = np.random.default_rng(5)
    q = np.stack([_axis_rotation(rng, 40.0) for _ in SEGMENTS])
    x2 = _remount(x, q)
    moved = Calibration.fit(x2[stand], x2[walk])
    for i, seg in enumerate(SEGMENTS):
        np.testing.assert_allclose(moved.rotations[seg], base.rotations[seg] @ q[i], rtol=0, atol=1e-9)
    np.testing.assert_allclose(moved.apply(x2), base.apply(x), rtol=0, atol=1e-9)
