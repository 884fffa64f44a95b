"""Physics operator of PDC-KD: Newton–Euler torque from the IMU (paper §3.4, App. A–B).

Per joint j, with the IMU of its distal segment (hip→thigh, knee→shank, ankle→foot,
:data:`pdckd.schema.JOINT_DISTAL_SEGMENT`), in that sensor's (body-fixed) frame:

    ω_f, ω̇_f = SG(ω_gyro)                                   Savitzky–Golay, window 11, order 3 (App. A.2, C.2)
    τ_vec    = I_eff ω̇_f + ω_f × (I_eff ω_f)                Euler's rigid-body equation (eq. 8)
    τ_dyn,j  = s_j · ( τ_vec[z] + g_jᵀ ĝ )                   reduced to the sagittal axis, + gravity G(θ)

Choices, written down once:

* **Time step.** A cycle is resampled to T = 101 points, so the real step is dt = duration / (T − 1)
  and ω̇ is in rad/s² (``smooth_and_differentiate``).
* **Edges.** The SG operator is an exact T × T matrix built from ``scipy.signal.savgol_coeffs``:
  interior rows use the centred window; the first/last ``window // 2`` rows evaluate the polynomial
  fitted to the first/last ``window`` samples at their own position (``pos=``). That is exactly
  ``scipy.signal.savgol_filter(mode="interp")``: no padding, no wrap-around (a cycle is not exactly
  periodic, so ``mode="wrap"`` would invent a jump at heel strike).
* **Inertia.** ``robust``: I_eff = c · (L Lᵀ + ε·1), L lower-triangular with a softplus diagonal,
  L = 1 at initialisation (App. A.1, C.3). Positive diagonal ⇒ L invertible ⇒ L Lᵀ ≻ 0, and the ε·1
  floor keeps λ_min ≥ c·ε even if a diagonal entry underflows to 0. I_eff is formed in float64, so
  it stays positive definite as computed for any finite parameters up to |L| ~ 1e4.
  ``naive`` (ablation, paper Table 4): I_eff = c · A with A an unconstrained full 3×3 matrix (neither
  symmetry nor definiteness imposed — "learned as unconstrained variables"), A = 1 at init.
  c = ``inertia_scale`` (default 0.01 m² = N·m/kg per rad/s²) is the unit of L Lᵀ: labels are
  moments per body mass, so the "inertia" is per kg of body mass, and c ~ a leg segment's inertia
  about its proximal joint per body mass (thigh ≈ 0.005 m², Winter). It makes "L = identity" a
  physically sized start instead of one whose τ_dyn is ~100× the labels.
* **Axis and sign.** The sagittal axis is the sensor z axis (:data:`pdckd.schema.SAGITTAL_AXIS`:
  medio-lateral, pointing right, before misalignment; the learned off-diagonal entries of I_eff
  absorb part of the misalignment, eq. 7). A positive ω_z swings the thigh forward (hip flexion),
  the shank's distal end forward (knee extension) and the toes up (dorsiflexion). The labels are
  internal moments with extensor/plantarflexor positive (:mod:`pdckd.schema`), which act on the
  distal segment in −z (hip), +z (knee), −z (ankle): hence the fixed signs ``JOINT_SIGN``
  = (−1, +1, −1). Nothing else rescales τ_dyn: its magnitude is learned through I_eff and g.
* **Gravity.** The accelerometer measures specific force f = a − g; its low-pass (SG smoothing,
  window 31 ≈ 30 % of a cycle, order 2, ≈ 3 harmonics of the stride) is ≈ −g, so
  ĝ = −f_lp / max(‖f_lp‖, 1 m/s²) is the gravity direction seen by the sensor (the clamp only acts
  near free fall). The gravity moment r × (m g) about the joint is linear in ĝ; its sagittal
  component is gᵀĝ with g ∈ R³ learnable (init 0), which also covers a tilted reduction axis.

All of τ_dyn is linear in (the 6 entries of a symmetric I_eff, g): :func:`newton_euler_regressors`
gives that design matrix, which :mod:`pdckd.core.metrics` uses to fit PCE identically for every model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple, Sequence

import numpy as np
import torch
from scipy.signal import savgol_coeffs
from torch import nn
from torch.nn import functional as F

from pdckd.errors import DataError
from pdckd.schema import (
    CHANNELS,
    JOINT_DISTAL_SEGMENT,
    JOINTS,
    N_CHANNELS,
    SAGITTAL_AXIS,
    acc_slice,
    gyro_slice,
)

from pdckd.sensors import physics_joints, segments_of

from .device import full_precision

__all__ = [
    "SG_WINDOW", "SG_ORDER", "GRAVITY_WINDOW", "GRAVITY_ORDER", "JOINT_SIGN", "SavgolOps",
    "savgol_derivative_ops", "smooth_and_differentiate", "gravity_direction", "joint_kinematics",
    "newton_euler_regressors", "REGRESSOR_NAMES", "PhysicsConfig", "PhysicsModel", "physics_loss",
]

SG_WINDOW, SG_ORDER = 11, 3  # paper App. C.2
GRAVITY_WINDOW, GRAVITY_ORDER = 31, 2  # low-pass for the gravity direction (module docstring)
ACC_NORM_FLOOR = 1.0  # m/s^2: ‖f_lp‖ clamp, only reached near free fall
#: sign taking the distal segment's +z moment to the label convention (module docstring)
JOINT_SIGN = {"hip": -1.0, "knee": +1.0, "ankle": -1.0}
#: columns of :func:`newton_euler_regressors`: symmetric inertia entries, then gravity coefficients
REGRESSOR_NAMES = ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz", "gx", "gy", "gz")


# --------------------------------------------------------------------------- Savitzky–Golay
@lru_cache(maxsize=32)
def _savgol_matrix(length: int, window: int, order: int, deriv: int) -> np.ndarray:
    """(T, T) float64 matrix M with M @ x == savgol_filter(x, window, order, deriv, mode="interp")."""
    if window % 2 != 1 or window <= order:
        raise ValueError(f"Savitzky–Golay window must be odd and > order, got window={window}, order={order}")
    if length < window:
        raise DataError(f"Savitzky–Golay window {window} needs at least {window} time steps, got {length}")
    half = window // 2
    M = np.zeros((length, length))
    centre = savgol_coeffs(window, order, deriv=deriv, use="dot")  # evaluated at the window centre
    for t in range(half, length - half):
        M[t, t - half:t + half + 1] = centre
    for p in range(half):  # edges: polynomial fitted to the first / last window, evaluated at p
        M[p, :window] = savgol_coeffs(window, order, deriv=deriv, pos=p, use="dot")
        q = window - half + p  # position inside the last window of row T - half + p
        M[length - half + p, length - window:] = savgol_coeffs(window, order, deriv=deriv, pos=q, use="dot")
    M.setflags(write=False)
    return M


class SavgolOps(NamedTuple):
    smooth: torch.Tensor  # (T, T): ω_f = smooth @ ω
    deriv: torch.Tensor  # (T, T): dω/d(sample) = deriv @ ω; divide by dt for rad/s²


def savgol_derivative_ops(window: int = SG_WINDOW, order: int = SG_ORDER, length: int = 101,
                          dtype: torch.dtype = torch.float64) -> SavgolOps:
    """Savitzky–Golay smoothing and first-derivative operators as (T, T) matrices (App. A.2).

    Built from ``scipy.signal.savgol_coeffs`` with ``mode="interp"`` edges (module docstring); the
    derivative is per sample (delta = 1).
    """
    return SavgolOps(torch.tensor(_savgol_matrix(length, window, order, 0), dtype=dtype),
                     torch.tensor(_savgol_matrix(length, window, order, 1), dtype=dtype))


def _apply_time(M: np.ndarray, x: torch.Tensor) -> torch.Tensor:
    """(T, T) operator along the time axis of x (B, T, C)."""
    return torch.einsum("st,btc->bsc", torch.tensor(M, dtype=x.dtype, device=x.device), x)


def smooth_and_differentiate(omega: torch.Tensor, dt: torch.Tensor, window: int = SG_WINDOW,
                             order: int = SG_ORDER) -> tuple[torch.Tensor, torch.Tensor]:
    """SG-filtered angular velocity and angular acceleration along time (App. A.2, eq. A2).

    ``omega`` (B, T, 3) rad/s; ``dt`` (B,) s, the real time step of each cycle = duration / (T − 1).
    Returns ω_f (B, T, 3) rad/s and ω̇_f (B, T, 3) rad/s², equal to
    ``savgol_filter(omega, window, order, deriv=d, delta=dt, axis=1, mode="interp")`` for d = 0, 1.
    """
    if omega.ndim != 3:
        raise DataError(f"omega must be (B, T, 3), got {tuple(omega.shape)}")
    dt = torch.as_tensor(dt, dtype=omega.dtype, device=omega.device).reshape(-1)
    if dt.shape[0] != omega.shape[0]:
        raise DataError(f"dt must be ({omega.shape[0]},), got {tuple(dt.shape)}")
    if not (torch.isfinite(dt).all() and (dt > 0).all()):
        raise DataError("dt must be finite and > 0 for every cycle")
    T = omega.shape[1]
    omega_f = _apply_time(_savgol_matrix(T, window, order, 0), omega)
    omega_dot = _apply_time(_savgol_matrix(T, window, order, 1), omega) / dt[:, None, None]
    return omega_f, omega_dot


def gravity_direction(acc: torch.Tensor, window: int = GRAVITY_WINDOW, order: int = GRAVITY_ORDER) -> torch.Tensor:
    """Unit gravity direction seen by a sensor: ĝ = −f_lp / max(‖f_lp‖, 1 m/s²); acc (B, T, 3) m/s²."""
    f_lp = _apply_time(_savgol_matrix(acc.shape[1], window, order, 0), acc)  # (B, T, 3)
    return -f_lp / f_lp.norm(dim=-1, keepdim=True).clamp_min(ACC_NORM_FLOOR)


def _check_inputs(x: torch.Tensor, duration: torch.Tensor, n_channels: int = N_CHANNELS) -> torch.Tensor:
    if x.ndim != 3 or x.shape[-1] != n_channels:
        raise DataError(f"IMU input must be (B, T, {n_channels}) raw units, got {tuple(x.shape)}")
    if not torch.isfinite(x).all():
        raise DataError("IMU input contains NaN/inf")
    duration = torch.as_tensor(duration, device=x.device).reshape(-1)
    if duration.shape[0] != x.shape[0]:
        raise DataError(f"duration must be ({x.shape[0]},) seconds, got {tuple(duration.shape)}")
    if not (torch.isfinite(duration).all() and (duration > 0).all()):
        raise DataError("duration must be finite and > 0 s for every cycle")
    return duration


def joint_kinematics(x: torch.Tensor, duration: torch.Tensor, window: int = SG_WINDOW, order: int = SG_ORDER,
                     channels: Sequence[str] = CHANNELS) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """ω_f, ω̇_f, ĝ of each joint's distal-segment IMU, each (B, T, J', 3), computed in float64.

    ``x`` (B, T, C) raw units in the order of ``channels`` (schema.CHANNELS by default, or a sensor
    subset: pdckd.sensors); ``duration`` (B,) s of each cycle. J' = the joints whose distal IMU is
    among ``channels`` (:func:`pdckd.sensors.physics_joints`), in JOINTS order: all three for 24 channels.
    """
    channels = tuple(channels)
    duration = _check_inputs(x, duration, len(channels))
    x = x.double()
    dt = duration.double() / (x.shape[1] - 1)  # (B,) s per resampled step
    w, wd, g = [], [], []
    full = channels == CHANNELS
    for joint in physics_joints(segments_of(channels)):
        seg = JOINT_DISTAL_SEGMENT[joint]
        gs = gyro_slice(seg) if full else _slice_in(channels, f"{seg}_gyro_x")
        acs = acc_slice(seg) if full else _slice_in(channels, f"{seg}_acc_x")
        wf, wdot = smooth_and_differentiate(x[..., gs], dt, window, order)
        w.append(wf)
        wd.append(wdot)
        g.append(gravity_direction(x[..., acs]))
    return torch.stack(w, 2), torch.stack(wd, 2), torch.stack(g, 2)


def _slice_in(channels: tuple[str, ...], first: str) -> slice:
    i = channels.index(first)
    return slice(i, i + 3)


def newton_euler_regressors(omega: torch.Tensor, omega_dot: torch.Tensor, g_hat: torch.Tensor,
                            axis: int = SAGITTAL_AXIS) -> torch.Tensor:
    """Design matrix Φ (..., 9) with e_axisᵀ(I ω̇ + ω × (I ω)) + gᵀĝ = Φ · θ for a SYMMETRIC I.

    θ = (Ixx, Iyy, Izz, Ixy, Ixz, Iyz, gx, gy, gz) (:data:`REGRESSOR_NAMES`). Derived by expanding
    the axis component; for axis z: Ixx·(−ωxωy) + Iyy·ωxωy + Izz·ω̇z + Ixy·(ωx² − ωy²)
    + Ixz·(ω̇x − ωyωz) + Iyz·(ω̇y + ωxωz). Other axes follow by cyclic permutation.
    """
    i, j, k = axis, (axis + 1) % 3, (axis + 2) % 3  # (i, j, k) cyclic, so e_j × e_k = e_i
    wj, wk, wi = omega[..., j], omega[..., k], omega[..., i]
    aj, ak, ai = omega_dot[..., j], omega_dot[..., k], omega_dot[..., i]
    # (ω × Iω)_i = ωj (Iω)_k − ωk (Iω)_j ; (Iω̇)_i = I_ii ω̇i + I_ij ω̇j + I_ik ω̇k ; I symmetric
    coef = {
        (i, i): ai,
        (j, j): -wj * wk,
        (k, k): wj * wk,
        (j, k): wj * wj - wk * wk,
        (i, j): aj - wi * wk,
        (i, k): ak + wi * wj,
    }
    coef = {tuple(sorted(p)): v for p, v in coef.items()}
    inertia = [coef[p] for p in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]
    return torch.stack(inertia + [g_hat[..., 0], g_hat[..., 1], g_hat[..., 2]], dim=-1)


# --------------------------------------------------------------------------- learnable physics
@dataclass(frozen=True)
class PhysicsConfig:
    window: int = SG_WINDOW
    order: int = SG_ORDER
    inertia_scale: float = 0.01  # m^2: unit of L Lᵀ (module docstring)
    eps: float = 1e-4  # λ_min(L Lᵀ + eps·1) ≥ eps, in units of inertia_scale


_SOFTPLUS_INV_1 = math.log(math.e - 1.0)  # softplus(this) == 1, so L == identity at init


def physics_loss(tau_s: torch.Tensor, tau_dyn: torch.Tensor) -> torch.Tensor:
    """Physics-consistency loss, paper eq. 9 / A3: L_phy = (1/BT) Σ_i Σ_t ‖τ_S(i,t) − τ_dyn(i,t)‖²₂.

    Neither side is detached: the gradient updates the student (through τ_S) and the physics
    parameters L, g (through τ_dyn) together (App. B.1).
    """
    if tau_s.shape != tau_dyn.shape or tau_s.ndim != 3:
        raise DataError(f"physics_loss: need equal (B, T, J) shapes, got {tuple(tau_s.shape)} vs {tuple(tau_dyn.shape)}")
    with full_precision(tau_s.device):  # float32 at least, even under autocast (pdckd.core.device)
        dt = torch.promote_types(tau_s.dtype, torch.float32)
        return (tau_s.to(dt) - tau_dyn.to(dt)).pow(2).sum(-1).mean()


class PhysicsModel(nn.Module):
    """Learnable Newton–Euler operator: ``forward(x_raw (B,T,C), duration (B,)) -> τ_dyn (B,T,J')``.

    ``channels``: the input's sensor set (schema.CHANNELS by default). A joint whose distal segment's
    IMU is absent (the ankle without a foot IMU) has no physics term: τ_dyn has only the J' joints of
    :attr:`joints`, and :meth:`physics_loss` compares the student's torque on those joints alone. The
    parameters keep all three joints' shapes (an absent joint's stay at their initial values).
    """

    def __init__(self, robust: bool = True, cfg: PhysicsConfig = PhysicsConfig(), channels: Sequence[str] = CHANNELS):
        super().__init__()
        self.robust, self.cfg = bool(robust), cfg
        self.channels = tuple(channels)
        self.joints = physics_joints(segments_of(self.channels))  # joints with a physics term
        self._jidx = [JOINTS.index(j) for j in self.joints]
        self._all = self.joints == tuple(JOINTS)
        J = len(JOINTS)
        if self.robust:
            # Cholesky factor: softplus diagonal (J, 3) and the 3 strictly-lower entries (J, 3)
            self.L_diag = nn.Parameter(torch.full((J, 3), _SOFTPLUS_INV_1, dtype=torch.float64))
            self.L_lower = nn.Parameter(torch.zeros(J, 3, dtype=torch.float64))
        else:
            self.I_raw = nn.Parameter(torch.eye(3, dtype=torch.float64).repeat(J, 1, 1))  # (J, 3, 3)
        self.g = nn.Parameter(torch.zeros(J, 3, dtype=torch.float64))  # gravity coefficients
        self.register_buffer("sign", torch.tensor([JOINT_SIGN[j] for j in JOINTS], dtype=torch.float64))

    @property
    def variant(self) -> str:
        return "robust" if self.robust else "naive"

    def cholesky_factor(self) -> torch.Tensor:
        """L (J, 3, 3), lower-triangular with positive diagonal (robust variant only)."""
        if not self.robust:
            raise AttributeError("the naive physics variant has no Cholesky factor")
        J = self.L_diag.shape[0]
        L = torch.diag_embed(F.softplus(self.L_diag))
        rows, cols = torch.tril_indices(3, 3, offset=-1)
        dev = self.L_diag.device
        return L.index_put((torch.arange(J, device=dev)[:, None], rows[None].to(dev), cols[None].to(dev)), self.L_lower)

    def inertia(self) -> torch.Tensor:
        """I_eff (J, 3, 3) in float64, SI units per body mass (m² = N·m/kg per rad/s²)."""
        c = self.cfg.inertia_scale
        if self.robust:
            L = self.cholesky_factor()
            return c * (L @ L.transpose(-1, -2) + self.cfg.eps * torch.eye(3, dtype=L.dtype, device=L.device))
        return c * self.I_raw

    def forward(self, x_raw: torch.Tensor, duration: torch.Tensor) -> torch.Tensor:
        with full_precision(x_raw.device):  # never bf16, whatever encloses it (pdckd.core.device)
            return self._forward(x_raw, duration)

    def _forward(self, x_raw: torch.Tensor, duration: torch.Tensor) -> torch.Tensor:
        w, wd, g_hat = joint_kinematics(x_raw, duration, self.cfg.window, self.cfg.order,
                                        self.channels)  # (B, T, J', 3)
        I, gc, sign = self.inertia().to(w.device), self.g.to(w.device), self.sign.to(w.device)  # (J, 3, 3), (J, 3), (J,)
        if not self._all:
            I, gc, sign = I[self._jidx], gc[self._jidx], sign[self._jidx]
        Iw = torch.einsum("jpq,btjq->btjp", I, w)
        tau_vec = torch.einsum("jpq,btjq->btjp", I, wd) + torch.cross(w, Iw, dim=-1)  # (B, T, J', 3)
        grav = (g_hat * gc).sum(-1)  # (B, T, J')
        tau = sign * (tau_vec[..., SAGITTAL_AXIS] + grav)
        return tau.to(x_raw.dtype)  # (B, T, J') N·m/kg

    def on_joints(self, tau_s: torch.Tensor) -> torch.Tensor:
        """``tau_s`` (B, T, J) restricted to :attr:`joints` (B, T, J'), the joints τ_dyn has."""
        return tau_s if self._all else tau_s[..., self._jidx]

    def physics_loss(self, tau_s: torch.Tensor, tau_dyn: torch.Tensor) -> torch.Tensor:
        """See :func:`physics_loss` (eq. 9 / A3); ``tau_s`` (B, T, J) is restricted to :attr:`joints`."""
        return physics_loss(tau_s if self._all else tau_s[..., self._jidx], tau_dyn)

    @torch.no_grad()
    def state(self) -> dict:
        """Plain tensors for the checkpoint (``torch.load(weights_only=True)``-safe).

        ``L`` (J,3,3) Cholesky factors in units of sqrt(inertia_scale) (None for ``naive``), ``I``
        (J,3,3) I_eff in m², ``g`` (J,3) gravity coefficients in N·m/kg, ``sign`` (J,), plus the
        constants needed to recompute τ_dyn.
        """
        return {
            "variant": self.variant,
            "L": self.cholesky_factor().detach().cpu().clone() if self.robust else None,
            "I": self.inertia().detach().cpu().clone(),
            "g": self.g.detach().cpu().clone(),
            "sign": self.sign.detach().cpu().clone(),
            "joints": list(JOINTS),
            **({} if self._all else {"physics_joints": list(self.joints), "channels": list(self.channels)}),
            "axis": SAGITTAL_AXIS,
            "window": self.cfg.window, "order": self.cfg.order,
            "inertia_scale": self.cfg.inertia_scale, "eps": self.cfg.eps,
        }
