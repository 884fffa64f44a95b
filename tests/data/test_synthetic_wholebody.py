"""Whole-body Newton in the synthetic gait (generator v3): the ground force is what the motion requires.

Each check uses a formulation other than the one that built the data: the legs' own Newton–Euler
recursions against the trunk's Newton equation, the body's centre of mass differentiated twice on
the sample grid against Σ m_i (a_ci − g) from the analytic accelerations, Lagrange's equations for
the left leg, and the sacrum accelerometer against the body's force.
"""

import numpy as np
import pytest

from pdckd.data import dynamics as dyn
from pdckd.data import synthetic as S
from pdckd.data import wholebody as wb
from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, GRAVITY

CFG = S.SynthConfig(n_subjects=3, cycles_per_trial=3, activities=("level_walk", "stair_ascent"))


@pytest.fixture(scope="module", params=["level_walk", "stair_ascent"])
def trial(request):
    subj = S.sample_subject(CFG, 1)
    return subj, S.simulate_trial_internals(CFG, subj, ACTIVITIES.index(request.param))


def test_free_body_residual_is_zero(trial):
    # the two legs' hip forces (each from its own foot up) and the trunk's m (a − g) must balance:
    # float64 rounding of ~1e3 N forces is ~1e-12 N, so 1e-9 body weights leaves room for that only
    subj, (_, _, _, it) = trial
    res = wb.free_body_residual(it.leg, it.motion.hip_acc, it.tilt, it.motion, it.motion_left, it.grf,
                                it.grf_left, it.cop_foot, it.cop_foot_left)
    assert np.abs(res).max() <= 1e-9 * subj.mass * GRAVITY
    assert np.abs(it.grf_total).max() > 1.2 * subj.mass * GRAVITY  # a real gait, not a body at rest


def _com(it, height: float) -> np.ndarray:
    """(M, 2) whole-body centre of mass from segment positions (no accelerations used)."""
    leg = it.leg
    hip = it.hip_pos
    m_hat = leg.body_mass - 2 * sum(s.mass for s in leg.segments())
    tot = m_hat * (hip + dyn.rot(it.tilt[0], np.broadcast_to([0.0, wb.hat_com_height(height)], hip.shape)))
    for motion in (it.motion, it.motion_left):
        base = hip
        for i, seg in enumerate(leg.segments()):
            tot = tot + seg.mass * (base + dyn.rot(motion.phi[:, i], np.broadcast_to(seg.com, hip.shape)))
            base = base + dyn.rot(motion.phi[:, i], np.broadcast_to(seg.distal, hip.shape))
    return tot / leg.body_mass


def test_total_force_is_the_mass_times_the_com_acceleration(trial):
    # second central differences of the COM position at 200 Hz: truncation h²/12·|a''''| plus the
    # Hermite-integrated hip position's rounding amplified by 1/h²; measured ≤ 2e-3 BW, so 0.01 BW
    subj, (stream, _, _, it) = trial
    h = 1.0 / CFG.fs
    c = _com(it, subj.height)
    acc = (c[2:] - 2 * c[1:-1] + c[:-2]) / h ** 2
    newton = subj.leg.body_mass * (acc - wb.G_VEC)
    np.testing.assert_allclose(newton, it.grf_total[1:-1], rtol=0, atol=0.01 * subj.mass * GRAVITY)


def test_the_feet_share_the_total_exactly_and_never_pull(trial):
    subj, (stream, truth, steady, it) = trial
    np.testing.assert_allclose(it.grf + it.grf_left, it.grf_total, rtol=1e-12, atol=1e-9)
    assert (it.grf[:, 1] >= 0).all() and (it.grf_left[:, 1] >= 0).all()
    swing = it.grf[:, 1] == 0.0  # right swing: exactly nothing on the right foot, all on the left
    assert 0.3 < swing[stream.t >= steady[0]].mean() < 0.45  # swing ~37-40 % of a stride
    assert (it.grf[swing] == 0).all()
    np.testing.assert_array_equal(it.grf_left[swing], it.grf_total[swing])
    np.testing.assert_allclose(truth.grf_left, it.grf_left / subj.mass, rtol=1e-6, atol=1e-6)


def test_a_pulling_ground_or_a_flight_phase_is_refused():
    both = np.array([[0.0, 300.0], [0.0, 300.0]])
    with pytest.raises(DataError, match="pull at sample 1"):
        wb.share_grf(np.array([[10.0, 600.0], [0.0, -5.0]]), both, both)
    lifted = np.array([[0.0, 300.0], [0.0, 0.0]])  # sample 1: neither foot loaded
    with pytest.raises(DataError, match="no foot on the ground at sample 1"):
        wb.share_grf(np.array([[0.0, 600.0], [0.0, 600.0]]), lifted, lifted)
    with pytest.raises(DataError, match="negative"):
        wb.share_grf(np.array([[0.0, 600.0]]), np.array([[0.0, -1.0]]), np.array([[0.0, 300.0]]))


def test_left_leg_moments_are_the_left_legs_inverse_dynamics(trial):
    # Lagrange's equations of the left chain with the left foot's share: an independent formulation
    subj, (stream, truth, _, it) = trial
    # (what the labels' pipeline saw: kinematics and force low-passed alike, dyn.LABEL_CUTOFF_HZ)
    m = it.lab_motion_left
    q = np.column_stack([it.hip_pos, m.phi])
    qd = np.column_stack([dyn.lowpass(it.hip_vel, S.SynthConfig().fs), m.omega])
    qdd = np.column_stack([m.hip_acc, m.alpha])
    lg = dyn.lagrange_joint_moments(it.leg, q, qd, qdd, it.lab_grf_left, it.cop_foot_left).schema_moments(subj.mass)
    np.testing.assert_allclose(truth.torque_left, lg, rtol=1e-6, atol=1e-6)  # float32 storage


def test_left_and_right_legs_walk_alike_half_a_cycle_apart():
    # same body, same templates: the left leg's mean cycle (from left heel strike) is the right leg's
    # within stride noise; a wrong phase shift or share would differ by ~1 N·m/kg
    cfg = S.SynthConfig(n_subjects=3, cycles_per_trial=6, activities=("level_walk",), stride_variation=0.0)
    stream, truth, hs, _ = S.simulate_trial_internals(cfg, S.sample_subject(cfg, 0), 0)
    right = S.resample_cycles(stream.t, stream.torque, hs).mean(0)
    mid = 0.5 * (hs[:-1] + hs[1:])
    left = S.resample_cycles(stream.t, truth.torque_left, mid).mean(0)
    assert np.abs(right - left).max() < 0.25, np.abs(right - left).max(0)


@pytest.mark.parametrize("activity", ["level_walk", "treadmill"])
def test_sacrum_accelerometer_tracks_the_whole_body_force(activity):
    # issue 10: r >= 0.95 (vertical) and >= 0.9 (magnitudes) with ideal sensors; the v2 generator's
    # prescribed ground force gave 0.40 / 0.55 on level walking
    for row in S.pelvis_tracking(S.SIZES["quick"], activity, subjects=(0, 1)):
        assert row["r_vertical"] >= 0.95 and row["r_norm"] >= 0.9, row


def test_the_consistency_solve_brings_the_force_to_the_published_curves(trial):
    _, (_, _, _, it) = trial
    s = it.consistency
    assert s["grf_rms_bw_after"] < 0.6 * s["grf_rms_bw_before"] and s["grf_rms_bw_after"] < 0.12, s
    assert s["cost_after"] < s["cost_before"]


def test_trunk_balance_residual_is_the_statics_of_a_leaning_trunk():
    """Against statics, not against itself: both legs straight and still, each foot flat with its CoP
    at x_cop ahead of the hip, each carrying half the body's weight, the trunk leaning by theta. Each
    leg's foot-up inverse dynamics gives the pelvis' force (0, -m_HAT g / 2) and moment
    m_foot g x_foot - x_cop F_y on the thigh, so the HAT's residual is
    2 (m_foot g x_foot - x_cop F_y) - m_HAT g h sin(theta); at the x_cop that zeroes it, the two hips
    hold the trunk's weight moment exactly. rtol 1e-10: float64 rounding of ~1e2 N m terms."""
    leg = dyn.LegModel.from_subject(1.75, 70.0)
    m_hat, h, theta, m = wb.hat_mass(leg), wb.hat_com_height(leg.height), 0.2, 3
    zeros = np.zeros((m, 3))
    still = dyn.ChainMotion(np.zeros((m, 2)), zeros, zeros, zeros)  # thigh, shank down; foot flat
    m_leg = sum(s.mass for s in leg.segments())
    f_y = (m_leg + m_hat / 2) * GRAVITY
    x_foot = float(leg.foot.com[0])
    tilt = (np.full(m, theta), np.zeros(m), np.zeros(m))

    def residual(x_cop: float) -> np.ndarray:
        frac = dyn.ANKLE_FROM_HEEL + x_cop / leg.foot_length  # the ankle is straight under the hip
        loads = dyn.newton_euler(leg, still, np.tile([0.0, f_y], (m, 1)), leg.sole_point(np.full(m, frac)))
        return wb.hat_moment_residual(leg, tilt, loads, loads)

    expect = lambda x: 2 * (leg.foot.mass * GRAVITY * x_foot - x * f_y) - m_hat * GRAVITY * h * np.sin(theta)
    for x in (0.0, 0.04):
        np.testing.assert_allclose(residual(x), expect(x), rtol=1e-10)
    balanced = (leg.foot.mass * GRAVITY * x_foot - m_hat * GRAVITY * h * np.sin(theta) / 2) / f_y
    np.testing.assert_allclose(residual(balanced), 0.0, atol=1e-9)
    assert abs(m_hat * GRAVITY * h * np.sin(theta)) > 20  # N m: a real imbalance when the CoP is elsewhere


def test_consistency_solve_balances_the_trunk(trial):
    """The solve at least halves the trunk-balance residual (N·m/kg rms over the steady stride).
    Measured 2026-12-20 (subject 1): level walking 2.09 -> 0.45, stair ascent 1.83 -> 0.75; the
    priors on the corrections keep it from reaching the ~0.1 of real bottom-up vs top-down gaps."""
    s = trial[1][3].consistency  # (stream, truth, heel strikes, internals)
    assert s["trunk_balance_rms_nmkg_after"] < 0.5 * s["trunk_balance_rms_nmkg_before"], s
