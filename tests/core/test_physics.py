"""Physics operator (paper §3.4, App. A–B): SG derivative, rigid-body τ_dyn, SPD inertia, gradients."""

import io
import math

import numpy as np
import pytest
import torch
from scipy.signal import savgol_filter

from pdckd.errors import DataError
from pdckd.core.physics import (JOINT_SIGN, PhysicsConfig, PhysicsModel, gravity_direction, joint_kinematics,
                           newton_euler_regressors, physics_loss, savgol_derivative_ops, smooth_and_differentiate)
from pdckd.schema import GRAVITY, JOINTS, SAGITTAL_AXIS, acc_slice, gyro_slice
from pdckd.core.student import Student, StudentConfig

T = 101


def imu(omega, acc=(0.0, GRAVITY, 0.0), batch=1):
    """(B, T, 24) with the same gyro (T, 3) and accelerometer on the three distal segments."""
    x = np.zeros((batch, T, 24))
    for seg in ("thigh", "shank", "foot"):
        x[:, :, gyro_slice(seg)] = omega
        x[:, :, acc_slice(seg)] = acc
    return torch.tensor(x)


def set_inertia(model: PhysicsModel, I_si: np.ndarray) -> None:
    """Set the robust model's L so that I_eff == I_si (J, 3, 3) exactly (inverse of the parameterisation)."""
    c, eps = model.cfg.inertia_scale, model.cfg.eps
    Lc = np.linalg.cholesky(I_si / c - eps * np.eye(3))
    rows, cols = np.tril_indices(3, -1)
    with torch.no_grad():
        model.L_diag.copy_(torch.tensor(np.log(np.expm1(np.diagonal(Lc, axis1=-2, axis2=-1)))))
        model.L_lower.copy_(torch.tensor(Lc[:, rows, cols]))


# ----------------------------------------------------------------------------- Savitzky–Golay
def test_sg_matches_scipy_savgol_filter_interp():
    r = np.random.default_rng(0)
    omega = r.normal(size=(3, T, 3)).cumsum(1)
    dt = np.array([0.009, 0.011, 0.014])
    wf, wd = smooth_and_differentiate(torch.tensor(omega), torch.tensor(dt))
    for b in range(3):
        ref0 = savgol_filter(omega[b], 11, 3, deriv=0, axis=0, mode="interp")
        ref1 = savgol_filter(omega[b], 11, 3, deriv=1, delta=dt[b], axis=0, mode="interp")
        # float64, identical coefficients, only the summation order differs: ~1e-13 relative
        np.testing.assert_allclose(wf[b].numpy(), ref0, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(wd[b].numpy(), ref1, rtol=1e-10, atol=1e-10 * np.abs(ref1).max())


def test_sg_float32_path_agrees_with_scipy():
    r = np.random.default_rng(1)
    omega = r.normal(size=(2, T, 3)).astype(np.float32)
    dt = np.array([0.01, 0.012], dtype=np.float32)
    _, wd = smooth_and_differentiate(torch.tensor(omega), torch.tensor(dt))
    ref = savgol_filter(omega.astype(np.float64), 11, 3, deriv=1, axis=1, mode="interp") / dt[:, None, None]
    # float32 sums of 11 terms of O(1)/dt: relative error ~1e-6 of the signal scale
    np.testing.assert_allclose(wd.numpy(), ref, rtol=1e-5, atol=1e-5 * np.abs(ref).max())


def test_sg_is_exact_for_a_cubic_including_edges():
    dt = 0.0113
    t = np.arange(T) * dt
    w = 0.5 - 2.0 * t + 3.0 * t ** 2 - 1.5 * t ** 3  # order-3 polynomial: SG(order 3) reproduces it exactly
    dw = -2.0 + 6.0 * t - 4.5 * t ** 2
    omega = torch.tensor(np.stack([w, -w, 2 * w], -1)[None])
    wf, wd = smooth_and_differentiate(omega, torch.tensor([dt]))
    np.testing.assert_allclose(wf[0, :, 0].numpy(), w, rtol=0, atol=1e-9)  # rounding only
    np.testing.assert_allclose(wd[0, :, 0].numpy(), dw, rtol=0, atol=1e-7)  # /dt amplifies rounding
    np.testing.assert_allclose(wd[0, :, 2].numpy(), 2 * dw, rtol=0, atol=2e-7)


def test_sg_operator_matrices():
    ops = savgol_derivative_ops(11, 3, length=T)
    assert ops.smooth.shape == ops.deriv.shape == (T, T)
    np.testing.assert_allclose(ops.smooth.sum(1).numpy(), 1.0, rtol=0, atol=1e-12)  # preserves constants
    np.testing.assert_allclose(ops.deriv.sum(1).numpy(), 0.0, rtol=0, atol=1e-12)  # d/dt const = 0


def test_sg_rejects_bad_arguments():
    with pytest.raises(ValueError, match="odd"):
        savgol_derivative_ops(10, 3)
    with pytest.raises(DataError, match="at least 11"):
        smooth_and_differentiate(torch.zeros(1, 8, 3), torch.tensor([0.01]))
    with pytest.raises(DataError, match="dt"):
        smooth_and_differentiate(torch.zeros(1, T, 3), torch.tensor([0.0]))


def test_dt_is_duration_over_T_minus_1():
    t = np.linspace(0.0, 1.0, T)
    x = imu(np.stack([0 * t, 0 * t, 2.0 * t], -1))  # ω_z = 2 t_norm: dω/dt = 2 / duration
    for dur in (0.9, 1.4):
        _, wd, _ = joint_kinematics(x, torch.tensor([dur], dtype=torch.float64))
        np.testing.assert_allclose(wd[0, :, :, 2].numpy(), 2.0 / dur, rtol=1e-9, atol=0)


# ----------------------------------------------------------------------------- gravity direction
def test_gravity_direction_of_a_static_sensor():
    R = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)  # 90° about z
    f = torch.tensor([0.0, GRAVITY, 0.0], dtype=torch.float64)  # specific force at rest points up
    acc = (R @ f).expand(2, T, 3).clone() + 0.3 * torch.randn(2, T, 3, dtype=torch.float64)
    g = gravity_direction(acc)
    np.testing.assert_allclose(g.norm(dim=-1).numpy(), 1.0, rtol=1e-12, atol=0)  # unit vectors
    np.testing.assert_allclose(g.mean((0, 1)).numpy(), [1.0, 0.0, 0.0], rtol=0, atol=0.02)  # R @ (0,-1,0)


# ----------------------------------------------------------------------------- τ_dyn vs hand-computed bodies
def test_tau_dyn_constant_angular_acceleration_about_z():
    alpha, dur = 12.0, 1.1  # rad/s²
    t = np.linspace(0.0, dur, T)
    x = imu(np.stack([0 * t, 0 * t, alpha * t], -1))
    m = PhysicsModel()
    I = np.array([[3e-3, 2e-4, 1e-4], [2e-4, 4e-3, 3e-4], [1e-4, 3e-4, 6e-3]])
    set_inertia(m, np.repeat(I[None], 3, 0))
    np.testing.assert_allclose(m.inertia().detach().numpy(), np.repeat(I[None], 3, 0), rtol=1e-12, atol=1e-15)
    with torch.no_grad():
        m.g.copy_(torch.tensor([[0.0, 0.2, 0.0], [0.1, 0.0, 0.0], [0.0, -0.3, 0.5]]))
    tau = m(x, torch.tensor([dur], dtype=torch.float64))[0].detach().numpy()  # (T, J)
    # ω ∥ z ⇒ (ω × Iω)_z = ωx(Iω)_y − ωy(Iω)_x = 0; (I ω̇)_z = I_zz α; ĝ = (0, −1, 0) ⇒ gᵀĝ = −g_y
    for j, name in enumerate(JOINTS):
        want = JOINT_SIGN[name] * (I[2, 2] * alpha - m.g[j, 1].item())
        np.testing.assert_allclose(tau[:, j], want, rtol=1e-9, atol=1e-12)


def test_tau_dyn_gyroscopic_term_of_a_steadily_spinning_body():
    p, q, r_ = 3.0, -2.0, 5.0  # constant ω: ω̇ = 0, torque is purely gyroscopic
    A, B, C = 2e-3, 5e-3, 7e-3
    x = imu(np.tile([p, q, r_], (T, 1)))
    m = PhysicsModel()
    set_inertia(m, np.repeat(np.diag([A, B, C])[None], 3, 0))
    tau = m(x, torch.tensor([1.0]))[0].detach().numpy()
    for j, name in enumerate(JOINTS):  # Euler: τ_z = (B − A) p q
        np.testing.assert_allclose(tau[:, j], JOINT_SIGN[name] * (B - A) * p * q, rtol=1e-9, atol=1e-12)


def test_tau_dyn_torque_free_precession_is_zero():
    """Axisymmetric body (I = diag(C, A, A)) in torque-free precession: ω = (ω1, Ω cos νt, Ω sin νt),
    ν = (C − A) ω1 / A. Its z-torque is A ω̇_z (≠ 0) cancelled by the gyroscopic (A − C) ω1 ω_y."""
    A, C, w1, Om, dur = 4e-3, 1e-3, 8.0, 3.0, 1.2
    nu = (C - A) * w1 / A
    t = np.linspace(0.0, dur, T)
    x = imu(np.stack([np.full(T, w1), Om * np.cos(nu * t), Om * np.sin(nu * t)], -1))
    m = PhysicsModel(cfg=PhysicsConfig(eps=0.0))
    set_inertia(m, np.repeat(np.diag([C, A, A])[None], 3, 0))
    tau = m(x, torch.tensor([dur], dtype=torch.float64))[0].detach().numpy()
    inertial = A * Om * abs(nu)  # amplitude of each of the two cancelling parts
    # residual is the SG derivative error of a sinusoid (largest at the interp edges): ~0.3 %
    assert np.abs(tau).max() < 1e-2 * inertial


def test_full_operator_equals_its_linear_regressors():
    """τ_dyn(robust, symmetric I) == Φ θ: the design matrix PCE uses is the same equation."""
    torch.manual_seed(0)
    m = PhysicsModel()
    with torch.no_grad():
        m.L_diag.normal_()
        m.L_lower.normal_()
        m.g.normal_()
    x = torch.randn(3, T, 24, dtype=torch.float64) + torch.tensor([0.0, GRAVITY, 0.0] * 8, dtype=torch.float64)
    d = torch.tensor([0.95, 1.1, 1.3], dtype=torch.float64)
    w, wd, g = joint_kinematics(x, d)
    Phi = newton_euler_regressors(w, wd, g)
    I = m.inertia().detach()
    ix, iy = [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]
    theta = torch.stack([torch.cat([I[j][ix, iy], m.g[j].detach()]) for j in range(3)])  # (J, 9)
    want = (Phi * theta).sum(-1) * m.sign
    np.testing.assert_allclose(m(x, d).detach().numpy(), want.numpy(), rtol=1e-10, atol=1e-12)
    # and against an explicit numpy Euler equation
    wn, wdn = w.numpy(), wd.numpy()
    In = I.numpy()
    full = np.einsum("jpq,btjq->btjp", In, wdn) + np.cross(wn, np.einsum("jpq,btjq->btjp", In, wn))
    np_tau = m.sign.numpy() * (full[..., SAGITTAL_AXIS] + (g.numpy() * m.g.detach().numpy()).sum(-1))
    np.testing.assert_allclose(m(x, d).detach().numpy(), np_tau, rtol=1e-10, atol=1e-12)


# ----------------------------------------------------------------------------- inertia parameterisation
def test_initialisation_is_identity_L_and_zero_gravity():
    m = PhysicsModel()
    np.testing.assert_allclose(m.cholesky_factor().detach().numpy(), np.repeat(np.eye(3)[None], 3, 0), rtol=0, atol=1e-15)
    c, eps = m.cfg.inertia_scale, m.cfg.eps
    np.testing.assert_allclose(m.inertia().detach().numpy(), c * (1 + eps) * np.repeat(np.eye(3)[None], 3, 0),
                               rtol=1e-12, atol=0)
    assert float(m.g.detach().abs().max()) == 0.0
    n = PhysicsModel(robust=False)
    np.testing.assert_allclose(n.inertia().detach().numpy(), c * np.repeat(np.eye(3)[None], 3, 0), rtol=0, atol=0)


@pytest.mark.parametrize("scale", [0.1, 3.0, 30.0, 1e3, 1e4])
def test_robust_inertia_is_strictly_positive_definite_for_random_parameters(scale):
    g = torch.Generator().manual_seed(int(scale * 10))
    m = PhysicsModel()
    floor = m.cfg.inertia_scale * m.cfg.eps
    for _ in range(20):
        with torch.no_grad():
            m.L_diag.copy_(torch.randn(3, 3, generator=g, dtype=torch.float64) * scale)
            m.L_lower.copy_(torch.randn(3, 3, generator=g, dtype=torch.float64) * scale)
        I = m.inertia().detach()
        assert torch.equal(I, I.transpose(-1, -2))
        lam = torch.linalg.eigvalsh(I)
        # λ_min ≥ c·ε in exact arithmetic; eigvalsh error ~1e-16·‖I‖ (≤ 1e-7 here) ≪ 1 % of the floor
        assert float(lam.min()) >= 0.99 * floor, (scale, lam)


def test_robust_inertia_with_extreme_values_is_still_positive_definite():
    m = PhysicsModel()
    with torch.no_grad():  # diagonal softplus underflows to exactly 0, huge off-diagonals
        m.L_diag.fill_(-1e3)
        m.L_lower.copy_(torch.tensor([[1e4, -1e4, 1e4]] * 3, dtype=torch.float64))
    assert float(torch.nn.functional.softplus(m.L_diag.detach()).max()) == 0.0
    lam = torch.linalg.eigvalsh(m.inertia().detach())
    assert float(lam.min()) > 0.0
    assert np.isfinite(m(imu(np.ones((T, 3))), torch.tensor([1.0])).detach().numpy()).all()


def test_naive_inertia_is_unconstrained():
    m = PhysicsModel(robust=False)
    with torch.no_grad():
        m.I_raw.copy_(torch.tensor([[1.0, 2.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]).repeat(3, 1, 1))
    I = m.inertia().detach()
    assert not torch.equal(I, I.transpose(-1, -2))  # neither symmetric ...
    assert float(torch.linalg.eigvals(I).real.min()) < 0  # ... nor positive definite
    with pytest.raises(AttributeError, match="naive"):
        m.cholesky_factor()
    assert m.state()["L"] is None and m.state()["variant"] == "naive"


# ----------------------------------------------------------------------------- loss, gradients, I/O
def test_physics_loss_is_eq_A3():
    r = np.random.default_rng(3)
    a, b = r.normal(size=(2, T, 3)), r.normal(size=(2, T, 3))
    np.testing.assert_allclose(float(physics_loss(torch.tensor(a), torch.tensor(b))),
                               np.mean(np.sum((a - b) ** 2, -1)), rtol=1e-12, atol=0)


@pytest.mark.parametrize("robust", [True, False])
def test_gradients_reach_both_the_student_and_the_physics_parameters(robust):
    torch.manual_seed(0)
    student = Student(StudentConfig(hidden=8))
    physics = PhysicsModel(robust=robust)
    t = torch.linspace(0, 2 * math.pi, T)
    x = torch.randn(4, T, 24) * 0.5
    for seg in ("thigh", "shank", "foot"):
        x[:, :, gyro_slice(seg)] += torch.stack([torch.sin(t), torch.cos(t), 3 * torch.sin(2 * t)], -1)
        x[:, :, acc_slice(seg).start + 1] += GRAVITY
    loss = physics.physics_loss(student(x), physics(x, torch.full((4,), 1.1)))
    loss.backward()
    assert student.gru.weight_ih_l0.grad.abs().sum() > 0 and student.head.weight.grad.abs().sum() > 0
    names = ["L_diag", "L_lower", "g"] if robust else ["I_raw", "g"]
    for n in names:
        assert getattr(physics, n).grad.abs().sum() > 0, n


def test_forward_shapes_dtype_and_bad_input():
    m = PhysicsModel()
    x = torch.randn(2, T, 24)
    tau = m(x, torch.tensor([1.0, 1.2]))
    assert tau.shape == (2, T, 3) and tau.dtype == torch.float32
    with pytest.raises(DataError, match="24"):
        m(torch.randn(2, T, 23), torch.tensor([1.0, 1.0]))
    bad = x.clone()
    bad[0, 3, 4] = float("nan")
    with pytest.raises(DataError, match="NaN"):
        m(bad, torch.tensor([1.0, 1.0]))
    with pytest.raises(DataError, match="duration"):
        m(x, torch.tensor([1.0, -1.0]))
    with pytest.raises(DataError, match="duration"):
        m(x, torch.tensor([1.0]))


def test_state_is_plain_tensors_and_loads_weights_only():
    m = PhysicsModel()
    st = m.state()
    assert st["variant"] == "robust" and st["L"].shape == st["I"].shape == (3, 3, 3) and st["g"].shape == (3, 3)
    assert torch.equal(st["L"], torch.tril(st["L"]))
    buf = io.BytesIO()
    torch.save(st, buf)
    buf.seek(0)
    back = torch.load(buf, weights_only=True)
    assert torch.equal(back["I"], st["I"]) and back["joints"] == list(JOINTS)
