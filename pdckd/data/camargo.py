"""Loader for the Camargo et al. 2021 lower-limb dataset (Dataset A of the paper) from CSV exports.

Camargo J, Ramanathan A, Flanagan W, Young A. "A comprehensive, open-source dataset of lower limb
biomechanics in multiple conditions of stairs, ramps, and level-ground ambulation and transitions."
J Biomech 119 (2021) 110320. The release stores one MATLAB table per file; this module reads the
same tables written to CSV (e.g. MATLAB ``writetable(data, 'x.csv')``), one file per table and trial.

Directory convention (the release's own layout, ``.mat`` replaced by ``.csv``)::

    ROOT/SubjectInfo.csv                         columns Subject, Weight (kg; "Mass" also accepted)
    ROOT/AB06/10_09_18/<mode>/<table>/<trial>.csv  the release: subject / session date / mode / table
    ROOT/AB06/<mode>/<table>/<trial>.csv           also accepted: no session-date level
    ROOT/AB06/AB06/10_09_18/...                    also accepted: how per-subject archives unpack

``<mode>`` is one of the release's folders ``levelground``, ``ramp``, ``stair``, ``treadmill``
(other folders, e.g. model files, are listed in the report as ignored). ``<table>`` is:

- ``imu``: ``Header`` (time, s) and ``{foot,shank,thigh,trunk}_{Accel,Gyro}_{X,Y,Z}`` at 200 Hz;
- ``id``: ``Header`` and OpenSim inverse-dynamics moments ``hip_flexion_r_moment``,
  ``knee_angle_r_moment``, ``ankle_angle_r_moment`` in N*m (NaN where no force plate is under the foot);
- ``gcRight``: ``Header`` and ``HeelStrike``, the right-leg gait phase, a 0 -> 100 % ramp that
  restarts at every right heel strike;
- ``conditions`` (optional for levelground/treadmill, needed for ramp/stair): ``Header`` and
  ``Label`` (the release's ``labels`` table: ``walk``, ``rampascent``, ``stairdescent``, ``idle``,
  transitions such as ``walk-rampascent``, ...).

Every table of a trial is read on its own time base (``Header``), so tables at different rates
(gcRight and the force plates are 1000 Hz in the release, the IMU 200 Hz) are fine; their time spans
must agree within ``CamargoOptions.time_tol_s``.

What a sample is: one right-leg gait cycle, heel strike to next heel strike, with the IMU channels
and the three sagittal moments resampled to ``schema.SEQ_LEN`` (101) points at
``t_j = t_hs + j/100 * (t_next_hs - t_hs)``, by a cubic spline through the table's own samples
(the physics loss differentiates the cycle, so a C2 interpolant is preferred to a piecewise-linear
one), plus the cycle duration in seconds. Heel-strike times are taken from the ramp to sub-sample
precision (the ramp is linear in time, so its zero crossing is extrapolated from the first two
samples of each new cycle).

Channels: the trunk IMU takes pelvis's slot (design §3), then thigh, shank, foot; acc then gyro;
x, y, z. Sensor axes are passed through unchanged: the contract says "each IMU's own frame". The
report says which gyro axis carries most of the variance per segment (in gait that is the sagittal
axis), because the physics loss assumes ``schema.SAGITTAL_AXIS`` (z) and real sensors may differ.

Units: accelerometers are classified per sensor from the median of |acc| over the trial (about 1
in g, about 9.81 in m/s^2; anything else is an error), gyroscopes per trial from the 99th
percentile of |omega| over all four sensors (1-25 -> rad/s; 60-1500 -> deg/s; anything else is
ambiguous and an error). Both can be forced with ``acc_units=`` / ``gyro_units=``. Output is m/s^2
and rad/s.

Moment signs (see ``CAMARGO_MOMENT_SIGNS``; pdckd's convention, ``pdckd.schema``: internal moment,
extensor / plantarflexor positive). OpenSim's inverse dynamics reports, for each coordinate q, the
generalised force the model's actuators (the muscles: an internal moment) must apply, positive in
the direction that *increases* q. So the sign to use is -1 where q increases with flexion or
dorsiflexion and +1 where it increases with extension or plantarflexion:

- ``hip_flexion_r`` increases with hip flexion -> its moment is flexor-positive -> hip = -moment.
- ``knee_angle_r``: in the gait2392 / Hamner family of models (coordinate range about -120..+10 deg)
  the coordinate *increases with extension* (flexion is negative). The Camargo release follows this:
  its ``knee_angle_r`` is negative in flexion (community converters negate it to get a
  flexion-positive knee angle, and negate the knee moment with it). So the moment is
  extensor-positive -> knee = +moment. Models with a flexion-positive knee (Rajagopal 2015) need
  ``moment_signs={"hip": -1, "knee": -1, "ankle": -1}``.
- ``ankle_angle_r`` increases with dorsiflexion -> its moment is dorsiflexor-positive ->
  ankle = -moment (the dataset's own example scripts plot ``-ankle_angle_r_moment``).

One wrong sign silently inverts a training target, so after loading, per subject, the mapped
level-ground/treadmill mean curves are checked against features every walking moment curve has
(Winter's data, design §3): ankle positive on average over 0-60 % of the cycle with a peak between
0.3 and 5 N*m/kg (the latter also catches moments already divided by mass, or a wrong mass); knee
positive on average over 5-25 % (loading-response extensor moment); hip higher over 0-15 % than over
40-60 % (extensor at heel strike, flexor in late stance). A failed check is a ``DataError``; a
subject with fewer than 5 such cycles is recorded as skipped in the report.

Activities (``schema.ACTIVITIES``): ``levelground`` -> level_walk, ``treadmill`` -> treadmill. The
ramp and stair folders hold both directions (a trial walks up and back down), and direction cannot
be read reliably from the IMU/moment tables, so it comes from, in this order of preference
(``CamargoOptions.direction``):

- ``"labels"`` (default): the ``conditions`` table's ``Label`` per cycle: ``rampascent`` /
  ``rampdescent`` / ``stairascent`` / ``stairdescent``; for levelground, ``walk``. A cycle whose
  samples carry more than one label is dropped as ``label_mixed``; one with another single label
  (``idle``, ``stand``, turns, level ``walk`` inside a ramp trial, transitions) as
  ``label_excluded``. Missing ``conditions`` for a ramp/stair trial is an error; for a levelground
  trial the whole trial is taken as level walking, logged and listed in the report. Treadmill trials
  never use labels (their conditions table holds belt speed).
- ``"filename"``: the trial file name, split at non-letters, contains ``ascent`` or ``up`` (ramp/stair
  ascent) or ``descent`` or ``down`` (descent); neither or both is an error. The whole trial gets
  that direction: meant for exports cut into one-direction trials.
- a mapping ``{trial: "ascent" | "descent"}`` keyed by the trial file stem or by
  ``"<subject>/<mode>/<stem>"``; a ramp/stair trial missing from it is an error.

Dropped cycles are counted per subject, activity (or mode folder when the activity is unknown) and
reason, never filled: ``duration`` (outside ``[min_cycle_s, max_cycle_s]``), ``phase_invalid`` (the
gcRight ramp between the two heel strikes is not a clean linear 0->100 % ramp: a missed event or a
gap), ``label_mixed``, ``label_excluded``, ``out_of_range`` (the cycle runs past the end of the imu
or id table), ``imu_nan``, ``moment_nan`` (moments NaN: off the force plates). The checks run in
that order and a cycle is counted once, under the first that fails.

Hard errors (``DataError``, naming the file and the column): missing files or columns, non-numeric
cells, empty tables, non-finite or non-increasing ``Header``, an IMU not at 200 Hz (e.g. a Header in
ms), time spans of one trial's tables that disagree, a ``HeelStrike`` outside 0..100 %, unknown
units, a subject missing from SubjectInfo or with an implausible mass, and the sign checks above.

Splits are by subject, 7:2:1, seeded (``subject_split``).
"""

from __future__ import annotations

import csv
import logging
import math
import os
import re
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from scipy.interpolate import CubicSpline
from tqdm import tqdm

from ..errors import DataError
from ..schema import ACTIVITIES, CHANNELS, GRAVITY, JOINTS, SAGITTAL_AXIS, SAMPLE_RATE_HZ, SEGMENTS, SEQ_LEN
from .dataset import SPLITS, GaitCycles

logger = logging.getLogger(__name__)

MODES = ("levelground", "ramp", "stair", "treadmill")
TABLES = ("imu", "id", "gcRight")  # required per trial; "conditions" is optional
CONDITIONS = "conditions"
SUBJECT_INFO = "SubjectInfo.csv"

#: pdckd segment -> Camargo sensor name (the trunk IMU takes the pelvis slot, design §3)
SENSOR_OF_SEGMENT = {"pelvis": "trunk", "thigh": "thigh", "shank": "shank", "foot": "foot"}
_KIND = {"acc": "Accel", "gyro": "Gyro"}


def _imu_column(channel: str) -> str:
    seg, kind, ax = channel.split("_")
    return f"{SENSOR_OF_SEGMENT[seg]}_{_KIND[kind]}_{ax.upper()}"


#: the 24 Camargo IMU columns, in pdckd channel order (schema.CHANNELS)
IMU_COLUMNS = tuple(_imu_column(c) for c in CHANNELS)
#: pdckd joint -> OpenSim id column
ID_COLUMNS = {"hip": "hip_flexion_r_moment", "knee": "knee_angle_r_moment", "ankle": "ankle_angle_r_moment"}
#: sign that turns each OpenSim moment into pdckd's convention (reasoning in the module docstring)
CAMARGO_MOMENT_SIGNS = {"hip": -1, "knee": +1, "ankle": -1}

DROP_REASONS = (
    "duration", "phase_invalid", "label_mixed", "label_excluded", "out_of_range", "imu_nan", "moment_nan",
)

#: conditions Label (lower case, letters only) -> activity, per mode folder
_LABEL_ACTIVITY = {
    "levelground": {"walk": "level_walk"},
    "ramp": {"rampascent": "ramp_ascent", "rampdescent": "ramp_descent"},
    "stair": {"stairascent": "stair_ascent", "stairdescent": "stair_descent"},
}
_DIRECTION_WORDS = {"ascent": ("ascent", "up"), "descent": ("descent", "down")}

ACC_UNITS = ("g", "m/s^2")
GYRO_UNITS = ("rad/s", "deg/s")
_ACC_G_BAND = (0.6, 1.6)  # median |acc| of a worn sensor during gait, in g
_GYRO_RAD_BAND = (1.0, 25.0)  # p99 |omega| during gait, rad/s (segments reach ~5-10 rad/s)
_GYRO_DEG_BAND = (60.0, 1500.0)  # the same in deg/s; 25..60 and <1 fit neither unit plausibly
_RAMP_EPS = 1e-9  # HeelStrike values at or below this count as "zero" (flat zero before walking)
_SPLIT_RATIO = (7, 2, 1)  # tenths


@dataclass(frozen=True)
class CamargoOptions:
    """Knobs of ``load_camargo`` beyond the common ones; defaults suit the released dataset."""

    direction: str | Mapping[str, str] = "labels"  # "labels" | "filename" | {trial: "ascent"|"descent"}
    moment_signs: Mapping[str, int] = field(default_factory=lambda: dict(CAMARGO_MOMENT_SIGNS))
    min_cycle_s: float = 0.4  # shorter "cycles" are double-detected events
    max_cycle_s: float = 3.0  # longer ones span a stop (standing, turning on the spot)
    phase_tol_pct: float = 5.0  # allowed deviation of the gcRight ramp from linear, in % of the cycle
    time_tol_s: float = 0.05  # allowed disagreement of table start/end times within a trial
    imu_rate_tol: float = 0.05  # relative tolerance on the 200 Hz IMU rate
    check_signs: bool = True  # physiological sign/magnitude check per subject (module docstring)

    def __post_init__(self) -> None:
        if set(self.moment_signs) != set(JOINTS) or any(v not in (-1, 1) for v in self.moment_signs.values()):
            raise ValueError(f"moment_signs must map each of {JOINTS} to +1 or -1, got {dict(self.moment_signs)}")
        if not (isinstance(self.direction, Mapping) or self.direction in ("labels", "filename")):
            raise ValueError(f"direction must be 'labels', 'filename' or a mapping, got {self.direction!r}")
        if not 0 < self.min_cycle_s < self.max_cycle_s:
            raise ValueError(f"need 0 < min_cycle_s < max_cycle_s, got {self.min_cycle_s}, {self.max_cycle_s}")
        if not (self.phase_tol_pct > 0 and self.time_tol_s >= 0 and self.imu_rate_tol > 0):
            raise ValueError("phase_tol_pct and imu_rate_tol must be > 0, time_tol_s >= 0")


@dataclass(frozen=True)
class TrialReport:
    """What one trial gave: cycles kept per activity, dropped per (activity-or-mode, reason)."""

    subject: str
    mode: str  # Camargo folder: levelground / ramp / stair / treadmill
    trial: str  # "<subject>/<session>/<mode>/<stem>" (session omitted when the layout has none)
    heel_strikes: int
    kept: dict[str, int]  # activity -> cycles
    dropped: dict[tuple[str, str], int]  # (activity or mode, reason) -> cycles
    first_index: int  # index in GaitCycles of this trial's first kept cycle (kept cycles are contiguous)
    acc_units: str
    gyro_units: str
    labelled_by: str  # "labels" | "folder" | "filename" | "mapping" | "unlabelled"
    gyro_dominant_axis: dict[str, str]  # pdckd segment -> axis with the largest gyro variance


@dataclass(frozen=True)
class LoadReport:
    """Everything ``load_camargo`` decided, so nothing it dropped or inferred is silent."""

    root: str
    trials: tuple[TrialReport, ...]
    subject_ids: dict[str, int]  # subject name -> GaitCycles.subject
    splits: dict[str, tuple[str, ...]]  # split name -> subject names
    sign_checks: dict[str, str]  # subject -> "passed" | "skipped: ..." | "disabled"
    ignored: tuple[str, ...]  # paths under root that were not read, with the reason

    def kept(self) -> dict[tuple[str, str], int]:
        """(subject, activity) -> cycles kept."""
        out: Counter = Counter()
        for t in self.trials:
            for act, n in t.kept.items():
                out[(t.subject, act)] += n
        return dict(out)

    def dropped(self) -> dict[tuple[str, str, str], int]:
        """(subject, activity or mode folder, reason) -> cycles dropped."""
        out: Counter = Counter()
        for t in self.trials:
            for (group, reason), n in t.dropped.items():
                out[(t.subject, group, reason)] += n
        return dict(out)

    def dropped_by_reason(self) -> dict[str, int]:
        out: Counter = Counter()
        for (_, _, reason), n in self.dropped().items():
            out[reason] += n
        return {r: out[r] for r in DROP_REASONS if out[r]}

    @property
    def n_kept(self) -> int:
        return sum(self.kept().values())

    @property
    def n_dropped(self) -> int:
        return sum(self.dropped().values())

    def gyro_dominant_axes(self) -> dict[str, dict[str, int]]:
        """segment -> {axis: number of trials where that gyro axis had the largest variance}."""
        out: dict[str, Counter] = {s: Counter() for s in SEGMENTS}
        for t in self.trials:
            for seg, ax in t.gyro_dominant_axis.items():
                out[seg][ax] += 1
        return {s: dict(c) for s, c in out.items()}

    def summary(self) -> str:
        lines = [f"Camargo load from {self.root}: {len(self.trials)} trials, "
                 f"{self.n_kept} cycles kept, {self.n_dropped} dropped"]
        kept = self.kept()
        for act in ACTIVITIES:
            n = sum(v for (_, a), v in kept.items() if a == act)
            if n:
                lines.append(f"  kept {act:14s} {n}")
        for reason, n in self.dropped_by_reason().items():
            lines.append(f"  dropped {reason:12s} {n}")
        for name in SPLITS:
            lines.append(f"  {name:5s} subjects: {', '.join(self.splits.get(name, ())) or '-'}")
        lines.append(f"  gyro axis of largest variance per segment (trials): {self.gyro_dominant_axes()}")
        for subj, res in self.sign_checks.items():
            if res != "passed":
                lines.append(f"  sign check {subj}: {res}")
        for path in self.ignored:
            lines.append(f"  ignored {path}")
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# CSV tables


def _match_column(path: Path, header: list[str], name: str) -> int:
    """Index of column ``name``: exact first, then ignoring case and surrounding whitespace."""
    if name in header:
        if header.count(name) > 1:
            raise DataError(f"{path}: column {name!r} appears {header.count(name)} times")
        return header.index(name)
    hits = [i for i, h in enumerate(header) if h.strip().lower() == name.lower()]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise DataError(f"{path}: column {name!r} is ambiguous: {[header[i] for i in hits]}")
    shown = ", ".join(header[:40]) + (" ..." if len(header) > 40 else "")
    raise DataError(f"{path}: missing column {name!r} (columns present: {shown})")


def _read_csv(path: Path, numeric: Sequence[str], text: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Read the named columns of a CSV export: float64 arrays for ``numeric``, str arrays for ``text``.

    Empty cells and ``NaN`` read as NaN (a missing value stays missing; cycles touching it are
    dropped and counted later). Anything else non-numeric is an error naming file, column and line.
    All-numeric tables go through numpy's C parser; anything it refuses is re-read with the csv
    module, which finds and names the offending line.
    """
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: exporters often write a BOM
            header = next(csv.reader(f), None)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise DataError(f"{path}: cannot read CSV: {e}") from e
    if header is None:
        raise DataError(f"{path}: empty file (no header line)")
    header = [h.strip() for h in header]
    cols = {name: _match_column(path, header, name) for name in (*numeric, *text)}
    if not text:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "input contained no data": reported below instead
                arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, comments=None, quotechar='"',
                                 encoding="utf-8-sig", dtype=np.float64)
            if arr.shape[0] > 0 and arr.shape[1] == len(header):
                return {name: arr[:, j].copy() for name, j in cols.items()}
        except ValueError:
            pass  # the slow path below says precisely what is wrong
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            next(reader)
            rows = [r for r in reader if r and (len(r) > 1 or r[0].strip())]  # skip blank lines
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise DataError(f"{path}: cannot read CSV: {e}") from e
    if not rows:
        raise DataError(f"{path}: no data rows (empty trial)")
    width = len(header)
    for i, r in enumerate(rows):
        if len(r) != width:
            raise DataError(f"{path}: line {i + 2} has {len(r)} fields, header has {width}")
    out: dict[str, np.ndarray] = {}
    for name in numeric:
        j = cols[name]
        col = np.array([r[j].strip() for r in rows])
        col[col == ""] = "nan"
        try:
            out[name] = col.astype(np.float64)
        except ValueError:
            for i, v in enumerate(col):
                try:
                    float(v)
                except ValueError:
                    raise DataError(f"{path}: column {name!r}, line {i + 2}: not a number: {v!r}") from None
            raise  # unreachable: astype failed, so some cell must fail float()
    for name in text:
        out[name] = np.array([r[cols[name]].strip() for r in rows])
    return out


def _check_header(path: Path, t: np.ndarray) -> None:
    """``Header`` must be finite, strictly increasing, and in seconds."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{path}: column 'Header' is not finite at line {bad[0] + 2}")
    if t.size < 2:
        raise DataError(f"{path}: column 'Header' has {t.size} sample(s); a trial needs more")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = bad[0]
        raise DataError(f"{path}: column 'Header' is not strictly increasing at line {i + 3} "
                        f"({t[i]!r} then {t[i + 1]!r})")
    dt = float(np.median(steps))
    if not 1e-4 <= dt <= 0.05:
        raise DataError(f"{path}: column 'Header' has a median step of {dt:.6g}, not 0.1-50 ms in "
                        "seconds: is Header in another unit?")


def _check_imu_rate(path: Path, t: np.ndarray, tol: float) -> None:
    dt = float(np.median(np.diff(t)))
    if abs(dt * SAMPLE_RATE_HZ - 1.0) > tol:
        raise DataError(f"{path}: column 'Header' steps by {dt:.6g} s ({1 / dt:.5g} Hz); the imu table "
                        f"must be at {SAMPLE_RATE_HZ:g} Hz with Header in seconds")


def _check_aligned(tables: Mapping[str, tuple[Path, np.ndarray]], tol: float) -> None:
    """All tables of a trial must span the same time interval (they share one clock in the release)."""
    ref_path, ref_t = tables["gcRight"]
    for name, (path, t) in tables.items():
        if name == "gcRight":
            continue
        if abs(t[0] - ref_t[0]) > tol or abs(t[-1] - ref_t[-1]) > tol:
            raise DataError(
                f"{path}: column 'Header' spans {t[0]:.4f}..{t[-1]:.4f} s but {ref_path} spans "
                f"{ref_t[0]:.4f}..{ref_t[-1]:.4f} s: the tables of one trial must share a time base "
                f"(tolerance {tol:g} s, CamargoOptions.time_tol_s)")


# ----------------------------------------------------------------------------------------------
# units


def _detect_acc_units(path: Path, imu: Mapping[str, np.ndarray], given: str) -> str:
    if given != "auto":
        return given
    found: dict[str, str] = {}
    lo, hi = _ACC_G_BAND
    for sensor in SENSOR_OF_SEGMENT.values():
        cols = [f"{sensor}_Accel_{a}" for a in "XYZ"]
        norm = np.linalg.norm(np.stack([imu[c] for c in cols], axis=1), axis=1)
        norm = norm[np.isfinite(norm)]
        if norm.size == 0:
            raise DataError(f"{path}: columns {cols[0][:-1]}X/Y/Z have no finite value")
        med = float(np.median(norm))
        if lo <= med <= hi:
            found[sensor] = "g"
        elif lo * GRAVITY <= med <= hi * GRAVITY:
            found[sensor] = "m/s^2"
        else:
            raise DataError(
                f"{path}: columns {sensor}_Accel_X/Y/Z: median |acc| is {med:.4g}, neither about 1 (g) nor "
                f"about {GRAVITY:.2f} (m/s^2): unknown accelerometer unit; pass acc_units= if known")
    if len(set(found.values())) > 1:
        raise DataError(f"{path}: accelerometer columns disagree on units ({found}): "
                        "columns '<sensor>_Accel_X/Y/Z'; pass acc_units= if this is intended")
    return next(iter(found.values()))


def _detect_gyro_units(path: Path, imu: Mapping[str, np.ndarray], given: str) -> str:
    if given != "auto":
        return given
    p99: dict[str, float] = {}
    for sensor in SENSOR_OF_SEGMENT.values():
        cols = [f"{sensor}_Gyro_{a}" for a in "XYZ"]
        norm = np.linalg.norm(np.stack([imu[c] for c in cols], axis=1), axis=1)
        norm = norm[np.isfinite(norm)]
        if norm.size == 0:
            raise DataError(f"{path}: columns {cols[0][:-1]}X/Y/Z have no finite value")
        p99[sensor] = float(np.percentile(norm, 99))
    # one device system, one unit: decide on the most active sensor (foot or shank in gait)
    top = max(p99, key=p99.get)
    s = p99[top]
    if _GYRO_RAD_BAND[0] <= s <= _GYRO_RAD_BAND[1]:
        return "rad/s"
    if _GYRO_DEG_BAND[0] <= s <= _GYRO_DEG_BAND[1]:
        return "deg/s"
    raise DataError(
        f"{path}: columns {top}_Gyro_X/Y/Z: 99th percentile of |omega| is {s:.4g}, plausible neither "
        f"as rad/s ({_GYRO_RAD_BAND[0]:g}-{_GYRO_RAD_BAND[1]:g}) nor as deg/s "
        f"({_GYRO_DEG_BAND[0]:g}-{_GYRO_DEG_BAND[1]:g}) for walking: ambiguous gyroscope unit; "
        "pass gyro_units='rad/s' or 'deg/s'")


# ----------------------------------------------------------------------------------------------
# heel strikes and resampling


def heel_strikes_from_ramp(t: np.ndarray, ramp: np.ndarray, *, path: str | os.PathLike = "gcRight") -> np.ndarray:
    """Heel-strike times (s) from a gait-phase ramp (0 -> 100 %, restarting at each heel strike).

    A new cycle starts at a sample where the ramp drops by more than 50 points (a reset), or where it
    rises again after a flat zero or a NaN gap. Since the ramp is linear in time, its zero crossing is
    extrapolated from the first two samples of the new cycle: exact for a linear ramp, whatever the
    table's rate, and equal to the sample time where the export writes an exact 0 at heel strike.
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(ramp, dtype=np.float64)
    fin = v[np.isfinite(v)]
    if fin.size and (fin.min() < -1.0 or fin.max() > 101.0):
        raise DataError(f"{path}: column 'HeelStrike' ranges {fin.min():.4g}..{fin.max():.4g}, "
                        "expected a 0..100 % ramp")
    if fin.size > 10 and fin.max() <= 1.5:
        raise DataError(f"{path}: column 'HeelStrike' stays within 0..{fin.max():.3g}: a 0..1 fraction? "
                        "expected a 0..100 % ramp")
    n = v.size
    prev, cur = v[:-1], v[1:]  # candidate k = 1..n-1 is index i = k - 1 here
    with np.errstate(invalid="ignore"):
        reset = np.isfinite(prev) & np.isfinite(cur) & (prev - cur > 50.0)
        restart = (np.isfinite(cur) & (cur > _RAMP_EPS)
                   & (~np.isfinite(prev) | (np.abs(prev) <= _RAMP_EPS)))
    restart[1:] &= ~reset[:-1]  # the rise right after a reset to exactly 0 is the same heel strike
    strikes: list[float] = []
    for k in np.flatnonzero(reset | restart) + 1:
        c = v[k]
        slope = np.nan
        if k + 1 < n and np.isfinite(v[k + 1]) and v[k + 1] > c:
            slope = (v[k + 1] - c) / (t[k + 1] - t[k])
        if reset[k - 1]:
            t_hs = t[k] - c / slope if np.isfinite(slope) else t[k]
            strikes.append(float(min(max(t_hs, t[k - 1]), t[k])))
        elif np.isfinite(slope):
            t_hs = t[k] - c / slope
            # a restart marks a heel strike only if the ramp starts from zero within the last step
            if t[k - 1] - 1e-9 <= t_hs <= t[k]:
                strikes.append(float(t_hs))
    return np.asarray(strikes, dtype=np.float64)


def _resample(t: np.ndarray, y: np.ndarray, tq: np.ndarray, margin: int = 3) -> tuple[np.ndarray | None, str]:
    """Values of ``y`` (n, C) sampled at ``t``, at times ``tq`` (within one cycle): (array, "") or (None, why).

    Uses a cubic spline through the samples that bracket the cycle plus up to ``margin`` finite
    samples on each side (so the spline's end conditions sit outside the cycle). Any non-finite
    sample among the bracketing ones makes the cycle unusable: it is reported, never filled.
    """
    lo = int(np.searchsorted(t, tq[0], side="right")) - 1
    hi = int(np.searchsorted(t, tq[-1], side="left"))
    if lo < 0 or hi >= t.size:
        return None, "out_of_range"
    if not np.isfinite(y[lo:hi + 1]).all():
        return None, "nan"
    a, b = lo, hi
    while a > 0 and lo - a < margin and np.isfinite(y[a - 1]).all():
        a -= 1
    while b < t.size - 1 and b - hi < margin and np.isfinite(y[b + 1]).all():
        b += 1
    ts, ys = t[a:b + 1], y[a:b + 1]
    if ts.size >= 4:
        return CubicSpline(ts, ys, axis=0)(tq), ""
    return np.stack([np.interp(tq, ts, ys[:, c]) for c in range(ys.shape[1])], axis=1), ""


# ----------------------------------------------------------------------------------------------
# layout


def _canon_label(s: str) -> str:
    return re.sub(r"[^a-z]", "", s.lower())


def _read_subject_info(root: Path) -> tuple[str, dict[str, tuple[float, int]]]:
    """(mass column, {subject: (mass kg, line)}) from SubjectInfo.csv; values checked per loaded subject."""
    path = root / SUBJECT_INFO
    if not path.is_file():
        raise DataError(f"{path}: file not found (needed for each subject's mass)")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            header = [h.strip() for h in next(csv.reader(f), [])]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise DataError(f"{path}: cannot read CSV: {e}") from e
    cands = [h for h in header if re.fullmatch(r"(weight|mass|bodymass)(_?\(?kg\)?)?", re.sub(r"\s", "", h.lower()))]
    if not cands:
        if any(re.search(r"(weight|mass)", h.lower()) for h in header):
            raise DataError(f"{path}: column 'Weight' must be in kg; found {header}")
        raise DataError(f"{path}: missing column 'Weight' (body mass, kg); columns present: {header}")
    if len(cands) > 1:
        raise DataError(f"{path}: several mass columns {cands}; keep one 'Weight' column in kg")
    table = _read_csv(path, numeric=(cands[0],), text=("Subject",))
    masses: dict[str, tuple[float, int]] = {}
    for i, (name, m) in enumerate(zip(table["Subject"], table[cands[0]])):
        if name in masses:
            raise DataError(f"{path}: column 'Subject': {name!r} appears twice")
        masses[str(name)] = (float(m), i + 2)
    return cands[0], masses


def _subject_mass(root: Path, column: str, masses: Mapping[str, tuple[float, int]], subject: str) -> float:
    path = root / SUBJECT_INFO
    if subject not in masses:
        raise DataError(f"{path}: column 'Subject' has no row for {subject!r} (its mass, column "
                        f"{column!r}, is needed)")
    m, line = masses[subject]
    if not (np.isfinite(m) and 30.0 <= m <= 200.0):
        raise DataError(f"{path}: column {column!r}, line {line}: mass {m!r} kg of {subject!r} is not a "
                        "plausible adult body mass (30-200 kg)")
    return m


def _sessions(subject_dir: Path) -> tuple[list[tuple[str, Path]], list[str]]:
    """([(session name, folder holding mode folders)], [ignored paths]) of one subject folder.

    The mode folders sit in the subject folder itself or in its session (date) folders; a folder of
    the subject's own name in between (``AB06/AB06/10_09_18``: how the release's per-subject archives
    unpack) is stepped into.
    """
    def has_modes(d: Path) -> bool:
        return any((d / m).is_dir() for m in MODES)

    base = subject_dir
    if not has_modes(base) and (base / base.name).is_dir():
        base = base / base.name
    children = [d for d in sorted(base.iterdir()) if d.is_dir() and not d.name.startswith(".")]
    if has_modes(base):
        return [("", base)], [f"{d} (not one of {'/'.join(MODES)})" for d in children if d.name not in MODES]
    sessions = [(d.name, d) for d in children if has_modes(d)]
    ignored = [f"{d} (no {'/'.join(MODES)} folder)" for d in children if not has_modes(d)]
    for _, d in sessions:
        ignored += [f"{c} (not one of {'/'.join(MODES)})" for c in sorted(d.iterdir())
                    if c.is_dir() and c.name not in MODES and not c.name.startswith(".")]
    return sessions, ignored


def _trial_stems(mode_dir: Path) -> list[str]:
    present = [t for t in TABLES if (mode_dir / t).is_dir()]
    if not present:
        raise DataError(f"{mode_dir}: none of the table folders {TABLES} found")
    stems: set[str] = set()
    for t in present:
        stems |= {p.stem for p in (mode_dir / t).iterdir() if p.suffix.lower() == ".csv"}
    return sorted(stems)


def _table_path(mode_dir: Path, table: str, stem: str) -> Path:
    for suffix in (".csv", ".CSV"):
        p = mode_dir / table / f"{stem}{suffix}"
        if p.is_file():
            return p
    return mode_dir / table / f"{stem}.csv"


def _trial_direction(direction, mode: str, subject: str, stem: str, path: Path) -> tuple[str | None, str]:
    """For ramp/stair trials with ``direction`` not "labels": ("ascent"|"descent", how)."""
    if direction == "filename":
        tokens = set(re.split(r"[^a-z]+", stem.lower()))
        hits = [d for d, words in _DIRECTION_WORDS.items() if tokens & set(words)]
        if len(hits) != 1:
            raise DataError(f"{path}: cannot read the {mode} direction from the file name {stem!r} "
                            f"(direction='filename' needs exactly one of 'ascent'/'up' or 'descent'/'down')")
        return hits[0], "filename"
    if isinstance(direction, Mapping):
        for key in (f"{subject}/{mode}/{stem}", stem):
            if key in direction:
                d = str(direction[key]).lower()
                if d not in _DIRECTION_WORDS:
                    raise DataError(f"direction[{key!r}] = {direction[key]!r}; expected 'ascent' or 'descent'")
                return d, "mapping"
        raise DataError(f"{path}: {mode} trial {stem!r} ({subject}) is not in the direction mapping")
    raise ValueError(f"direction must be 'labels', 'filename' or a mapping, got {direction!r}")


# ----------------------------------------------------------------------------------------------
# splits


def _split_counts(n: int) -> tuple[int, int, int]:
    """Largest-remainder apportionment of n subjects in 7:2:1 (integer arithmetic: no float ties)."""
    if n < 3:
        return (n, 0, 0) if n < 2 else (1, 1, 0)
    c = [max(n * r // 10, 1) for r in _SPLIT_RATIO]
    while sum(c) > n:
        c[c.index(max(c))] -= 1
    while sum(c) < n:
        deficit = [n * r - 10 * k for r, k in zip(_SPLIT_RATIO, c)]  # (exact - given) x 10
        c[deficit.index(max(deficit))] += 1  # ties go to the earlier split (train first)
    return c[0], c[1], c[2]


def subject_split(subjects: Iterable[str], seed: int) -> dict[str, int]:
    """Subject -> split index (0 train, 1 val, 2 test), 7:2:1 by subject, from a seeded permutation.

    At least one subject per split once there are 3; the same seed and subject set give the same
    split whatever order the subjects come in.
    """
    names = sorted(set(subjects))
    n = len(names)
    if n < 3:
        logger.warning("only %d subject(s): a 7:2:1 subject split needs 3; val/test left short", n)
    order = [names[i] for i in np.random.default_rng(seed).permutation(n)]
    n_train, n_val, _ = _split_counts(n)
    return {s: (0 if i < n_train else 1 if i < n_train + n_val else 2) for i, s in enumerate(order)}


def _subject_ids(names: Sequence[str]) -> dict[str, int]:
    """AB06 -> 6 when every name ends in a distinct number; else the index in sorted order."""
    nums = [re.search(r"(\d+)$", s) for s in names]
    if all(nums) and len({int(m.group(1)) for m in nums}) == len(names):
        return {s: int(m.group(1)) for s, m in zip(names, nums)}
    return {s: i for i, s in enumerate(sorted(names))}


# ----------------------------------------------------------------------------------------------
# one trial


@dataclass(frozen=True)
class _TrialCycles:
    x: list[np.ndarray]  # each (101, 24) m/s^2, rad/s
    y: list[np.ndarray]  # each (101, 3) N*m/kg
    duration: list[float]
    activity: list[int]
    report: TrialReport


def _trial_labels(subject: str, mode: str, mode_dir: Path, stem: str, gc_path: Path, opt: CamargoOptions):
    """How this trial's cycles get their activity: (labels or None, trial activity or None, how, conditions).

    ``labels`` is (Header, canonical Label) from the conditions table; ``conditions`` is its
    (path, Header) for the time-base checks, or None.
    """
    if mode == "treadmill":
        return None, "treadmill", "folder", None
    cond_path = _table_path(mode_dir, CONDITIONS, stem)
    if opt.direction == "labels" or mode == "levelground":
        if cond_path.is_file():
            cond = _read_csv(cond_path, ("Header",), text=("Label",))
            uniq, inverse = np.unique(cond["Label"], return_inverse=True)
            labels = (cond["Header"], np.array([_canon_label(v) for v in uniq])[inverse])
            return labels, None, "labels", (cond_path, cond["Header"])
        if mode == "levelground":
            logger.warning("%s: no conditions table; every cycle of this levelground trial is taken as "
                           "level walking (turns and stops included)", cond_path)
            return None, "level_walk", "unlabelled", None
        raise DataError(f"{cond_path}: file not found: the {mode} direction (ascent/descent) comes from its "
                        "'Label' column; or set CamargoOptions.direction to 'filename' or a mapping")
    d, how = _trial_direction(opt.direction, mode, subject, stem, gc_path)
    return None, f"{mode}_{d}", how, None


def _cycle_activity(labels, mode: str, t0: float, t1: float) -> tuple[str | None, str]:
    """(activity, "") from the labels over [t0, t1), or (None, "label_mixed" | "label_excluded")."""
    lt, lv = labels
    i0, i1 = int(np.searchsorted(lt, t0, side="left")), int(np.searchsorted(lt, t1, side="left"))
    sel = lv[i0:i1]
    if sel.size == 0:  # labels sparser than the cycle: the label in force at its start
        sel = lv[max(i0 - 1, 0):][:1]
    uniq = set(sel.tolist())
    if len(uniq) > 1:
        return None, "label_mixed"
    activity = _LABEL_ACTIVITY[mode].get(next(iter(uniq)))
    return (activity, "") if activity else (None, "label_excluded")


def _load_trial(subject: str, session: str, mode: str, mode_dir: Path, stem: str, mass: float,
                acc_units: str, gyro_units: str, opt: CamargoOptions, first_index: int) -> _TrialCycles:
    paths = {t: _table_path(mode_dir, t, stem) for t in TABLES}
    for t, p in paths.items():
        if not p.is_file():
            raise DataError(f"{p}: file not found (trial {stem!r} has no {t} table)")
    imu = _read_csv(paths["imu"], ("Header",) + IMU_COLUMNS)
    idt = _read_csv(paths["id"], ("Header",) + tuple(ID_COLUMNS.values()))
    gc = _read_csv(paths["gcRight"], ("Header", "HeelStrike"))
    labels, trial_activity, labelled_by, cond = _trial_labels(subject, mode, mode_dir, stem, paths["gcRight"], opt)
    times = {"imu": (paths["imu"], imu["Header"]), "id": (paths["id"], idt["Header"]),
             "gcRight": (paths["gcRight"], gc["Header"])}
    if cond is not None:
        times["conditions"] = cond
    for path, t in times.values():
        _check_header(path, t)
    _check_imu_rate(paths["imu"], imu["Header"], opt.imu_rate_tol)
    _check_aligned(times, opt.time_tol_s)

    acc_u = _detect_acc_units(paths["imu"], imu, acc_units)
    gyro_u = _detect_gyro_units(paths["imu"], imu, gyro_units)
    scale = np.array([(GRAVITY if acc_u == "g" else 1.0) if "_acc_" in c else
                      (math.pi / 180.0 if gyro_u == "deg/s" else 1.0) for c in CHANNELS])
    t_imu = imu["Header"]
    imu_x = np.stack([imu[c] for c in IMU_COLUMNS], axis=1) * scale  # (M, 24) m/s^2, rad/s
    signs = np.array([opt.moment_signs[j] for j in JOINTS], dtype=np.float64)
    t_id = idt["Header"]
    id_y = np.stack([idt[ID_COLUMNS[j]] for j in JOINTS], axis=1) * (signs / mass)  # (K, 3) N*m/kg

    dominant = {}
    for seg in SEGMENTS:
        g = imu_x[:, [CHANNELS.index(f"{seg}_gyro_{a}") for a in "xyz"]]  # (M, 3)
        g = g[np.isfinite(g).all(axis=1)]
        if g.shape[0] > 1:
            dominant[seg] = "xyz"[int(np.argmax(g.var(axis=0)))]

    t_gc, ramp = gc["Header"], gc["HeelStrike"]
    hs = heel_strikes_from_ramp(t_gc, ramp, path=paths["gcRight"])
    if hs.size < 2:
        logger.warning("%s: fewer than 2 right heel strikes in 'HeelStrike': no cycles", paths["gcRight"])
    frac = np.linspace(0.0, 1.0, SEQ_LEN)  # (101,) 0..100 % of the cycle
    xs, ys, durations, activities = [], [], [], []
    kept: Counter = Counter()
    dropped: Counter = Counter()
    for t0, t1 in zip(hs[:-1], hs[1:]):
        dur = t1 - t0
        activity, label_problem = trial_activity, ""
        if labels is not None:
            activity, label_problem = _cycle_activity(labels, mode, t0, t1)
        group = activity or mode  # what a dropped cycle is counted under
        # checks in the order of DROP_REASONS; a cycle is counted under the first that fails
        if not opt.min_cycle_s <= dur <= opt.max_cycle_s:
            dropped[(group, "duration")] += 1
            continue
        i0, i1 = int(np.searchsorted(t_gc, t0, side="right")), int(np.searchsorted(t_gc, t1, side="left"))
        v, tv = ramp[i0:i1], t_gc[i0:i1]  # the ramp strictly inside the cycle
        if v.size < 3 or not np.isfinite(v).all() or np.max(np.abs(v - 100.0 * (tv - t0) / dur)) > opt.phase_tol_pct:
            dropped[(group, "phase_invalid")] += 1
            continue
        if label_problem:
            dropped[(group, label_problem)] += 1
            continue
        tq = t0 + frac * dur  # (101,) s
        x, why_x = _resample(t_imu, imu_x, tq)  # (101, 24)
        y, why_y = _resample(t_id, id_y, tq) if x is not None else (None, "")  # (101, 3)
        if x is None or y is None:
            if "out_of_range" in (why_x, why_y):
                dropped[(group, "out_of_range")] += 1
            else:
                dropped[(group, "imu_nan" if x is None else "moment_nan")] += 1
            continue
        xs.append(x)
        ys.append(y)
        durations.append(dur)
        activities.append(ACTIVITIES.index(activity))
        kept[activity] += 1
    report = TrialReport(
        subject=subject, mode=mode, trial="/".join(p for p in (subject, session, mode, stem) if p),
        heel_strikes=int(hs.size), kept=dict(kept), dropped=dict(dropped), first_index=first_index,
        acc_units=acc_u, gyro_units=gyro_u, labelled_by=labelled_by, gyro_dominant_axis=dominant)
    return _TrialCycles(xs, ys, durations, activities, report)


# ----------------------------------------------------------------------------------------------
# physiological sign check


def _check_signs(subject: str, y: np.ndarray, signs: Mapping[str, int]) -> str:
    """Raise if the mapped level/treadmill mean curves contradict walking physiology (docstring)."""
    if y.shape[0] < 5:
        return f"skipped: {y.shape[0]} level/treadmill cycles (need 5)"
    mean = y.mean(axis=0)  # (101, 3)
    hip, knee, ankle = (mean[:, JOINTS.index(j)] for j in ("hip", "knee", "ankle"))
    n = y.shape[0]

    def fail(joint: str, what: str) -> DataError:
        return DataError(
            f"subject {subject}: id column {ID_COLUMNS[joint]!r} mapped with sign {signs[joint]:+d} gives "
            f"{what} over {n} level/treadmill cycles, contrary to walking physiology (pdckd convention: "
            "internal moment, extensor/plantarflexor +). Check the OpenSim model's coordinate directions "
            "and pass CamargoOptions(moment_signs=...), or check_signs=False to accept as is")

    if ankle[:61].mean() <= 0:
        raise fail("ankle", f"a mean ankle moment of {ankle[:61].mean():.3f} N*m/kg over 0-60 % (expected > 0)")
    peak = float(np.abs(ankle).max())
    if not 0.3 <= peak <= 5.0:
        raise fail("ankle", f"a peak ankle moment of {peak:.3g} N*m/kg (expected 0.3-5: moments in N*m, "
                            "divided once by the SubjectInfo mass)")
    if knee[5:26].mean() <= 0:
        raise fail("knee", f"a mean knee moment of {knee[5:26].mean():.3f} N*m/kg over 5-25 % (expected > 0)")
    if hip[:16].mean() <= hip[40:61].mean():
        raise fail("hip", f"a mean hip moment of {hip[:16].mean():.3f} over 0-15 % not above "
                          f"{hip[40:61].mean():.3f} over 40-60 %")
    return "passed"


# ----------------------------------------------------------------------------------------------
# entry point


def load_camargo(
    root: str | os.PathLike,
    *,
    subjects: Iterable[str] | None = None,
    seed: int = 0,
    acc_units: str = "auto",
    gyro_units: str = "auto",
    options: CamargoOptions | None = None,
    progress: bool = True,
) -> tuple[GaitCycles, LoadReport]:
    """Load right-leg gait cycles from a Camargo et al. 2021 CSV export (layout: module docstring).

    ``subjects``: names such as ``"AB06"`` (default: every subject folder under ``root``).
    ``acc_units``: "auto" | "g" | "m/s^2"; ``gyro_units``: "auto" | "rad/s" | "deg/s" (explicit units
    skip detection). Returns the cycles (subject-wise 7:2:1 split from ``seed``) and a report of
    everything kept, dropped and inferred. Raises ``DataError`` on malformed data.
    """
    opt = options or CamargoOptions()
    if acc_units not in ("auto",) + ACC_UNITS:
        raise ValueError(f"acc_units must be 'auto', 'g' or 'm/s^2', got {acc_units!r}")
    if gyro_units not in ("auto",) + GYRO_UNITS:
        raise ValueError(f"gyro_units must be 'auto', 'rad/s' or 'deg/s', got {gyro_units!r}")
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: not a directory")
    mass_col, mass_rows = _read_subject_info(root)

    ignored: list[str] = []
    found: dict[str, list[tuple[str, Path]]] = {}
    ignored_in: dict[str, list[str]] = {}
    for d in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        sess, ign = _sessions(d)
        if sess:
            found[d.name], ignored_in[d.name] = sess, ign
        else:
            ignored.append(f"{d} (no {'/'.join(MODES)} folder)")
    if subjects is None:
        names = sorted(found)
    else:
        names = sorted(set(subjects))
        missing = [s for s in names if s not in found]
        if missing:
            raise DataError(f"{root}: subject folder(s) {missing} not found; present: {sorted(found)}")
    if not names:
        raise DataError(f"{root}: no subject folders with {'/'.join(MODES)} data")
    masses = {s: _subject_mass(root, mass_col, mass_rows, s) for s in names}

    jobs = []
    for s in names:
        ignored += ignored_in[s]
        for session, sdir in found[s]:
            for mode in MODES:
                mdir = sdir / mode
                if mdir.is_dir():
                    jobs += [(s, session, mode, mdir, stem) for stem in _trial_stems(mdir)]

    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    dur: list[float] = []
    act: list[int] = []
    subj: list[str] = []
    trials: list[TrialReport] = []
    for s, session, mode, mdir, stem in tqdm(jobs, desc="camargo trials", unit="trial", disable=not progress):
        tc = _load_trial(s, session, mode, mdir, stem, masses[s], acc_units, gyro_units, opt, len(xs))
        xs += tc.x
        ys += tc.y
        dur += tc.duration
        act += tc.activity
        subj += [s] * len(tc.x)
        trials.append(tc.report)
    report_partial = LoadReport(str(root), tuple(trials), {}, {}, {}, tuple(ignored))
    if not xs:
        raise DataError(f"{root}: no usable gait cycles.\n{report_partial.summary()}")

    y = np.stack(ys).astype(np.float32)  # (N, 101, 3)
    subj_arr = np.array(subj)
    act_arr = np.array(act, dtype=np.int32)
    sign_checks: dict[str, str] = {}
    level = np.isin(act_arr, [ACTIVITIES.index("level_walk"), ACTIVITIES.index("treadmill")])
    for s in names:
        sign_checks[s] = (_check_signs(s, y[(subj_arr == s) & level], opt.moment_signs)
                          if opt.check_signs else "disabled")

    ids = _subject_ids(names)
    with_cycles = sorted(set(subj))  # a subject with no usable cycle must not take a split's place
    for s in sorted(set(names) - set(with_cycles)):
        logger.warning("subject %s: no usable cycles (see the report's drop counts)", s)
    split_of = subject_split(with_cycles, seed)
    cycles = GaitCycles(
        x=np.stack(xs).astype(np.float32),
        y=y,
        duration=np.array(dur, dtype=np.float32),
        subject=np.array([ids[s] for s in subj], dtype=np.int32),
        activity=act_arr,
        mass=np.array([masses[s] for s in subj], dtype=np.float32),
        split=np.array([split_of[s] for s in subj], dtype=np.int8),
    )
    report = LoadReport(
        root=str(root), trials=tuple(trials), subject_ids=ids,
        splits={name: tuple(s for s in with_cycles if split_of[s] == i) for i, name in enumerate(SPLITS)},
        sign_checks=sign_checks, ignored=tuple(ignored))
    for seg, axes in report.gyro_dominant_axes().items():
        if axes and max(axes, key=axes.get) != "xyz"[SAGITTAL_AXIS]:
            logger.warning("camargo %s gyro: largest variance mostly on axis %s, not %s (schema.SAGITTAL_AXIS), "
                           "where the physics loss reads the sagittal rate", seg, max(axes, key=axes.get),
                           "xyz"[SAGITTAL_AXIS])
    logger.info("%s", report.summary())
    return cycles, report
