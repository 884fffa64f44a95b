"""Loader for the Camargo et al. 2021 lower-limb dataset (Dataset A of the paper): the release as
released (one MATLAB ``table`` per ``.mat`` file) or its CSV re-export.

Camargo J, Ramanathan A, Flanagan W, Young A. "A comprehensive, open-source dataset of lower limb
biomechanics in multiple conditions of stairs, ramps, and level-ground ambulation and transitions."
J Biomech 119 (2021) 110320. The release stores one MATLAB table per file, which scipy cannot read;
the ``.mat`` files are read with mat-io (the ``[import]`` extra, :mod:`pdckd.data.tables`), CSV
re-exports (e.g. MATLAB ``writetable(data, 'x.csv')``) with the csv module. Both go through the same
cutter (:func:`pdckd.data.mapped.cut_trial`) with the same checks, so they give identical cycles.
The columns, moment signs, heel-strike source, mass table and label rules come from the shipped
column map ``pdckd/data/maps/camargo2021.toml`` (:mod:`pdckd.data.colmap`); what stays here is the
release's directory layout and its direction rules for ramps and stairs.

Directory convention (the release's own layout; each file ``.mat`` or ``.csv``; where a trial has
both, the ``.mat`` is read and the ``.csv`` listed as ignored)::

    ROOT/SubjectInfo.csv                         columns Subject, Weight (kg; "Mass" also accepted); or .mat
    ROOT/AB06/10_09_18/<mode>/<table>/<trial>.mat  the release: subject / session date / mode / table
    ROOT/AB06/<mode>/<table>/<trial>.csv           also accepted: no session-date level, CSV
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

Channels: the trunk IMU takes pelvis's slot (docs/design.md §3), then thigh, shank, foot; acc then gyro;
x, y, z. Sensor axes are passed through unchanged: the contract says "each IMU's own frame". The
report says which gyro axis carries most of the variance per segment (in gait that is the sagittal
axis), because the physics loss assumes ``schema.SAGITTAL_AXIS`` (z) and real sensors may differ.

Units: the release stores accelerometers in g and gyroscopes in rad/s, and the shipped map states
so: nothing is guessed, but the data are still checked (a trial whose still sensors read 9.8 "g" is
refused, naming its columns). With units "auto" (a map saying so, or ``acc_units=``/``gyro_units=``
"auto" on such a map), accelerometers are classified per sensor from the median |acc| over its
quasi-static samples (the fifth with the lowest |gyro|: a still sensor reads exactly |g|, so this
holds for walking-only trials, where a foot's whole-trial median is 1.5-2 g): about 1 in g, about
9.81 in m/s^2, anything else an error; gyroscopes per trial from the 99th percentile of |omega| of
the most active sensor (1-25 -> rad/s; 60-1500 -> deg/s; anything else is ambiguous and an error).
Either can be forced with ``acc_units=`` / ``gyro_units=``. Output is m/s^2 and rad/s.

Conditions: ``conditions/<trial>`` holds the ``labels`` table for levelground/ramp/stair but a
``speed`` table (Header, Speed) for the treadmill; treadmill cycles take their activity from the
folder, and their speed from that table (the map's ``[speed]``: the mean belt speed over the
cycle's samples, ``GaitCycles.speed``; NaN for the other modes' cycles, whose speed the release
does not state), so accuracy can be broken down by speed as on the synthetic data. ``SubjectInfo.mat`` is the MATLAB table ``data`` (Subject,
Weight, Height).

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
(Winter's data, docs/design.md §3): ankle positive on average over 0-60 % of the cycle with a peak between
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

import logging
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
from tqdm import tqdm

from pdckd.errors import DataError
from pdckd.schema import CHANNELS, JOINTS

from .colmap import ColumnMap, Source, builtin_map, load_map
from .dataset import GaitCycles
from .mapped import (  # noqa: F401  (re-exported: the loader's public names before the column maps)
    DROP_REASONS,
    ImportOptions,
    LoadReport,
    TrialActivity,
    TrialCycles,
    TrialReport,
    cut_trial,
    finish,
    heel_strikes_from_ramp,
    subject_mass,
)
from .split import subject_split  # noqa: F401  (re-exported)
from .tables import read_table, table_columns

logger = logging.getLogger(__name__)

MODES = ("levelground", "ramp", "stair", "treadmill")
CAMARGO_MAP = builtin_map("camargo2021")
_SUFFIXES = (".mat", ".csv")  # the release's format first
SUBJECT_INFO = "SubjectInfo"

#: pdckd segment -> Camargo sensor name (the trunk IMU takes the pelvis slot, docs/design.md §3)
SENSOR_OF_SEGMENT = {"pelvis": "trunk", "thigh": "thigh", "shank": "shank", "foot": "foot"}


def _shipped() -> ColumnMap:
    return load_map(CAMARGO_MAP)


#: the 24 Camargo IMU columns, in pdckd channel order (schema.CHANNELS), as the shipped map says
IMU_COLUMNS = tuple(_shipped().channels[c].column for c in CHANNELS)
#: pdckd joint -> OpenSim id column
ID_COLUMNS = {j: _shipped().moments[j].column for j in JOINTS}
#: sign that turns each OpenSim moment into pdckd's convention (reasoning in the module docstring)
CAMARGO_MOMENT_SIGNS = {j: _shipped().moments[j].sign for j in JOINTS}
TABLES = tuple(_shipped().files[r] for r in ("imu", "moments", "events"))  # required per trial
CONDITIONS = _shipped().files["labels"]  # optional per trial

ACC_UNITS = ("g", "m/s^2")
GYRO_UNITS = ("rad/s", "deg/s")
_DIRECTION_WORDS = {"ascent": ("ascent", "up"), "descent": ("descent", "down")}


@dataclass(frozen=True)
class CamargoOptions(ImportOptions):
    """Knobs of ``load_camargo`` beyond the common ones; defaults suit the released dataset."""

    direction: str | Mapping[str, str] = "labels"  # "labels" | "filename" | {trial: "ascent"|"descent"}
    moment_signs: Mapping[str, int] = field(default_factory=lambda: dict(CAMARGO_MOMENT_SIGNS))

    def __post_init__(self) -> None:
        super().__post_init__()
        if set(self.moment_signs) != set(JOINTS) or any(v not in (-1, 1) for v in self.moment_signs.values()):
            raise ValueError(f"moment_signs must map each of {JOINTS} to +1 or -1, got {dict(self.moment_signs)}")
        if not (isinstance(self.direction, Mapping) or self.direction in ("labels", "filename")):
            raise ValueError(f"direction must be 'labels', 'filename' or a mapping, got {self.direction!r}")


# ----------------------------------------------------------------------------------------------
# layout


def _canon_label(s: str) -> str:
    return re.sub(r"[^a-z]", "", s.lower())


def _read_subject_info(root: Path, cmap: ColumnMap) -> tuple[Path, str, dict[str, tuple[float, str]]]:
    """(file, mass column, {subject: (mass kg, where)}) from the map's mass table (SubjectInfo.csv or
    .mat), its subject column, and a mass column in kg (Weight, Mass, ...); checked per loaded subject."""
    stem = Path(cmap.mass_file or SUBJECT_INFO).stem
    cands_p = [root / f"{stem}{s}" for s in _SUFFIXES if (root / f"{stem}{s}").is_file()]
    if not cands_p:
        raise DataError(f"{root / (stem + '.csv')}: file not found (needed for each subject's mass; "
                        f"{stem}.mat also accepted)")
    path = cands_p[0]
    var = cmap.mat_variable  # the release's SubjectInfo.mat: table 'data' (Subject, Weight, Height)
    header = table_columns(path, variable=var)
    cands = [h for h in header if re.fullmatch(r"(weight|mass|bodymass)(_?\(?kg\)?)?", re.sub(r"\s", "", h.lower()))]
    if not cands:
        if any(re.search(r"(weight|mass)", h.lower()) for h in header):
            raise DataError(f"{path}: column 'Weight' must be in kg; found {header}")
        raise DataError(f"{path}: missing column 'Weight' (body mass, kg); columns present: {header}")
    if len(cands) > 1:
        raise DataError(f"{path}: several mass columns {cands}; keep one 'Weight' column in kg")
    subj = cmap.mass_subject_column
    table = read_table(path, numeric=(cands[0],), text=(subj,), variable=var)
    masses: dict[str, tuple[float, str]] = {}
    for i, (name, m) in enumerate(zip(table[subj], table[cands[0]])):
        if name in masses:
            raise DataError(f"{path}: column {subj!r}: {name!r} appears twice")
        masses[str(name)] = (float(m), f"{path}: column {cands[0]!r}, line {i + 2}")
    return path, cands[0], masses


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


def _trial_stems(mode_dir: Path, cmap: ColumnMap) -> tuple[list[str], list[str]]:
    """(trial stems, ignored files): every .mat/.csv in the mode's table folders; a .csv whose trial
    also has a .mat is ignored (the release's .mat is read)."""
    tables = [cmap.files[r] for r in cmap.files]
    present = [t for t in tables if (mode_dir / t).is_dir()]
    if not present:
        raise DataError(f"{mode_dir}: none of the table folders {tuple(tables)} found")
    stems: set[str] = set()
    ignored: list[str] = []
    for t in present:
        files = [p for p in (mode_dir / t).iterdir() if p.is_file()]
        mats = {p.stem for p in files if p.suffix.lower() == ".mat"}
        for p in files:
            if p.suffix.lower() in _SUFFIXES:
                stems.add(p.stem)
                if p.suffix.lower() == ".csv" and p.stem in mats:
                    ignored.append(f"{p} (the same table as .mat was read)")
    return sorted(stems), ignored


def _table_path(mode_dir: Path, table: str, stem: str) -> Path:
    for suffix in (".mat", ".MAT", ".csv", ".CSV"):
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


def _trial_activity(cmap: ColumnMap, subject: str, mode: str, mode_dir: Path, stem: str, gc_path: Path,
                    opt: CamargoOptions) -> TrialActivity:
    """How this trial's cycles get their activity (module docstring: labels, folder, filename, mapping)."""
    if mode in cmap.activity_folders:
        return TrialActivity(trial=cmap.activity_folders[mode], labelled_by="folder")
    label_dir, col = cmap.files[cmap.activity_table], cmap.activity_column
    cond_path = _table_path(mode_dir, label_dir, stem)
    if opt.direction == "labels" or mode == "levelground":
        if cond_path.is_file():
            t_col = cmap.time[cmap.activity_table]
            cond = read_table(cond_path, (t_col,), text=(col,), variable=cmap.variables[cmap.activity_table])
            uniq, inverse = np.unique(cond[col], return_inverse=True)
            labels = (cond[t_col], np.array([_canon_label(v) for v in uniq])[inverse])
            return TrialActivity(labels=labels, label_activity=cmap.activity_labels.get(mode, {}),
                                 labelled_by="labels", timebase=(cond_path, cond[t_col], t_col))
        if mode == "levelground":
            logger.warning("%s: no conditions table; every cycle of this levelground trial is taken as "
                           "level walking (turns and stops included)", cond_path)
            return TrialActivity(trial="level_walk", labelled_by="unlabelled")
        raise DataError(f"{cond_path}: file not found: the {mode} direction (ascent/descent) comes from its "
                        f"{col!r} column; or set CamargoOptions.direction to 'filename' or a mapping")
    d, how = _trial_direction(opt.direction, mode, subject, stem, gc_path)
    return TrialActivity(trial=f"{mode}_{d}", labelled_by=how)


def _load_trial(cmap: ColumnMap, subject: str, session: str, mode: str, mode_dir: Path, stem: str, mass: float,
                acc_units: str, gyro_units: str, opt: CamargoOptions, first_index: int) -> TrialCycles:
    # the label table is read by _trial_activity; the speed table only where the map says trials have it
    roles = [r for r in cmap.files if r != cmap.activity_table
             and (cmap.speed is None or r != cmap.speed.table or cmap.speed_applies(mode))]
    paths = {r: _table_path(mode_dir, cmap.files[r], stem) for r in roles}
    sp = cmap.speed.table if cmap.speed is not None else None
    if sp in paths and not paths[sp].is_file():  # speed is an annotation: without its table the cycles' speed is NaN
        logger.warning("%s: not found; the cycles of this %s trial carry no speed (NaN)", paths.pop(sp), mode)
    for r, p in paths.items():
        if not p.is_file():
            raise DataError(f"{p}: file not found (trial {stem!r} has no {cmap.files[r]} table)")
    activity = _trial_activity(cmap, subject, mode, mode_dir, stem, paths[cmap.heel_strike.table], opt)
    trial = "/".join(p for p in (subject, session, mode, stem) if p)
    return cut_trial(cmap, paths, subject=subject, trial=trial, group=mode, mass=mass, activity=activity,
                     acc_units=acc_units, gyro_units=gyro_units, opt=opt, first_index=first_index)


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
    colmap: ColumnMap | None = None,
) -> tuple[GaitCycles, LoadReport]:
    """Load right-leg gait cycles from the Camargo et al. 2021 release (.mat) or its CSV export.

    Args:
        root: the data folder (layout: module docstring).
        subjects: names such as ``"AB06"`` (default: every subject folder under ``root``).
        acc_units: "auto" | "g" | "m/s^2"; gyro_units: "auto" | "rad/s" | "deg/s" (given units are
            still checked against the data).
        options: CamargoOptions (direction rules, moment signs, checks).
        colmap: the column map (default: the shipped ``camargo2021.toml``); ``options.moment_signs``
            override its moment signs.
    Returns:
        The cycles (subject-wise 7:2:1 split from ``seed``) and a report of everything kept, dropped
        and inferred.
    Raises:
        DataError: malformed data, naming the file and the column.
    """
    opt = options or CamargoOptions()
    if acc_units not in ("auto",) + ACC_UNITS:
        raise ValueError(f"acc_units must be 'auto', 'g' or 'm/s^2', got {acc_units!r}")
    if gyro_units not in ("auto",) + GYRO_UNITS:
        raise ValueError(f"gyro_units must be 'auto', 'rad/s' or 'deg/s', got {gyro_units!r}")
    cmap = colmap or _shipped()
    moments = {j: Source(s.table, s.column, int(opt.moment_signs[j])) for j, s in cmap.moments.items()}
    cmap = replace(cmap, moments=moments)
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: not a directory")
    info_path, mass_col, mass_rows = _read_subject_info(root, cmap)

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
    masses = {}
    for s in names:
        if s not in mass_rows:
            raise DataError(f"{info_path}: column {cmap.mass_subject_column!r} has no row for {s!r} (its mass, column "
                            f"{mass_col!r}, is needed)")
        masses[s] = subject_mass(mass_rows, s, str(info_path))

    jobs = []
    for s in names:
        ignored += ignored_in[s]
        for session, sdir in found[s]:
            for mode in MODES:
                mdir = sdir / mode
                if mdir.is_dir():
                    stems, ign = _trial_stems(mdir, cmap)
                    ignored += ign
                    jobs += [(s, session, mode, mdir, stem) for stem in stems]

    parts: list[TrialCycles] = []
    n = 0
    for s, session, mode, mdir, stem in tqdm(jobs, desc="camargo trials", unit="trial", disable=not progress):
        tc = _load_trial(cmap, s, session, mode, mdir, stem, masses[s], acc_units, gyro_units, opt, n)
        n += len(tc.x)
        parts.append(tc)
    return finish(cmap, root, parts, names, masses, ignored, seed, opt.check_signs,
                  "the signs: pass CamargoOptions(moment_signs=...)")
