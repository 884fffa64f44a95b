"""Containers for gait data: per-cycle samples (``GaitCycles``) and continuous streams (``GaitStream``).

Both are plain numpy; saving goes through a temporary file and ``os.replace`` so an interrupted
write never leaves a file that later loads as complete.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from pdckd.errors import DataError
from pdckd.io import atomic_savez
from pdckd.schema import ACTIVITIES, CHANNELS, N_CHANNELS, N_JOINTS, SEQ_LEN

SPLITS = ("train", "val", "test")
#: optional per-cycle walking conditions (float32 (N,) or None): not every recording states them
CONDITIONS = ("speed", "incline_deg", "step_height_m")


class ChannelSubsets:
    """What a frozen dataclass of per-cycle arrays with a ``channels`` list (:class:`GaitCycles`,
    :class:`pdckd.data.unlabelled.UnlabelledCycles`) derives from them: its sensors, a subset of its
    cycles, and the same cycles on a sensor subset. ``_WHAT`` names the set in errors."""

    _WHAT = "these cycles"

    def _arrays(self) -> dict[str, np.ndarray]:
        """Every array that is present (absent conditions left out; ``channels`` is not per cycle)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name != "channels" and getattr(self, f.name) is not None}

    @property
    def sensors(self) -> tuple[str, ...]:
        """The IMUs of ``channels`` (pdckd.sensors.segments_of)."""
        from pdckd.sensors import segments_of

        return segments_of(self.channels)

    def take(self, idx: np.ndarray):
        return type(self)(**{k: v[idx] for k, v in self._arrays().items()}, channels=self.channels)

    def with_sensors(self, sensors):
        """The same cycles restricted to a sensor subset (names, ``"pelvis,thigh,shank"``, or the
        segments of a channel list).

        Raises:
            DataError: a sensor these cycles do not have (the message names both sets), an unknown name.
        """
        from pdckd.sensors import channels_of, parse_sensors

        segs = parse_sensors(sensors)
        missing = [s for s in segs if s not in self.sensors]
        if missing:
            raise DataError(f"{self._WHAT} has sensors {list(self.sensors)}; cannot select {list(segs)} "
                            f"(missing {missing})")
        want = channels_of(segs)
        if want == self.channels:
            return self
        idx = [self.channels.index(c) for c in want]
        arrays = self._arrays()
        arrays["x"] = np.ascontiguousarray(self.x[..., idx])
        return type(self)(**arrays, channels=want)


@dataclass(frozen=True)
class GaitCycles(ChannelSubsets):
    """N gait cycles, each resampled to 101 points (heel strike to next heel strike, 0..100 %).

    The walking conditions (:data:`CONDITIONS`) are optional: None when the source does not state
    them (an imported recording may not), else float32 (N,), NaN for a cycle the source states it
    for not (an import whose treadmill trials carry the belt speed and whose overground trials do
    not); never infinite. Every method that rebuilds a GaitCycles (take, select, save/load) carries them.

    ``channels`` names the columns of ``x``: the 24 of ``schema.CHANNELS`` (the default) or a sensor
    subset (:mod:`pdckd.sensors`: whole IMUs, same order). A subset is saved as an extra ``channels``
    array; a 24-channel file is written exactly as before (no extra array).
    """

    x: np.ndarray  # (N, 101, C) float32, raw units (m/s^2, rad/s); C = len(channels), 24 by default
    y: np.ndarray  # (N, 101, 3) float32, N*m/kg
    duration: np.ndarray  # (N,) float32, seconds
    subject: np.ndarray  # (N,) int32
    activity: np.ndarray  # (N,) int32, index into schema.ACTIVITIES
    mass: np.ndarray  # (N,) float32, kg
    split: np.ndarray  # (N,) int8, index into SPLITS
    speed: np.ndarray | None = None  # (N,) float32 m/s, walking speed
    incline_deg: np.ndarray | None = None  # (N,) float32 deg, ground incline (+ uphill)
    step_height_m: np.ndarray | None = None  # (N,) float32 m, stair step height (0 on flat ground)
    channels: tuple[str, ...] = CHANNELS  # the columns of x (pdckd.sensors)

    def __post_init__(self) -> None:
        n = self.x.shape[0] if self.x.ndim == 3 else -1
        if tuple(self.channels) != CHANNELS:
            from pdckd.sensors import segments_of

            object.__setattr__(self, "channels", tuple(str(c) for c in self.channels))
            segments_of(self.channels)  # whole IMUs in pdckd's order, else DataError
        if self.x.shape != (n, SEQ_LEN, len(self.channels)):
            raise DataError(f"x must be (N, {SEQ_LEN}, {len(self.channels)}) for channels "
                            f"{self.channels[0]}..{self.channels[-1]}, got {self.x.shape}")
        if self.y.shape != (n, SEQ_LEN, N_JOINTS):
            raise DataError(f"y must be (N, {SEQ_LEN}, {N_JOINTS}), got {self.y.shape}")
        for f in ("duration", "subject", "activity", "mass", "split"):
            a = getattr(self, f)
            if a.shape != (n,):
                raise DataError(f"{f} must be ({n},), got {a.shape}")
        if not (np.isfinite(self.x).all() and np.isfinite(self.y).all()):
            raise DataError("x and y must be finite (NaN/inf found)")
        if n and (self.duration <= 0).any():
            raise DataError("every cycle duration must be > 0 s")
        if n and ((self.activity < 0) | (self.activity >= len(ACTIVITIES))).any():
            raise DataError(f"activity index outside 0..{len(ACTIVITIES) - 1}")
        for f in CONDITIONS:
            self._check_condition(f, n)

    def _check_condition(self, f: str, n: int) -> None:
        a = getattr(self, f)
        if a is None:
            return
        a = np.asarray(a)
        if a.shape != (n,) or not np.issubdtype(a.dtype, np.number) or np.isinf(a).any():
            raise DataError(f"{f} must be None or ({n},) numbers (NaN: not stated for that cycle; never inf), "
                            f"got shape {a.shape} dtype {a.dtype}")
        object.__setattr__(self, f, a.astype(np.float32, copy=False))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def select(self, split: str) -> "GaitCycles":
        if split not in SPLITS:
            raise DataError(f"unknown split {split!r}; expected one of {SPLITS}")
        return self.take(np.flatnonzero(self.split == SPLITS.index(split)))

    def save(self, path: str | os.PathLike) -> Path:
        extra = {} if self.channels == CHANNELS else {"channels": np.array(self.channels)}
        return atomic_savez(path, **self._arrays(), **extra)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GaitCycles":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [f.name for f in fields(cls) if f.name not in z.files
                           and f.name not in CONDITIONS and f.name != "channels"]
                if missing:
                    raise DataError(f"{path}: not a GaitCycles file, missing arrays {missing}")
                kw = {f.name: z[f.name] for f in fields(cls) if f.name in z.files and f.name != "channels"}
                if "channels" in z.files:
                    kw["channels"] = tuple(str(c) for c in z["channels"].tolist())
                return cls(**kw)
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise DataError(f"{path}: cannot read gait cycles (corrupt or truncated?): {e}") from e


@dataclass(frozen=True)
class GaitStream:
    """One continuous 200 Hz recording (one subject, one activity) with ground-truth heel strikes."""

    t: np.ndarray  # (M,) float64 seconds, strictly increasing
    imu: np.ndarray  # (M, 24) float32 raw units
    torque: np.ndarray  # (M, 3) float32 N*m/kg
    heel_strikes: np.ndarray  # (K,) float64 seconds, right heel strikes
    subject: int
    activity: int
    mass: float

    def __post_init__(self) -> None:
        m = self.t.shape[0]
        if self.t.ndim != 1 or self.imu.shape != (m, N_CHANNELS) or self.torque.shape != (m, N_JOINTS):
            raise DataError(f"stream arrays disagree: t {self.t.shape}, imu {self.imu.shape}, torque {self.torque.shape}")
        if m > 1 and not (np.diff(self.t) > 0).all():
            raise DataError("stream time stamps must be strictly increasing")
