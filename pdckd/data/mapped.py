"""Cut gait cycles out of recordings described by a column map (:mod:`pdckd.data.colmap`).

One code path for every layout: the Camargo loader (:mod:`pdckd.data.camargo`, layout ``camargo``)
and ``pdckd-data import MAP ROOT`` (layout ``pattern``) both read each trial through
:func:`cut_trial`, which

1. reads the map's tables (:func:`pdckd.data.tables.read_table`: CSV, MATLAB table, OpenSim .sto/.mot);
2. checks every time column (finite, increasing, in seconds), the IMU rate and that the tables
   share one time base;
3. maps the map's channels (the 24 of four IMUs, or its sensor set's: ``[map] sensors``; column,
   sign) and converts units (detected or given, and checked against the data either way, on each
   sensor's quasi-static samples, :func:`pdckd.data.signals.quasi_static_acc`: a "g" accelerometer
   that reads 9.8 when still is an error naming its columns);
4. optionally applies a sensor-to-segment :class:`pdckd.runtime.calibration.Calibration` fitted on
   the trial's own standing + walking windows (map section ``[calibration]``);
5. maps the three moments (column, sign, per kg or divided by the subject's mass);
6. finds right heel strikes from the map's source: a 0..100 %% gait-phase ramp, a vertical-force
   threshold crossing, or pdckd.runtime's :class:`HeelStrikeDetector` run over a gyro channel;
7. cuts each heel strike to next heel strike into a cycle resampled to 101 points (cubic spline
   through the table's own samples), and counts every cycle it does not keep under the first failed
   check of ``DROP_REASONS``: ``duration``, ``phase_invalid`` (the heel-strike source is not clean
   over the cycle: a broken phase ramp, NaN force), ``label_mixed``, ``label_excluded``,
   ``out_of_range``, ``imu_nan``, ``moment_nan``. A cycle whose IMU is usable but whose moments are NaN
   (off the force plates; Dataset B's broken right plate, whose strides the map's ``fallback = "detector"``
   cuts) is not dropped: it is an IMU-only cycle and goes to the IMU-only pool (``LoadReport.unlabelled``,
   :class:`pdckd.data.unlabelled.UnlabelledCycles`, with the map's channels; ``pdckd-train --unlabelled
   data``), counted per trial under ``TrialReport.pooled``.

The signal checks of steps 2, 3 and 6 live in :mod:`pdckd.data.signals`. Per subject, the level-ground/treadmill mean moment curves are checked against walking physiology
(:func:`check_signs`: one wrong sign inverts a training target). Splits are by subject, 7:2:1,
seeded (:func:`subject_split`).
"""

from __future__ import annotations

import logging
import math
import re
import string
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from pdckd.errors import DataError
from pdckd.schema import (
    ACTIVITIES,
    GRAVITY,
    JOINTS,
    SAGITTAL_AXIS,
    SEGMENTS,
    SEQ_LEN,
)

from .colmap import ColumnMap, Source
from .dataset import SPLITS, GaitCycles
from .signals import (
    check_aligned,
    check_imu_rate,
    check_time_column,
    detect_acc_units,
    detect_gyro_units,
    heel_strikes_from_detector,
    heel_strikes_from_force,
    heel_strikes_from_ramp,
)
from .split import subject_split
from .tables import SUFFIXES, read_table

logger = logging.getLogger(__name__)

DROP_REASONS = (
    "duration", "phase_invalid", "label_mixed", "label_excluded", "out_of_range", "imu_nan", "moment_nan",
)
_MASS_RANGE = (30.0, 200.0)  # kg, a plausible adult body mass
_SHOW_IGNORED = 30  # ignored paths listed by LoadReport.summary()


@dataclass(frozen=True)
class ImportOptions:
    """Checks of the cycle cutter; defaults suit 200 Hz lab recordings of walking."""

    min_cycle_s: float = 0.4  # shorter "cycles" are double-detected events
    max_cycle_s: float = 3.0  # longer ones span a stop (standing, turning on the spot)
    phase_tol_pct: float = 5.0  # allowed deviation of a gait-phase ramp from linear, in % of the cycle
    time_tol_s: float = 0.05  # allowed disagreement of table start/end times within a trial
    imu_rate_tol: float = 0.05  # relative tolerance on the IMU rate
    check_signs: bool = True  # physiological sign/magnitude check per subject (check_signs)

    def __post_init__(self) -> None:
        if not 0 < self.min_cycle_s < self.max_cycle_s:
            raise ValueError(f"need 0 < min_cycle_s < max_cycle_s, got {self.min_cycle_s}, {self.max_cycle_s}")
        if not (self.phase_tol_pct > 0 and self.time_tol_s >= 0 and self.imu_rate_tol > 0):
            raise ValueError("phase_tol_pct and imu_rate_tol must be > 0, time_tol_s >= 0")


@dataclass(frozen=True)
class TrialReport:
    """What one trial gave: cycles kept per activity, dropped per (activity-or-mode, reason)."""

    subject: str
    mode: str  # group a dropped cycle of unknown activity is counted under (Camargo: the mode folder)
    trial: str  # Camargo: "<subject>/<session>/<mode>/<stem>"; pattern layout: "<subject>/<trial>"
    heel_strikes: int
    kept: dict[str, int]  # activity -> cycles
    dropped: dict[tuple[str, str], int]  # (activity or mode, reason) -> cycles
    first_index: int  # index in GaitCycles of this trial's first kept cycle (kept cycles are contiguous)
    acc_units: str
    gyro_units: str
    labelled_by: str  # "labels" | "folder" | "filename" | "mapping" | "unlabelled"
    gyro_dominant_axis: dict[str, str]  # pdckd segment -> axis with the largest gyro variance
    files: tuple[str, ...] = ()  # the table files read
    calibration_deg: dict[str, float] | None = None  # segment -> rotation applied (deg), when calibrated
    pooled: dict[str, int] = field(default_factory=dict)  # activity -> NaN-moment cycles moved to the IMU-only pool


@dataclass(frozen=True)
class LoadReport:
    """Everything a loader (``load_camargo``, ``import_directory``) decided, so nothing it dropped or inferred is silent."""

    root: str
    trials: tuple[TrialReport, ...]
    subject_ids: dict[str, int]  # subject name -> GaitCycles.subject
    splits: dict[str, tuple[str, ...]]  # split name -> subject names
    sign_checks: dict[str, str]  # subject -> "passed" | "skipped: ..." | "disabled"
    ignored: tuple[str, ...]  # paths under root that were not read, with the reason
    source: str = "Camargo"  # what was loaded (the column map's name)
    unconfirmed: tuple[str, ...] = ()  # the map's notes on what its author could not check
    unlabelled: object = None  # UnlabelledCycles of the NaN-moment cycles (split: their subject's), or None

    @property
    def n_pooled(self) -> int:
        """Cycles with usable IMU and NaN moments, kept in the IMU-only pool instead of dropped."""
        return sum(n for t in self.trials for n in t.pooled.values())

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
        lines = [f"{self.source} load from {self.root}: {len(self.trials)} trials, "
                 f"{self.n_kept} cycles kept, {self.n_dropped} dropped"]
        kept = self.kept()
        for act in ACTIVITIES:
            n = sum(v for (_, a), v in kept.items() if a == act)
            if n:
                lines.append(f"  kept {act:14s} {n}")
        for reason, n in self.dropped_by_reason().items():
            lines.append(f"  dropped {reason:12s} {n}")
        if self.n_pooled:
            lines.append(f"  IMU-only pool (moments NaN) {self.n_pooled}")
        for name in SPLITS:
            lines.append(f"  {name:5s} subjects: {', '.join(self.splits.get(name, ())) or '-'}")
        lines.append(f"  gyro axis of largest variance per segment (trials): {self.gyro_dominant_axes()}")
        for subj, res in self.sign_checks.items():
            if res != "passed":
                lines.append(f"  sign check {subj}: {res}")
        for path in self.ignored[:_SHOW_IGNORED]:
            lines.append(f"  ignored {path}")
        if len(self.ignored) > _SHOW_IGNORED:  # the full list stays in .ignored (and the import's report JSON)
            lines.append(f"  ... and {len(self.ignored) - _SHOW_IGNORED} more ignored paths (LoadReport.ignored)")
        for note in self.unconfirmed:
            lines.append(f"  unconfirmed in the map: {note}")
        return "\n".join(lines)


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
# one trial


@dataclass(frozen=True)
class TrialCycles:
    x: list[np.ndarray]  # each (101, C) m/s^2, rad/s (C: the map's channel_list)
    y: list[np.ndarray]  # each (101, 3) N*m/kg
    duration: list[float]
    activity: list[int]
    report: TrialReport
    pool_x: list[np.ndarray] = field(default_factory=list)  # each (101, C): usable IMU, NaN moments
    pool_duration: list[float] = field(default_factory=list)
    pool_activity: list[int] = field(default_factory=list)
    speed: list[float] | None = None  # per kept cycle, m/s (the map's [speed] column), when the trial has it


@dataclass(frozen=True)
class TrialActivity:
    """How a trial's cycles get their activity: one for the whole trial, or per cycle from labels."""

    trial: str | None = None  # activity of every cycle
    labels: tuple[np.ndarray, np.ndarray] | None = None  # (time s, canonical label) per label row
    label_activity: Mapping[str, str] | None = None  # canonical label -> activity
    labelled_by: str = "rules"
    timebase: tuple[Path, np.ndarray, str] | None = None  # the label table's (path, time, column): aligned too

    def of_cycle(self, t0: float, t1: float) -> tuple[str | None, str]:
        """(activity, "") or (None, "label_mixed" | "label_excluded")."""
        if self.labels is None:
            return self.trial, ""
        lt, lv = self.labels
        i0, i1 = int(np.searchsorted(lt, t0, side="left")), int(np.searchsorted(lt, t1, side="left"))
        sel = lv[i0:i1]
        if sel.size == 0:  # labels sparser than the cycle: the label in force at its start
            sel = lv[max(i0 - 1, 0):][:1]
        uniq = set(sel.tolist())
        if len(uniq) > 1:
            return None, "label_mixed"
        activity = (self.label_activity or {}).get(next(iter(uniq)))
        return (activity, "") if activity else (None, "label_excluded")


def _read_roles(cmap: ColumnMap, paths: Mapping[str, Path]) -> dict[str, tuple[Path, dict[str, np.ndarray]]]:
    """role -> (path, columns) for every role the map reads; a file shared by roles is read once."""
    by_path: dict[Path, list[str]] = {}
    for role in paths:
        cols = cmap.columns_of(role)
        if len(cols) > 1:
            by_path.setdefault(paths[role], []).extend(c for c in cols if c not in by_path.get(paths[role], []))
    var = {paths[r]: cmap.variables.get(r) for r in paths}
    tables = {p: read_table(p, cols, variable=var[p]).columns for p, cols in by_path.items()}
    return {role: (paths[role], tables[paths[role]]) for role in paths if paths[role] in tables}


def _mapped(cols: Mapping[str, np.ndarray], src: Source) -> np.ndarray:
    return cols[src.column] * float(src.sign)


def cut_trial(cmap: ColumnMap, paths: Mapping[str, Path], *, subject: str, trial: str, group: str, mass: float,
              activity: TrialActivity, acc_units: str = "auto", gyro_units: str = "auto",
              opt: ImportOptions = ImportOptions(), first_index: int = 0) -> TrialCycles:
    """Cut one trial's tables into gait cycles, counting every cycle not kept (module docstring).

    Args:
        cmap: the column map; ``paths``: role -> file of this trial for every role in ``cmap.files``
            the trial has (the label table may be absent).
        subject, trial, group: names for the report (``group``: what a dropped cycle of unknown
            activity is counted under); ``mass``: kg.
        acc_units / gyro_units: "auto" to use the map's units (which may themselves be "auto").
    Raises:
        DataError: a missing file or column, bad time columns, wrong units, a malformed phase ramp
            (each naming the file and the column).
    """
    for role, p in paths.items():
        if not p.is_file():
            raise DataError(f"{p}: file not found (trial {trial!r} has no {role} table)")
    read = _read_roles(cmap, paths)
    imu_role = next(iter(cmap.files))
    times = {role: (p, cols[cmap.time[role]]) for role, (p, cols) in read.items()}
    if activity.timebase is not None:
        p, t, col = activity.timebase
        times["_labels"] = (p, t)
    for role, (p, t) in times.items():
        check_time_column(p, t, cmap.time.get(role, activity.timebase[2] if activity.timebase else "time"))
    check_imu_rate(read[imu_role][0], times[imu_role][1], opt.imu_rate_tol, cmap.sample_rate_hz, cmap.time[imu_role])
    hs_src = cmap.heel_strike
    ref = hs_src.table if hs_src.table in times else imu_role
    check_aligned(times, opt.time_tol_s, ref, cmap.time[ref])

    imu_path = read[imu_role][0]
    t_imu = times[imu_role][1]
    chans = cmap.channel_list  # CHANNELS, or the map's sensor subset in the same order
    raw = np.stack([_mapped(read[cmap.channels[c].table][1], cmap.channels[c]) for c in chans], axis=1)  # (M, C)
    acc_u = detect_acc_units(imu_path, raw, cmap, cmap.acc_units if acc_units == "auto" else acc_units)
    gyro_u = detect_gyro_units(imu_path, raw, cmap, cmap.gyro_units if gyro_units == "auto" else gyro_units)
    scale = np.array([(GRAVITY if acc_u == "g" else 1.0) if "_acc_" in c else
                      (math.pi / 180.0 if gyro_u == "deg/s" else 1.0) for c in chans])
    imu_x = raw * scale  # (M, C) m/s^2, rad/s
    cal_deg = None
    if cmap.calibration is not None:
        imu_x, cal_deg = _calibrate(imu_path, t_imu, imu_x, cmap.calibration, cmap.sample_rate_hz)

    mpath, mcols = read[cmap.moments["hip"].table]
    t_id = times[cmap.moments["hip"].table][1]
    per = 1.0 if cmap.moments_per_kg else 1.0 / mass
    id_y = np.stack([_mapped(mcols, cmap.moments[j]) for j in JOINTS], axis=1) * per  # (K, 3) N*m/kg

    dominant = {}
    for seg in cmap.segments:
        g = imu_x[:, [chans.index(f"{seg}_gyro_{a}") for a in "xyz"]]  # (M, 3)
        g = g[np.isfinite(g).all(axis=1)]
        if g.shape[0] > 1:
            dominant[seg] = "xyz"[int(np.argmax(g.var(axis=0)))]

    speed_of = _speed_of(cmap, read)
    hs, valid = _heel_strikes(cmap, read, times, t_imu, imu_x)
    if hs.size < 2:
        logger.warning("%s: fewer than 2 right heel strikes (%s): no cycles", trial, hs_src.kind)
    frac = np.linspace(0.0, 1.0, SEQ_LEN)  # (101,) 0..100 % of the cycle
    xs, ys, durations, activities, speeds = [], [], [], [], []
    kept: Counter = Counter()
    dropped: Counter = Counter()
    pooled: Counter = Counter()
    pool_x, pool_d, pool_a = [], [], []
    for t0, t1 in zip(hs[:-1], hs[1:]):
        dur = t1 - t0
        act, label_problem = activity.of_cycle(t0, t1)
        where = act or group  # what a dropped cycle is counted under
        # checks in the order of DROP_REASONS; a cycle is counted under the first that fails
        if not opt.min_cycle_s <= dur <= opt.max_cycle_s:
            dropped[(where, "duration")] += 1
            continue
        if not valid(t0, t1, dur, opt):
            dropped[(where, "phase_invalid")] += 1
            continue
        if label_problem:
            dropped[(where, label_problem)] += 1
            continue
        tq = t0 + frac * dur  # (101,) s
        x, why_x = _resample(t_imu, imu_x, tq)  # (101, 24)
        y, why_y = _resample(t_id, id_y, tq) if x is not None else (None, "")  # (101, 3)
        if x is None or y is None:
            if "out_of_range" in (why_x, why_y):
                dropped[(where, "out_of_range")] += 1
            elif x is not None:  # usable IMU, NaN moments: the IMU-only pool, not the bin
                pool_x.append(x)
                pool_d.append(dur)
                pool_a.append(ACTIVITIES.index(act))
                pooled[act] += 1
            else:
                dropped[(where, "imu_nan")] += 1
            continue
        xs.append(x)
        ys.append(y)
        durations.append(dur)
        activities.append(ACTIVITIES.index(act))
        if speed_of is not None:
            speeds.append(speed_of(t0, t1))
        kept[act] += 1
    files = tuple(sorted({str(p) for p, _ in read.values()} | ({str(activity.timebase[0])} if activity.timebase else set())))
    report = TrialReport(
        subject=subject, mode=group, trial=trial, heel_strikes=int(hs.size), kept=dict(kept), dropped=dict(dropped),
        first_index=first_index, acc_units=acc_u, gyro_units=gyro_u, labelled_by=activity.labelled_by,
        gyro_dominant_axis=dominant, files=files, calibration_deg=cal_deg, pooled=dict(pooled))
    return TrialCycles(xs, ys, durations, activities, report, pool_x, pool_d, pool_a,
                       speeds if speed_of is not None else None)


def _speed_of(cmap: ColumnMap, read):
    """``(t0, t1) -> m/s``: the mean of the map's [speed] column over the cycle's samples (NaN where the
    table has none there, or a NaN in them: not a speed), or None when this trial has no speed table."""
    if cmap.speed is None or cmap.speed.table not in read:
        return None
    path, cols = read[cmap.speed.table]
    t, v = cols[cmap.time[cmap.speed.table]], cols[cmap.speed.column].astype(np.float64)
    if np.isfinite(v).any() and not (np.nanmin(v) >= 0 and np.nanmax(v) < 10):
        raise DataError(f"{path}: column {cmap.speed.column!r} ranges {np.nanmin(v):.3g}..{np.nanmax(v):.3g}; "
                        "expected a walking speed in m/s (0..10)")

    def of(t0: float, t1: float) -> float:
        i0, i1 = np.searchsorted(t, t0, side="left"), np.searchsorted(t, t1, side="right")
        return float(v[i0:i1].mean()) if i1 > i0 else float("nan")
    return of


def _heel_strikes(cmap: ColumnMap, read, times, t_imu: np.ndarray, imu_x: np.ndarray):
    """(heel strikes (K,) s, valid(t0, t1, dur, opt) -> bool: is the source clean over the cycle)."""
    src = cmap.heel_strike
    chans = cmap.channel_list
    if src.kind == "detector":
        return heel_strikes_from_detector(t_imu, imu_x[:, chans.index(src.channel)]), lambda *a: True
    path, cols = read[src.table]
    t = times[src.table][1]
    if src.kind == "phase":
        v = cols[src.column] * float(src.sign)
        hs = heel_strikes_from_ramp(t, v, path=path, column=src.column)

        def phase_ok(t0, t1, dur, opt) -> bool:
            i0, i1 = int(np.searchsorted(t, t0, side="right")), int(np.searchsorted(t, t1, side="left"))
            r, tr = v[i0:i1], t[i0:i1]  # the ramp strictly inside the cycle
            return r.size >= 3 and bool(np.isfinite(r).all()) and \
                float(np.max(np.abs(r - 100.0 * (tr - t0) / dur))) <= opt.phase_tol_pct
        return hs, phase_ok
    f = cols[src.column] * float(src.sign)
    hs = heel_strikes_from_force(t, f, src.threshold_n, src.min_stance_s)
    gap = None
    if src.fallback == "detector" and not np.isfinite(f).all():
        # a broken plate: where the force is NaN, heel strikes come from the IMU (HeelStrikeDetector);
        # the moments there are NaN too, so those cycles go to the IMU-only pool (TrialReport.pooled)
        nan_f = ~np.isfinite(f)
        hs_d = heel_strikes_from_detector(t_imu, imu_x[:, chans.index(src.channel)])
        at = np.clip(np.searchsorted(t, hs_d), 0, t.size - 1)
        hs = np.sort(np.concatenate([hs, hs_d[nan_f[at]]]))
        gap = np.interp(t_imu, t, nan_f.astype(float)) > 0.5  # (M,) the IMU samples without a force

    def force_ok(t0, t1, dur, opt) -> bool:
        i0, i1 = int(np.searchsorted(t, t0, side="left")), int(np.searchsorted(t, t1, side="right"))
        seg = f[max(i0 - 1, 0):i1 + 1]
        if np.isfinite(seg).all():
            return True
        if gap is None:
            return False
        j0, j1 = int(np.searchsorted(t_imu, t0)), int(np.searchsorted(t_imu, t1))
        return bool(gap[j0:j1 + 1].all())  # a stride wholly without force: cut by the detector
    return hs, force_ok


def _calibrate(path: Path, t: np.ndarray, x: np.ndarray, windows, rate_hz: float) -> tuple[np.ndarray, dict[str, float]]:
    """Fit a Calibration on the trial's own standing and walking windows and apply it to ``x`` (M, 24);
    ``rate_hz`` is the map's IMU rate (checked before), which the stride search needs."""
    from pdckd.runtime.calibration import Calibration, CalibrationError

    (s0, s1), (w0, w1) = windows
    rel = t - t[0]
    stand, walk = (rel >= s0) & (rel < s1), (rel >= w0) & (rel < w1)
    try:
        cal = Calibration.fit(x[stand], x[walk], rate_hz=rate_hz)
    except CalibrationError as e:
        raise DataError(f"{path}: sensor-to-segment calibration on standing {s0:g}-{s1:g} s and walking "
                        f"{w0:g}-{w1:g} s (the map's [calibration]) failed: {e}") from e
    return cal.apply(x), {s: round(a, 2) for s, a in cal.angles_deg().items()}


# ----------------------------------------------------------------------------------------------
# pattern layout


def _template_regex(template: str) -> tuple[re.Pattern, list[str]]:
    """'{subject}/{trial}/imu.csv' -> regex with a named group per field (a field is one path part
    or a piece of one), and the field names."""
    out, fields = [], []
    for lit, fname, _, _ in string.Formatter().parse(template):
        out.append(re.escape(lit))
        if fname is not None:
            if fname in fields:
                out.append(f"(?P={fname})")
            else:
                fields.append(fname)
                out.append(f"(?P<{fname}>[^/]+?)")
    return re.compile("^" + "".join(out) + "$"), fields


def _masses(cmap: ColumnMap, root: Path) -> dict[str, tuple[float, str]]:
    """subject -> (kg, where it came from) from the map's values and/or mass table."""
    out = {s: (m, f"{cmap.path} [mass] values") for s, m in cmap.mass_values.items()}
    if cmap.mass_file:
        p = root / cmap.mass_file
        tab = read_table(p, (cmap.mass_column,), (cmap.mass_subject_column,), variable=None)
        for i, (s, m) in enumerate(zip(tab[cmap.mass_subject_column], tab[cmap.mass_column])):
            out.setdefault(str(s), (float(m), f"{p}: column {cmap.mass_column!r}, row {i + 1}"))
    return out


def subject_mass(masses: Mapping[str, tuple[float, str]], subject: str, where: str) -> float:
    """A subject's mass, checked plausible (30-200 kg: catches a weight in N or a mass in lb)."""
    if subject not in masses:
        raise DataError(f"{where}: no body mass for subject {subject!r} (known: {sorted(masses)})")
    m, src = masses[subject]
    if not (np.isfinite(m) and _MASS_RANGE[0] <= m <= _MASS_RANGE[1]):
        raise DataError(f"{src}: mass {m!r} kg of {subject!r} is not a plausible adult body mass "
                        f"({_MASS_RANGE[0]:g}-{_MASS_RANGE[1]:g} kg)")
    return m


def finish(cmap: ColumnMap, root: Path, parts: list[TrialCycles], subjects: Sequence[str], masses: Mapping[str, float],
           ignored: Sequence[str], seed: int, check: bool, sign_hint: str) -> tuple[GaitCycles, LoadReport]:
    """Stack the trials' cycles, run the sign checks, split by subject; the LoadReport of it all."""
    xs = [x for p in parts for x in p.x]
    trials = tuple(p.report for p in parts)
    subj = [p.report.subject for p in parts for _ in p.x]
    partial = LoadReport(str(root), trials, {}, {}, {}, tuple(ignored), cmap.name, cmap.unconfirmed)
    if not xs:
        raise DataError(f"{root}: no usable gait cycles.\n{partial.summary()}")
    y = np.stack([v for p in parts for v in p.y]).astype(np.float32)  # (N, 101, 3)
    act = np.array([a for p in parts for a in p.activity], dtype=np.int32)
    subj_arr = np.array(subj)
    level = np.isin(act, [ACTIVITIES.index("level_walk"), ACTIVITIES.index("treadmill")])
    sign_checks = {s: (check_signs(s, y[(subj_arr == s) & level], cmap.moments, sign_hint) if check else "disabled")
                   for s in subjects}
    ids = _subject_ids(list(subjects))
    with_cycles = sorted(set(subj))  # a subject with no usable cycle must not take a split's place
    for s in sorted(set(subjects) - set(with_cycles)):
        logger.warning("subject %s: no usable cycles (see the report's drop counts)", s)
    split_of = subject_split(with_cycles, seed)
    cycles = GaitCycles(
        x=np.stack(xs).astype(np.float32), y=y, channels=cmap.channel_list,
        duration=np.array([d for p in parts for d in p.duration], dtype=np.float32),
        subject=np.array([ids[s] for s in subj], dtype=np.int32), activity=act,
        mass=np.array([masses[s] for s in subj], dtype=np.float32),
        split=np.array([split_of[s] for s in subj], dtype=np.int8),
        # speed per cycle where a trial has the map's [speed] table, NaN elsewhere (not a speed); None without one
        speed=np.array([v for p in parts for v in (p.speed or [np.nan] * len(p.x))], dtype=np.float32)
        if any(p.speed is not None for p in parts) else None,
    )
    report = LoadReport(
        root=str(root), trials=trials, subject_ids=ids,
        splits={name: tuple(s for s in with_cycles if split_of[s] == i) for i, name in enumerate(SPLITS)},
        sign_checks=sign_checks, ignored=tuple(ignored), source=cmap.name, unconfirmed=cmap.unconfirmed,
        unlabelled=_pool(parts, ids, masses, split_of, cmap.channel_list))
    for seg, axes in report.gyro_dominant_axes().items():
        if axes and max(axes, key=axes.get) != "xyz"[SAGITTAL_AXIS]:
            logger.warning("%s %s gyro: largest variance mostly on axis %s, not %s (schema.SAGITTAL_AXIS), "
                           "where the physics loss reads the sagittal rate", cmap.name, seg, max(axes, key=axes.get),
                           "xyz"[SAGITTAL_AXIS])
    logger.info("%s", report.summary())
    return cycles, report


def _pool(parts: list[TrialCycles], ids: Mapping[str, int], masses: Mapping[str, float],
          split_of: Mapping[str, int], channels: Sequence[str]):
    """The NaN-moment cycles of every trial as UnlabelledCycles on the map's ``channels`` (split: the
    subject's, or none), or None."""
    from .unlabelled import NO_SPLIT, UnlabelledCycles

    subj = [p.report.subject for p in parts for _ in p.pool_x]
    if not subj:
        return None
    return UnlabelledCycles(
        x=np.stack([x for p in parts for x in p.pool_x]).astype(np.float32),
        duration=np.array([d for p in parts for d in p.pool_duration], np.float32),
        subject=np.array([ids[s] for s in subj], np.int32),
        activity=np.array([a for p in parts for a in p.pool_activity], np.int32),
        mass=np.array([masses[s] for s in subj], np.float32),
        split=np.array([split_of.get(s, NO_SPLIT) for s in subj], np.int8), channels=tuple(channels))


def import_pattern(cmap: ColumnMap, root: Path, *, seed: int = 0, options: "ImportOptions",
                   progress: bool = True) -> tuple[GaitCycles, LoadReport]:
    """The ``pattern`` layout of :func:`pdckd.data.source.import_directory`: trials found by the
    first ``[files]`` template under ``root`` (an existing directory), cut with ``options``."""
    from tqdm import tqdm

    opt = options
    roles = list(cmap.files)
    rx, fields = _template_regex(cmap.files[roles[0]])
    if "subject" not in fields:
        raise DataError(f"{cmap.path}: [files] {roles[0]} = {cmap.files[roles[0]]!r} must contain {{subject}}")
    trials, ignored = [], []
    other = {r: _template_regex(cmap.files[r])[0] for r in roles[1:]}
    for p in sorted(q for q in root.rglob("*") if q.is_file() and q.suffix.lower() in SUFFIXES):
        rel = p.relative_to(root).as_posix()
        m = rx.match(rel)
        if m:
            trials.append((m.groupdict(), p))
        elif not any(r.match(rel) for r in other.values()) and rel != cmap.mass_file:
            ignored.append(f"{p} (matches no [files] template of {cmap.name})")
    if not trials:
        raise DataError(f"{root}: no file matches [files] {roles[0]} = {cmap.files[roles[0]]!r} of {cmap.path}")
    masses_all = _masses(cmap, root)
    jobs, subjects = [], []
    for f, p in trials:
        key = "/".join(v for v in f.values())
        act = cmap.activity_of(key)
        if act is None:
            ignored.append(f"{p} (trial {key!r}: no [activity] rule matches)")
            continue
        paths = {r: root / cmap.files[r].format(**f) for r in roles}
        jobs.append((f, key, act, paths))
        if f["subject"] not in subjects:
            subjects.append(f["subject"])
    if not jobs:
        raise DataError(f"{root}: every trial was ignored (no [activity] rule matches any):\n  " + "\n  ".join(ignored))
    masses = {s: subject_mass(masses_all, s, cmap.path) for s in subjects}
    parts: list[TrialCycles] = []
    n = 0
    for f, key, act, paths in tqdm(jobs, desc=f"{cmap.name} trials", unit="trial", disable=not progress):
        tc = cut_trial(cmap, paths, subject=f["subject"], trial=key, group=act, mass=masses[f["subject"]],
                       activity=TrialActivity(trial=act, labelled_by="rules"), opt=opt, first_index=n)
        n += len(tc.x)
        parts.append(tc)
    return finish(cmap, root, parts, sorted(subjects), masses, ignored, seed, opt.check_signs,
                  f"the [moments] signs of {cmap.path}")


# ----------------------------------------------------------------------------------------------
# splits and sign checks


def _subject_ids(names: Sequence[str]) -> dict[str, int]:
    """AB06 -> 6 when every name ends in a distinct number; else the index in sorted order."""
    nums = [re.search(r"(\d+)$", s) for s in names]
    if all(nums) and len({int(m.group(1)) for m in nums}) == len(names):
        return {s: int(m.group(1)) for s, m in zip(names, nums)}
    return {s: i for i, s in enumerate(sorted(names))}


def check_signs(subject: str, y: np.ndarray, moments: Mapping[str, "Source"], hint: str = "the map's [moments] signs") -> str:
    """Raise if the mapped level/treadmill mean curves contradict walking physiology (docstring)."""
    if y.shape[0] < 5:
        return f"skipped: {y.shape[0]} level/treadmill cycles (need 5)"
    mean = y.mean(axis=0)  # (101, 3)
    hip, knee, ankle = (mean[:, JOINTS.index(j)] for j in ("hip", "knee", "ankle"))
    n = y.shape[0]

    def fail(joint: str, what: str) -> DataError:
        return DataError(
            f"subject {subject}: moment column {moments[joint].column!r} mapped with sign {moments[joint].sign:+d} gives "
            f"{what} over {n} level/treadmill cycles, contrary to walking physiology (pdckd convention: "
            "internal moment, extensor/plantarflexor +). Check the OpenSim model's coordinate directions "
            f"and fix {hint}, or pass check_signs=False to accept as is")

    if ankle[:61].mean() <= 0:
        raise fail("ankle", f"a mean ankle moment of {ankle[:61].mean():.3f} N*m/kg over 0-60 % (expected > 0)")
    peak = float(np.abs(ankle).max())
    if not 0.3 <= peak <= 5.0:
        raise fail("ankle", f"a peak ankle moment of {peak:.3g} N*m/kg (expected 0.3-5: moments in N*m, "
                            "divided once by the body mass)")
    if knee[5:26].mean() <= 0:
        raise fail("knee", f"a mean knee moment of {knee[5:26].mean():.3f} N*m/kg over 5-25 % (expected > 0)")
    if hip[:16].mean() <= hip[40:61].mean():
        raise fail("hip", f"a mean hip moment of {hip[:16].mean():.3f} over 0-15 % not above "
                          f"{hip[40:61].mean():.3f} over 40-60 %")
    return "passed"
