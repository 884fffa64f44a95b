"""Trial conditions of the real datasets (speed, ramp incline, stair step height) and gait key points
adapted to them.

The templates of :mod:`pdckd.data.gait_patterns` describe one condition per activity
(:func:`reference_condition`). The real datasets record each activity over a range of conditions —
Camargo et al. (2021, J Biomech 119:110320): treadmill 0.5-1.85 m/s, overground level walking at
self-selected slow/normal/fast speeds, ramps of 5.2-18 deg, stairs of 102-178 mm step height. This
module samples such conditions (:func:`sample_condition`) and maps a condition to a key-point dict of
the ``_KEYPOINTS`` format (:func:`keypoints_for`), ready for ``gait_patterns.build_pattern``.

Every mapping is a smooth change of the template's key points, linear in the condition variable and
zero at the reference condition (so the reference returns the template key points bit for bit):

* speed (level, treadmill, ramps) — cadence from the walk-ratio invariance, stance fraction, hip
  range, knee loading-response and swing peaks, foot angles at heel strike / toe-off, vertical GRF
  peaks and valley, AP GRF; the slopes are approximate group trends (cited at each constant), chosen
  so that 0.5 and 1.85 m/s stay physiological;
* ramp incline — linear inter-/extrapolation between the level template (0 deg) and the ramp template
  (``RAMP_REF_INCLINE_DEG``), McIntosh et al. (2006) finding near-linear changes with grade;
* stair step height — hip/knee flexion excursions scaled with the stair inclination
  (Riener et al. 2002), inclination = atan(step height / ``STAIR_TREAD_M``).

Speed is an outcome in the generator (stride length from joint angles and leg length / stride time):
:func:`expected_stride_length` gives the stride length a condition implies, and the generator's
kinematics have to be tuned to reach it; this module sets only cadence, timing and shapes.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES

from . import gait_patterns as gp

log = logging.getLogger(__name__)

# ----------------------------------------------------------------------------- the datasets' grid
INCLINES_DEG = (5.2, 7.8, 9.2, 11.0, 12.4, 18.0)  #: Camargo et al. 2021 ramps
STAIR_HEIGHTS_M = (0.102, 0.127, 0.152, 0.178)  #: Camargo et al. 2021 stair step heights
TREADMILL_SPEEDS_MPS = (0.5, 1.85)  #: Camargo et al. 2021 treadmill belt-speed range (uniform here)
#: self-selected overground speeds of healthy young adults, m/s, group means. Camargo et al. (2021)
#: record slow/normal/fast but their exact means were not verified here: these are typical
#: literature values (normal ~1.2-1.4 m/s, e.g. Lelas et al. 2003, Fukuchi et al. 2018 PeerJ 6:e4640).
LEVEL_SPEEDS_MPS = {"slow": 0.85, "normal": 1.20, "fast": 1.55}
LEVEL_SPEED_CV = 0.08  # between-subject scatter of self-selected speed (SD ~0.1 m/s at 1.2 m/s)
REF_HEIGHT_M = 1.75
#: published stride-time constant T·sqrt(v)·sqrt(REF_HEIGHT_M / height) (s · (m/s)^0.5), the generator's own
#: invariant (walk ratio: T ∝ 1/sqrt(v); dynamic similarity: T ∝ sqrt(height)). Treadmill: 22 young adults
#: of Fukuchi, Fukuchi & Duarte (2018) PeerJ 6:e4640 at six belt speeds 0.49-1.42 m/s, from the authors'
#: per-subject table (github.com/BMClab/h2a_age_spt, data/h2a_allspeeds_43subs.csv: step length, cadence,
#: height): the mean per speed is 1.152-1.175, no trend with speed (so the walk ratio holds on a treadmill
#: to 1.4 m/s). The generator's treadmill is 1.055 and its level walk 1.096 (2026-12-21): stride times
#: 5-9 % below it, strides 7-11 % short for their speed, a known gap (docs/results/2026-12-21_physiological_v7.md).
PUBLISHED_STRIDE_CONSTANT_S = {"treadmill": 1.16}

# ----------------------------------------------------------------------------- reference conditions
#: speed the level/treadmill templates stand for: the speed the generator's kinematics reach with them
#: at their own cadence (stride 1.10 s; the mean subject's measured speed rounds to this value:
#: docs/results/2026-12-17_docstring_measurements.md#pdckddataconditions). The generator sets a
#: trial's stride time from its target speed and the stride length its kinematics make, so anchoring
#: here keeps the reference condition at the template's cadence. Known gap: that stride is shorter
#: than the walk ratio of Murakami & Otaka (2017) gives at 1.0 m/s, so cadence is high for the speed
#: (measured: docs/results/2026-12-17_generator_v3.md, "Conditions").
LEVEL_REF_SPEED_MPS = 1.0
RAMP_REF_INCLINE_DEG = 10.0  # McIntosh et al. 2006 / Lay et al. 2006 ramp templates
#: stair templates (Riener et al. 2002 middle staircase, ~30 deg): step 0.17 m on an assumed 0.29 m tread
STAIR_REF_HEIGHT_M = 0.17
STAIR_TREAD_M = 0.29
#: speed loss per degree of ramp (ascent, descent), fraction of level speed: people walk slower on
#: steeper ramps, more so uphill (Lay et al. 2006 J Biomech 39:1621; McIntosh et al. 2006) — approximate
RAMP_SPEED_LOSS_PER_DEG = {"ramp_ascent": 0.012, "ramp_descent": 0.006}

# ----------------------------------------------------------------------------- speed slopes (per m/s)
STANCE_SLOPE = -0.045  # toe-off fraction; stance shortens with speed (Hebenstreit et al. 2015, Fukuchi 2019)
STANCE_BOUNDS = (0.56, 0.70)
HIP_ROM_SLOPE = 12.0  # deg of sagittal hip range per m/s (Lelas et al. 2003 Fig./Table hip ROM trend)
KNEE_LR_SLOPE = 9.0  # deg of loading-response knee flexion per m/s (Lelas 2003; Fukuchi 2019 meta-analysis)
KNEE_SWING_SLOPE = 2.0  # deg of swing knee peak per m/s: near constant, slightly up (Lelas 2003)
FOOT_GAIN_SLOPE = 0.15  # relative growth of heel-strike / toe-off foot angles per m/s (longer steps)
#: BW per m/s of the *template* force's 1st peak, valley, 2nd peak (Nilsson & Thorstensson 1989; Keller et
#: al. 1996; Fukuchi 2019: peaks rise, mid-stance valley deepens, 2nd peak changes least). These are targets:
#: the force is Newton's for the corrected motion, and the motion of a faster, shorter stance adds a
#: second-peak rise of its own. v8: the 2nd peak's target slope -0.10 (v7: +0.10), so that the *output*
#: 2nd peak follows the published trend (envelope references 1.05 / 1.08 / 1.10 BW slow / normal / fast).
#: Measured on the default set, median 2nd peak from 0.6 to 1.7 m/s: treadmill 1.04 -> 1.17 BW, level
#: 1.06 -> 1.22 (v7: 1.01 -> 1.25 and 1.04 -> 1.31); per envelope bin within 0.76 SD of the reference
#: (v7: up to 1.75 SD). -0.15 tracks the trend closer but pushes one fast treadmill cycle's braking
#: peak to -0.452 BW, past the +-0.45 BW bound: docs/results/2026-12-21_physiological_v8.md
GRF_V_SLOPES = (0.25, -0.20, -0.10)
GRF_AP_SLOPE = 0.7  # relative growth of braking/propulsive peaks per m/s (Nilsson & Thorstensson 1989)
SPEED_MODEL_RANGE = (0.4, 2.0)  # m/s where the linear speed relations are used (bounded extrapolation)
#: relative hip/knee excursion change per degree of stair inclination (Riener et al. 2002 Gait Posture
#: 15:32: knee/hip flexion at contact and peak knee flexion grow with inclination, ~1 deg per deg)
#: (v5: the stair-ascent knee's stance minimum rose from 1 to 23 deg, so its excursion about the minimum
#: shrank from 62.6 to 40.6 deg at contact; 0.015 x 62.6 / 40.6 = 0.023 keeps ~1 deg per deg at contact)
STAIR_EXCURSION_SLOPE = {"stair_ascent": (0.015, 0.023), "stair_descent": (0.005, 0.015)}  # (hip, knee)


@dataclass(frozen=True)
class TrialCondition:
    """One trial's condition: walking speed (m/s; stairs: horizontal progression), ramp incline
    (deg, magnitude; the activity gives the direction) and stair step height (m). Validated on creation."""

    speed_mps: float
    incline_deg: float
    step_height_m: float

    def __post_init__(self):
        for name, lo, hi in (("speed_mps", 0.3, 2.5), ("incline_deg", 0.0, 20.0), ("step_height_m", 0.0, 0.25)):
            x = getattr(self, name)
            if not isinstance(x, (int, float, np.floating, np.integer)) or not math.isfinite(x):
                raise DataError(f"TrialCondition.{name} must be a finite number, got {x!r}")
            if not lo <= x <= hi:
                raise DataError(f"TrialCondition.{name} = {x} outside [{lo}, {hi}]")


def _check_activity(activity: str) -> None:
    if activity not in ACTIVITIES:
        raise DataError(f"unknown activity {activity!r}; expected one of {ACTIVITIES}")


def stair_inclination_deg(step_height_m: float) -> float:
    """Stair inclination for a step height on the assumed tread ``STAIR_TREAD_M``."""
    return math.degrees(math.atan2(step_height_m, STAIR_TREAD_M))


def _ramp_speed(activity: str, level_speed: float, incline: float) -> float:
    return level_speed * (1.0 - RAMP_SPEED_LOSS_PER_DEG[activity] * incline)


def reference_condition(activity: str) -> TrialCondition:
    """The condition the activity's template in ``gait_patterns._KEYPOINTS`` stands for."""
    _check_activity(activity)
    if activity in ("level_walk", "treadmill"):
        return TrialCondition(LEVEL_REF_SPEED_MPS, 0.0, 0.0)
    if activity.startswith("ramp"):
        return TrialCondition(_ramp_speed(activity, LEVEL_REF_SPEED_MPS, RAMP_REF_INCLINE_DEG), RAMP_REF_INCLINE_DEG, 0.0)
    stride_time = gp._KEYPOINTS[activity]["stride_time"]
    return TrialCondition(2 * STAIR_TREAD_M / stride_time, 0.0, STAIR_REF_HEIGHT_M)


def reference_for_incline(activity: str, incline_deg: float) -> TrialCondition:
    """A ramp at ``incline_deg`` at the speed the ramp's reference pace implies (no speed relation)."""
    if not activity.startswith("ramp"):
        raise DataError(f"reference_for_incline is for ramps, got {activity!r}")
    return TrialCondition(_ramp_speed(activity, LEVEL_REF_SPEED_MPS, incline_deg), float(incline_deg), 0.0)


def sample_condition(rng: np.random.Generator, activity: str, height_m: float) -> TrialCondition:
    """A random condition of the datasets' grid for one trial of a subject of ``height_m``.

    Treadmill: belt speed uniform in ``TREADMILL_SPEEDS_MPS``. Level walking: slow/normal/fast with
    equal chance, scaled by sqrt(height / 1.75 m) — dynamic similarity, equal Froude number v²/(g L)
    (Alexander 1989; Grieve & Gear 1966) — with lognormal subject scatter. Ramps: an incline of
    ``INCLINES_DEG`` and the normal speed slowed per degree. Stairs: a step height of ``STAIR_HEIGHTS_M``
    at the template cadence. Deterministic given ``rng``."""
    _check_activity(activity)
    if not (isinstance(height_m, (int, float, np.floating)) and math.isfinite(height_m) and 1.2 <= height_m <= 2.2):
        raise DataError(f"height_m must be a finite height in [1.2, 2.2] m, got {height_m!r}")
    if activity == "treadmill":
        return TrialCondition(float(rng.uniform(*TREADMILL_SPEEDS_MPS)), 0.0, 0.0)
    if activity.startswith("stair"):
        h = float(STAIR_HEIGHTS_M[rng.integers(len(STAIR_HEIGHTS_M))])
        return TrialCondition(reference_condition(activity).speed_mps, 0.0, h)
    pace = "normal" if activity.startswith("ramp") else ("slow", "normal", "fast")[rng.integers(3)]
    v = LEVEL_SPEEDS_MPS[pace] * math.sqrt(height_m / REF_HEIGHT_M) * math.exp(LEVEL_SPEED_CV * rng.standard_normal())
    if activity == "level_walk":
        return TrialCondition(float(np.clip(v, 0.5, 2.0)), 0.0, 0.0)
    inc = float(INCLINES_DEG[rng.integers(len(INCLINES_DEG))])
    return TrialCondition(float(np.clip(_ramp_speed(activity, v, inc), 0.4, 2.0)), inc, 0.0)


def expected_stride_length(speed_mps: float, stride_time_s: float) -> float:
    """Stride length (m) that a speed and stride time imply: speed × stride time. The generator's
    stride length comes from joint angles and leg length; its kinematics are to be tuned to this."""
    if not (math.isfinite(speed_mps) and math.isfinite(stride_time_s)) or speed_mps < 0 or stride_time_s <= 0:
        raise DataError(f"need speed >= 0 and stride time > 0, got {speed_mps!r}, {stride_time_s!r}")
    return speed_mps * stride_time_s


# ----------------------------------------------------------------------------- key-point helpers
Pts = tuple  # ((percent, value), ...)


def _phases(pts: Pts) -> np.ndarray:
    return np.array([q for q, _ in pts], dtype=np.float64)


def _values(pts: Pts) -> np.ndarray:
    return np.array([x for _, x in pts], dtype=np.float64)


def _bump(p: np.ndarray, centre: float, half: float) -> np.ndarray:
    """Raised cosine, 1 at ``centre``, 0 beyond ``half`` either side (phase in percent)."""
    u = np.clip(np.abs(p - centre) / half, 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * u))


def _add(pts: Pts, delta) -> Pts:
    """Key points plus a per-point delta (a Python float of 0.0 leaves a value bit-identical)."""
    return tuple((p, v + float(d)) for (p, v), d in zip(pts, delta))


def _argext(pts: Pts, lo: float, hi: float, sign: float = 1.0) -> float:
    """Phase of the largest (sign=+1) or smallest (sign=-1) key point with lo <= p <= hi."""
    return max((sign * v, p) for p, v in pts if lo <= p <= hi)[1]


def _warp(pts: Pts, old: float, new: float) -> Pts:
    """Move toe-off from ``old`` to ``new`` percent of the cycle, piecewise linearly (stance, swing)."""
    if new == old:
        return pts
    return tuple((p * new / old if p <= old else new + (p - old) * (100 - new) / (100 - old), v) for p, v in pts)


def _speed_keypoints(k: dict, v_ref: float, v: float) -> dict:
    """Key points ``k`` of reference speed ``v_ref`` moved to speed ``v`` (m/s)."""
    k, dv = dict(k), v - v_ref
    # cadence: the walk ratio (step length / step rate) is invariant over speed (Sekiya & Nagasaki 1998
    # Gait Posture 7:225; Murakami & Otaka 2017 J Phys Ther Sci 29:722, who find it breaks below
    # ~1.0 m/s), so step rate ∝ sqrt(speed) and stride time ∝ 1/sqrt(speed)
    k["stride_time"] = k["stride_time"] * math.sqrt(v_ref / v)
    stance = float(np.clip(k["stance"] + STANCE_SLOPE * dv, *STANCE_BOUNDS))
    # hip: excursion about its mean grows by HIP_ROM_SLOPE deg per m/s (mean posture kept)
    hv = _values(k["hip"])
    mid = 0.5 * (hv.max() + hv.min())
    k["hip"] = _add(k["hip"], (hv - mid) * (HIP_ROM_SLOPE * dv / (hv.max() - hv.min())))
    # knee: loading-response peak (first 40 %) and swing peak raised by bumps centred on them
    kp = _phases(k["knee"])
    c_lr, c_sw = _argext(k["knee"], 0, 40), _argext(k["knee"], 55, 95)
    k["knee"] = _add(k["knee"], dv * (KNEE_LR_SLOPE * _bump(kp, c_lr, 12.0) + KNEE_SWING_SLOPE * _bump(kp, c_sw, 20.0)))
    # foot: heel-strike and push-off angles grow with step length (flat stance stays flat)
    k["foot"] = tuple((q, x * (1.0 + FOOT_GAIN_SLOPE * dv)) for q, x in k["foot"])
    # vertical GRF: bumps on the first peak, valley, second peak (percent of stance)
    g = k["grf_v"]
    s1, s2 = _argext(g, 0, 50), _argext(g, 50, 100)
    sv = _argext(g, s1, s2, -1.0)
    gp_ = _phases(g)
    a1, av, a2 = GRF_V_SLOPES
    k["grf_v"] = _add(g, dv * (a1 * _bump(gp_, s1, 15.0) + av * _bump(gp_, sv, 20.0) + a2 * _bump(gp_, s2, 15.0)))
    k["grf_ap"] = tuple((q, x * (1.0 + GRF_AP_SLOPE * dv)) for q, x in k["grf_ap"])
    for key in ("hip", "knee", "foot", "ankle_swing"):
        k[key] = _warp(k[key], k["stance"] * 100, stance * 100)
    k["stance"] = stance
    return k


def _level_at(key: str, pct: np.ndarray) -> list[float]:
    """The level-walk template's ``key`` at the given phases: the fitted periodic curves for the
    joints (cycle %), PCHIP through the key points for foot (cycle %, held after its last point),
    GRF and CoP (stance %)."""
    lev = gp.pattern("level_walk")
    if key in ("hip", "knee", "ankle_swing"):
        series = {"hip": lev.hip, "knee": lev.knee, "ankle_swing": lev.ankle}[key]
        return [float(x) for x in series(pct)]
    pts = gp._KEYPOINTS["level_walk"][key]
    f = PchipInterpolator(_phases(pts), _values(pts))
    return [float(x) for x in f(np.minimum(pct, pts[-1][0]))]


def _ramp_keypoints(activity: str, incline: float) -> dict:
    """Ramp key points at ``incline`` deg: w = incline / 10 deg, (1 − w)·level + w·ramp on the ramp
    template's phases (linear in grade, McIntosh et al. 2006). The incline enters the stance foot angle
    directly: interpolating the foot angle relative to the ramp surface and adding ±incline gives the
    same numbers, since the level foot lies flat at 0 and the ramp's at ~±10 deg. Exact at w = 1."""
    ramp, level = gp._KEYPOINTS[activity], gp._KEYPOINTS["level_walk"]
    w = incline / RAMP_REF_INCLINE_DEG
    k = {key: tuple((q, (1.0 - w) * lv + w * x) for (q, x), lv in zip(ramp[key], _level_at(key, _phases(ramp[key]))))
         for key in ("hip", "knee", "ankle_swing", "foot", "grf_v", "grf_ap", "cop")}
    for key in ("grf_v", "grf_ap"):  # stance series must start and end exactly at 0
        k[key] = ((0, 0.0),) + k[key][1:-1] + ((100, 0.0),) if w != 1.0 else ramp[key]
    for key in ("stride_time", "stance", "pelvis_tilt", "pelvis_tilt_mean", "pelvis_obliquity", "pelvis_rotation"):
        k[key] = (1.0 - w) * level[key] + w * ramp[key]
    return k


def _stair_keypoints(activity: str, step_height: float) -> dict:
    """Stair key points: hip and knee excursions about their minimum scaled by
    1 + slope·(inclination − reference inclination) (Riener et al. 2002: flexion at contact and peak
    knee flexion grow with stair inclination). Cadence, GRF and foot kept (not modelled)."""
    k = dict(gp._KEYPOINTS[activity])
    d_incl = stair_inclination_deg(step_height) - stair_inclination_deg(STAIR_REF_HEIGHT_M)
    for key, slope in zip(("hip", "knee"), STAIR_EXCURSION_SLOPE[activity]):
        lo = min(x for _, x in k[key])
        k[key] = tuple((q, x + (x - lo) * slope * d_incl) for q, x in k[key])
    return k


def keypoints_for(activity: str, cond: TrialCondition) -> dict:
    """Key points (``gait_patterns._KEYPOINTS`` format) of ``activity`` under ``cond``.

    Level walking / treadmill: the speed relations around the template's reference speed. Ramps: the
    incline interpolation, then the speed relations around the ramp's reference speed. Stairs: the
    step-height relation (speed follows from cadence and tread). The reference condition returns
    values equal to the template's. DataError if the condition does not fit the activity."""
    _check_activity(activity)
    if not isinstance(cond, TrialCondition):
        raise DataError(f"cond must be a TrialCondition, got {type(cond).__name__}")
    ref = reference_condition(activity)
    if activity.startswith("stair"):
        if cond.step_height_m <= 0 or cond.incline_deg != 0:
            raise DataError(f"{activity} needs step_height_m > 0 and incline_deg = 0, got {cond}")
        return _stair_keypoints(activity, cond.step_height_m)
    if cond.step_height_m != 0:
        raise DataError(f"{activity} has no stair step: step_height_m must be 0, got {cond.step_height_m}")
    if not SPEED_MODEL_RANGE[0] <= cond.speed_mps <= SPEED_MODEL_RANGE[1]:
        raise DataError(f"speed {cond.speed_mps} m/s outside the modelled range {SPEED_MODEL_RANGE}")
    if activity.startswith("ramp"):
        if cond.incline_deg <= 0:
            raise DataError(f"{activity} needs incline_deg > 0, got {cond.incline_deg}")
        base = _ramp_keypoints(activity, cond.incline_deg)
        ref = TrialCondition(_ramp_speed(activity, LEVEL_REF_SPEED_MPS, cond.incline_deg), cond.incline_deg, 0.0)
    elif cond.incline_deg != 0:
        raise DataError(f"{activity} is on level ground: incline_deg must be 0, got {cond.incline_deg}")
    else:
        base = gp._KEYPOINTS[activity]
    if cond.speed_mps == ref.speed_mps:
        return dict(base)
    return _speed_keypoints(base, ref.speed_mps, cond.speed_mps)
