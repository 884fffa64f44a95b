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

Calibration (:func:`calibration_swap`): a rotation cannot undo two swapped IMUs, so before
``StreamingEstimator.calibrate`` fits one it calibrates the walking window as given and with each
pair of leg IMUs exchanged, cuts cycles and checks them; a swap that turns mostly-suspect cycles
into mostly-ok ones is reported (``SegmentSwapError``) instead of calibrated away.

Cost: ~45 numpy calls per batch of cycles (measured by ``pdckd-bench faults``: 30 % of the
model's time at one cycle per call on the 2-core bench machine, 13 % at 32;
docs/results/2026-12-20_faults.md).

Input frames: the model's (after calibration): x anterior, y along the segment to its proximal
joint, z to the right = sagittal axis (docs/contracts.md). Run it on calibrated samples.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .calibration import CalibrationError
from .errors import InvalidInputError, ModelLoadError
from .manifest import MANIFEST_NAME

log = logging.getLogger(__name__)

GRAVITY = 9.80665
FORMAT, VERSION = "pdckd-fault-detector", 1
DETECTOR_FILE = "fault_detector.json"
SEGMENTS = ("pelvis", "thigh", "shank", "foot")
#: pdckd's channel order (pdckd.schema.CHANNELS, repeated: the runtime imports only the base layer)
CHANNELS = tuple(f"{s}_{k}_{a}" for s in SEGMENTS for k in ("acc", "gyro") for a in "xyz")

NOMINAL_CYCLE_S = 1.1  #: duration assumed when integrating rates of a cycle whose duration is not given
SEQ_LEN = 101  #: samples per cycle (pdckd.schema.SEQ_LEN)
ANGLE_POINTS = np.arange(10, 101, 10)  #: phase samples (of 101) at which joint-angle excursions enter the score

#: the physics thresholds (module docstring says why each value)
PHYSICS = {"acc_mean_g": (0.5, 2.0), "gyro_max_rad_s": 25.0, "gravity_cos_min": 0.5, "shank_rate_sd_min": 0.5,
           "knee_deg": (-45.0, 150.0), "knee_flexion_min_deg": 30.0, "ankle_deg": (-80.0, 60.0),
           "periodic_max_deg": 30.0}
#: torque envelope margin: fraction of the joint's whole training range, plus an absolute floor
ENVELOPE_MARGIN = {"fraction_of_range": 0.10, "absolute_n_m_kg": 0.1, "phase_window": 3}
PHYSICS_CHECKS = ("units", "gravity", "no_gait", "chain", "periodic")  #: reasons, in physics_reasons' order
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
#: the columns of Quantities.phys, in order (units: m/s^2, cos, rad/s, rad), and the check each belongs to
_GYRO_NAMES = [f"{sg}_gyro_{a}" for sg in SEGMENTS for a in "xyz"]
PHYS_COLUMNS = (*(f"acc_mean_{sg}" for sg in SEGMENTS), *(f"gravity_cos_{sg}" for sg in SEGMENTS),
                *(f"max_{c}" for c in _GYRO_NAMES), *(f"min_{c}" for c in _GYRO_NAMES), "shank_rate_sd",
                "knee_min", "ankle_min", "knee_max", "ankle_max", "net_thigh", "net_shank", "net_foot")
_PHYS_CHECK = ("units",) * 4 + ("gravity",) * 4 + ("units",) * 24 + ("no_gait",) + ("chain",) * 4 + ("periodic",) * 3


def physics_limits(limits: dict = PHYSICS) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per column of Quantities.phys (PHYS_COLUMNS), in its units, from the PHYSICS table."""
    inf, r = np.inf, np.radians
    a_lo, a_hi = (v * GRAVITY for v in limits["acc_mean_g"])
    k, an, g, p = limits["knee_deg"], limits["ankle_deg"], limits["gyro_max_rad_s"], r(limits["periodic_max_deg"])
    lo = [a_lo] * 4 + [limits["gravity_cos_min"]] * 4 + [-g] * 24 + [limits["shank_rate_sd_min"], r(k[0]), r(an[0]),
                                                                     r(limits["knee_flexion_min_deg"]), -inf] + [-p] * 3
    hi = [a_hi] * 4 + [inf] * 4 + [g] * 24 + [inf, inf, inf, r(k[1]), r(an[1])] + [p] * 3
    return np.array(lo), np.array(hi)


#: (40, 5) which check each physics column belongs to (PHYSICS_CHECKS order)
_GROUP = np.array([[c == g for g in ("units", "gravity", "no_gait", "chain", "periodic")] for c in _PHYS_CHECK], np.float64)
assert len(PHYS_COLUMNS) == len(_PHYS_CHECK) == 40


@dataclass
class Quantities:
    """Physics quantities of a batch of cycles and the learned score's features."""

    phys: np.ndarray  # (B, 40) float64, columns PHYS_COLUMNS (m/s^2, cos, rad/s, rad)
    feats: np.ndarray  # (B, D) float64, the learned score's features

    def column(self, name: str) -> np.ndarray:
        return self.phys[:, PHYS_COLUMNS.index(name)]


# quantities() works on one signal matrix Z (B, T, 34): the 24 channels, 7 integrated sagittal angles
# (pelvis, thigh, shank, foot, hip, knee, ankle), 3 accelerometer tilts (thigh, shank, foot); both
# extra groups come from one product x @ _W (24, 13): the 7 rates, then a_x and a_y of the leg sensors
_W = np.zeros((24, 13), np.float32)
for _s in range(4):
    _W[_s * 6 + 5, _s] = 1  # {segment}_gyro_z -> its sagittal rate
_W[[11, 5], 4] = [1, -1]  # hip = thigh - pelvis (flexion +)
_W[[11, 17], 5] = [1, -1]  # knee = thigh - shank (flexion +)
_W[[23, 17], 6] = [1, -1]  # ankle = foot - shank (dorsiflexion +)
_W[[6, 12, 18], [7, 8, 9]] = 1  # a_x of thigh, shank, foot
_W[[7, 13, 19], [10, 11, 12]] = 1  # a_y
_K, _TH, _TILT = 34, 24, 31  # columns of Z; first angle column; first tilt column
_GZ = np.array([5, 11, 17, 23])  # {segment}_gyro_z
_ACC = np.array([s * 6 + a for s in range(4) for a in range(3)])  # (12,) {segment}_acc_{x,y,z}
_GYRO = _ACC + 3
_PAIRS_I = np.array([_TILT, _TILT + 1, _TILT + 2, 11, 17, 11])  # gyro/acc consistency (3), chain (3)
_PAIRS_J = np.array([_TH + 1, _TH + 2, _TH + 3, 17, 23, 23])
# V = [mean, sd, max, min] of Z's columns (B, 4 * 34): the score's summary features picked from it
_LIN = np.concatenate([_ACC, _GZ, _K + _GZ, 2 * _K + _GZ, 3 * _K + _GZ, _K + _ACC])
# the integrated angles picked from th (B, T * 7): hip/knee/ankle at ANGLE_POINTS, segments at the end
# physics columns taken from V: every gyro channel's max and min, the shank's sagittal sd, knee/ankle min and max
_PHYS_V = np.concatenate([2 * _K + _GYRO, 3 * _K + _GYRO, [_K + 17],
                          [3 * _K + _TH + 5, 3 * _K + _TH + 6, 2 * _K + _TH + 5, 2 * _K + _TH + 6]])
_KA_MEAN = np.array([_TH + 5, _TH + 6, _TH + 5, _TH + 6])  # mean knee, ankle (integrated), for min then max
# segment tilts (pelvis, thigh, shank, foot) -> knee (thigh - shank), ankle (foot - shank), for min then max
_TILT_DIFF = np.array([[0, 0, 0, 0], [1, 0, 1, 0], [-1, -1, -1, -1], [0, 1, 0, 1]], np.float32)
_CUM = np.tril(np.ones((SEQ_LEN, SEQ_LEN), np.float32))  # (T, T): _CUM @ v = cumsum(v) along time
_THF = np.concatenate([(ANGLE_POINTS[:, None] * 7 + np.arange(4, 7)).ravel(), (SEQ_LEN - 1) * 7 + np.arange(1, 4)])


def rowwise_matmul(a: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``a @ m`` for a (B, K), m (K, L), each row on its own: numpy computes a one-row product with
    BLAS gemv and a many-row one with gemm, whose summation orders differ, so a cycle's quantities
    and score would depend on the batch it was checked in. Row by row they do not, and a batch of
    a tick's cycles (MultiStreamEstimator) gets bitwise each cycle's own result. The other products
    here are per cycle already ((B, T, .) stacks: one BLAS call per cycle, whatever B)."""
    if a.shape[0] == 1:
        return a @ m
    return np.concatenate([a[b: b + 1] @ m for b in range(a.shape[0])])


def quantities(x: np.ndarray, duration=None) -> Quantities:
    """x (B, 101, 24) in the model's channel order and frames (after calibration); ``duration`` (B,)
    s or None (then NOMINAL_CYCLE_S, as at fit time). Built for batch-1 cost (numpy's per-call
    overhead dominates at these sizes): one product and one cumulative sum build the signal matrix,
    then one mean vector, one Gram matrix (every sd and correlation) and one max/min per column;
    ~45 numpy calls in all. The score's features are unscaled: the Mahalanobis distance (and the
    shrinkage towards the diagonal) does not depend on their units."""
    x = np.asarray(x, np.float32)
    B, T, C = x.shape
    if T != SEQ_LEN or C != 24:
        raise InvalidInputError(f"fault detector: cycles of shape (B, {SEQ_LEN}, 24) expected, got {x.shape}")
    dt = NOMINAL_CYCLE_S / (T - 1) if duration is None else \
        (np.broadcast_to(np.asarray(duration, np.float64), (B,)) / (T - 1)).astype(np.float32)[:, None, None]
    y = x @ _W  # (B, T, 13)
    th = (_CUM @ y[..., :7]) * dt  # (B, T, 7) rad since the cycle's start (a cumulative sum as one product)
    Z = np.concatenate([x, th, np.arctan2(y[..., 7:10], y[..., 10:])], axis=2)  # (B, T, 34)
    mu = np.full(T, 1.0 / T, np.float32) @ Z  # (B, 34)
    cov = np.matmul(Z.transpose(0, 2, 1), Z) * np.float32(1.0 / T) - mu[:, :, None] * mu[:, None, :]  # (B, 34, 34)
    var = np.maximum(np.diagonal(cov, axis1=1, axis2=2), 1e-12)  # (B, 34)
    V = np.concatenate([mu, np.sqrt(var), Z.max(axis=1), Z.min(axis=1)], axis=1)  # (B, 136)
    den = var[:, _PAIRS_I] * var[:, _PAIRS_J]
    corr = cov[:, _PAIRS_I, _PAIRS_J] / np.sqrt(np.maximum(den, 1e-10))  # (B, 6); ~0 where a signal is constant
    thf = th.reshape(B, T * 7)[:, _THF]  # (B, 33): 30 joint-angle excursions, 3 net segment rotations
    feats = np.concatenate([V[:, _LIN], thf, corr], axis=1).astype(np.float64)  # (B, 79)
    m = V[:, _ACC].reshape(B, 4, 3)  # (B, S, 3) m/s^2: cycle-mean specific force
    mn = np.sqrt((m * m).sum(axis=-1))  # (B, S)
    pv = V[:, _PHYS_V]  # (B, 29): gyro max (12), min (12), shank rate sd, knee/ankle min, max (integrated)
    # absolute knee/ankle: cycle-mean accelerometer tilt + the integrated rate about its own mean
    pv[:, 25:] += rowwise_matmul(np.arctan2(m[..., 0], m[..., 1]), _TILT_DIFF) - mu[:, _KA_MEAN]
    phys = np.concatenate([mn, m[..., 1] / np.maximum(mn, 1e-9), pv, thf[:, -3:]], axis=1).astype(np.float64)  # (B, 40)
    return Quantities(phys=phys, feats=feats)


def physics_reasons(q: Quantities, limits: tuple[np.ndarray, np.ndarray] | None = None) -> list[list[str]]:
    """The physics checks that fire for each cycle of ``q`` (module docstring); ``limits`` from
    physics_limits (default: PHYSICS)."""
    lo, hi = physics_limits() if limits is None else limits
    fired = ((q.phys < lo) | (q.phys > hi)) @ _GROUP  # (B, 5) columns out of range, per check
    if not fired.any():
        return [[] for _ in range(fired.shape[0])]
    return [[PHYSICS_CHECKS[k] for k in np.flatnonzero(row)] for row in fired]


# ---- the fitted detector ------------------------------------------------------------------------------
@dataclass(frozen=True)
class FaultDetector:
    """The fitted detector of one export (``fault_detector.json``): feature mean and whitening
    matrix of the training cycles, the score threshold and the torque envelope."""

    mean: np.ndarray  # (D,)
    whiten: np.ndarray  # (D, D): d = |(f - mean) @ whiten| is the Mahalanobis distance
    threshold: float  # score above it: suspect
    env_lo: np.ndarray  # (T, J) N*m/kg, margin included
    env_hi: np.ndarray  # (T, J)
    physics: dict = field(default_factory=lambda: dict(PHYSICS))
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "limits", physics_limits(self.physics))  # (lo, hi) per physics column
        object.__setattr__(self, "_shift", self.mean @ self.whiten)

    # ---- file -------------------------------------------------------------------------------------
    def to_dict(self, **info) -> dict:
        return {"format": FORMAT, "version": VERSION, "physics": self.physics,
                "score": {"definition": "Mahalanobis distance of quantities().feats to the training cycles (shrunk "
                                        "covariance); suspect above threshold",
                          "mean": self.mean.tolist(), "whiten": self.whiten.tolist(), "threshold": self.threshold},
                "torque_envelope": {"margin": ENVELOPE_MARGIN, "lo": self.env_lo.tolist(), "hi": self.env_hi.tolist()},
                **info}

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "FaultDetector":
        try:
            if d.get("format") != FORMAT or d.get("version") != VERSION:
                raise ValueError(f"format {d.get('format')!r} version {d.get('version')!r}, expected {FORMAT!r} {VERSION}")
            s, e = d["score"], d["torque_envelope"]
            det = cls(mean=np.asarray(s["mean"], np.float64), whiten=np.asarray(s["whiten"], np.float64),
                      threshold=float(s["threshold"]), env_lo=np.asarray(e["lo"], np.float32),
                      env_hi=np.asarray(e["hi"], np.float32), physics={**PHYSICS, **d.get("physics", {})}, raw=d)
            D = det.mean.shape[0]
            if det.whiten.shape != (D, D) or det.env_lo.shape != det.env_hi.shape \
                    or not all(np.isfinite(a).all() for a in (det.mean, det.whiten, det.env_lo, det.env_hi)):
                raise ValueError("inconsistent or non-finite arrays")
        except (TypeError, KeyError, ValueError) as err:
            raise ModelLoadError(f"{where}: not a valid {FORMAT} v{VERSION} file ({err})") from None
        return det

    # ---- checks -----------------------------------------------------------------------------------
    def scores(self, feats: np.ndarray) -> np.ndarray:
        """(B, D) -> (B,) Mahalanobis distance."""
        z = rowwise_matmul(feats, self.whiten) - self._shift  # = (feats - mean) @ whiten
        return np.sqrt((z * z).sum(axis=1))

    def envelope_joints(self, torque: np.ndarray, joints) -> list[list[str]]:
        """torque (B, T, J) N*m/kg -> per cycle the joints outside their per-phase envelope."""
        bad = ((torque < self.env_lo) | (torque > self.env_hi)).any(axis=1)  # (B, J)
        if not bad.any():
            return [[] for _ in range(bad.shape[0])]
        return [[f"torque_envelope:{joints[j]}" for j in np.flatnonzero(bad[b])] for b in range(bad.shape[0])]

    def check(self, x: np.ndarray, torque: np.ndarray | None = None, joints=("hip", "knee", "ankle"),
              duration=None) -> list[CycleStatus]:
        """Status of each cycle: x (B, T, 24) model-frame input, torque (B, T, J) N*m/kg the model's
        output for it (None: input checks only)."""
        if x.shape[0] == 0:
            return []
        q = quantities(x, duration)
        reasons = physics_reasons(q, self.limits)
        sc = self.scores(q.feats)
        env = self.envelope_joints(torque, joints) if torque is not None else [[] for _ in reasons]
        over = sc > self.threshold
        if not over.any() and not any(reasons) and not any(env):  # the common case: every cycle ok
            return [CycleStatus("ok", (), s, self.threshold) for s in sc.tolist()]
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
    where = manifest.directory / MANIFEST_NAME
    if entry is None:
        log.info("%s lists no fault detector: cycle status will be 'unchecked' (re-export, or add one with "
                 "`python -m pdckd.export.detector %s`)", where, manifest.directory)
        return None
    if not isinstance(entry, dict) or not isinstance(entry.get("file"), str) or not isinstance(entry.get("sha256"), str) \
            or Path(entry["file"]).name != entry["file"]:
        raise ModelLoadError(f"{where}: 'detector' must be {{'file': plain name, 'sha256': ...}}, got {entry!r}")
    if tuple(manifest.channels) != CHANNELS:
        raise ModelLoadError(f"{where}: the fault detector reads pdckd's channel order {CHANNELS[0]}..{CHANNELS[-1]}; "
                             f"this export's channels differ ({list(manifest.channels)[:3]}...)")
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
LEG_SWAPS = (("thigh", "shank"), ("shank", "foot"), ("thigh", "foot"))


def _swapped(x: np.ndarray, a: str, b: str) -> np.ndarray:
    """x (n, 24) with the six channels of segments a and b exchanged."""
    i, j = SEGMENTS.index(a) * 6, SEGMENTS.index(b) * 6
    y = x.copy()
    y[:, i:i + 6], y[:, j:j + 6] = x[:, j:j + 6], x[:, i:i + 6]
    return y


def cut_cycles(t: np.ndarray, x: np.ndarray, *, min_s: float = 0.6, max_s: float = 2.0,
               channel: int = 17) -> np.ndarray:
    """Gait cycles (K, 101, 24) float32 of a calibrated window t (n,) s, x (n, 24), cut between
    consecutive heel strikes of the runtime's detector on the shank's sagittal rate and resampled
    as the streaming runtime does (np.interp per channel)."""
    from .segmentation import DetectorConfig, HeelStrikeDetector

    det = HeelStrikeDetector(DetectorConfig())
    hs: list[float] = []
    for ti, gi in zip(t.tolist(), x[:, channel].tolist()):
        h = det.update(ti, gi)
        if h is not None:
            if det.replaced and hs:
                hs.pop()
            hs.append(h)
    out = []
    for a, b in zip(hs[:-1], hs[1:]):
        if min_s <= b - a <= max_s:
            grid = np.linspace(a, b, SEQ_LEN)
            out.append(np.stack([np.interp(grid, t, x[:, c]) for c in range(x.shape[1])], axis=1))
    return np.asarray(out, np.float32).reshape(-1, SEQ_LEN, x.shape[1])


def calibration_swap(det: "FaultDetector", fit, standing: np.ndarray, t_walk: np.ndarray,
                     walking: np.ndarray) -> dict | None:
    """Would calibrating on these windows fit a rotation to what is really a segment swap?

    ``fit(standing, walking) -> Calibration`` (Calibration.fit with the channel order bound). The
    windows are calibrated as given, cut into cycles and checked by the detector (input checks);
    when most cycles are suspect, each swap of two leg IMUs is tried the same way. Returns
    ``{"segments": (a, b), "suspect": share as given, "suspect_swapped": share after the swap,
    "cycles": K}`` for the swap that makes most cycles plausible again, or None (no swap: either the
    calibrated cycles look like gait, or no swap explains them, or the window has < 2 cycles).
    A rotation cannot undo a swap; the runtime would otherwise calibrate and then flag every cycle."""
    def share(std, walk):
        try:
            cal = fit(std, walk)
        except CalibrationError:
            return None, 0
        cyc = cut_cycles(t_walk, cal.apply(walk))
        if cyc.shape[0] < 2:
            return None, cyc.shape[0]
        return float(np.mean([s.suspect for s in det.check(cyc)])), cyc.shape[0]

    base, n = share(standing, walking)
    if base is not None and base <= 0.5:
        return None
    best = None
    for a, b in LEG_SWAPS:
        sh, k = share(_swapped(standing, a, b), _swapped(walking, a, b))
        if sh is not None and sh <= 0.5 and (best is None or sh < best["suspect_swapped"]):
            best = {"segments": (a, b), "suspect": 1.0 if base is None else base, "suspect_swapped": sh, "cycles": k}
    return best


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
