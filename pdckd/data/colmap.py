"""Column maps: a small TOML file that says how a directory of recordings maps onto pdckd's data.

A map names, for CSV, ``.mat`` (MATLAB table) or OpenSim ``.sto``/``.mot`` files
(:mod:`pdckd.data.tables`): which columns are the 24 IMU channels (with units and axis
permutation/sign), where the three sagittal moments are (sign convention, per kg or not), where heel
strikes come from, each subject's body mass and each trial's activity. ``pdckd-data import MAP ROOT
--out cycles.npz`` (:func:`pdckd.data.source.import_directory`) cuts the gait cycles. The shipped maps
are in ``pdckd/data/maps/``: ``camargo2021.toml`` (the built-in Camargo loader reads its columns,
signs and sources from it) and ``scherpereel2023.toml`` (Dataset B). Parsed with the standard
library's ``tomllib`` (Python >= 3.11; ``tomli`` on 3.10).

Sensor sets: ``[map] sensors`` names the IMUs the recordings have (pdckd.sensors; default all four).
``[channels]`` then lists exactly those sensors' six channels each, and the cycles carry that channel
list (``GaitCycles.channels``): Dataset B's map has no foot IMU, so its cycles have 18 channels.

Schema (every key is checked; an unknown key, a channel name that is not one of pdckd's 24 or not
of the map's sensors, a missing entry or a bad value is a ``DataError`` naming the map file and the key)::

    [map]
    name = "mylab"
    layout = "pattern"              # "pattern": tables found by [files] templates; "camargo": that tree
    time = "time"                   # time column (s) of every table unless [files.<t>].time says otherwise
    sample_rate_hz = 200            # the IMU table's rate (checked: catches a time column in ms)
    mat_variable = "data"           # .mat only: the table variable (default: the file's only table)
    unconfirmed = ["..."]           # what the map's author could not check (printed by the importer)
    confirmed = ["..."]             # what was checked, and against what (documentation only)
    sensors = ["pelvis", "thigh", "shank"]   # the IMUs present (default: all four; trunk = pelvis)

    [files]                         # table role -> path template under ROOT, {field}s shared by all
    imu = "{subject}/{trial}/imu.csv"          # the first role's template finds the trials
    moments = { path = "{subject}/{trial}/id.sto", time = "time" }
    labels = { path = "...", variable = "labels" }   # .mat: this role's table variable

    [channels]                      # the 6 channels of each sensor in [map] sensors (all 24 by default);
                                    # "-col" negates; permute by naming columns
    pelvis_acc_x = "IMU1_AccX"
    pelvis_acc_y = { column = "IMU1_AccZ", sign = -1, table = "imu" }
    ...
    [units]
    acc = "auto"                    # "g" | "m/s^2" | "auto" (checked against the data either way)
    gyro = "deg/s"                  # "rad/s" | "deg/s" | "auto"

    [moments]                       # pdckd: internal moment, extensor / plantarflexor positive
    table = "moments"
    per_kg = false                  # false: N*m, divided by the subject's mass
    hip = "-hip_flexion_r_moment"
    knee = "knee_angle_r_moment"
    ankle = "-ankle_angle_r_moment"

    [heel_strike]                   # right heel strikes, one of:
    source = "phase"                #   a 0..100 % gait-phase column: table, column
    source = "force"                #   a vertical force: table, column, threshold_n (rising crossing)
    source = "detector"             #   pdckd.runtime's detector on a gyro channel (default shank_gyro_z)
    fallback = "detector"           # force only: strides where the force is NaN (a broken plate) are cut
                                    # by the detector on `channel`; their moments are NaN: IMU-only cycles
    column = "-FZ"                  # phase/force: a leading "-" negates the column

    [mass]                          # kg; values inline and/or a table
    values = { AB01 = 78.9 }
    file = "Subject_masses.csv"     # with subject_column, mass_column

    [activity]                      # per trial: the first rule whose regex matches "{subject}/{trial}"
    rules = [["normal_walk", "treadmill"], ["stairs_\\d+_up", "stair_ascent"]]
    # (layout "camargo": source = "labels", table/column of the label table, [activity.labels.<mode>])

    [speed]                         # optional: walking (belt) speed per cycle, m/s: the mean of a column
    table = "speed"                 #   over the cycle's samples (GaitCycles.speed; metrics by speed bin)
    column = "Speed"
    groups = ["treadmill"]          #   camargo layout: the mode folders whose trials have that table

    [calibration]                   # optional: sensor-to-segment calibration per trial (runtime/calibration.py)
    standing = [0.0, 1.0]           # s from the trial's start: quiet standing
    walking = [1.0, 8.0]            # s: level walking
"""

from __future__ import annotations

import os
import re
import string
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, CHANNELS, JOINTS, SEGMENTS
from pdckd.sensors import channels_of, parse_sensors

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - 3.10 only
    import tomli as tomllib

MAPS_DIR = Path(__file__).with_name("maps")
LAYOUTS = ("pattern", "camargo")
HS_SOURCES = ("phase", "force", "detector")
ACC_UNITS = ("g", "m/s^2")
GYRO_UNITS = ("rad/s", "deg/s")

_TOP = {"map", "files", "channels", "units", "moments", "heel_strike", "mass", "activity", "calibration", "speed"}
_KEYS = {
    "map": {"name", "layout", "time", "sample_rate_hz", "mat_variable", "unconfirmed", "confirmed", "description",
            "source", "sensors"},
    "units": {"acc", "gyro"},
    "moments": {"table", "per_kg", "convention", *JOINTS},
    "heel_strike": {"source", "table", "column", "threshold_n", "channel", "min_stance_s", "fallback"},
    "mass": {"values", "file", "subject_column", "mass_column"},
    "activity": {"source", "rules", "default", "table", "column", "labels", "folders"},
    "calibration": {"standing", "walking"},
    "speed": {"table", "column", "groups"},
}


@dataclass(frozen=True)
class Source:
    """One column of one table, times ``sign`` (+1/-1)."""

    table: str
    column: str
    sign: int = 1


@dataclass(frozen=True)
class HeelStrikeSource:
    kind: str  # "phase" | "force" | "detector"
    table: str | None = None
    column: str | None = None
    threshold_n: float = 20.0  # force: a rising crossing of this vertical force is a heel strike
    min_stance_s: float = 0.2  # force: contacts shorter than this are noise, not a stance
    channel: str = "shank_gyro_z"  # detector: the gyro channel (pdckd order) fed to HeelStrikeDetector
    #: force only: "detector" = where the force is NaN over a whole stride (a broken plate), heel strikes
    #: come from the detector on ``channel``; those cycles have NaN moments (counted, kept as IMU-only)
    fallback: str | None = None
    sign: int = 1  # phase/force: "-col" in the map negates the column (a force negative in stance)


@dataclass(frozen=True)
class ColumnMap:
    """A parsed, checked column map (module docstring). Build with :func:`load_map` / :func:`parse_map`."""

    path: str
    name: str
    layout: str
    files: dict[str, str]  # role -> path template (pattern) or table folder name (camargo)
    time: dict[str, str]  # role -> time column
    sample_rate_hz: float
    mat_variable: str | None
    variables: dict[str, str | None]  # role -> .mat table variable (None: the file's only table)
    channels: dict[str, Source]  # every channel of the map's sensor set (channel_list), pdckd names
    acc_units: str  # "auto" | ACC_UNITS
    gyro_units: str
    moments: dict[str, Source]  # joint -> source (sign = to pdckd's convention)
    moments_per_kg: bool
    heel_strike: HeelStrikeSource
    mass_values: dict[str, float]
    mass_file: str | None
    mass_subject_column: str
    mass_column: str
    activity_source: str  # "rules" | "labels"
    activity_rules: tuple[tuple[str, str], ...]
    activity_default: str | None
    activity_table: str | None  # labels: role of the label table
    activity_column: str | None
    activity_labels: dict[str, dict[str, str]]  # labels: group -> {label (letters only, lower) -> activity}
    activity_folders: dict[str, str]  # labels: group whose every cycle has this activity (no labels read)
    calibration: tuple[tuple[float, float], tuple[float, float]] | None  # (standing, walking) windows, s
    unconfirmed: tuple[str, ...] = ()
    description: str = ""
    sensors: tuple[str, ...] = tuple(SEGMENTS)  # the IMUs present, in SEGMENTS order
    confirmed: tuple[str, ...] = ()
    speed: Source | None = None  # [speed]: the column whose mean over a cycle is its speed (m/s)
    speed_groups: tuple[str, ...] | None = None  # camargo: the mode folders with the speed table (None: all)

    def speed_applies(self, group: str) -> bool:
        """Whether trials of ``group`` (a camargo mode folder) carry the speed table."""
        return self.speed is not None and (self.speed_groups is None or group in self.speed_groups)

    @property
    def segments(self) -> tuple[str, ...]:
        """The sensor set (alias of ``sensors``)."""
        return self.sensors

    @property
    def channel_list(self) -> tuple[str, ...]:
        """The map's channels in model order (CHANNELS for the four-IMU default)."""
        return channels_of(self.sensors)

    def columns_of(self, role: str) -> list[str]:
        """Every column the map reads from table ``role`` (time column first)."""
        cols = [self.time[role]]
        for src in (*self.channels.values(), *self.moments.values()):
            if src.table == role and src.column not in cols:
                cols.append(src.column)
        hs = self.heel_strike
        if hs.table == role and hs.column not in cols:
            cols.append(hs.column)
        if self.speed is not None and self.speed.table == role and self.speed.column not in cols:
            cols.append(self.speed.column)
        return cols

    def channel_column(self, channel: str) -> str:
        """'table:column' the channel is read from (for error messages)."""
        s = self.channels[channel]
        return f"{'-' if s.sign < 0 else ''}{s.column}"

    def activity_of(self, key: str) -> str | None:
        """Activity of a trial from its ``"{subject}/{trial}"`` key, by the first matching rule."""
        for pattern, act in self.activity_rules:
            if re.search(pattern, key):
                return act
        return self.activity_default


def builtin_map(name: str) -> Path:
    """Path of a shipped map (``camargo2021``, ``scherpereel2023``)."""
    p = MAPS_DIR / f"{name}.toml"
    if not p.is_file():
        have = sorted(q.stem for q in MAPS_DIR.glob("*.toml"))
        raise DataError(f"no shipped column map {name!r}; shipped: {have}")
    return p


def load_map(path: str | os.PathLike) -> ColumnMap:
    """Read and check a column map file (schema: module docstring).

    Raises:
        DataError: the file is missing, is not valid TOML (with the line), or breaks the schema
            (naming the key).
    """
    path = Path(path)
    if not path.is_file() and not path.suffix and (MAPS_DIR / f"{path.name}.toml").is_file():
        path = MAPS_DIR / f"{path.name}.toml"  # "camargo2021" names a shipped map
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise DataError(f"{path}: column map not found") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: cannot parse the column map: {e}") from e
    return parse_map(doc, str(path))


def _err(where: str, key: str, what: str) -> DataError:
    return DataError(f"{where}: [{key}] {what}")


def _table(doc: Mapping, key: str, where: str, required: bool = True) -> dict:
    v = doc.get(key)
    if v is None:
        if required:
            raise _err(where, key, "section missing")
        return {}
    if not isinstance(v, dict):
        raise _err(where, key, f"must be a table, got {type(v).__name__}")
    allowed = _KEYS.get(key)
    if allowed is not None:
        extra = sorted(set(v) - allowed)
        if extra:
            raise _err(where, key, f"unknown key(s) {extra}; allowed: {sorted(allowed)}")
    return v


def _str(sec: Mapping, key: str, sect: str, where: str, default: Any = ..., choices=None) -> Any:
    v = sec.get(key, default)
    if v is ...:
        raise _err(where, sect, f"missing key {key!r}")
    if v is not None and not isinstance(v, str):
        raise _err(where, sect, f"{key} must be a string, got {v!r}")
    if choices is not None and v not in choices:
        raise _err(where, sect, f"{key} = {v!r}; expected one of {list(choices)}")
    return v


def _source(spec: Any, default_table: str, name: str, sect: str, where: str) -> Source:
    """``"col"`` / ``"-col"`` / ``{column=, sign=, table=}`` -> Source."""
    if isinstance(spec, str):
        neg = spec.startswith("-")
        col = spec[1:] if neg else spec
        if not col.strip():
            raise _err(where, sect, f"{name}: empty column name")
        return Source(default_table, col, -1 if neg else 1)
    if isinstance(spec, dict):
        extra = sorted(set(spec) - {"column", "sign", "table"})
        if extra or "column" not in spec or not isinstance(spec["column"], str):
            raise _err(where, sect, f"{name}: expected {{column = \"...\", sign = 1|-1, table = \"...\"}}, got {spec!r}")
        sign = spec.get("sign", 1)
        if sign not in (1, -1):
            raise _err(where, sect, f"{name}: sign must be 1 or -1, got {sign!r}")
        table = spec.get("table", default_table)
        if not isinstance(table, str):
            raise _err(where, sect, f"{name}: table must be a string")
        return Source(table, spec["column"], int(sign))
    raise _err(where, sect, f"{name}: expected a column name or an inline table, got {spec!r}")


def _window(v: Any, key: str, where: str) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v) and 0 <= v[0] < v[1]):
        raise _err(where, "calibration", f"{key} must be [start, end] seconds with 0 <= start < end, got {v!r}")
    return float(v[0]), float(v[1])


def parse_map(doc: Mapping[str, Any], where: str = "<map>") -> ColumnMap:
    """Check a parsed TOML document against the schema and build the ColumnMap (raises DataError)."""
    extra = sorted(set(doc) - _TOP)
    if extra:
        raise DataError(f"{where}: unknown section(s) {extra}; allowed: {sorted(_TOP)}")
    m = _table(doc, "map", where)
    name = _str(m, "name", "map", where)
    layout = _str(m, "layout", "map", where, "pattern", LAYOUTS)
    time_default = _str(m, "time", "map", where, "time")
    rate = m.get("sample_rate_hz", 200.0)
    if not isinstance(rate, (int, float)) or not 10 <= rate <= 10000:
        raise _err(where, "map", f"sample_rate_hz must be a number in 10..10000, got {rate!r}")
    unconfirmed = m.get("unconfirmed", [])
    if not (isinstance(unconfirmed, list) and all(isinstance(u, str) for u in unconfirmed)):
        raise _err(where, "map", "unconfirmed must be a list of strings")

    files_sec = _table(doc, "files", where)
    if not files_sec:
        raise _err(where, "files", "no table roles given")
    mat_default = _str(m, "mat_variable", "map", where, None)
    files, times, variables = {}, {}, {}
    for role, spec in files_sec.items():
        if isinstance(spec, str):
            files[role], times[role], variables[role] = spec, time_default, mat_default
        elif isinstance(spec, dict) and set(spec) <= {"path", "time", "variable"} and isinstance(spec.get("path"), str) \
                and all(isinstance(spec.get(k, ""), str) for k in ("time", "variable")):
            files[role], times[role] = spec["path"], spec.get("time", time_default)
            variables[role] = spec.get("variable", mat_default)
        else:
            raise _err(where, "files", f"{role}: expected a path template or {{path = ..., time = ..., "
                                       f"variable = ...}}, got {spec!r}")
        if layout == "pattern":
            try:
                fields = [f for _, f, _, _ in string.Formatter().parse(files[role]) if f is not None]
            except ValueError as e:
                raise _err(where, "files", f"{role}: bad template {files[role]!r}: {e}") from None
            bad = [f for f in fields if not re.fullmatch(r"[A-Za-z_]\w*", f)]
            if bad:
                raise _err(where, "files", f"{role}: template fields must be plain names, got {bad}")
    first_role = next(iter(files))

    sens = m.get("sensors", list(SEGMENTS))
    if not (isinstance(sens, list) and all(isinstance(x, str) for x in sens)):
        raise _err(where, "map", f"sensors must be a list of names out of {list(SEGMENTS)}, got {sens!r}")
    try:
        sensors = parse_sensors(sens)
    except DataError as e:
        raise _err(where, "map", f"sensors: {e}") from None
    wanted = channels_of(sensors)
    ch_sec = _table(doc, "channels", where)
    unknown = sorted(set(ch_sec) - set(CHANNELS))
    if unknown:
        raise _err(where, "channels", f"{unknown} match no pdckd channel; channels are {', '.join(CHANNELS)}")
    absent = sorted(set(ch_sec) - set(wanted))
    if absent:
        raise _err(where, "channels", f"{absent} belong to sensors not in [map] sensors = {list(sensors)}")
    missing = [c for c in wanted if c not in ch_sec]
    if missing:
        raise _err(where, "channels", f"missing channel(s) {missing} (all six of each sensor in "
                                      f"[map] sensors = {list(sensors)} are needed)")
    channels = {c: _source(ch_sec[c], first_role, c, "channels", where) for c in wanted}

    u = _table(doc, "units", where, required=False)
    acc_units = _str(u, "acc", "units", where, "auto", ("auto",) + ACC_UNITS)
    gyro_units = _str(u, "gyro", "units", where, "auto", ("auto",) + GYRO_UNITS)

    mo = _table(doc, "moments", where)
    mtable = _str(mo, "table", "moments", where, "moments")
    missing = [j for j in JOINTS if j not in mo]
    if missing:
        raise _err(where, "moments", f"missing joint(s) {missing}")
    moments = {j: _source(mo[j], mtable, j, "moments", where) for j in JOINTS}
    per_kg = mo.get("per_kg", False)
    if not isinstance(per_kg, bool):
        raise _err(where, "moments", f"per_kg must be true or false, got {per_kg!r}")

    hs = _table(doc, "heel_strike", where)
    kind = _str(hs, "source", "heel_strike", where, ..., HS_SOURCES)
    channel = _str(hs, "channel", "heel_strike", where, "shank_gyro_z")
    fallback = _str(hs, "fallback", "heel_strike", where, None, (None, "detector"))
    if fallback is not None and kind != "force":
        raise _err(where, "heel_strike", "fallback = \"detector\" applies to source = \"force\" only")
    if (kind == "detector" or fallback) and (channel not in wanted or "_gyro_" not in channel):
        raise _err(where, "heel_strike", f"channel {channel!r} is not a gyro channel of the map's sensors "
                                         f"{list(sensors)}")
    if kind in ("phase", "force"):
        col = _str(hs, "column", "heel_strike", where)
        hss = HeelStrikeSource(kind, _str(hs, "table", "heel_strike", where), col.lstrip("-"),
                               float(hs.get("threshold_n", 20.0)), float(hs.get("min_stance_s", 0.2)),
                               channel=channel, fallback=fallback, sign=-1 if col.startswith("-") else 1)
        if kind == "force" and not (hss.threshold_n > 0 and hss.min_stance_s > 0):
            raise _err(where, "heel_strike", "threshold_n and min_stance_s must be > 0")
    else:
        hss = HeelStrikeSource(kind, channel=channel)

    ms = _table(doc, "mass", where)
    values = ms.get("values", {})
    if not isinstance(values, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                               for v in values.values()):
        raise _err(where, "mass", f"values must map subject -> kg, got {values!r}")
    mass_file = _str(ms, "file", "mass", where, None)
    if not values and mass_file is None:
        raise _err(where, "mass", "give values = {subject = kg, ...} and/or file = \"...\"")

    act = _table(doc, "activity", where)
    a_source = _str(act, "source", "activity", where, "rules", ("rules", "labels"))
    rules = act.get("rules", [])
    if not (isinstance(rules, list) and all(isinstance(r, list) and len(r) == 2 and all(isinstance(s, str) for s in r)
                                            for r in rules)):
        raise _err(where, "activity", "rules must be a list of [regex, activity] pairs")
    for pat, a in rules:
        if a not in ACTIVITIES:
            raise _err(where, "activity", f"rule {pat!r} -> {a!r}: unknown activity; expected one of {ACTIVITIES}")
        try:
            re.compile(pat)
        except re.error as e:
            raise _err(where, "activity", f"rule {pat!r}: bad regex: {e}") from None
    default = _str(act, "default", "activity", where, None)
    if default is not None and default not in ACTIVITIES:
        raise _err(where, "activity", f"default {default!r}: unknown activity; expected one of {ACTIVITIES}")
    labels = act.get("labels", {})
    folders = act.get("folders", {})
    for nm, sec in (("labels", labels), ("folders", folders)):
        if not isinstance(sec, dict):
            raise _err(where, "activity", f"{nm} must be a table")
    for group, lab in labels.items():
        if not isinstance(lab, dict) or any(v not in ACTIVITIES for v in lab.values()):
            raise _err(where, "activity", f"labels.{group} must map label -> one of {ACTIVITIES}")
    if any(v not in ACTIVITIES for v in folders.values()):
        raise _err(where, "activity", f"folders must map folder -> one of {ACTIVITIES}")
    if a_source == "rules" and not rules and default is None:
        raise _err(where, "activity", "give rules = [[regex, activity], ...] and/or default")
    if a_source == "labels" and layout != "camargo":
        raise _err(where, "activity", "source = \"labels\" is read by the camargo layout only")

    cal = _table(doc, "calibration", where, required=False)
    calibration = None
    if cal:
        if set(cal) != {"standing", "walking"}:
            raise _err(where, "calibration", "needs both standing = [s, s] and walking = [s, s]")
        calibration = (_window(cal["standing"], "standing", where), _window(cal["walking"], "walking", where))
        if sensors != tuple(SEGMENTS):
            raise _err(where, "calibration", f"the sensor-to-segment calibration (runtime/calibration.py) needs all "
                                             f"four IMUs; this map has {list(sensors)}")

    sp = _table(doc, "speed", where, required=False)
    speed, speed_groups = None, None
    if sp:
        speed = Source(_str(sp, "table", "speed", where), _str(sp, "column", "speed", where))
        g = sp.get("groups")
        if g is not None and not (isinstance(g, list) and g and all(isinstance(x, str) for x in g)):
            raise _err(where, "speed", f"groups must be a non-empty list of mode folders, got {g!r}")
        speed_groups = None if g is None else tuple(g)
    roles_used = {s.table for s in (*channels.values(), *moments.values())} | ({hss.table} - {None})
    if speed is not None:
        roles_used.add(speed.table)
    if a_source == "labels":
        roles_used |= {act.get("table")} - {None}
    unknown_roles = sorted(r for r in roles_used if r not in files)
    if unknown_roles:
        raise _err(where, "files", f"table role(s) {unknown_roles} are used but not listed in [files]")

    return ColumnMap(
        path=where, name=name, layout=layout, files=files, time=times, sample_rate_hz=float(rate),
        mat_variable=mat_default, variables=variables, channels=channels, acc_units=acc_units,
        gyro_units=gyro_units, moments=moments, moments_per_kg=per_kg, heel_strike=hss,
        mass_values={str(k): float(v) for k, v in values.items()}, mass_file=mass_file,
        mass_subject_column=_str(ms, "subject_column", "mass", where, "Subject"),
        mass_column=_str(ms, "mass_column", "mass", where, "Weight"),
        activity_source=a_source, activity_rules=tuple((p, a) for p, a in rules), activity_default=default,
        activity_table=_str(act, "table", "activity", where, None), activity_column=_str(act, "column", "activity", where, None),
        activity_labels={g: {re.sub(r"[^a-z]", "", k.lower()): v for k, v in lab.items()} for g, lab in labels.items()},
        activity_folders=dict(folders), calibration=calibration, unconfirmed=tuple(unconfirmed),
        description=_str(m, "description", "map", where, "") or "", sensors=sensors,
        confirmed=tuple(_strings(m, "confirmed", where)), speed=speed, speed_groups=speed_groups,
    )


def _strings(sec: Mapping, key: str, where: str) -> list[str]:
    v = sec.get(key, [])
    if not (isinstance(v, list) and all(isinstance(u, str) for u in v)):
        raise _err(where, "map", f"{key} must be a list of strings")
    return v
