"""The embedded default dataset: deterministic, physics-based synthetic gait (generator v3).

One trial = one subject doing one activity under one walking condition: a continuous 200 Hz
recording that starts with quiet standing, ramps into gait over ``ramp_cycles`` strides and then
walks ``cycles_per_trial`` steady strides whose durations vary stride to stride. How a trial is built:

0. **Condition** (:mod:`pdckd.data.conditions`): a target speed (level walking, treadmill), ramp
   incline or stair step height from the real datasets' grid, and the key points of that condition;
   level walking and treadmill take the published cadence for the speed and scale the hip excursion
   until the stride covers it (:func:`_stride_scale`).
1. **Phase.** Heel-strike times t_k come from the cadence with stride-to-stride noise; the stride
   count Φ(t) is a quintic spline through (t_k, k), so Φ(t_k) = k exactly (the ground truth heel
   strikes) and the phase ψ = 2πΦ is C4. A per-subject warp χ = ψ + ε sin 2ψ moves toe-off while
   keeping both heel strikes (and the left leg's, at χ + π) in place.
2. **Joint angles** (:mod:`pdckd.data.gait_patterns`): template(χ), with subject offsets and
   amplitude scales and stride-level posture offsets interpolated between strides by cubic splines,
   so every angle is C2 across cycle boundaries; blended from the standing posture by a quintic
   ramp; plus the trial's consistency corrections (step 4). The left leg walks the same pattern
   half a cycle later.
3. **Hip trajectory from ground contact.** The stance foot rolls on its centre of pressure: the
   foot's material point under the CoP has zero velocity, which fixes the hip velocity
   v_H = −Σ ω_i × r_i (+ the CoP's own motion along the sole) from each leg's angles. Through
   double support the two legs' hip velocities are blended with a C2 weight, and the hip position
   is their integral. The hip offset is tuned so that the steady strides rise as the terrain does.
4. **Ground reaction force from Newton** (:mod:`pdckd.data.wholebody`): F_total = Σ m_i (a_ci − g)
   over both legs and the head-arms-trunk, shared between the feet along the published per-foot
   curves. Newton's force is exact for any motion but hypersensitive to it, so each trial first
   solves for smooth joint corrections (:func:`consistency_solve`) that make its motion ask for the
   published force and keep the published moments' lever arms.
5. **Inverse dynamics** (:func:`pdckd.data.dynamics.newton_euler`) of each leg from its own foot up
   with Winter's segment parameters → hip/knee/ankle moments in N·m/kg (extensor/plantarflexor +);
   the right leg's are the labels, the left leg's stay in the truth. As in a lab, the inverse
   dynamics sees the kinematics and the force plate's force low-passed alike at 6 Hz
   (:data:`pdckd.data.dynamics.LABEL_CUTOFF_HZ`), the force set to zero where the plate reads no
   contact (:func:`pdckd.data.dynamics.plate_force`); the body, its force and the IMUs stay unfiltered.
6. **IMUs** (:mod:`pdckd.data.imu_sim`) on pelvis, thigh, shank, foot from the same kinematics:
   soft tissue, per-sensor sample-time jitter, noise and bias, then full-scale saturation.

Cycles (heel strike to heel strike) are cut from the steady part of each stream and resampled
linearly to 101 points — what a streaming runtime does with detected heel strikes. Each cycle
carries its trial's condition as simulated (speed, incline, step height).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicSpline, make_interp_spline

from pdckd.errors import DataError
from pdckd.schema import (
    ACTIVITIES,
    CHANNELS,
    GRAVITY,
    N_CHANNELS,
    SAMPLE_RATE_HZ,
    SEGMENTS,
    SEQ_LEN,
)

from . import conditions, imu_sim
from . import dynamics as dyn
from . import gait_patterns as gp
from . import wholebody as wb
from .dataset import CONDITIONS, SPLITS, GaitCycles, GaitStream
from .split import split_counts, split_labels

log = logging.getLogger(__name__)

#: bump when the generator's output changes for a given config (invalidates caches)
GENERATOR_VERSION = 10  # v7: labels' force zeroed off the plate (dynamics.plate_force); v8: 2nd vertical peak's speed slope (conditions.GRF_V_SLOPES);
# v9: ramp ascent's terminal stance, knee flexed and heel rising earlier (gait_patterns._KEYPOINTS);
# v10: no per-stride joint amplitude or phase warp (simulate_trial_internals: they broke the closed chain)
LEVEL_GROUND = ("level_walk", "treadmill")  # activities whose floor is level by construction


@dataclass(frozen=True)
class SynthConfig:
    """Everything that determines the synthetic dataset. Same config → identical arrays."""

    seed: int = 0
    n_subjects: int = 22
    cycles_per_trial: int = 24  # steady strides cut into GaitCycles per subject x activity
    activities: tuple[str, ...] = ACTIVITIES
    fs: float = SAMPLE_RATE_HZ  # Hz
    standing_s: float = 1.5  # quiet standing at the start of each stream
    ramp_cycles: int = 2  # strides of gait initiation (amplitude ramp), not cut into cycles
    tail_s: float = 0.3  # recording after the last heel strike
    # variability (1 = realistic, 0 = every subject/stride is the template)
    subject_variation: float = 1.0
    stride_variation: float = 1.0
    stride_cv: float = 0.02  # stride-time coefficient of variation within a trial
    # IMU imperfections
    acc_noise_std: float = 0.05  # m/s^2 white noise
    gyro_noise_std: float = 0.01  # rad/s
    acc_bias_std: float = 0.10  # m/s^2, constant per sensor and trial
    gyro_bias_std: float = 0.01  # rad/s
    sta_scale: float = 1.0  # soft-tissue artefact amplitude (0 = rigidly attached sensors)
    misalign_max_deg: float = 10.0  # sensor-to-segment rotation angle, uniform in [0, max]
    site_jitter_m: float = 0.01  # sensor placement scatter around the nominal site
    out_of_plane: float = 1.0  # pelvic obliquity / rotation amplitude scale
    # walking conditions: "sampled" from the real datasets' grid (speed, incline, step height per
    # trial), or "reference" (each activity at its template's condition, e.g. for literature checks)
    conditions: str = "sampled"
    # sensor limits (imu_sim): full scale (the runtime's defaults) and sample-time jitter sd
    acc_range_g: float = imu_sim.DEFAULT_ACC_G
    gyro_range_dps: float = imu_sim.DEFAULT_GYRO_DPS
    sample_jitter_s: float = 2e-4  # s; assumption between a wired/hardware-synced clock and BLE

    def __post_init__(self) -> None:
        unknown = [a for a in self.activities if a not in ACTIVITIES]
        if unknown or not self.activities or len(set(self.activities)) != len(self.activities):
            raise DataError(f"activities must be distinct names from {ACTIVITIES}, got {self.activities}")
        if self.n_subjects < 3:
            raise DataError(f"n_subjects must be >= 3 (one per split), got {self.n_subjects}")
        if self.cycles_per_trial < 1 or self.ramp_cycles < 1:
            raise DataError("cycles_per_trial and ramp_cycles must be >= 1")
        if not (50.0 <= self.fs <= 5000.0):
            raise DataError(f"fs must be in [50, 5000] Hz, got {self.fs}")
        if self.standing_s < 0.2 or not (0.05 <= self.tail_s <= 0.8):
            raise DataError("standing_s must be >= 0.2 s and tail_s in [0.05, 0.8] s")
        knobs = ("subject_variation", "stride_variation", "stride_cv", "acc_noise_std", "gyro_noise_std",
                 "acc_bias_std", "gyro_bias_std", "sta_scale", "misalign_max_deg", "site_jitter_m", "out_of_plane")
        bad = [k for k in knobs if not (np.isfinite(getattr(self, k)) and getattr(self, k) >= 0)]
        if bad:
            raise DataError(f"config knobs must be finite and >= 0: {bad}")
        if self.conditions not in ("sampled", "reference"):
            raise DataError(f"conditions must be 'sampled' or 'reference', got {self.conditions!r}")
        if self.stride_cv > 0.1 or self.misalign_max_deg > 45:
            raise DataError("stride_cv must be <= 0.1 and misalign_max_deg <= 45")
        imu_sim.full_scale_si(self.acc_range_g, self.gyro_range_dps)  # DataError unless finite > 0
        if not (np.isfinite(self.sample_jitter_s) and 0 <= self.sample_jitter_s <= 0.1 / self.fs):
            raise DataError(f"sample_jitter_s must be in [0, 0.1 / fs = {0.1 / self.fs:g}] s, got {self.sample_jitter_s}")

    def noiseless(self, misalign: bool = False) -> "SynthConfig":
        """A copy with ideal sensors: no noise, bias, soft-tissue artefact, sample-time jitter (and
        misalignment unless asked). The full-scale ranges stay: an ideal sensor still has a range."""
        return replace(self, acc_noise_std=0.0, gyro_noise_std=0.0, acc_bias_std=0.0, gyro_bias_std=0.0,
                       sta_scale=0.0, sample_jitter_s=0.0, misalign_max_deg=self.misalign_max_deg if misalign else 0.0)

    def key(self) -> str:
        """Hash of the config and the generator version (cache key)."""
        ident = {"config": asdict(self), "generator": GENERATOR_VERSION}
        if _float_split_counts(self.n_subjects) != split_counts(self.n_subjects):
            ident["split_counts"] = split_counts(self.n_subjects)  # other arrays than before: another key
        blob = json.dumps(ident, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


SIZES = {
    "default": SynthConfig(),
    "quick": SynthConfig(n_subjects=10, cycles_per_trial=4),
}


@dataclass(frozen=True)
class Subject:
    index: int
    height: float
    mass: float
    leg: dyn.LegModel
    stride_factor: float
    joint_offset: np.ndarray  # (3,) deg
    joint_scale: np.ndarray  # (3,)
    warp: float
    grf_coef_scale: np.ndarray  # (N_STANCE_TERMS,)
    ap_scale: float
    cop_shift: np.ndarray  # (2,) fraction of foot length at heel strike, toe-off
    pelvis_scale: np.ndarray  # (3,) tilt, obliquity, rotation
    sites: np.ndarray  # (4, 3) m, sensor sites in segment frames
    misalign: np.ndarray  # (4, 3, 3)
    sta_disp: np.ndarray  # (4, 3, 3) m/rad: sensor x joint (hip, knee, ankle) x axis
    sta_rot: np.ndarray  # (4, 3, 3) rad/rad


@dataclass(frozen=True)
class StreamTruth:
    """Ground truth behind one stream (same samples as the stream)."""

    joint_angle_deg: np.ndarray  # (M, 3) hip flexion, knee flexion, ankle dorsiflexion
    segment_angle: np.ndarray  # (M, 4) rad about +Z: pelvis tilt, thigh, shank, foot
    grf: np.ndarray  # (M, 2) N/kg on the right foot, global (anterior, up)
    cop: np.ndarray  # (M,) fraction of foot length from the heel, right foot
    hip_pos: np.ndarray  # (M, 2) m, right hip joint centre, global
    walk_start: float  # s: end of quiet standing
    misalign: np.ndarray  # (4, 3, 3) sensor-to-segment rotations (pelvis, thigh, shank, foot)
    sites: np.ndarray  # (4, 3) m sensor sites in the segment frames
    height: float
    stance_fraction: float  # toe-off of the mean stride, fraction of the cycle
    torque_left: np.ndarray  # (M, 3) N·m/kg, left hip/knee/ankle (schema signs), from the left foot's GRF
    grf_left: np.ndarray  # (M, 2) N/kg on the left foot, global (anterior, up)
    cop_left: np.ndarray  # (M,) fraction of foot length from the heel, left foot
    n_saturated: int  # IMU values (samples x channels) clipped at full scale in this stream
    condition: tuple  # (speed m/s, incline deg, step height m) of the walking


@dataclass(frozen=True)
class SyntheticData:
    config: SynthConfig
    cycles: GaitCycles
    streams: list[GaitStream]
    truth: list[StreamTruth]
    cycle_stream: np.ndarray  # (N,) int32: index into streams
    cycle_start: np.ndarray  # (N,) float64 s: the cycle's heel strike in its stream
    cycle_angles: np.ndarray  # (N, 101, 3) float32 deg (truth)
    cycle_grf: np.ndarray  # (N, 101, 2) float32 N/kg (truth)
    generation_seconds: float = field(default=float("nan"), compare=False)


# --------------------------------------------------------------------------- subjects
_NOMINAL_SITES = {  # m in segment frames for a 1.75 m subject (thigh/shank y as length fractions)
    "pelvis": (-0.14, 0.06, -0.09),  # sacrum: posterior, superior, medial of the right hip centre
    "thigh": (0.02, -0.50, 0.08),  # lateral mid-thigh
    "shank": (0.03, -0.35, 0.05),  # lateral-anterior upper shank
    "foot": (0.06, 0.00, 0.01),  # dorsum, mid-foot
}
_STA_AMP = {  # (displacement m/rad, rotation rad/rad) per joint (hip, knee, ankle) driving each sensor
    "pelvis": ((0.003, 0, 0), (0.02, 0, 0)),
    "thigh": ((0.004, 0.006, 0), (0.02, 0.03, 0)),
    "shank": ((0, 0.004, 0.002), (0, 0.02, 0.01)),
    "foot": ((0, 0, 0.002), (0, 0, 0.01)),
}


def sample_subject(cfg: SynthConfig, index: int) -> Subject:
    rng = np.random.default_rng([cfg.seed, 1, index])
    sv = cfg.subject_variation
    height = float(np.clip(1.72 + 0.09 * sv * rng.standard_normal(), 1.52, 1.95))
    bmi = float(np.clip(23.5 + 2.5 * sv * rng.standard_normal(), 18.5, 31.0))
    mass = bmi * height ** 2
    leg = dyn.LegModel.from_subject(height, mass)
    scale = height / 1.75
    sites = []
    for seg in SEGMENTS:
        x, y, z = _NOMINAL_SITES[seg]
        if seg == "thigh":
            y *= leg.thigh.length / scale
        elif seg == "shank":
            y *= leg.shank.length / scale
        sites.append(np.array([x, y, z]) * scale + cfg.site_jitter_m * rng.uniform(-1, 1, 3))
    misalign = np.stack([imu_sim.random_misalignment(rng, cfg.misalign_max_deg) for _ in SEGMENTS])
    sta_d, sta_r = np.zeros((4, 3, 3)), np.zeros((4, 3, 3))
    for i, seg in enumerate(SEGMENTS):
        amp_d, amp_r = _STA_AMP[seg]
        for j in range(3):
            sta_d[i, j] = cfg.sta_scale * amp_d[j] * rng.standard_normal(3) / np.sqrt(3)
            sta_r[i, j] = cfg.sta_scale * amp_r[j] * rng.standard_normal(3) / np.sqrt(3)
    return Subject(
        index=index, height=height, mass=mass, leg=leg,
        stride_factor=float(np.exp(0.06 * sv * rng.standard_normal())),
        # posture: a "crouch" c flexes the knee by c and hip and ankle by c/2, which keeps the foot flat
        # and the hip over the foot (independent joint offsets would tilt the whole leg over a CoP
        # that the GRF template does not follow); plus small independent offsets
        joint_offset=sv * (rng.normal(0, 3.0) * np.array([0.5, 1.0, 0.5]) + rng.normal(0, 1.0, 3)),
        joint_scale=1 + sv * rng.normal(0, 0.07, 3),
        warp=float(0.03 * sv * rng.standard_normal()),
        grf_coef_scale=1 + sv * rng.normal(0, 0.05, gp.N_STANCE_TERMS),
        ap_scale=float(np.clip(1 + 0.12 * sv * rng.standard_normal(), 0.6, 1.4)),
        cop_shift=sv * rng.normal(0, 0.02, 2),
        pelvis_scale=np.clip(1 + 0.2 * sv * rng.standard_normal(3), 0.3, 1.7) * np.array([1, cfg.out_of_plane, cfg.out_of_plane]),
        sites=np.stack(sites), misalign=misalign, sta_disp=sta_d, sta_rot=sta_r,
    )


# --------------------------------------------------------------------------- planar vector jets
def _sv(s: gp.Jet, v: gp.Jet) -> gp.Jet:
    """scalar jet (M,) times vector jet (M, 2)."""
    a, b = s.v[:, None], v.v
    return gp.Jet(a * b, s.d[:, None] * b + a * v.d, s.dd[:, None] * b + 2 * s.d[:, None] * v.d + a * v.dd)


def _rot_const(phi: gp.Jet, vec: np.ndarray) -> gp.Jet:
    """R(φ(t)) v for a constant planar vector v."""
    r = dyn.rot(phi.v, np.broadcast_to(vec, phi.v.shape + (2,)))
    p = dyn.perp(r)
    return gp.Jet(r, phi.d[:, None] * p, phi.dd[:, None] * p - (phi.d ** 2)[:, None] * r)


def _rot_var(phi: gp.Jet, vec: gp.Jet) -> gp.Jet:
    """R(φ(t)) v(t)."""
    r, rd, rdd = (dyn.rot(phi.v, x) for x in (vec.v, vec.d, vec.dd))
    w, wd = phi.d[:, None], phi.dd[:, None]
    return gp.Jet(r, w * dyn.perp(r) + rd, wd * dyn.perp(r) - w ** 2 * r + 2 * w * dyn.perp(rd) + rdd)


def _spline_jet(t_knots: np.ndarray, values: np.ndarray, t: np.ndarray) -> gp.Jet:
    """C2 cubic spline through per-stride values (natural ends), evaluated with derivatives."""
    cs = CubicSpline(t_knots, values, bc_type="natural", axis=0)
    return gp.Jet(cs(t), cs(t, 1), cs(t, 2))


# --------------------------------------------------------------------------- one trial
@dataclass(frozen=True)
class _Leg:
    angles: list[gp.Jet]  # hip, knee, ankle, rad
    phi: list[gp.Jet]  # thigh, shank, foot absolute, rad
    cop_frac: gp.Jet  # fraction of foot length from heel
    stance_u: np.ndarray  # stance fraction (0..1 in stance)


def _leg_kinematics(pat: gp.ActivityPattern, basis: gp.PhaseBasis, ramp: gp.Jet, offs, scales,
                    tilt: gp.Jet, cop_shift: np.ndarray, corr: list[gp.Jet] | None = None) -> _Leg:
    """One leg's joint angles (template, subject/stride offsets and scales, per-trial corrections
    ``corr`` in degrees), its absolute segment angles and its CoP along the sole."""
    deg = np.pi / 180.0
    chi = basis.chi
    angles = []
    for j, series in enumerate(pat.joints()):
        f = series.of_basis(basis)
        g = (f - series.a0) * scales[j] + (series.a0 + offs[j])
        if corr is not None:
            g = g + corr[j]
        stand = gp.STANDING_ANGLES_DEG[j]
        angles.append((ramp * (g - stand) + stand) * deg)
    hip, knee, ankle = angles
    th = tilt + hip
    sh = th - knee
    ft = sh + ankle
    chi_to = 2 * np.pi * pat.stance
    x = np.mod(chi.v, 2 * np.pi)
    u = gp.Jet(x / chi_to, chi.d / chi_to, chi.dd / chi_to)
    f, f1, f2 = pat.cop.eval(u.v)
    inside = (u.v >= 0) & (u.v <= 1)
    uc = np.clip(u.v, 0, 1)
    f = f + cop_shift[0] + (cop_shift[1] - cop_shift[0]) * uc
    f1 = f1 + np.where(inside, cop_shift[1] - cop_shift[0], 0.0)
    cop = u.compose(f, f1, f2)
    cop = ramp * (cop - gp.STANDING_COP) + gp.STANDING_COP
    return _Leg(angles, [th, sh, ft], cop, u.v)


def _correction_jets(basis: gp.PhaseBasis, coef: np.ndarray) -> list[gp.Jet]:
    """Corrections Δq_j(χ) = Σ_k a_jk cos kχ + b_jk sin kχ in degrees, as jets, one per row j.

    ``coef`` is (J, 2K) for one trial, or (B, J, 2K) for B parameter sets whose samples lie one
    after the other in ``basis`` (the batched Jacobian of the consistency solve)."""
    coef = coef[None] if coef.ndim == 2 else coef
    n_b, n_h = coef.shape[0], coef.shape[-1] // 2
    k = np.arange(1, n_h + 1)
    c = basis.c[:, :n_h].reshape(n_b, -1, n_h)  # (B, n, K)
    s = basis.s[:, :n_h].reshape(n_b, -1, n_h)
    a, b = coef[..., :n_h], coef[..., n_h:]  # (B, J, K)
    prod = lambda x, y: np.einsum("bnk,bjk->bnj", x, y).reshape(-1, coef.shape[1])  # (M, J)
    f = prod(c, a) + prod(s, b)
    f1 = prod(s, -k * a) + prod(c, k * b)
    f2 = -(prod(c, k ** 2 * a) + prod(s, k ** 2 * b))
    return [basis.chi.compose(f[:, j], f1[:, j], f2[:, j]) for j in range(coef.shape[1])]


def _hip_velocity(leg: dyn.LegModel, lk: _Leg) -> tuple[np.ndarray, np.ndarray, gp.Jet]:
    """Hip velocity and acceleration that keep this leg's CoP material point still."""
    m = lk.cop_frac.v.shape[0]
    scale = leg.foot_length
    pf = gp.Jet(np.column_stack([(lk.cop_frac.v - dyn.ANKLE_FROM_HEEL) * scale, np.full(m, leg.sole_y)]),
                np.column_stack([lk.cop_frac.d * scale, np.zeros(m)]),
                np.column_stack([lk.cop_frac.dd * scale, np.zeros(m)]))
    r = _rot_const(lk.phi[0], leg.thigh.distal) + _rot_const(lk.phi[1], leg.shank.distal) + _rot_var(lk.phi[2], pf)
    slide = dyn.rot(lk.phi[2].v, pf.d)  # the CoP's own motion along the sole (not a material velocity)
    v = -r.d + slide
    a = -r.dd + lk.phi[2].d[:, None] * dyn.perp(slide) + dyn.rot(lk.phi[2].v, pf.dd)
    return v, a, r


def _support_weight(pat: gp.ActivityPattern, chi: gp.Jet) -> gp.Jet:
    """C2 weight of the right leg in setting the hip path: 1 in right single support, 0 in right
    swing, quintic smoothstep through each double support."""
    chi_to = 2 * np.pi * pat.stance
    ds = chi_to - np.pi
    x = np.mod(chi.v, 2 * np.pi)
    s1, d1, dd1 = gp.smoothstep(x / ds)
    s2, d2, dd2 = gp.smoothstep((x - np.pi) / ds)
    first = x < np.pi
    w = np.where(first, s1, 1 - s2)
    w1 = np.where(first, d1, -d2) / ds
    w2 = np.where(first, dd1, -dd2) / ds ** 2
    return chi.compose(w, w1, w2)


def _stride_times(cfg: SynthConfig, t_mean: float, rng: np.random.Generator) -> np.ndarray:
    """Stride durations: AR(1) around the trial mean (stride-to-stride correlation 0.5), clipped."""
    n = cfg.cycles_per_trial + 3
    e = np.zeros(n)
    z = rng.standard_normal(n)
    for i in range(n):
        e[i] = 0.5 * (e[i - 1] if i else 0.0) + np.sqrt(1 - 0.25) * z[i]
    return t_mean * np.clip(1 + cfg.stride_cv * cfg.stride_variation * e, 0.8, 1.2)


def _grf_shapes(pat: gp.ActivityPattern, subj: Subject, warp: float) -> tuple[gp.StanceSeries, float, float]:
    """Subject's vertical GRF shape with its impulse scale k_v, and the AP correction λ.

    k_v makes the right leg's mean vertical force over a stride 0.5 BW (the left leg carries the
    other half); λ·vertical added to the AP shape makes the AP impulse 0.
    """
    fv = gp.StanceSeries(pat.grf_vertical.c * subj.grf_coef_scale)
    psi = (np.arange(2048) + 0.5) * 2 * np.pi / 2048
    chi = psi + warp * np.sin(2 * psi)
    basis = gp.stance_basis(np.mod(chi, 2 * np.pi) / (2 * np.pi * pat.stance))
    iv = fv.eval_basis(basis).mean()
    iap = pat.grf_ap.eval_basis(basis).mean()
    return fv, 0.5 / iv, -iap / iv


@dataclass(frozen=True)
class TrialInternals:
    """Float64 kinematics and loads behind a stream (for verification; not stored in the dataset)."""

    leg: dyn.LegModel
    motion: dyn.ChainMotion  # right leg: hip acceleration, segment angles and their derivatives
    motion_left: dyn.ChainMotion  # left leg, same hip
    hip_pos: np.ndarray  # (M, 2) m
    hip_vel: np.ndarray  # (M, 2) m/s
    grf: np.ndarray  # (M, 2) N on the right foot
    grf_left: np.ndarray  # (M, 2) N on the left foot
    grf_total: np.ndarray  # (M, 2) N: Newton's Σ m_i (a_ci − g), = grf + grf_left
    cop_foot: np.ndarray  # (M, 2) right CoP in the foot frame, m
    cop_foot_left: np.ndarray  # (M, 2)
    tilt: tuple  # pelvis tilt (value, rate, acceleration), (M,) each, rad
    joint_angles: gp.Jet  # (M, 3) rad (hip, knee, ankle) with first and second time derivatives
    support_weight: np.ndarray  # (M,) weight of the right leg in the hip path
    segments: tuple  # (pelvis, thigh, shank, foot) imu_sim.SegmentMotion
    correction: np.ndarray  # (4, 2K) deg: the trial's hip/knee/ankle/pelvis-tilt corrections (consistency solve)
    consistency: dict  # the solve's summary (GRF rms error before/after, BW; cost; steps)
    # what the labels' inverse dynamics saw: the same, low-passed at dyn.LABEL_CUTOFF_HZ
    lab_motion: dyn.ChainMotion
    lab_motion_left: dyn.ChainMotion
    lab_grf: np.ndarray  # (M, 2) N, right foot
    lab_grf_left: np.ndarray  # (M, 2) N


@dataclass(frozen=True)
class _Gait:
    """What is fixed for a trial before its kinematics: phase, stride-level variation, pelvis."""

    pat: gp.ActivityPattern
    basis: gp.PhaseBasis
    half: gp.PhaseBasis
    ramp: gp.Jet
    offs: list
    scales: list
    tilt: gp.Jet
    support: gp.Jet


@dataclass(frozen=True)
class _Walk:
    right: _Leg
    left: _Leg
    r_right: gp.Jet  # right hip relative to the right CoP material point
    hip_v: np.ndarray  # (M, 2)
    hip_a: np.ndarray  # (M, 2)
    mismatch: np.ndarray  # (M, 2) m/s: right-leg minus left-leg hip velocity (a closed chain has 0)
    tilt: gp.Jet  # pelvis (and trunk) tilt with its correction, rad


def _walk(g: _Gait, subj: Subject, coef: np.ndarray, shift) -> _Walk:
    """Both legs with corrections ``coef`` (hip, knee, ankle, pelvis tilt; deg) and hip offset
    ``shift`` (deg), and the hip path they imply. A pelvis-tilt correction turns the pelvis and the
    trunk on it but not the thighs (the hip angle takes it up), so it moves the HAT's centre of mass
    without changing the legs."""
    o = [g.offs[0] + shift] + list(g.offs[1:])
    legs, tilts = [], []
    for basis in (g.basis, g.half):
        c = [g.ramp * x for x in _correction_jets(basis, coef)]
        tilts.append(g.tilt + c[3] * (np.pi / 180))
        legs.append(_leg_kinematics(g.pat, basis, g.ramp, o, g.scales, tilts[-1], subj.cop_shift,
                                    [c[0] - c[3], c[1], c[2]]))
    right, left = legs
    v_r, a_r, r_r = _hip_velocity(subj.leg, right)
    v_l, a_l, _ = _hip_velocity(subj.leg, left)
    wv, wd = g.support.v[:, None], g.support.d[:, None]
    # the tilt correction is the same function of χ on both bases (it is added to the pelvis, whose
    # template is the same seen from either leg), so the right leg's is the pelvis'
    return _Walk(right, left, r_r, wv * v_r + (1 - wv) * v_l, wv * a_r + (1 - wv) * a_l + wd * (v_r - v_l),
                 v_r - v_l, tilts[0])


def _angles(lk: _Leg) -> wb.LegAngles:
    return wb.LegAngles(np.column_stack([p.v for p in lk.phi]), np.column_stack([p.d for p in lk.phi]),
                        np.column_stack([p.dd for p in lk.phi]))


def _newton_total(subj: Subject, w: _Walk) -> np.ndarray:
    return wb.total_grf(subj.leg, w.hip_a, (w.tilt.v, w.tilt.d, w.tilt.dd), _angles(w.right), _angles(w.left))


def _template_feet(g: _Gait, subj: Subject, w: _Walk, fv: gp.StanceSeries, k_v: float, lam: float,
                   amp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) N each: the published per-foot force curves of this subject (the transfer's shape)."""
    bw = subj.mass * GRAVITY
    out = []
    for lk in (w.right, w.left):
        sb = gp.stance_basis(lk.stance_u)
        fv_u = fv.eval_basis(sb)
        f_vert = g.ramp.v * amp * k_v * fv_u + (1 - g.ramp.v) * 0.5
        f_ap = g.ramp.v * amp * k_v * (subj.ap_scale * (g.pat.grf_ap.eval_basis(sb) + lam * fv_u))
        out.append(bw * np.column_stack([f_ap, f_vert]))
    return out[0], out[1]


#: consistency solve: harmonics of the joint corrections, samples of the steady stride, and the
#: residual scales (GRF error in BW rms, prior sd of a correction coefficient in degrees)
CORR_HARMONICS = 8
_SOLVE_SAMPLES = 64
_SIGMA_GRF_BW = 0.04
_SIGMA_COEF_DEG = 3.5
_SIGMA_RISE_M = 0.002
_SIGMA_CHAIN_MPS = 0.006
# the templates' moments: a target per joint (hip, knee, ankle). The hip's is softer (0.07 N·m/kg), so
# that the trunk's balance below can move the hip moments of templates whose ground force misses the
# body's centre of mass (stairs, fast walking); knee and ankle keep the published lever arms (0.03)
# (probe and the choice between settings: docs/results/2026-12-20_physiological_v4.md)
_SIGMA_MOMENT = np.array([0.07, 0.03, 0.03])  # N·m/kg
# the trunk's angular-momentum balance on the two hips' moments (wholebody.hat_moment_residual), scaled
# like the residual moments of real bottom-up vs top-down inverse dynamics (~0.1 N·m/kg)
_SIGMA_HAT_MOMENT = 0.1  # N·m/kg
# v6: on stairs the balance is held 3x tighter. The stair templates' force passed ~11 cm in front of the
# hip with the trunk upright (v5 probe), and at 0.1 the template's hip target won: stair descent kept
# 0.73-1.06 N·m/kg rms of trunk residual after the solve (level walking 0.42-0.71) and its hip extensor
# reached 1.2 N·m/kg at the low steps (published 0.55 ± 0.25). Probe, 22 subjects x 24 cycles per
# activity (docs/results/2026-12-21_physiological_v6.md): 0.1 / 0.05 / 0.03 give stair descent
# 20.6 / 3.8 / 1.1 % of cycles outside the envelope, stair ascent 3.8 / 0.6 / 0.2 %; on level ground
# and ramps 0.03 moved cells both ways (level hip extensor 0.2 -> 1.7 %, ramp descent braking
# 5.1 -> 10.4 %), so they keep 0.1
_SIGMA_HAT_MOMENT_STAIRS = 0.03  # N·m/kg
_N_CORR = 4  # corrected: hip, knee, ankle, pelvis tilt
_TILT_PRIOR_SCALE = 0.05  # trunk pitch corrections stay small: the sacrum must keep tracking the body's force
_HIP_PRIOR_SCALE = 0.2  # the hip's corrections smallest: they move the whole leg under the trunk
_SOLVE_JACOBIANS = 2
_SOLVE_CHORD_STEPS = 8


def _steady_gait(pat: gp.ActivityPattern, subj: Subject, t_mean: float, offs0, scale0, warp0, n: int,
                 batch: int) -> _Gait:
    """One periodic stride at the trial's mean parameters, tiled ``batch`` times (one per parameter set)."""
    t = np.tile((np.arange(n) + 0.5) * t_mean / n, batch)
    psi = gp.Jet(2 * np.pi * t / t_mean, np.full(t.size, 2 * np.pi / t_mean), np.zeros(t.size))
    chi = psi + warp0 * (psi * 2.0).sin()
    basis = gp.PhaseBasis.of(chi)
    one = gp.Jet.const(1.0, t.shape)
    const = [gp.Jet.const(x, t.shape) for x in offs0], [gp.Jet.const(x, t.shape) for x in scale0]
    tilt = pat.pelvis_tilt.of_basis(basis) * (subj.pelvis_scale[0] * np.pi / 180)
    return _Gait(pat, basis, basis.half_cycle_later(), one, const[0], const[1], tilt, _support_weight(pat, chi))


def _grf_rms(res: np.ndarray, n: int) -> float:
    """rms of (F_newton − F_template)/BW over the stride from the solve's scaled residual vector."""
    return float(np.sqrt(np.mean(res[: 2 * n] ** 2)) * _SIGMA_GRF_BW * np.sqrt(n))


def _rise_error(hip_v: np.ndarray, terrain: tuple[float, float], t_mean: float) -> np.ndarray:
    """(…,) rise per stride minus the terrain's: ``terrain`` = (slope, step), the rise a stride must
    make being slope × its progression + step (level: (0, 0); ramp: (±tan θ, 0); stairs: (0, ±2h))."""
    rise, prog = hip_v[..., 1].mean(-1) * t_mean, hip_v[..., 0].mean(-1) * t_mean
    return rise - (terrain[0] * prog + terrain[1])


def consistency_solve(pat: gp.ActivityPattern, subj: Subject, t_mean: float, offs0, scale0, warp0,
                      terrain: tuple[float, float]) -> tuple[np.ndarray, float, dict]:
    """Per-trial corrections that make the motion ask for the published ground force.

    Newton's F_total is exact for any motion but hypersensitive to it (a 1 cm error in the hip's
    twice-per-stride oscillation is ~1.3 m/s² of acceleration), while real walkers coordinate their
    joints so that the force follows the familiar double hump. Like a residual-reduction step of a
    motion-capture pipeline (OpenSim RRA: adjust the kinematics until they agree with the measured
    force), least squares over one steady stride at the trial's mean parameters:

    * unknowns: smooth corrections Δq_j(χ) of hip, knee and ankle (``CORR_HARMONICS`` harmonics, the
      same on both legs), of the pelvis/trunk pitch (even harmonics: once per step) and the hip offset;
    * residuals: Newton's total force against the sum of the two feet's template forces (σ = 0.04 BW);
      the right leg's moments against those of the uncorrected motion under the template force, i.e.
      what inverse dynamics of the templates reports (σ = 0.07 N·m/kg at the hip, 0.03 at knee and
      ankle: the lever arms of the published moments); the trunk's angular-momentum balance on the two legs' hip
      moments (σ = 0.1 N·m/kg, 0.03 on stairs, :func:`wholebody.hat_moment_residual`: the ground force's line of
      action must pass near the body's centre of mass, as it does in people); the two legs' hip
      velocities in double support (σ = 6 mm/s: a
      closed chain, no sliding foot); the stride's rise against the terrain (σ = 2 mm); and a prior
      on the corrections (σ = 3.5° per low harmonic, falling as 1/k; ×0.2 at the hip, which swings
      the whole leg; ×0.05 for the trunk, so that a sacrum sensor keeps tracking the body's force).

    Solved by Gauss–Newton with a frozen, batched finite-difference Jacobian (refreshed once) and a
    fixed step budget, so the result is deterministic. The force that results is still exactly
    Newton's for the corrected motion; the templates are only targets.

    Returns:
        (coef (4, 2K) deg: hip, knee, ankle, pelvis tilt; hip offset deg; summary with the GRF rms
        error before/after in BW and the cost before/after).
    """
    n, n_c = _SOLVE_SAMPLES, _N_CORR * 2 * CORR_HARMONICS
    n_p = n_c + 1
    fv, k_v, lam = _grf_shapes(pat, subj, float(warp0))
    bw = subj.mass * GRAVITY
    k = np.arange(1, CORR_HARMONICS + 1)
    # prior sd per coefficient: _SIGMA_COEF_DEG for the first two harmonics, falling as 1/k beyond (a high
    # harmonic of an angle is a large acceleration: k² in the force)
    prior_sd = np.tile(_SIGMA_COEF_DEG * np.minimum(1.0, 2.0 / k), 2 * _N_CORR)
    prior_sd[3 * 2 * CORR_HARMONICS:] *= _TILT_PRIOR_SCALE
    prior_sd[: 2 * CORR_HARMONICS] *= _HIP_PRIOR_SCALE
    # the pelvis pitches once per step, not per stride: its correction has even harmonics only, else
    # the body would walk differently on its left and right legs
    free = np.ones(n_p, dtype=bool)
    free[3 * 2 * CORR_HARMONICS: 4 * 2 * CORR_HARMONICS] = np.tile(k % 2 == 0, 2)
    leg = subj.leg
    sigma_hat = _SIGMA_HAT_MOMENT_STAIRS if pat.name.startswith("stair") else _SIGMA_HAT_MOMENT

    def loads(lk: _Leg, w: _Walk, grf: np.ndarray) -> dyn.JointLoads:  # one leg's inverse dynamics
        a = _angles(lk)
        return dyn.newton_euler(leg, dyn.ChainMotion(w.hip_a, a.phi, a.omega, a.alpha), grf,
                                leg.sole_point(lk.cop_frac.v))

    def moments(w: _Walk, grf: np.ndarray) -> np.ndarray:  # (M, 3) right leg, N·m/kg
        return loads(w.right, w, grf).schema_moments(subj.mass)

    # the moments of the uncorrected motion under the template force: what inverse dynamics of the
    # templates (an inconsistent "lab" dataset) reports; the solve keeps the lever arms that give them
    g0 = _steady_gait(pat, subj, t_mean, offs0, scale0, warp0, n, 1)
    zero = np.zeros((_N_CORR, 2 * CORR_HARMONICS))
    # the uncorrected motion on its terrain: the hip offset that gives the stride its rise (linear in it)
    e0, e1 = (_rise_error(_walk(g0, subj, zero, x).hip_v, terrain, t_mean) for x in (0.0, 1.0))
    shift0 = float(np.clip(-e0 / (e1 - e0), -12.0, 12.0)) if abs(e1 - e0) > 1e-9 else 0.0
    w0 = _walk(g0, subj, zero, shift0)
    m_ref = moments(w0, _template_feet(g0, subj, w0, fv, k_v, lam, np.ones(n))[0])
    gaits = {1: g0}

    def unpack(p: np.ndarray):  # (B, n_p) -> per-row coefficients and shifts, repeated over samples
        coef = p[:, :n_c].reshape(-1, _N_CORR, 2 * CORR_HARMONICS)
        shift = np.repeat(p[:, n_c], n)
        return coef, shift

    def forward(p: np.ndarray) -> np.ndarray:  # (B, n_p) -> (B, n_res), one batched walk
        b = p.shape[0]
        if b not in gaits:  # one batch size for the residual, one for the Jacobian
            gaits[b] = _steady_gait(pat, subj, t_mean, offs0, scale0, warp0, n, b)
        g = gaits[b]
        w = _walk(g, subj, *unpack(p))
        f = _newton_total(subj, w)
        t_r, t_l = _template_feet(g, subj, w, fv, k_v, lam, np.ones(b * n))
        err = ((f - t_r - t_l) / (bw * _SIGMA_GRF_BW * np.sqrt(n))).reshape(b, n * 2)
        # through double support both feet are planted: the two legs must agree on the hip's velocity
        # (else a foot slides and the blend of their paths is a spurious force w'·Δv)
        ds = np.sqrt(g.support.v * (1 - g.support.v))[:, None] * w.mismatch
        grf = wb.share_grf(f, t_r, t_l, check=False)  # a step may pass through a pulling ground
        ld_r, ld_l = loads(w.right, w, grf), loads(w.left, w, f - grf)
        dm = (ld_r.schema_moments(subj.mass) - np.tile(m_ref, (b, 1))) / (_SIGMA_MOMENT * np.sqrt(n))
        hat = wb.hat_moment_residual(leg, (w.tilt.v, w.tilt.d, w.tilt.dd), ld_r, ld_l) / (
            subj.mass * sigma_hat * np.sqrt(n))
        parts = [err, (ds / (_SIGMA_CHAIN_MPS * np.sqrt(n))).reshape(b, n * 2), dm.reshape(b, n * 3),
                 hat.reshape(b, n), p[:, :n_c] / prior_sd]
        rise = _rise_error(w.hip_v.reshape(b, n, 2), terrain, t_mean)
        parts += [(rise / _SIGMA_RISE_M)[:, None], (p[:, n_c:] - shift0) / _SIGMA_COEF_DEG]
        return np.concatenate(parts, axis=1)

    step = 1e-4  # deg: forward differences of a smooth map (relative error ~1e-4 of the curvature)

    def jac(p: np.ndarray) -> np.ndarray:  # (n_res, n_p), zero columns for fixed parameters
        rows = np.concatenate([p[None], p[None] + step * np.eye(n_p)[free]])
        r = forward(rows)
        out = np.zeros((r.shape[1], n_p))
        out[:, free] = ((r[1:] - r[0]) / step).T
        return out

    # Gauss–Newton with a frozen Jacobian (chord steps), refreshed once: each Jacobian is one
    # batched walk of n_p + 1 parameter sets, each step one walk of a single set. A fixed number of
    # steps keeps the result deterministic; the data are exact Newton whatever the solve reaches.
    p = np.zeros(n_p)
    p[n_c] = shift0
    r0 = r = forward(p[None])[0]
    n_steps = 0
    for _ in range(_SOLVE_JACOBIANS):
        jm = jac(p)
        a = jm.T @ jm
        a_damped = a + 1e-6 * np.diag(np.diag(a)) + np.diag(~free)  # fixed parameters: zero steps
        for _ in range(_SOLVE_CHORD_STEPS):
            p_new = p - np.linalg.solve(a_damped, jm.T @ r)
            r_new = forward(p_new[None])[0]
            n_steps += 1
            if r_new @ r_new >= r @ r:  # no longer descending along this Jacobian
                break
            p, r = p_new, r_new
    coef = p[:n_c].reshape(_N_CORR, 2 * CORR_HARMONICS)
    hat = slice(7 * n, 8 * n)  # the trunk-balance residuals (see forward's parts)
    hat_rms = lambda res: float(np.sqrt(np.mean(res[hat] ** 2)) * sigma_hat * np.sqrt(n))
    summary = {"grf_rms_bw_before": _grf_rms(r0, n), "grf_rms_bw_after": _grf_rms(r, n),
               "trunk_balance_rms_nmkg_before": hat_rms(r0), "trunk_balance_rms_nmkg_after": hat_rms(r),
               "max_correction_deg": float(np.abs(coef).sum(1).max()), "steps": n_steps,
               "cost_before": float(r0 @ r0), "cost_after": float(r @ r)}
    return coef, float(p[n_c]), summary


def trial_condition(cfg: SynthConfig, subj: Subject, activity: int) -> conditions.TrialCondition:
    """The walking condition a trial aims at: sampled from the datasets' grid (its own random stream,
    so the other draws do not depend on it), or each activity's reference with ``conditions="reference"``.
    Level walking and treadmill aim at a speed; ramps at an incline and stairs at a step height, each
    at its template's cadence (the speed the kinematics then make is recorded, not imposed)."""
    name = ACTIVITIES[activity]
    if cfg.conditions == "reference":
        return conditions.reference_condition(name)
    cond = conditions.sample_condition(np.random.default_rng([cfg.seed, 5, subj.index, activity]), name, subj.height)
    if name.startswith("ramp"):
        # ramps at the template's cadence: their speed is an outcome (what the incline's kinematics make)
        cond = replace(cond, speed_mps=conditions.reference_for_incline(name, cond.incline_deg).speed_mps)
    return cond


def _terrain(name: str, cond: conditions.TrialCondition) -> tuple[float, float]:
    """(slope, step) of the rise per stride (see :func:`_rise_error`)."""
    sign = -1.0 if name.endswith("descent") else 1.0
    if name.startswith("ramp"):
        return sign * float(np.tan(np.radians(cond.incline_deg))), 0.0
    if name.startswith("stair"):
        return 0.0, sign * 2.0 * cond.step_height_m
    return 0.0, 0.0


#: how far a trial may scale its hip excursion to make the stride its speed needs
HIP_STRIDE_SCALE = (0.6, 1.6)


def _stride_scale(pat: gp.ActivityPattern, subj: Subject, cond: conditions.TrialCondition, t_mean: float, offs0,
                  scale0, warp0, coef: np.ndarray, shift: float) -> np.ndarray:
    """``scale0`` with the hip excursion scaled so that the stride, at the pattern's (published) cadence,
    covers the target speed: walkers lengthen their strides with speed mostly by a larger hip range
    (Lelas et al. 2003). The stride length is a function of the phase alone (linear in the hip scale
    to a few %), so two walks and a secant step suffice; the speed as simulated is recorded."""
    want = conditions.expected_stride_length(cond.speed_mps, t_mean)

    def length(k: float) -> float:
        sc = np.array([k, scale0[1], scale0[2]])
        g = _steady_gait(pat, subj, t_mean, offs0, sc, warp0, _SOLVE_SAMPLES, 1)
        return float(_walk(g, subj, coef, shift).hip_v[:, 0].mean() * t_mean)

    k0 = float(scale0[0])
    l0, l1 = length(k0), length(1.1 * k0)
    k = k0 + (want - l0) * 0.1 * k0 / (l1 - l0) if abs(l1 - l0) > 1e-6 else k0
    lo, hi = HIP_STRIDE_SCALE
    if not lo <= k / subj.joint_scale[0] <= hi:
        log.debug("subject %d %s: hip scale %.2f for %.2f m/s clipped", subj.index, pat.name, k, cond.speed_mps)
    return np.array([float(np.clip(k, lo * subj.joint_scale[0], hi * subj.joint_scale[0])), scale0[1], scale0[2]])


def simulate_trial(cfg: SynthConfig, subj: Subject, activity: int) -> tuple[GaitStream, StreamTruth, np.ndarray]:
    """One continuous stream; returns (stream, truth, steady heel-strike times)."""
    stream, truth, steady, _ = simulate_trial_internals(cfg, subj, activity)
    return stream, truth, steady


def simulate_trial_internals(cfg: SynthConfig, subj: Subject, activity: int):
    """:func:`simulate_trial` plus the :class:`TrialInternals` it was computed from."""
    name = ACTIVITIES[activity]
    rng = np.random.default_rng([cfg.seed, 2, subj.index, activity])
    sv, tv = cfg.subject_variation, cfg.stride_variation
    offs0 = subj.joint_offset + sv * rng.normal(0, 1.0, 3)
    scale0 = subj.joint_scale * (1 + sv * rng.normal(0, 0.02, 3))
    warp0 = subj.warp + 0.01 * sv * rng.standard_normal()
    target = trial_condition(cfg, subj, activity)
    pat = gp.build_pattern(name, conditions.keypoints_for(name, target))
    terrain = _terrain(name, target)
    # level ground: the speed already scales with sqrt(height) (equal Froude number, conditions.py), and
    # dynamic similarity scales the stride time the same way, so the stride scales with leg length
    # (a tall walker takes longer, not faster, strides; Alexander 1989). Other activities: the subject's
    # own cadence factor around the template's.
    t_mean = float(pat.stride_time * (np.sqrt(subj.height / conditions.REF_HEIGHT_M) if name in LEVEL_GROUND
                                      else subj.stride_factor))
    zero = np.zeros((_N_CORR, 2 * CORR_HARMONICS))
    if name in LEVEL_GROUND:  # stride length for the target speed at the published cadence
        scale0 = _stride_scale(pat, subj, target, t_mean, offs0, scale0, warp0, zero, 0.0)
    coef, shift, solve = consistency_solve(pat, subj, t_mean, offs0, scale0, warp0, terrain)
    if name in LEVEL_GROUND:
        # the corrections change the stride a little: aim it at the target speed once more
        new = _stride_scale(pat, subj, target, t_mean, offs0, scale0, warp0, coef, shift)
        if abs(new[0] / scale0[0] - 1) > 0.01:
            scale0 = new
            coef, shift, solve = consistency_solve(pat, subj, t_mean, offs0, scale0, warp0, terrain)

    # heel strikes: constant stride before the steady part (masked by the ramp), noisy after
    strides = _stride_times(cfg, t_mean, rng)
    t_walk = cfg.standing_s
    t_first = t_walk + cfg.ramp_cycles * t_mean
    n_pre = int(np.ceil(t_first / t_mean)) + 2
    pre = t_first - t_mean * np.arange(n_pre, 0, -1)
    post = t_first + np.concatenate([[0.0], np.cumsum(strides)])
    knots = np.concatenate([pre, post])
    steady = post[: cfg.cycles_per_trial + 1]
    t_end = steady[-1] + cfg.tail_s
    t = np.arange(int(np.floor(t_end * cfg.fs)) + 1) / cfg.fs
    m = t.size

    phase = make_interp_spline(knots, np.arange(knots.size, dtype=np.float64), k=5)
    phid = phase(t, 1)
    if not (phid > 0).all():
        raise DataError("internal: gait phase not monotone (stride times too irregular)")
    psi = gp.Jet(2 * np.pi * phase(t), 2 * np.pi * phid, 2 * np.pi * phase(t, 2))

    # stride-level variation, one value per heel strike (none before the steady part)
    nk = knots.size
    steady_mask = (knots >= t_first - 1e-9).astype(np.float64)[:, None]
    # posture per stride along the same synergy as the subjects' (a crouch c flexes the knee by c, hip and
    # ankle by c/2: the foot stays flat and the hip over it) plus a small independent part: independent
    # 0.8 deg per joint and stride moved the hip path by centimetres, which Newton turned into spikes
    # (probe: docs/results/2026-12-20_physiological_v4.md)
    crouch = rng.normal(0, 0.8, (nk, 1)) * np.array([0.5, 1.0, 0.5]) + rng.normal(0, 0.25, (nk, 3))
    offs = _spline_jet(knots, offs0 + tv * steady_mask * crouch, t)
    # The joint amplitudes and the phase warp are the trial's, the same in every stride (v10). v3-v9 drew
    # a 2 % amplitude factor and a 0.01 warp per stride, splined through the heel strikes: that changed
    # the stance leg's angles mid-stance, and left the two legs of a double support at amplitudes the
    # consistency solve (made for the mean stride) never saw. The planted feet turned it into hip motion
    # that Newton made into up to 0.15 BW of late-stance braking and hip flexor moments to -3 N·m/kg in single
    # strides; a swing-only amplitude change at 0.7 % still put 1.1 % of treadmill cycles outside
    # (docs/results/2026-12-22_physiological_v10.md). Stride-to-stride variation stays in the heel-strike
    # times (_stride_times), the posture (crouch) and the force's amplitude.
    amp = _spline_jet(knots, 1 + tv * steady_mask[:, 0] * rng.normal(0, 0.03, nk), t)
    offs_j = [gp.Jet(offs.v[:, j], offs.d[:, j], offs.dd[:, j]) for j in range(3)]
    scales_j = [gp.Jet.const(float(sc), t.shape) for sc in scale0]

    chi = psi + warp0 * (psi * 2.0).sin()
    r, r1, r2 = gp.smoothstep((t - t_walk) / (t_first - t_walk))
    ramp = gp.Jet(r, r1 / (t_first - t_walk), r2 / (t_first - t_walk) ** 2)

    deg = np.pi / 180
    ps = subj.pelvis_scale
    basis = gp.PhaseBasis.of(chi)
    tilt = ramp * pat.pelvis_tilt.of_basis(basis) * (ps[0] * deg)
    obliq = ramp * pat.pelvis_obliquity.of_basis(basis) * (ps[1] * deg)
    prot = ramp * pat.pelvis_rotation.of_basis(basis) * (ps[2] * deg)

    leg = subj.leg
    g = _Gait(pat, basis, basis.half_cycle_later(), ramp, offs_j, scales_j, tilt, _support_weight(pat, chi))
    wk = _walk(g, subj, coef, shift)
    # The steady-stride solve sets the mean stride's rise; the trial's own stride variation leaves a
    # small drift. Like a walker keeping to the floor, ramp or stairs, tune the hip offset (which sets
    # where the landing foot meets the ground) so that the steady strides rise exactly as the terrain;
    # the rise is linear in the offset, so one secant step solves it.
    steady_part = (t >= steady[0]) & (t < steady[-1])
    t_stride = (steady[-1] - steady[0]) / cfg.cycles_per_trial  # rise and progression per stride
    err = lambda w: _rise_error(w.hip_v[steady_part], terrain, t_stride)
    e0, e1 = err(wk), err(_walk(g, subj, coef, shift + 1.0))
    if abs(e1 - e0) > 1e-9:
        shift += float(np.clip(-e0 / (e1 - e0), -8.0, 8.0))
        wk = _walk(g, subj, coef, shift)
    right, hip_v, hip_a, tilt = wk.right, wk.hip_v, wk.hip_a, wk.tilt
    # position: 4th-order Hermite integration of the velocity (positions enter no dynamics)
    h = 1.0 / cfg.fs
    steps = 0.5 * h * (hip_v[1:] + hip_v[:-1]) + h * h / 12 * (hip_a[:-1] - hip_a[1:])
    hip_pos = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)]) + np.array([0.0, -wk.r_right.v[0, 1]])

    # ground reaction force: Newton's total, shared between the feet along the published curves
    fv, k_v, lam = _grf_shapes(pat, subj, warp0)
    bw = subj.mass * GRAVITY
    f_total = _newton_total(subj, wk)
    t_r, t_l = _template_feet(g, subj, wk, fv, k_v, lam, amp.v)
    grf = wb.share_grf(f_total, t_r, t_l, what=f"subject {subj.index} {ACTIVITIES[activity]}")
    grf_left = f_total - grf
    cop_frac = right.cop_frac.v
    cop_foot, cop_left = leg.sole_point(cop_frac), leg.sole_point(wk.left.cop_frac.v)

    ang_r, ang_l = _angles(right), _angles(wk.left)
    motion = dyn.ChainMotion(hip_a, ang_r.phi, ang_r.omega, ang_r.alpha)
    motion_left = dyn.ChainMotion(hip_a, ang_l.phi, ang_l.omega, ang_l.alpha)
    # labels as a lab computes them: inverse dynamics of the kinematics and the force plates' force,
    # both low-passed at dyn.LABEL_CUTOFF_HZ, the force then zeroed off the plate (v7: dyn.plate_force);
    # the body itself, the IMUs and Newton's balance stay raw
    lab_motion, lab_motion_left = motion.lowpassed(cfg.fs), motion_left.lowpassed(cfg.fs)
    lab_grf, lab_grf_left = dyn.plate_force(grf, cfg.fs), dyn.plate_force(grf_left, cfg.fs)  # off the plate: 0
    torque = dyn.newton_euler(leg, lab_motion, lab_grf, cop_foot).schema_moments(subj.mass)
    torque_left = dyn.newton_euler(leg, lab_motion_left, lab_grf_left, cop_left).schema_moments(subj.mass)
    phi = ang_r.phi

    # IMUs
    r_pel, w_pel, al_pel = imu_sim.euler_kinematics(
        "zxy", np.column_stack([tilt.v, obliq.v, prot.v]), np.column_stack([tilt.d, obliq.d, prot.d]),
        np.column_stack([tilt.dd, obliq.dd, prot.dd]))
    a3 = np.column_stack([hip_a, np.zeros(m)])
    knee_acc = hip_a + _rot_const(right.phi[0], leg.thigh.distal).dd
    ankle_acc = knee_acc + _rot_const(right.phi[1], leg.shank.distal).dd
    seg_motion = [
        imu_sim.SegmentMotion(r_pel, None, w_pel, al_pel, a3),
        imu_sim.SegmentMotion.planar(right.phi[0].v, right.phi[0].d, right.phi[0].dd, hip_a),
        imu_sim.SegmentMotion.planar(right.phi[1].v, right.phi[1].d, right.phi[1].dd, knee_acc),
        imu_sim.SegmentMotion.planar(right.phi[2].v, right.phi[2].d, right.phi[2].dd, ankle_acc),
    ]
    mean_angles = np.array([s.a0 for s in pat.joints()]) * deg
    # soft-tissue artefact driven by the joint motions (deviation from the template mean), per sensor
    dj = [np.column_stack([a.v for a in right.angles]) - mean_angles,
          np.column_stack([a.d for a in right.angles]), np.column_stack([a.dd for a in right.angles])]
    imu = np.empty((m, N_CHANNELS))
    jit_rng = np.random.default_rng([cfg.seed, 4, subj.index, activity])  # own stream: noise draws unchanged
    n_sat = 0
    for i, seg in enumerate(SEGMENTS):
        sta = None
        if cfg.sta_scale > 0:
            kd, kr = subj.sta_disp[i], subj.sta_rot[i]  # (joint, axis)
            sta = imu_sim.SoftTissue(dj[0] @ kd, dj[1] @ kd, dj[2] @ kd, dj[0] @ kr, dj[1] @ kr)
        acc, gyro = imu_sim.ideal_imu(seg_motion[i], subj.sites[i], subj.misalign[i], sta)
        acc, gyro = imu_sim.jitter_samples(t, acc, gyro, cfg.sample_jitter_s, cfg.fs, jit_rng)
        noise = imu_sim.SensorNoise(cfg.acc_noise_std, cfg.gyro_noise_std, cfg.acc_bias_std * rng.standard_normal(3),
                                    cfg.gyro_bias_std * rng.standard_normal(3))
        acc, gyro = imu_sim.add_noise(acc, gyro, noise, rng)
        acc, gyro, k = imu_sim.saturate(acc, gyro, cfg.acc_range_g, cfg.gyro_range_dps)
        n_sat += k
        imu[:, 6 * i: 6 * i + 3] = acc
        imu[:, 6 * i + 3: 6 * i + 6] = gyro

    stream = GaitStream(t=t, imu=imu.astype(np.float32), torque=torque.astype(np.float32),
                        heel_strikes=steady.copy(), subject=subj.index, activity=activity, mass=float(subj.mass))
    stance_frac = float(np.mean((grf[:, 1] > 1e-9 * bw)[t >= steady[0]]))
    # walking condition as simulated (the target is only aimed at): speed = the hip's mean forward
    # velocity over the steady strides; the ramp's incline and the stair step from their rise
    i0, i1 = np.searchsorted(t, [steady[0], steady[-1]])
    prog, rise = hip_pos[i1] - hip_pos[i0]
    speed = float(prog / (t[i1] - t[i0]))
    incline = float(np.degrees(np.arctan(abs(rise) / prog))) if name.startswith("ramp") else 0.0
    step = float(abs(rise) / (2 * cfg.cycles_per_trial)) if name.startswith("stair") else 0.0
    truth = StreamTruth(
        joint_angle_deg=np.column_stack([a.v for a in right.angles]).astype(np.float32) / np.float32(deg),
        segment_angle=np.column_stack([tilt.v, phi]).astype(np.float32),
        grf=(grf / subj.mass).astype(np.float32), cop=cop_frac.astype(np.float32),
        hip_pos=hip_pos.astype(np.float32), walk_start=t_walk, misalign=subj.misalign.copy(),
        sites=subj.sites.copy(), height=subj.height, stance_fraction=stance_frac,
        torque_left=torque_left.astype(np.float32), grf_left=(grf_left / subj.mass).astype(np.float32),
        cop_left=wk.left.cop_frac.v.astype(np.float32),
        n_saturated=n_sat, condition=(speed, incline, step),
    )
    ja = gp.Jet(np.column_stack([a.v for a in right.angles]), np.column_stack([a.d for a in right.angles]),
                np.column_stack([a.dd for a in right.angles]))
    internals = TrialInternals(leg, motion, motion_left, hip_pos, hip_v, grf, grf_left, f_total, cop_foot, cop_left,
                               (tilt.v, tilt.d, tilt.dd), ja, g.support.v, tuple(seg_motion), coef, solve,
                               lab_motion, lab_motion_left, lab_grf, lab_grf_left)
    return stream, truth, steady, internals


# --------------------------------------------------------------------------- cycles and splits
def resample_cycles(t: np.ndarray, signals: np.ndarray, heel_strikes: np.ndarray, n: int = SEQ_LEN) -> np.ndarray:
    """(K−1, n, C): each heel-strike-to-heel-strike interval linearly resampled to n points."""
    hs = np.asarray(heel_strikes, dtype=np.float64)
    if hs.ndim != 1 or hs.size < 2 or not (np.diff(hs) > 0).all():
        raise DataError("need >= 2 strictly increasing heel strikes to cut cycles")
    if hs[0] < t[0] or hs[-1] > t[-1]:
        raise DataError(f"heel strikes [{hs[0]:.3f}, {hs[-1]:.3f}] s outside the stream [{t[0]:.3f}, {t[-1]:.3f}] s")
    frac = np.linspace(0.0, 1.0, n)
    tq = hs[:-1, None] + frac[None, :] * np.diff(hs)[:, None]  # (K-1, n)
    pos = (tq - t[0]) * (t.size - 1) / (t[-1] - t[0])
    i0 = np.clip(np.floor(pos).astype(np.int64), 0, t.size - 2)
    # exact fractional position from the actual time stamps (robust to rounding of the grid)
    wgt = (tq - t[i0]) / (t[i0 + 1] - t[i0])
    sig = signals.reshape(signals.shape[0], -1)
    out = sig[i0] * (1 - wgt[..., None]) + sig[i0 + 1] * wgt[..., None]
    return out.reshape(tq.shape + signals.shape[1:])


def split_subjects(n_subjects: int, seed: int) -> np.ndarray:
    """(n_subjects,) int8 split per subject (pdckd.data.split, the rule every source uses)."""
    return split_labels(n_subjects, seed)


def _float_split_counts(n: int) -> tuple[int, ...]:
    """The 7:2:1 counts of generator v3 before the split had one owner (2026-12-17): float remainders,
    so a tie (n = 8: 5.6/1.6/0.8) could go to val by rounding noise. Used by :meth:`SynthConfig.key`
    only: where it differs from pdckd.data.split, the arrays changed, so the key must."""
    exact = np.round(np.array((0.7, 0.2, 0.1)) * n, 9)
    counts = np.maximum(np.floor(exact).astype(int), 1)
    while counts.sum() < n:
        counts[np.argmax(exact - counts)] += 1
    while counts.sum() > n:
        counts[np.argmax(counts)] -= 1
    return tuple(int(c) for c in counts)


def _trial_job(job: tuple[SynthConfig, int, int]):
    cfg, s, a = job
    return simulate_trial(cfg, sample_subject(cfg, s), a)


def _default_workers(n_jobs: int) -> int:
    """Processes for a generation: each trial is independent and deterministic, so the arrays are
    the same for any count; two cores halve the per-trial consistency solves of a default set."""
    return 1 if n_jobs < 24 else max(1, min(2, os.cpu_count() or 1))


def generate(cfg: SynthConfig = SynthConfig(), progress: bool = True, workers: int | None = None) -> SyntheticData:
    """Generate the dataset of ``cfg`` (deterministic in ``cfg``; ``workers`` changes only the speed)."""
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    split = split_subjects(cfg.n_subjects, cfg.seed)
    acts = [ACTIVITIES.index(a) for a in cfg.activities]
    streams, truths = [], []
    xs, ys, durs, subj_ids, act_ids, masses, splits, cstream, cstart, cang, cgrf, conds = ([] for _ in range(12))
    jobs = [(cfg, s, a) for s in range(cfg.n_subjects) for a in acts]
    workers = _default_workers(len(jobs)) if workers is None else int(workers)
    bar = dict(total=len(jobs), desc="synthetic gait", unit="trial", disable=not progress, leave=False)
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers) as pool:
            results = list(tqdm(pool.imap(_trial_job, jobs, chunksize=2), **bar))
    else:
        results = [_trial_job(j) for j in tqdm(jobs, **bar)]
    for (_, s, a), (stream, truth, hs) in zip(jobs, results):
        k = len(hs) - 1
        xs.append(resample_cycles(stream.t, stream.imu, hs))
        ys.append(resample_cycles(stream.t, stream.torque, hs))
        cang.append(resample_cycles(stream.t, truth.joint_angle_deg, hs))
        cgrf.append(resample_cycles(stream.t, truth.grf, hs))
        durs.append(np.diff(hs))
        subj_ids.append(np.full(k, s))
        act_ids.append(np.full(k, a))
        masses.append(np.full(k, stream.mass))
        splits.append(np.full(k, split[s]))
        cstream.append(np.full(k, len(streams)))
        cstart.append(hs[:-1])
        conds.append(np.tile(np.asarray(truth.condition, np.float32), (k, 1)))  # (k, 3)
        streams.append(stream)
        truths.append(truth)
    cycles = GaitCycles(
        x=np.concatenate(xs).astype(np.float32), y=np.concatenate(ys).astype(np.float32),
        duration=np.concatenate(durs).astype(np.float32), subject=np.concatenate(subj_ids).astype(np.int32),
        activity=np.concatenate(act_ids).astype(np.int32), mass=np.concatenate(masses).astype(np.float32),
        split=np.concatenate(splits).astype(np.int8),
        **dict(zip(CONDITIONS, np.concatenate(conds).T)),
    )
    dt = time.perf_counter() - t0
    log.info("generated %d cycles, %d streams in %.2f s", len(cycles), len(streams), dt)
    return SyntheticData(cfg, cycles, streams, truths, np.concatenate(cstream).astype(np.int32),
                         np.concatenate(cstart), np.concatenate(cang).astype(np.float32),
                         np.concatenate(cgrf).astype(np.float32), dt)


# --------------------------------------------------------------------------- reference agreement
@dataclass(frozen=True)
class Reference:
    """One literature reference point of a mean curve (pdckd sign conventions)."""

    activity: str
    quantity: str  # "angle" (deg), "moment" (N·m/kg) or "grf" (body weights)
    joint: str  # hip / knee / ankle, or "vertical" for the GRF
    pct: float  # % of the gait cycle
    value: float
    kind: str  # "max" / "min" of the mean curve inside ``window``, or "value" at pct
    window: tuple[int, int]
    source: str


_W, _B = "Winter 1991", "Bovi et al. 2011"
REFERENCES = (
    Reference("level_walk", "moment", "hip", 2, 0.60, "max", (0, 10), _W),
    Reference("level_walk", "moment", "hip", 50, -0.40, "min", (40, 60), _W),
    Reference("level_walk", "moment", "knee", 2, -0.28, "min", (0, 6), _W),
    Reference("level_walk", "moment", "knee", 14, 0.62, "max", (8, 25), _W),
    Reference("level_walk", "moment", "ankle", 48, 1.63, "max", (35, 60), _W),
    Reference("level_walk", "angle", "hip", 0, 19.0, "value", (0, 0), _W),
    Reference("level_walk", "angle", "hip", 52, -11.0, "min", (40, 65), _W),
    Reference("level_walk", "angle", "hip", 88, 22.0, "max", (75, 100), _W),
    Reference("level_walk", "angle", "knee", 12, 21.0, "max", (0, 30), _W),
    Reference("level_walk", "angle", "knee", 72, 65.0, "max", (60, 85), _W),
    Reference("level_walk", "angle", "ankle", 44, 10.0, "max", (30, 55), _W),
    Reference("level_walk", "angle", "ankle", 66, -20.0, "min", (55, 80), _W),
    Reference("level_walk", "grf", "vertical", 14, 1.10, "max", (5, 22), _W),
    Reference("level_walk", "grf", "vertical", 30, 0.70, "min", (22, 40), _W),
    Reference("level_walk", "grf", "vertical", 48, 1.10, "max", (40, 60), _W),
    Reference("stair_ascent", "moment", "knee", 18, 1.16, "max", (5, 35), _B),
    Reference("stair_ascent", "moment", "ankle", 55, 1.10, "max", (40, 65), _B),
    Reference("stair_descent", "moment", "knee", 52, 1.17, "max", (35, 65), _B),
)


def pelvis_tracking(cfg: SynthConfig, activity: str, subjects: tuple[int, ...] = (0, 1, 2)) -> list[dict]:
    """How well a sacrum accelerometer follows the whole-body force, per subject (ideal sensors).

    In real walking a pelvis/sacrum accelerometer tracks GRF/M closely (the HAT is two thirds of the
    mass). With ideal sensors (``cfg.noiseless()``), over the steady strides: Pearson r between the
    sensor's vertical acceleration in the world frame (truth orientation) and F_total,y/M − g, and
    between |specific force| (frame-free, what the sensor reads) and |F_total|/M.
    """
    ideal = cfg.noiseless()
    out = []
    for s in subjects:
        stream, _, steady, it = simulate_trial_internals(ideal, sample_subject(ideal, s), ACTIVITIES.index(activity))
        sel = stream.t >= steady[0]
        f_sensor = stream.imu[:, :3].astype(np.float64)  # pelvis sensor = pelvis frame (no misalignment)
        f_world = imu_sim.matvec3(it.segments[0].rotation(), f_sensor)
        force = it.grf_total / stream.mass
        r_v = np.corrcoef(f_world[sel, 1] - GRAVITY, force[sel, 1] - GRAVITY)[0, 1]
        r_n = np.corrcoef(np.linalg.norm(f_sensor[sel], axis=1), np.linalg.norm(force[sel], axis=1))[0, 1]
        out.append({"activity": activity, "subject": s, "r_vertical": float(r_v), "r_norm": float(r_n)})
    return out


def mean_curve(data: SyntheticData, activity: str, quantity: str, joint: str) -> np.ndarray:
    """(101,) mean over all cycles of one activity."""
    sel = data.cycles.activity == ACTIVITIES.index(activity)
    if not sel.any():
        raise DataError(f"no cycles of {activity!r} in this dataset")
    if quantity == "moment":
        arr = data.cycles.y[sel, :, ("hip", "knee", "ankle").index(joint)]
    elif quantity == "angle":
        arr = data.cycle_angles[sel, :, ("hip", "knee", "ankle").index(joint)]
    elif quantity == "grf":
        arr = data.cycle_grf[sel, :, 1 if joint == "vertical" else 0] / GRAVITY
    else:
        raise DataError(f"unknown quantity {quantity!r}")
    return arr.astype(np.float64).mean(0)


def toe_off_pct(data: SyntheticData, activity: str) -> float:
    """Mean toe-off (% cycle): first point after 20 % where the vertical GRF is back to zero."""
    sel = data.cycles.activity == ACTIVITIES.index(activity)
    fz = data.cycle_grf[sel, :, 1]
    off = fz[:, 20:] <= 1e-6 * np.abs(fz).max()
    return float((np.argmax(off, axis=1) + 20).mean())


def measure_agreement(data: SyntheticData) -> list[dict]:
    """Every reference point against the dataset's mean curve (activities absent are skipped)."""
    out = []
    present = {ACTIVITIES[a] for a in np.unique(data.cycles.activity)}
    for ref in REFERENCES:
        if ref.activity not in present:
            continue
        c = mean_curve(data, ref.activity, ref.quantity, ref.joint)
        if ref.kind == "value":
            i = int(round(ref.pct))
        else:
            lo, hi = ref.window
            seg = c[lo:hi + 1]
            i = lo + int(np.argmax(seg) if ref.kind == "max" else np.argmin(seg))
        out.append({"activity": ref.activity, "quantity": ref.quantity, "joint": ref.joint, "kind": ref.kind,
                    "ref_value": ref.value, "ref_pct": ref.pct, "value": round(float(c[i]), 3), "pct": i,
                    "source": ref.source})
    return out


__all__ = ["SynthConfig", "SIZES", "SyntheticData", "StreamTruth", "Subject", "generate", "simulate_trial",
           "sample_subject", "resample_cycles", "split_subjects", "GENERATOR_VERSION", "CHANNELS", "SPLITS",
           "REFERENCES", "Reference", "measure_agreement", "mean_curve", "toe_off_pct", "pelvis_tracking",
           "consistency_solve"]
