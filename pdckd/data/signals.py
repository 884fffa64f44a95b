"""Checks on a recording's raw signals, before any cycle is cut (:mod:`pdckd.data.mapped` applies them):

- the time base: a table's time column finite, increasing and in seconds; the IMU rate; the tables of
  one trial on one clock;
- the units of the IMU: accelerometers in g or m/s² and gyroscopes in rad/s or deg/s, detected (or,
  where the map states them, checked) on the data: |acc| = |g| only where the sensor is still, so the
  test uses each sensor's quasi-static samples (:func:`quasi_static_acc`), which a walking-only trial has;
- gait events: right heel strikes from a 0..100 % phase ramp, a vertical-force threshold, or the
  streaming runtime's own heel-strike detector over a gyroscope.

Every failure is a :class:`pdckd.errors.DataError` naming the file, the columns and what was measured.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from pdckd.errors import DataError
from pdckd.schema import GRAVITY, SAMPLE_RATE_HZ

from .colmap import ColumnMap

_ACC_G_BAND = (0.6, 1.6)  # median |acc| of a sensor over its quasi-static samples, in g
#: share of a sensor's samples with the lowest |gyro| taken as quasi-static for the |acc| = |g| test:
#: a foot IMU is still only from ~15 to 45 % of a walking cycle, so its median |acc| over the whole
#: trial is 1.5-2 g; over its quietest fifth it is within a few % of 1 g (any sensor, any activity)
QUASI_STATIC_FRACTION = 0.2
_QUASI_STATIC_MIN = 20  # fewer quiet samples than this: the whole trial's median is used
_GYRO_RAD_BAND = (1.0, 25.0)  # p99 |omega| during gait, rad/s (segments reach ~5-10 rad/s)
_GYRO_DEG_BAND = (60.0, 1500.0)  # the same in deg/s; 25..60 and <1 fit neither unit plausibly
_RAMP_EPS = 1e-9  # HeelStrike values at or below this count as "zero" (flat zero before walking)


def check_time_column(path: Path, t: np.ndarray, col: str = "Header") -> None:
    """The time column must be finite, strictly increasing, and in seconds."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{path}: column {col!r} is not finite at line {bad[0] + 2}")
    if t.size < 2:
        raise DataError(f"{path}: column {col!r} has {t.size} sample(s); a trial needs more")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = bad[0]
        raise DataError(f"{path}: column {col!r} is not strictly increasing at line {i + 3} "
                        f"({t[i]!r} then {t[i + 1]!r})")
    dt = float(np.median(steps))
    if not 1e-4 <= dt <= 0.05:
        raise DataError(f"{path}: column {col!r} has a median step of {dt:.6g}, not 0.1-50 ms in "
                        "seconds: is Header in another unit?")


def check_imu_rate(path: Path, t: np.ndarray, tol: float, rate: float = SAMPLE_RATE_HZ, col: str = "Header") -> None:
    dt = float(np.median(np.diff(t)))
    if abs(dt * rate - 1.0) > tol:
        raise DataError(f"{path}: column {col!r} steps by {dt:.6g} s ({1 / dt:.5g} Hz); the imu table "
                        f"must be at {rate:g} Hz with {col!r} in seconds")


def check_aligned(tables: Mapping[str, tuple[Path, np.ndarray]], tol: float, ref: str, col: str = "Header") -> None:
    """All tables of a trial must span the same time interval (they share one clock in the release)."""
    ref_path, ref_t = tables[ref]
    for name, (path, t) in tables.items():
        if name == ref:
            continue
        if abs(t[0] - ref_t[0]) > tol or abs(t[-1] - ref_t[-1]) > tol:
            raise DataError(
                f"{path}: column {col!r} spans {t[0]:.4f}..{t[-1]:.4f} s but {ref_path} spans "
                f"{ref_t[0]:.4f}..{ref_t[-1]:.4f} s: the tables of one trial must share a time base "
                f"(tolerance {tol:g} s, time_tol_s)")


def _cols3(names: Sequence[str]) -> str:
    """'trunk_Accel_X/Y/Z' for three columns that differ only in their tail, else 'a/b/c'."""
    p = os.path.commonprefix(list(names))
    return p + "/".join(n[len(p):] for n in names) if p else "/".join(names)


def _sensor_columns(cmap: ColumnMap, seg: str, kind: str) -> str:
    return _cols3([cmap.channels[f"{seg}_{kind}_{a}"].column for a in "xyz"])


def _classify_acc(med: float) -> str | None:
    lo, hi = _ACC_G_BAND
    return "g" if lo <= med <= hi else "m/s^2" if lo * GRAVITY <= med <= hi * GRAVITY else None


def _classify_gyro(p99: float) -> str | None:
    if _GYRO_RAD_BAND[0] <= p99 <= _GYRO_RAD_BAND[1]:
        return "rad/s"
    return "deg/s" if _GYRO_DEG_BAND[0] <= p99 <= _GYRO_DEG_BAND[1] else None


def _norms(path: Path, x: np.ndarray, cmap: ColumnMap, kind: str) -> dict[str, np.ndarray]:
    """segment -> |acc| or |gyro| per sample (M,), NaN where a sample is not finite (kept aligned
    across kinds so the quasi-static samples of a sensor index both)."""
    out = {}
    for seg in cmap.segments:
        idx = [cmap.channel_list.index(f"{seg}_{kind}_{a}") for a in "xyz"]
        n = np.linalg.norm(x[:, idx], axis=1)
        if not np.isfinite(n).any():
            raise DataError(f"{path}: columns {_sensor_columns(cmap, seg, kind)} have no finite value")
        out[seg] = n
    return out


def _check_given(path: Path, cols: str, measured: str, unit: str | None, given: str, sensor: str) -> None:
    """A unit given by the map or the caller must not contradict what the data clearly are."""
    if unit is not None and unit != given:
        raise DataError(f"{path}: columns {cols}: {measured}, which is {unit} for walking, but the units are "
                        f"given as {given!r}: wrong {sensor} unit")


def quasi_static_acc(acc_norm: np.ndarray, gyro_norm: np.ndarray,
                     fraction: float = QUASI_STATIC_FRACTION) -> tuple[float, int]:
    """(median |acc| over the sensor's quasi-static samples, how many): the ``fraction`` of finite
    samples with the lowest |gyro|. A still sensor reads exactly |g|; low rotation rate is the
    unit-free stillness test (any gyro unit orders samples the same way). Falls back to every finite
    sample when too few remain."""
    ok = np.isfinite(acc_norm) & np.isfinite(gyro_norm)
    a, g = acc_norm[ok], gyro_norm[ok]
    k = int(np.ceil(fraction * a.size))
    if k < _QUASI_STATIC_MIN:
        return float(np.median(a)) if a.size else float("nan"), int(a.size)
    quiet = np.argpartition(g, k - 1)[:k]
    return float(np.median(a[quiet])), k


def detect_acc_units(path: Path, x: np.ndarray, cmap: ColumnMap, given: str) -> str:
    """Accelerometer unit, per sensor, from the median |acc| over its quasi-static samples (the
    :data:`QUASI_STATIC_FRACTION` of samples with the lowest |gyro|): about 1 in g, about 9.81 in m/s^2.

    ``x`` (M, C) holds the mapped, not yet converted channels (``cmap.channel_list`` order). A
    ``given`` unit skips the guess but is checked too: the data contradicting it clearly (a "g"
    sensor reading 9.8 when still) is an error, never a silent x9.81.
    """
    found: dict[str, str] = {}
    gyro = _norms(path, x, cmap, "gyro")
    for seg, n in _norms(path, x, cmap, "acc").items():
        med, k = quasi_static_acc(n, gyro[seg])
        unit = _classify_acc(med)
        cols = _sensor_columns(cmap, seg, "acc")
        what = f"median |acc| over its {k} quasi-static samples (lowest |gyro|) is {med:.4g}"
        if given != "auto":
            _check_given(path, cols, what, unit, given, "accelerometer")
            continue
        if unit is None:
            whole = float(np.nanmedian(n))
            raise DataError(
                f"{path}: columns {cols}: {what} (whole trial {whole:.4g}), neither about 1 (g) nor "
                f"about {GRAVITY:.2f} (m/s^2): unknown accelerometer unit; state it in the map's [units] "
                "or pass acc_units=")
        found[seg] = unit
    if given != "auto":
        return given
    if len(set(found.values())) > 1:
        raise DataError(f"{path}: accelerometer columns disagree on units ({found}): "
                        f"columns {', '.join(_sensor_columns(cmap, s, 'acc') for s in found)}; "
                        "pass acc_units= if this is intended")
    return next(iter(found.values()))


def detect_gyro_units(path: Path, x: np.ndarray, cmap: ColumnMap, given: str) -> str:
    """Gyroscope unit per trial, from the 99th percentile of |omega| of the most active sensor
    (1-25 -> rad/s; 60-1500 -> deg/s; else ambiguous). A given unit is checked the same way."""
    p99 = {seg: float(np.nanpercentile(n, 99)) for seg, n in _norms(path, x, cmap, "gyro").items()}
    top = max(p99, key=p99.get)  # one device system, one unit: the most active sensor decides
    s = p99[top]
    unit = _classify_gyro(s)
    cols = _sensor_columns(cmap, top, "gyro")
    if given != "auto":
        _check_given(path, cols, f"99th percentile of |omega| is {s:.4g}", unit, given, "gyroscope")
        return given
    if unit is None:
        raise DataError(
            f"{path}: columns {cols}: 99th percentile of |omega| is {s:.4g}, plausible neither "
            f"as rad/s ({_GYRO_RAD_BAND[0]:g}-{_GYRO_RAD_BAND[1]:g}) nor as deg/s "
            f"({_GYRO_DEG_BAND[0]:g}-{_GYRO_DEG_BAND[1]:g}) for walking: ambiguous gyroscope unit; "
            "pass gyro_units='rad/s' or 'deg/s'")
    return unit


def heel_strikes_from_ramp(t: np.ndarray, ramp: np.ndarray, *, path: str | os.PathLike = "gcRight",
                           column: str = "HeelStrike") -> np.ndarray:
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
        raise DataError(f"{path}: column {column!r} ranges {fin.min():.4g}..{fin.max():.4g}, "
                        "expected a 0..100 % ramp")
    if fin.size > 10 and fin.max() <= 1.5:
        raise DataError(f"{path}: column {column!r} stays within 0..{fin.max():.3g}: a 0..1 fraction? "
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


def heel_strikes_from_force(t: np.ndarray, f: np.ndarray, threshold: float, min_stance_s: float) -> np.ndarray:
    """Heel-strike times (s): rising crossings of ``threshold`` by the vertical force ``f`` (N, up +).

    A crossing counts when the samples on both sides are finite and the contact it starts stays
    above the threshold for at least ``min_stance_s`` (shorter contacts are noise or a toe tap).
    The time is interpolated linearly between the two samples that bracket the crossing.
    """
    t = np.asarray(t, np.float64)
    f = np.asarray(f, np.float64)
    with np.errstate(invalid="ignore"):
        on = f >= threshold
        below = f < threshold  # False for NaN: a crossing next to a NaN is not trusted
    k = np.flatnonzero(below[:-1] & on[1:]) + 1  # first contact sample
    out = []
    for i in k:
        j = i
        while j < f.size and on[j]:
            j += 1
        if t[j - 1] - t[i] + (t[1] - t[0]) < min_stance_s:
            continue
        out.append(t[i - 1] + (threshold - f[i - 1]) / (f[i] - f[i - 1]) * (t[i] - t[i - 1]))
    return np.asarray(out, np.float64)


def heel_strikes_from_detector(t: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Heel strikes found by pdckd.runtime's causal detector on a sagittal gyro channel (rad/s).

    The same :class:`pdckd.runtime.segmentation.HeelStrikeDetector` the streaming runtime uses
    (so imported cycles are cut where the device will cut them); a heel strike it later replaces
    (a false start on a stance bump) is removed. NaN samples reset it, as in the runtime.
    """
    from pdckd.runtime.segmentation import HeelStrikeDetector

    det = HeelStrikeDetector()
    out: list[float] = []
    for ti, g in zip(t.tolist(), rate.tolist()):
        if g != g:
            det.reset()
            continue
        hs = det.update(ti, g)
        if hs is not None:
            if det.replaced and out:
                out.pop()
            out.append(hs)
    return np.asarray(out, np.float64)
