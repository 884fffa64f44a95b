"""Know when not to answer: sensor mix-ups and implausible torques, per gait cycle (numpy only).

The model answers every input with a torque. An exoskeleton controller needs to know when that
answer is garbage because the *input* is not what the model was trained on: two IMUs swapped, one
strapped on upside down or the left-leg way, a time-reversed buffer, a gain or bias fault, a stuck
channel, a dead sensor, the wrong units, or motion that is not gait at all. The per-channel OOD
score (pdckd.runtime.plausibility) misses all of these: each channel stays inside its own
training range. What changes are the *relations* between channels, which physics fixes:

Physics checks (fixed thresholds, no learning; each names its reason):

* ``units``: a segment's cycle-mean |acc| outside [0.5, 2] g (a still or walking IMU averages
  about 1 g: gravity plus accelerations that average to ~0 over a periodic cycle), or any |gyro|
  above 25 rad/s (1430 deg/s: no segment of walking turns that fast; deg/s read as rad/s does).
* ``gravity``: the cycle-mean specific force of each segment must point within 60 degrees of the
  segment's +y axis (thigh and shank: towards the proximal joint; foot: dorsal; pelvis: up). In
  walking the segments tilt by at most ~45 degrees on average; an IMU turned 180 degrees about z
  reads gravity along -y.
* ``no_gait``: the shank's sagittal rate varies by less than 0.5 rad/s (sd over the cycle):
  standing, sitting, a sensor lying on a table. Walking's is 2-4 rad/s.
* ``chain``: the kinematic chain thigh -> shank -> foot. Each segment's sagittal angle is its
  accelerometer tilt averaged over the cycle (gravity dominates the mean) plus its integrated
  sagittal rate; joint angles are differences (knee = thigh - shank, flexion +; ankle = foot -
  shank, dorsiflexion +). A knee must stay within -45..150 degrees and flex beyond 30 degrees
  at least once in a gait cycle (swing); an ankle must stay within -80..60 degrees. A thigh/shank
  swap turns the swing flexion into hyperextension; a sensor turned 180 degrees puts a joint near
  180 degrees.
* ``periodic``: a gait cycle starts and ends in the same posture, so each leg segment's sagittal
  rate integrates to about zero over the cycle; more than 30 degrees is a gyro bias, a stuck or
  dead gyro, or not a cycle.

Learned (fitted at export on training cycles, :mod:`pdckd.export.detector`):

* ``score``: Mahalanobis distance of a per-cycle feature vector (gravity direction per segment,
  sagittal-rate statistics, joint-angle excursions along the cycle, gyro/acc consistency and
  chain correlations; :func:`features`) to the training cycles (shrunk covariance), thresholded at
  the quantile of clean *validation* cycles that makes the whole detector's false-alarm rate 1 %.
* ``torque_envelope``: each joint's predicted torque against the per-phase envelope of the
  training labels (min/max within +-3 phase points), widened by a stated margin (10 % of the
  joint's whole training range + 0.1 N*m/kg).

The detector lives in the exported directory (``fault_detector.json``, listed in ``manifest.json``
under ``"detector"`` with its sha256 like the models). An export without one (older exports) gives
status ``unchecked``, never an error; a listed file that is missing or whose hash differs is a
``ModelLoadError`` (tampering is not the same as absence).

Input frames: the model's (after calibration): x anterior, y along the segment to its proximal
joint, z to the right = sagittal axis (docs/contracts.md). Run it on calibrated samples.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, field
from itertools import permutations
from pathlib import Path

import numpy as np

from .calibration import CalibrationError
from .errors import InvalidInputError, ModelLoadError

log = logging.getLogger(__name__)

GRAVITY = 9.80665
FORMAT, VERSION = "pdckd-fault-detector", 1
DETECTOR_FILE = "fault_detector.json"
SEGMENTS = ("pelvis", "thigh", "shank", "foot")
LEG = (1, 2, 3)  # thigh, shank, foot: indices into SEGMENTS
#: pdckd's channel order (pdckd.schema.CHANNELS, repeated: the runtime imports only the base layer)
CHANNELS = tuple(f"{s}_{k}_{a}" for s in SEGMENTS for k in ("acc", "gyro") for a in "xyz")
_ACC = np.array([CHANNELS.index(f"{s}_acc_{a}") for s in SEGMENTS for a in "xyz"])  # (12,)
_GYR = np.array([CHANNELS.index(f"{s}_gyro_{a}") for s in SEGMENTS for a in "xyz"])  # (12,)

NOMINAL_CYCLE_S = 1.1  #: duration assumed when integrating rates of a cycle whose duration is not given
ANGLE_POINTS = np.arange(10, 101, 10)  #: phase samples (of 101) at which joint-angle excursions enter the score

#: the physics thresholds (module docstring says why each value)
PHYSICS = {"acc_mean_g": (0.5, 2.0), "gyro_max_rad_s": 25.0, "gravity_cos_min": 0.5, "shank_rate_sd_min": 0.5,
           "knee_deg": (-45.0, 150.0), "knee_flexion_min_deg": 30.0, "ankle_deg": (-80.0, 60.0),
           "periodic_max_deg": 30.0}
#: torque envelope margin: fraction of the joint's whole training range, plus an absolute floor
ENVELOPE_MARGIN = {"fraction_of_range": 0.10, "absolute_n_m_kg": 0.1, "phase_window": 3}
STATUS_LABELS = ("ok", "suspect", "unchecked")
POLICIES = ("flag", "withhold")


class SegmentSwapError(CalibrationError):
    """Calibration refused: the walking window looks like two leg IMUs swapped (``segments``), which
    no sensor-to-segment rotation can undo. Re-strap the sensors (or fix the channel map)."""

    def __init__(self, message: str, segments: tuple[str, str]):
        super().__init__(message)
        self.segments = segments


@dataclass(frozen=True)
class CycleStatus:
    """Whether a cycle's torque may be trusted: ``label`` ok / suspect / unchecked (no detector in
    the export), ``reasons`` names every check that fired (empty when ok), ``score`` the learned
    Mahalanobis score (nan when unchecked) against ``threshold``; ``withheld`` when the policy
    replaced the torque with NaN."""

    label: str = "unchecked"
    reasons: tuple[str, ...] = ()
    score: float = float("nan")
    threshold: float = float("nan")
    withheld: bool = False

    @property
    def ok(self) -> bool:
        return self.label == "ok"

    @property
    def suspect(self) -> bool:
        return self.label == "suspect"

    def __str__(self) -> str:
        return self.label + (f" ({', '.join(self.reasons)})" if self.reasons else "") + (" [withheld]" if self.withheld else "")


UNCHECKED = CycleStatus()


def check_policy(policy: str) -> str:
    if policy not in POLICIES:
        raise InvalidInputError(f"policy={policy!r}; expected one of {POLICIES} ('flag': return the torque with the "
                                "status, 'withhold': a suspect cycle's torque becomes NaN)")
    return policy


# ---- features -------------------------------------------------------------------------------------
def _corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation along axis 1 of (B, T, K) arrays -> (B, K); 0 where one side is constant."""
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    return np.where(den > 1e-12, (a * b).sum(axis=1) / np.maximum(den, 1e-12), 0.0)


@dataclass
class Quantities:
    """Physics quantities of a batch of cycles (each (B,) or (B, K)), and the learned score's features."""

    acc_mean_g: np.ndarray  # (B, 4) |cycle-mean acc| per segment, g
    gravity_cos: np.ndarray  # (B, 4) cos(angle between cycle-mean acc and the segment's +y)
    gyro_max: np.ndarray  # (B,) largest |gyro| component, rad/s
    shank_rate_sd: np.ndarray  # (B,) sd of the shank's sagittal rate, rad/s
    knee_range_deg: np.ndarray  # (B, 2) min, max of the knee angle (flexion +), deg
    ankle_range_deg: np.ndarray  # (B, 2) min, max of the ankle angle (dorsiflexion +), deg
    periodic_deg: np.ndarray  # (B,) largest |net sagittal rotation| over the cycle of a leg segment, deg
    feats: np.ndarray  # (B, D) float64, the learned score's features
    rot_inv: np.ndarray  # (B, 3, 3) rotation-invariant stats of thigh/shank/foot (calibration swap check)


def rotation_invariant(acc: np.ndarray, gyr: np.ndarray) -> np.ndarray:
    """(B, T, S, 3) acc and gyro -> (B, S, 3): rms |gyro|, 95th-percentile |gyro|, sd of |acc| per
    segment. Independent of how each sensor is rotated on its segment, so they compare a raw,
    uncalibrated stream with the training cycles segment by segment (the swap check)."""
    wn = np.sqrt((gyr * gyr).sum(axis=-1))  # (B, T, S)
    an = np.sqrt((acc * acc).sum(axis=-1))
    return np.stack([np.sqrt((wn * wn).mean(axis=1)), np.quantile(wn, 0.95, axis=1), an.std(axis=1)], axis=-1)


def quantities(x: np.ndarray, duration=None) -> Quantities:
    """x (B, T, 24) in the model's channel order and frames (after calibration); ``duration`` (B,) s
    or None (then NOMINAL_CYCLE_S). Cost: ~40 vectorised numpy operations per batch."""
    x = np.asarray(x, np.float64)
    B, T, _ = x.shape
    acc = x[:, :, _ACC].reshape(B, T, 4, 3)  # (B, T, S, 3) m/s^2
    gyr = x[:, :, _GYR].reshape(B, T, 4, 3)  # (B, T, S, 3) rad/s
    dur = np.full(B, NOMINAL_CYCLE_S) if duration is None else np.broadcast_to(np.asarray(duration, np.float64), (B,))
    dt = (dur / (T - 1))[:, None, None]  # (B, 1, 1) s
    m = acc.mean(axis=1) / GRAVITY  # (B, S, 3) g
    mn = np.sqrt((m * m).sum(axis=-1))  # (B, S)
    gcos = m[..., 1] / np.maximum(mn, 1e-9)
    wz = gyr[..., 2]  # (B, T, S) sagittal rates
    # trapezoid integral from heel strike: theta[:, 0] = 0
    th = np.concatenate([np.zeros((B, 1, 4)), np.cumsum(0.5 * (wz[:, 1:] + wz[:, :-1]), axis=1)], axis=1) * dt
    rel = np.stack([th[..., 1] - th[..., 0], th[..., 1] - th[..., 2], th[..., 3] - th[..., 2]], axis=-1)  # hip/knee/ankle
    deg = np.degrees(rel)  # (B, T, 3) excursions from heel strike
    # absolute sagittal angles: cycle-mean accelerometer tilt + integrated rate about its own mean
    ab = np.arctan2(m[..., 0], m[..., 1])[:, None, :] + th - th.mean(axis=1, keepdims=True)  # (B, T, S) rad
    knee = np.degrees(ab[..., 1] - ab[..., 2])  # (B, T)
    ankle = np.degrees(ab[..., 3] - ab[..., 2])
    tilt = np.arctan2(acc[..., 0], acc[..., 1])  # (B, T, S) accelerometer tilt about z
    tcorr = _corr(tilt[..., 1:], th[..., 1:])  # (B, 3) thigh, shank, foot
    ccorr = _corr(wz[..., [1, 2, 1]], wz[..., [2, 3, 3]])  # (B, 3) thigh-shank, shank-foot, thigh-foot
    zs = np.stack([wz.mean(axis=1), wz.std(axis=1), wz.max(axis=1), wz.min(axis=1)], axis=-1)  # (B, S, 4)
    asd = acc.std(axis=1)  # (B, S, 3)
    ri = rotation_invariant(acc[:, :, 1:], gyr[:, :, 1:])  # (B, 3, 3)
    feats = np.concatenate([m.reshape(B, -1), zs.reshape(B, -1), asd.reshape(B, -1) / GRAVITY,
                            deg[:, ANGLE_POINTS - 1 if T == 101 else np.linspace(0, T - 1, 11)[1:].astype(int)].reshape(B, -1) / 30.0,
                            tcorr, ccorr, np.degrees(th[:, -1, 1:]) / 30.0], axis=1)
    return Quantities(acc_mean_g=mn, gravity_cos=gcos, gyro_max=np.abs(gyr).max(axis=(1, 2, 3)),
                      shank_rate_sd=wz[..., 2].std(axis=1),
                      knee_range_deg=np.stack([knee.min(axis=1), knee.max(axis=1)], axis=1),
                      ankle_range_deg=np.stack([ankle.min(axis=1), ankle.max(axis=1)], axis=1),
                      periodic_deg=np.abs(np.degrees(th[:, -1, 1:])).max(axis=1),
                      feats=feats, rot_inv=ri)


def physics_reasons(q: Quantities, limits: dict = PHYSICS) -> list[list[str]]:
    """The physics checks that fire for each cycle of ``q`` (module docstring)."""
    lo, hi = limits["acc_mean_g"]
    fired = {
        "units": ((q.acc_mean_g < lo) | (q.acc_mean_g > hi)).any(axis=1) | (q.gyro_max > limits["gyro_max_rad_s"]),
        "gravity": (q.gravity_cos < limits["gravity_cos_min"]).any(axis=1),
        "no_gait": q.shank_rate_sd < limits["shank_rate_sd_min"],
        "chain": (q.knee_range_deg[:, 0] < limits["knee_deg"][0]) | (q.knee_range_deg[:, 1] > limits["knee_deg"][1])
                 | (q.knee_range_deg[:, 1] < limits["knee_flexion_min_deg"])
                 | (q.ankle_range_deg[:, 0] < limits["ankle_deg"][0]) | (q.ankle_range_deg[:, 1] > limits["ankle_deg"][1]),
        "periodic": q.periodic_deg > limits["periodic_max_deg"],
    }
    B = q.feats.shape[0]
    return [[k for k, v in fired.items() if v[b]] for b in range(B)]


# ---- the fitted detector ------------------------------------------------------------------------------
@dataclass(frozen=True)
class FaultDetector:
    """The fitted detector of one export (``fault_detector.json``): feature mean and whitening
    matrix of the training cycles, the score threshold, the torque envelope and the rotation-
    invariant per-segment statistics (for :func:`calibration_swap`)."""

    mean: np.ndarray  # (D,)
    whiten: np.ndarray  # (D, D): d = |(f - mean) @ whiten| is the Mahalanobis distance
    threshold: float  # score above it: suspect
    env_lo: np.ndarray  # (T, J) N*m/kg, margin included
    env_hi: np.ndarray  # (T, J)
    seg_mean: np.ndarray  # (3, 3) thigh/shank/foot x rotation-invariant stats
    seg_sd: np.ndarray  # (3, 3)
    physics: dict = field(default_factory=lambda: dict(PHYSICS))
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    # ---- file -------------------------------------------------------------------------------------
    def to_dict(self, **info) -> dict:
        return {"format": FORMAT, "version": VERSION, "physics": self.physics,
                "score": {"definition": "Mahalanobis distance of quantities().feats to the training cycles (shrunk "
                                        "covariance); suspect above threshold",
                          "mean": self.mean.tolist(), "whiten": self.whiten.tolist(), "threshold": self.threshold},
                "torque_envelope": {"margin": ENVELOPE_MARGIN, "lo": self.env_lo.tolist(), "hi": self.env_hi.tolist()},
                "segments": {"names": ["thigh", "shank", "foot"], "stats": ["rms_gyro_norm", "p95_gyro_norm", "sd_acc_norm"],
                             "mean": self.seg_mean.tolist(), "sd": self.seg_sd.tolist()},
                **info}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "FaultDetector":
        try:
            if d.get("format") != FORMAT or d.get("version") != VERSION:
                raise ValueError(f"format {d.get('format')!r} version {d.get('version')!r}, expected {FORMAT!r} {VERSION}")
            s, e, g = d["score"], d["torque_envelope"], d["segments"]
            det = cls(mean=np.asarray(s["mean"], np.float64), whiten=np.asarray(s["whiten"], np.float64),
                      threshold=float(s["threshold"]), env_lo=np.asarray(e["lo"], np.float32),
                      env_hi=np.asarray(e["hi"], np.float32), seg_mean=np.asarray(g["mean"], np.float64),
                      seg_sd=np.asarray(g["sd"], np.float64), physics={**PHYSICS, **d.get("physics", {})}, raw=d)
            D = det.mean.shape[0]
            if det.whiten.shape != (D, D) or det.env_lo.shape != det.env_hi.shape or det.seg_mean.shape != (3, 3) \
                    or not all(np.isfinite(a).all() for a in (det.mean, det.whiten, det.env_lo, det.env_hi)):
                raise ValueError("inconsistent or non-finite arrays")
        except (TypeError, KeyError, ValueError) as err:
            raise ModelLoadError(f"{where}: not a valid {FORMAT} v{VERSION} file ({err})") from None
        return det

    # ---- checks -----------------------------------------------------------------------------------
    def scores(self, feats: np.ndarray) -> np.ndarray:
        """(B, D) -> (B,) Mahalanobis distance."""
        z = (feats - self.mean) @ self.whiten
        return np.sqrt((z * z).sum(axis=1))

    def envelope_joints(self, torque: np.ndarray, joints) -> list[list[str]]:
        """torque (B, T, J) N*m/kg -> per cycle the joints outside their per-phase envelope."""
        out = (torque < self.env_lo) | (torque > self.env_hi)  # (B, T, J)
        bad = out.any(axis=1)  # (B, J)
        return [[f"torque_envelope:{joints[j]}" for j in np.flatnonzero(bad[b])] for b in range(bad.shape[0])]

    def check(self, x: np.ndarray, torque: np.ndarray | None = None, joints=("hip", "knee", "ankle"),
              duration=None) -> list[CycleStatus]:
        """Status of each cycle: x (B, T, 24) model-frame input, torque (B, T, J) N*m/kg the model's
        output for it (None: input checks only)."""
        q = quantities(x, duration)
        reasons = physics_reasons(q, self.physics)
        sc = self.scores(q.feats)
        env = self.envelope_joints(torque, joints) if torque is not None else [[] for _ in reasons]
        out = []
        for b, r in enumerate(reasons):
            r = r + (["score"] if sc[b] > self.threshold else []) + env[b]
            out.append(CycleStatus("suspect" if r else "ok", tuple(r), float(sc[b]), self.threshold))
        return out


def apply_policy(torque: np.ndarray, status: list[CycleStatus], policy: str) -> tuple[np.ndarray, list[CycleStatus]]:
    """``withhold``: a suspect cycle's torque rows become NaN (never a number a controller could act
    on) and its status says so; ``flag``: unchanged. torque (B, T, J)."""
    if policy == "flag" or not any(s.suspect for s in status):
        return torque, status
    torque = torque.copy()
    new = []
    for b, s in enumerate(status):
        if s.suspect:
            torque[b] = np.nan
            s = CycleStatus(s.label, s.reasons, s.score, s.threshold, withheld=True)
        new.append(s)
    return torque, new


def load_detector(manifest) -> FaultDetector | None:
    """The export's detector, verified against the manifest's sha256; None when the manifest lists
    none (an export from before issue 26: statuses are ``unchecked``)."""
    entry = manifest.raw.get("detector")
    where = manifest.directory / "manifest.json"
    if entry is None:
        log.info("%s lists no fault detector: cycle status will be 'unchecked' (re-export, or add one with "
                 "`python -m pdckd.export.detector %s`)", where, manifest.directory)
        return None
    if not isinstance(entry, dict) or not isinstance(entry.get("file"), str) or not isinstance(entry.get("sha256"), str) \
            or Path(entry["file"]).name != entry["file"]:
        raise ModelLoadError(f"{where}: 'detector' must be {{'file': plain name, 'sha256': ...}}, got {entry!r}")
    path = manifest.directory / entry["file"]
    if not path.is_file():
        raise ModelLoadError(f"{path}: fault detector file not found (listed in {where}); restore it or re-export")
    data = path.read_bytes()
    got = hashlib.sha256(data).hexdigest()
    if got != entry["sha256"].strip().lower():
        raise ModelLoadError(f"{path}: sha256 mismatch: file has {got}, manifest expects {entry['sha256']} "
                             "(file modified, truncated or from another export)")
    try:
        d = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelLoadError(f"{path}: not valid JSON: {e}") from None
    return FaultDetector.from_dict(d, str(path))


# ---- calibration: a swap is not a rotation ----------------------------------------------------------
def calibration_swap(det: FaultDetector, walking: np.ndarray, margin: float = 9.0) -> tuple[tuple[str, str], float] | None:
    """Does the walking window (n, 24) raw sensor readings (any mounting rotation) look like two leg
    IMUs swapped? Compares the rotation-invariant per-segment statistics (:func:`rotation_invariant`)
    with the training cycles' under every assignment of the three leg sensors to thigh/shank/foot.
    Returns ((segment a, segment b), cost gain) for the best non-identity assignment when it beats
    the identity by more than ``margin`` (sum of squared z-scores; 9 = a 3-sd difference), else None.
    A rotation cannot undo a swap, so calibrating on it would hide the fault."""
    w = np.asarray(walking, np.float64)
    acc = w[None, :, _ACC].reshape(1, -1, 4, 3)[:, :, 1:]
    gyr = w[None, :, _GYR].reshape(1, -1, 4, 3)[:, :, 1:]
    st = rotation_invariant(acc, gyr)[0]  # (3, 3)

    def cost(p):
        return float((((st[list(p)] - det.seg_mean) / det.seg_sd) ** 2).sum())

    base = cost((0, 1, 2))
    best = min((p for p in permutations(range(3)) if p != (0, 1, 2)), key=cost)
    gain = base - cost(best)
    if gain <= margin:
        return None
    names = ("thigh", "shank", "foot")
    moved = [i for i in range(3) if best[i] != i]
    return (names[moved[0]], names[moved[-1]]), gain


def sample_status(t: np.ndarray, cycles: list[tuple[float, CycleStatus]], prev: CycleStatus) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample status: each sample at time t (m,) s carries the status of the last cycle that
    ended (heel strike) at or before it: ``cycles`` (end, status) of this push in order, ``prev``
    the status of the cycle before them. A per-sample torque is computed before its own cycle is
    complete, so the latest completed cycle is the evidence there is. Returns labels (m,) str and
    hold (m,) bool (suspect: withheld under the ``withhold`` policy)."""
    ends = np.array([e for e, _ in cycles], np.float64)
    sts = [prev, *(s for _, s in cycles)]
    idx = np.searchsorted(ends, np.asarray(t, np.float64), side="right")  # (m,) cycles ended by each sample
    return np.array([s.label for s in sts])[idx], np.array([s.suspect for s in sts])[idx]
