"""Whole-body Newton: the ground reaction force (GRF) the body's motion requires, and its two feet.

The planar (sagittal) body is seven rigid segments: each leg's thigh, shank and foot (Winter's
parameters, :mod:`pdckd.data.dynamics`) and a head-arms-trunk segment (HAT) riding on the pelvis.
Both hip joint centres coincide in the sagittal projection (the pelvis' transverse rotation moves
them ±6 mm fore-aft at most; neglected). Newton's second law for the whole body gives the total
external force exactly:

    F_total = Σ_i m_i (a_ci − g)        (the masses sum to the body mass)

It is then shared between the feet (:func:`share_grf`). The published per-foot force curves
(:mod:`pdckd.data.gait_patterns`, scaled per subject) serve only as the *shape of the transfer*
through double support: the vertical share of the right foot is w = T_r,y / (T_r,y + T_l,y) — 1 in
right single support, 0 in right swing, following the published loading and unloading curves in
between — and each foot's fore-aft force is its template plus its share w of what Newton requires
beyond the two templates. So the two feet always sum to F_total and a foot in swing carries exactly
nothing; if Newton asks the ground to pull (total vertical force < 0), the motion is wrong and a
:class:`~pdckd.errors.DataError` is raised — nothing is clipped.

HAT (Winter 2009, table 4.1): 0.678 of body mass, centre of mass 0.626 of the greater-trochanter to
glenohumeral length above the hip, that length 0.818 − 0.530 = 0.288 of body height (Winter's
fig. 4.1); it tilts with the pelvis. Its rotational inertia does not enter F_total.

Not modelled: the whole-body moment balance (the hip moments of the two legs and the HAT's angular
acceleration are not required to agree) and the frontal plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdckd.errors import DataError
from pdckd.schema import GRAVITY

from . import dynamics as dyn

HAT_MASS_FRACTION = 0.678
HAT_COM_FRACTION = 0.626  # of the HAT length, above the greater trochanter
HAT_LENGTH_FRACTION = 0.818 - 0.530  # of body height (shoulder height minus trochanter height)
G_VEC = np.array([0.0, -GRAVITY])


def hat_mass(leg: dyn.LegModel) -> float:
    """kg: the body mass the two legs do not carry (HAT_MASS_FRACTION of it, by Winter's fractions)."""
    return leg.body_mass - 2 * sum(s.mass for s in leg.segments())


def hat_com_height(height: float) -> float:
    """HAT centre of mass above the hip joint centre in the pelvis frame, m."""
    return HAT_COM_FRACTION * HAT_LENGTH_FRACTION * height


@dataclass(frozen=True)
class LegAngles:
    """Absolute segment angles (thigh, shank, foot) of one leg as values and time derivatives."""

    phi: np.ndarray  # (M, 3) rad
    omega: np.ndarray  # (M, 3) rad/s
    alpha: np.ndarray  # (M, 3) rad/s^2


def _point_acc(phi, om, al, v) -> np.ndarray:
    """(M, 2) acceleration of a body-fixed point v relative to the segment origin: α ẑ×r − ω² r."""
    r = dyn.rot(phi, np.broadcast_to(v, phi.shape + (2,)))
    return al[:, None] * dyn.perp(r) - (om ** 2)[:, None] * r


def leg_com_accelerations(leg: dyn.LegModel, hip_acc: np.ndarray, ang: LegAngles) -> list[np.ndarray]:
    """[(M, 2)] COM accelerations of thigh, shank, foot, global frame, from the hip's acceleration."""
    out, origin = [], hip_acc
    for i, seg in enumerate(leg.segments()):
        p, w, a = ang.phi[:, i], ang.omega[:, i], ang.alpha[:, i]
        out.append(origin + _point_acc(p, w, a, seg.com))
        origin = origin + _point_acc(p, w, a, seg.distal)
    return out


def hat_com_acceleration(height: float, hip_acc: np.ndarray, tilt: np.ndarray, tilt_d: np.ndarray,
                         tilt_dd: np.ndarray) -> np.ndarray:
    """(M, 2) acceleration of the HAT's centre of mass: hip + R(tilt) (0, h_HAT)."""
    return hip_acc + _point_acc(tilt, tilt_d, tilt_dd, np.array([0.0, hat_com_height(height)]))


def total_grf(leg: dyn.LegModel, hip_acc: np.ndarray, tilt: tuple[np.ndarray, np.ndarray, np.ndarray],
              right: LegAngles, left: LegAngles) -> np.ndarray:
    """(M, 2) N: the external force Newton requires, Σ m_i (a_ci − g) over the seven segments.

    Both legs share the subject's segment parameters (``leg``); the HAT takes the rest of the mass.
    """
    f = hat_mass(leg) * (hat_com_acceleration(leg.height, hip_acc, *tilt) - G_VEC)
    for ang in (right, left):
        for seg, a_c in zip(leg.segments(), leg_com_accelerations(leg, hip_acc, ang)):
            f = f + seg.mass * (a_c - G_VEC)
    return f


def share_grf(f_total: np.ndarray, t_right: np.ndarray, t_left: np.ndarray, *, what: str = "trial",
              check: bool = True) -> np.ndarray:
    """(M, 2) N on the right foot; the left foot carries ``f_total`` minus it.

    ``t_right``/``t_left`` (M, 2) are the feet's template forces (same units), zero in swing and
    non-negative vertically. Vertical: w·F_total,y with w = T_r,y / (T_r,y + T_l,y). Fore-aft:
    T_r,x + w (F_total,x − T_r,x − T_l,x). Hence exactly F_total in right single support (w = 1,
    T_l = 0) and exactly 0 in right swing (w = 0, T_r = 0). ``check=False`` skips the checks below,
    for trial motions inside a solver (its solution is shared with them).

    Raises:
        DataError: if the templates are negative or both zero at a sample (no foot on the ground),
            or if Newton needs the ground to pull (F_total,y < 0); names the first sample.
    """
    ty_r, ty_l = t_right[:, 1], t_left[:, 1]
    support = ty_r + ty_l
    if check:
        if (ty_r < 0).any() or (ty_l < 0).any():
            raise DataError(f"{what}: a foot's vertical template force is negative at sample "
                            f"{int(np.argmax((ty_r < 0) | (ty_l < 0)))}")
        if (support <= 0).any():
            raise DataError(f"{what}: no foot on the ground at sample {int(np.argmax(support <= 0))} (flight phase)")
        pull = f_total[:, 1] < 0
        if pull.any():
            i = int(np.argmax(pull))
            raise DataError(f"{what}: the motion needs the ground to pull at sample {i} (total vertical force "
                            f"{f_total[i, 1]:.1f} N < 0): the kinematics are wrong")
    # checked, support > 0 (hundreds of N) and the floor never binds; it keeps unchecked solver steps finite
    w = ty_r / np.maximum(support, 1e-12)
    fx = t_right[:, 0] + w * (f_total[:, 0] - t_right[:, 0] - t_left[:, 0])
    return np.column_stack([fx, w * f_total[:, 1]])


def free_body_residual(leg: dyn.LegModel, hip_acc: np.ndarray, tilt, right_motion: dyn.ChainMotion,
                       left_motion: dyn.ChainMotion, grf_right: np.ndarray, grf_left: np.ndarray,
                       cop_right: np.ndarray, cop_left: np.ndarray) -> np.ndarray:
    """(M, 2) N: the HAT's Newton residual with each leg's hip force from its own Newton–Euler.

    An independent check of :func:`total_grf` + :func:`share_grf`: the legs' inverse dynamics
    (foot up, each with its own GRF) give the force each hip exerts on its thigh, so the thighs
    push the pelvis with −F_hip; the HAT must then satisfy m_HAT (a_HAT − g) = −(F_hip,r + F_hip,l).
    """
    f_r = dyn.newton_euler(leg, right_motion, grf_right, cop_right).force[:, 0]
    f_l = dyn.newton_euler(leg, left_motion, grf_left, cop_left).force[:, 0]
    return hat_mass(leg) * (hat_com_acceleration(leg.height, hip_acc, *tilt) - G_VEC) + f_r + f_l


#: HAT radius of gyration about its centre of mass, fraction of the HAT length (Winter 2009, Table 4.1)
HAT_GYRATION_FRACTION = 0.496


def hat_inertia(leg: dyn.LegModel) -> float:
    """kg m²: the HAT's pitch moment of inertia about its centre of mass."""
    return hat_mass(leg) * (HAT_GYRATION_FRACTION * HAT_LENGTH_FRACTION * leg.height) ** 2


def hat_moment_residual(leg: dyn.LegModel, tilt, loads_right: dyn.JointLoads, loads_left: dyn.JointLoads) -> np.ndarray:
    """(M,) N m: the HAT's angular-momentum balance about its centre of mass with each leg's hip loads
    from its own (foot-up) inverse dynamics: I α = Σ_legs [−M_hip + (r_hip − r_c) × (−F_hip)], so the
    residual I α + Σ_legs [M_hip + (r_hip − r_c) × F_hip] is 0 for a rigid trunk that the two hip
    moments drive. Real bottom-up and top-down hip moments disagree by a residual of this kind (the
    trunk is not rigid, the arms swing); a motion whose residual is large asks the hips for moments no
    trunk motion explains — the GRF's line of action then misses the body's centre of mass."""
    tv, _, tdd = tilt
    r = -dyn.rot(tv, np.broadcast_to(np.array([0.0, hat_com_height(leg.height)]), tv.shape + (2,)))  # hip - COM
    out = hat_inertia(leg) * tdd
    for ld in (loads_right, loads_left):
        out = out + ld.moment[:, 0] + dyn.cross2(r, ld.force[:, 0])
    return out


__all__ = ["hat_inertia", "hat_moment_residual", "HAT_MASS_FRACTION", "LegAngles", "hat_mass", "hat_com_height", "leg_com_accelerations", "hat_com_acceleration",
           "total_grf", "share_grf", "free_body_residual"]
