"""IMU simulation: gyroscope and accelerometer of a sensor strapped to a moving rigid segment.

Frames and conventions (used by every part of pdckd that reads these signals)
-----------------------------------------------------------------------------
Global frame: X anterior (walking direction), Y up (against gravity), Z = X × Y to the subject's
right. Gravity is g = (0, −9.80665, 0) m/s².

Segment frames, right-handed, each parallel to the global frame in upright standing at zero joint
angles:

* pelvis — origin at the right hip joint centre; x anterior, y superior, z to the right.
  Orientation ``R = Rz(tilt) · Rx(obliquity) · Ry(rotation)`` (tilt about the medio-lateral axis
  first, so the sagittal angle stays the z rotation);
* thigh — origin at the hip joint centre; y from the knee towards the hip, x anterior, z to the
  right (lateral for the right leg);
* shank — origin at the knee joint centre; y from the ankle towards the knee, x anterior, z right;
* foot — origin at the ankle joint centre; x along the sole from heel to toe, y dorsal, z right.

Thigh, shank and foot rotate in the sagittal plane only: ``R = Rz(φ)`` with φ the absolute segment
angle of :mod:`pdckd.data.dynamics`, so a positive z rate swings the thigh forward (hip flexion),
the shank's distal end forward (knee extension) and the toes up (dorsiflexion).

Sensor frame: ``R_sensor(t) = R_segment(t) · R_sta(t) · R_mis``. ``R_mis`` is a constant random
rotation (a uniformly random axis, an angle up to ``misalign_max_deg``): the sensor's z axis stays
within that angle of the segment's medio-lateral axis (``pdckd.schema.SAGITTAL_AXIS``). ``R_sta`` is
the soft-tissue artefact's small rotation. The sensor sits at a site ``r(t) = r0 + d(t)`` in the
segment frame (``d``: the artefact's displacement).

Measured quantities, both expressed in the sensor frame:

* gyroscope: the sensor's angular velocity, ``R_sensorᵀ (ω_segment + R_segment ω_sta)`` rad/s;
* accelerometer: the specific force at the site, ``R_sensorᵀ (a_site − g)`` m/s², with
  ``a_site = a_o + α × ρ + ω × (ω × ρ) + 2 ω × (R ḋ) + R d̈``, ρ = R r, so a still sensor reads
  +9.81 m/s² along the world's up axis (on the segment's y axis in standing);

then a constant bias and white Gaussian noise are added per axis.

Sensor limits, in the order the generator applies them (ideal signal -> soft-tissue artefact ->
sample-time jitter -> noise + bias -> saturation):

* **Sample-time jitter** (:func:`jitter_samples`): each IMU samples at its own instants
  ``t_k + e_k`` while the stream records the nominal grid ``t_k``, e.g. a wireless sensor whose
  clock is re-synchronised to the receiver packet by packet. The ideal signal (smooth, computed on
  the nominal grid) is resampled at the jittered instants with a C2 cubic spline.
* **Saturation** (:func:`saturate`): a MEMS accelerometer or gyroscope cannot output beyond its
  full scale; the ADC clips there. This is sensor physics, not data cleaning: a clipped reading is
  what the device delivers. The ranges default to the runtime's full-scale check
  (``pdckd.runtime.plausibility``, one definition), so a synthetic reading at full scale is
  accepted by ``TorqueEstimator.predict`` (at full scale is real, beyond it is refused).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

from pdckd.errors import DataError
from pdckd.runtime.plausibility import DEFAULT_ACC_G, DEFAULT_GYRO_DPS, FullScale
from pdckd.schema import GRAVITY

log = logging.getLogger(__name__)

G_VEC = np.array([0.0, -GRAVITY, 0.0])
_E = np.eye(3)
_AXIS = {"x": 0, "y": 1, "z": 2}


def axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotation matrices about a principal axis (active, right-handed)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i = _AXIS[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def matmul3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched 3x3 product (M,3,3) @ (M,3,3)."""
    return np.einsum("mij,mjk->mik", a, b)


def matvec3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched (M,3,3) @ (M,3)."""
    return np.einsum("mij,mj->mi", a, v)


def tmatvec3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched (M,3,3)ᵀ @ (M,3)."""
    return np.einsum("mji,mj->mi", a, v)


def euler_kinematics(axes: str, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray | None = None):
    """Orientation, angular velocity and acceleration (parent frame) of R = R_a1(q1) R_a2(q2) R_a3(q3).

    ``q``, ``qd``, ``qdd``: (M, 3). ω = Σ_i (R_1…R_{i−1}) q̇_i e_i and α = dω/dt, which adds
    Σ_i (ω_{<i}) × (R_1…R_{i−1} q̇_i e_i) to the Σ_i (R_1…R_{i−1}) q̈_i e_i term.
    Returns (R (M,3,3), ω (M,3), α (M,3) or None).
    """
    m = q.shape[0]
    rot = None
    omega = np.zeros((m, 3))
    alpha = np.zeros((m, 3)) if qdd is not None else None
    for i, ax in enumerate(axes):
        k = _AXIS[ax]
        axis_now = np.broadcast_to(_E[k], (m, 3)) if rot is None else rot[:, :, k]  # e_i in the parent frame
        w_i = qd[:, i, None] * axis_now
        if alpha is not None:
            alpha += qdd[:, i, None] * axis_now + np.cross(omega, w_i)
        omega = omega + w_i
        r_i = axis_rotation(ax, q[:, i])
        rot = r_i if rot is None else matmul3(rot, r_i)
    return rot, omega, alpha


def random_misalignment(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """(3, 3) rotation about a uniformly random axis by an angle uniform in [0, max_deg]."""
    if max_deg < 0:
        raise DataError(f"misalign_max_deg must be >= 0, got {max_deg}")
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = np.deg2rad(max_deg) * rng.uniform()
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * k @ k  # Rodrigues


@dataclass(frozen=True)
class SegmentMotion:
    """Rigid motion of a segment frame over M samples, parent = world.

    ``rot`` is the (M, 3, 3) segment-to-world rotation, or None for a planar segment rotating about
    Z by ``phi`` (then ``rot = Rz(phi)`` and rotations are applied as 2-D rotations, for speed).
    """

    rot: np.ndarray | None  # (M, 3, 3) segment -> world
    phi: np.ndarray | None  # (M,) rad, planar segments only
    omega: np.ndarray  # (M, 3) rad/s, world
    alpha: np.ndarray  # (M, 3) rad/s^2, world
    origin_acc: np.ndarray  # (M, 3) m/s^2, world

    @classmethod
    def planar(cls, phi, phid, phidd, origin_acc_xy) -> "SegmentMotion":
        """A segment rotating about Z only, its origin moving in the sagittal plane."""
        m = phi.shape[0]
        z = np.zeros(m)
        acc = np.column_stack([origin_acc_xy, z])
        return cls(None, phi, np.column_stack([z, z, phid]), np.column_stack([z, z, phidd]), acc)

    def rotation(self) -> np.ndarray:
        return axis_rotation("z", self.phi) if self.rot is None else self.rot

    def to_segment(self, v: np.ndarray) -> np.ndarray:
        """World vectors (M, 3) expressed in the segment frame, Rᵀ v."""
        if self.rot is not None:
            return tmatvec3(self.rot, v)
        c, s = np.cos(self.phi), np.sin(self.phi)
        return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])


@dataclass(frozen=True)
class SoftTissue:
    """Soft-tissue artefact of one sensor, in the segment frame (all (M, 3))."""

    disp: np.ndarray  # m
    disp_d: np.ndarray  # m/s
    disp_dd: np.ndarray  # m/s^2
    angles: np.ndarray  # rad, small x-y-z rotation of the sensor on the skin
    angles_d: np.ndarray  # rad/s


@dataclass(frozen=True)
class SensorNoise:
    acc_std: float  # m/s^2 white noise per sample
    gyro_std: float  # rad/s
    acc_bias: np.ndarray  # (3,) m/s^2, constant
    gyro_bias: np.ndarray  # (3,) rad/s, constant


def ideal_imu(seg: SegmentMotion, site: np.ndarray, mis: np.ndarray,
              sta: SoftTissue | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free (acc (M,3) m/s², gyro (M,3) rad/s) in the sensor frame (module docstring).

    Computed in the segment frame: with ω_s = Rᵀω, α_s = Rᵀα (Rᵀ(a × b) = Rᵀa × Rᵀb),
    Rᵀ a_site = Rᵀ a_o + α_s × r + ω_s × (ω_s × r) + 2 ω_s × ḋ + d̈, then
    acc = R_misᵀ R_staᵀ Rᵀ (a_site − g) and gyro = R_misᵀ R_staᵀ (ω_s + ω_sta).
    """
    if site.shape != (3,) or mis.shape != (3, 3):
        raise DataError(f"site must be (3,) and misalignment (3, 3), got {site.shape}, {mis.shape}")
    w_s = seg.to_segment(seg.omega)
    al_s = seg.to_segment(seg.alpha)
    r = site if sta is None else site + sta.disp
    a_s = seg.to_segment(seg.origin_acc - G_VEC) + np.cross(al_s, r) + np.cross(w_s, np.cross(w_s, r))
    if sta is not None:
        a_s = a_s + 2 * np.cross(w_s, sta.disp_d) + sta.disp_dd
        r_sta, w_sta, _ = euler_kinematics("xyz", sta.angles, sta.angles_d)
        a_s = tmatvec3(r_sta, a_s)
        w_s = tmatvec3(r_sta, w_s + w_sta)
    return a_s @ mis, w_s @ mis  # v @ R_mis == (R_misᵀ v) row-wise


def add_noise(acc: np.ndarray, gyro: np.ndarray, noise: SensorNoise, rng: np.random.Generator):
    """Bias + white Gaussian noise (sensor frame)."""
    acc = acc + noise.acc_bias + noise.acc_std * rng.standard_normal(acc.shape)
    gyro = gyro + noise.gyro_bias + noise.gyro_std * rng.standard_normal(gyro.shape)
    return acc, gyro


#: largest |offset| of a jittered sample, as a fraction of the sample period: keeps the sensor's
#: sample instants strictly increasing whatever the draw (SynthConfig caps the jitter sd at 0.1/fs,
#: so the clip sits >= 4.5 sd out and almost never binds)
MAX_JITTER_FRACTION = 0.45


def sample_offsets(rng: np.random.Generator, m: int, sd_s: float, fs: float) -> np.ndarray:
    """(m,) s: iid N(0, sd_s²) sample-time offsets, clipped to ±MAX_JITTER_FRACTION / fs."""
    if not (math.isfinite(sd_s) and sd_s >= 0 and math.isfinite(fs) and fs > 0):
        raise DataError(f"jitter sd must be finite >= 0 s and fs > 0 Hz, got {sd_s!r}, {fs!r}")
    lim = MAX_JITTER_FRACTION / fs
    return np.clip(sd_s * rng.standard_normal(m), -lim, lim)


def resample_at(t: np.ndarray, x: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """x (M, C) sampled on the grid t (M,), evaluated at tq (M,) by a C2 cubic spline (not-a-knot;
    the interpolating cubic B-spline, the same spline as ``CubicSpline`` and about twice as fast).

    Why a cubic spline: the ideal signal is smooth (C2 kinematics), and at 200 Hz the interpolation
    error for gait-band content (<= 10 Hz) is at most (5/384) h^4 max|x^(4)|, about 1.3e-4 of the
    amplitude of a 10 Hz component (de Boor 1978, ch. V), far below sensor noise; linear
    interpolation would err by up to h^2/8 max|x''|, about 1.2e-2 of it. Instants slightly outside
    [t0, t_end] use the end polynomials.
    """
    t, tq = np.asarray(t, np.float64), np.asarray(tq, np.float64)
    if t.ndim != 1 or x.shape[0] != t.size or tq.shape != t.shape or t.size < 4:
        raise DataError(f"resample_at needs t (M>=4,), x (M, C), tq (M,); got {t.shape}, {x.shape}, {tq.shape}")
    return make_interp_spline(t, x, k=3, axis=0)(tq)


def jitter_samples(t: np.ndarray, acc: np.ndarray, gyro: np.ndarray, sd_s: float, fs: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One sensor's (acc, gyro) (M, 3) each, read at its own instants t + e (e: :func:`sample_offsets`).

    ``sd_s == 0`` returns the inputs unchanged and draws nothing (ideal sampling)."""
    if sd_s == 0:
        return acc, gyro
    both = resample_at(t, np.hstack([acc, gyro]), t + sample_offsets(rng, t.size, sd_s, fs))  # (M, 6)
    return both[:, :3], both[:, 3:]


def full_scale_si(acc_range_g: float = DEFAULT_ACC_G, gyro_range_dps: float = DEFAULT_GYRO_DPS) -> tuple[float, float]:
    """(acc m/s², gyro rad/s) full scale, computed exactly as the runtime's FullScale.from_units."""
    for name, v in (("acc_range_g", acc_range_g), ("gyro_range_dps", gyro_range_dps)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise DataError(f"{name} must be a finite number > 0, got {v!r}")
    fs = FullScale.from_units(acc_range_g, gyro_range_dps)
    return fs.acc, fs.gyro


def saturate(acc: np.ndarray, gyro: np.ndarray, acc_range_g: float = DEFAULT_ACC_G,
             gyro_range_dps: float = DEFAULT_GYRO_DPS) -> tuple[np.ndarray, np.ndarray, int]:
    """Clip (acc m/s², gyro rad/s) at the sensor's full scale, as its ADC does (module docstring).

    Returns (acc, gyro, n_saturated): n_saturated counts the clipped values (samples x axes). A
    clipped value equals the limit; cast to float32 it rounds onto the runtime's float32 limit, so the
    runtime's full-scale check (|x| > limit) accepts it.
    """
    a_lim, g_lim = full_scale_si(acc_range_g, gyro_range_dps)
    n = int((np.abs(acc) > a_lim).sum() + (np.abs(gyro) > g_lim).sum())
    if n:
        log.debug("saturated %d IMU values at +-%g g / +-%g dps", n, acc_range_g, gyro_range_dps)
    return np.clip(acc, -a_lim, a_lim), np.clip(gyro, -g_lim, g_lim), n
