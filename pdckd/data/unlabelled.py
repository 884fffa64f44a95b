"""IMU-only gait cycles (no moments) and the ``--unlabelled SPEC`` pool of ``pdckd-train``.

Torque labels need motion capture plus force plates; IMU streams do not. A student can be distilled
from the teacher on cycles that have no labels (docs/results/2026-12-17_kd_diagnosis.md §2: the
teacher's advantage exists only on cycles it did not train on). :class:`UnlabelledCycles` holds
such cycles; it has no ``y`` field at all, so a pool cycle's label cannot reach a data loss.

The ``--unlabelled SPEC`` resolver is :mod:`pdckd.data.pool`.

Every pool is checked against the held-out cycles (the validation and test splits of ``--data``
and the external population): a pool cycle equal to one of them (every input within
:data:`SAME_CYCLE_ATOL`, not a comparison of float bytes) is a :class:`DataError`, so a held-out
subject's IMU never becomes training input by mistake.
"""

from __future__ import annotations

import hashlib
import logging
import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from pdckd.errors import DataError
from pdckd.io import atomic_savez
from pdckd.schema import ACTIVITIES, CHANNELS, SEQ_LEN

from .dataset import ChannelSubsets, GaitCycles
from .fingerprint import ROUND_DECIMALS

log = logging.getLogger(__name__)

#: split value of a pool cycle whose subject has no split (no labelled cycle, or a synthetic pool subject)
NO_SPLIT = -1


@dataclass(frozen=True)
class UnlabelledCycles(ChannelSubsets):
    """N IMU-only gait cycles (heel strike to heel strike, 101 points), no moments.

    ``split``: the subject's split in its labelled source (0/1/2 train/val/test) or :data:`NO_SPLIT`;
    a training pool holds only 0 and NO_SPLIT (:func:`resolve_pool` and ``pdckd.core.train`` check it).
    ``channels`` names the columns of ``x`` as in :class:`GaitCycles` (the 24 of ``schema.CHANNELS``
    or a sensor subset, :mod:`pdckd.sensors`; saved in the file only for a subset). ``pdckd.core.train``
    restricts a pool to the training channels (:meth:`with_sensors`) and refuses one that lacks some.
    """

    _WHAT = "IMU-only pool"

    x: np.ndarray  # (N, 101, C) float32 raw units (m/s^2, rad/s); C = len(channels)
    duration: np.ndarray  # (N,) float32 s
    subject: np.ndarray  # (N,) int32
    activity: np.ndarray  # (N,) int32 index into ACTIVITIES
    mass: np.ndarray  # (N,) float32 kg
    split: np.ndarray  # (N,) int8: 0/1/2 or NO_SPLIT
    channels: tuple[str, ...] = CHANNELS  # the columns of x (pdckd.sensors)

    def __post_init__(self) -> None:
        if tuple(self.channels) != CHANNELS:
            from pdckd.sensors import segments_of

            object.__setattr__(self, "channels", tuple(str(c) for c in self.channels))
            segments_of(self.channels)  # whole IMUs in pdckd's order, else DataError
        else:
            object.__setattr__(self, "channels", CHANNELS)
        n = self.x.shape[0] if self.x.ndim == 3 else -1
        if self.x.shape != (n, SEQ_LEN, len(self.channels)):
            raise DataError(f"unlabelled x must be (N, {SEQ_LEN}, {len(self.channels)}) for channels "
                            f"{self.channels[0]}..{self.channels[-1]}, got {self.x.shape}")
        for f in ("duration", "subject", "activity", "mass", "split"):
            if getattr(self, f).shape != (n,):
                raise DataError(f"unlabelled {f} must be ({n},), got {getattr(self, f).shape}")
        if not np.isfinite(self.x).all():
            bad = np.argwhere(~np.isfinite(self.x))[0]
            raise DataError(f"unlabelled x must be finite: NaN/inf at cycle {bad[0]}, sample {bad[1]}, channel {bad[2]}")
        if n and (~np.isfinite(self.duration) | (self.duration <= 0)).any():
            raise DataError(f"unlabelled cycle {int(np.flatnonzero(~(self.duration > 0))[0])}: duration must be > 0 s")
        if n and ((self.activity < 0) | (self.activity >= len(ACTIVITIES))).any():
            raise DataError(f"unlabelled activity index outside 0..{len(ACTIVITIES) - 1}")
        if n and not np.isin(self.split, (NO_SPLIT, 0, 1, 2)).all():
            raise DataError(f"unlabelled split must be {NO_SPLIT} (none) or 0/1/2 (train/val/test), found "
                            f"{sorted(set(self.split.tolist()))}")

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def save(self, path: str | os.PathLike) -> Path:
        extra = {} if self.channels == CHANNELS else {"channels": np.array(self.channels)}
        return atomic_savez(path, **self._arrays(), **extra)

    @classmethod
    def empty(cls, channels: tuple[str, ...] = CHANNELS) -> "UnlabelledCycles":
        return cls(x=np.zeros((0, SEQ_LEN, len(channels)), np.float32), duration=np.zeros(0, np.float32),
                   subject=np.zeros(0, np.int32), activity=np.zeros(0, np.int32), mass=np.zeros(0, np.float32),
                   split=np.zeros(0, np.int8), channels=tuple(channels))

    @classmethod
    def from_cycles(cls, c: GaitCycles, split: int = 0) -> "UnlabelledCycles":
        """The IMU of labelled cycles (on their channels), their moments left behind."""
        return cls(x=c.x.astype(np.float32), duration=c.duration.astype(np.float32), subject=c.subject.astype(np.int32),
                   activity=c.activity.astype(np.int32), mass=c.mass.astype(np.float32),
                   split=np.full(len(c), split, np.int8), channels=c.channels)

    @classmethod
    def concat(cls, parts: list["UnlabelledCycles"]) -> "UnlabelledCycles":
        """One pool of several; they must have one channel list (restrict them first, :meth:`with_sensors`).

        Raises:
            DataError: parts on different channels (naming both sensor sets).
        """
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        for p in parts[1:]:
            if p.channels != parts[0].channels:
                raise DataError(f"IMU-only pools on different sensors cannot be joined: {list(parts[0].sensors)} "
                                f"and {list(p.sensors)}")
        return cls(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                      for f in fields(cls) if f.name != "channels"}, channels=parts[0].channels)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "UnlabelledCycles":
        """An UnlabelledCycles ``.npz``, or a GaitCycles one (its ``y`` and ``split`` are not read)."""
        path = Path(path)
        need = ("x", "duration", "subject", "activity", "mass")
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in need if k not in z.files]
                if missing:
                    raise DataError(f"{path}: not a file of gait cycles, missing arrays {missing}")
                a = {k: z[k] for k in need}
                if "y" in z.files:
                    log.info("%s: a labelled GaitCycles file used as IMU-only pool: its moments are not read", path)
                    split = np.full(len(a["x"]), NO_SPLIT, np.int8)
                else:
                    split = z["split"] if "split" in z.files else np.full(len(a["x"]), NO_SPLIT, np.int8)
                channels = tuple(str(c) for c in z["channels"].tolist()) if "channels" in z.files else CHANNELS
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise DataError(f"{path}: cannot read gait cycles (corrupt or truncated?): {e}") from e
        return cls(x=a["x"].astype(np.float32), duration=a["duration"].astype(np.float32),
                   subject=a["subject"].astype(np.int32), activity=a["activity"].astype(np.int32),
                   mass=a["mass"].astype(np.float32), split=split.astype(np.int8), channels=channels)


#: two cycles are the same recording when no input differs by more than this (m/s^2, rad/s): far
#: below the sensors' noise (0.05 m/s^2, 0.01 rad/s), far above a float32 round trip or a re-export
SAME_CYCLE_ATOL = 1e-3


def pool_fingerprint(pool: UnlabelledCycles) -> str:
    """Identity of a pool by its rounded inputs and durations (the teacher-target cache's key part)."""
    h = hashlib.sha256()
    for a in (pool.x, pool.duration):
        h.update(np.ascontiguousarray(np.round(np.asarray(a, np.float64), ROUND_DECIMALS) + 0.0).tobytes())
    return h.hexdigest()[:16]


def check_disjoint(pool: UnlabelledCycles, held_out: dict[str, np.ndarray | None]) -> None:
    """Raise DataError if a pool cycle is a held-out one (every input within SAME_CYCLE_ATOL).

    ``held_out``: name -> x (M, 101, C) on the pool's channels. Candidates are found by each cycle's input sum (two copies
    differ in it by at most SAME_CYCLE_ATOL per value), then compared value by value."""
    if not len(pool):
        return
    per = SEQ_LEN * len(pool.channels)
    tol = SAME_CYCLE_ATOL * per
    mine = pool.x.reshape(len(pool), -1).astype(np.float64)
    sig = mine.sum(1)
    for name, x in held_out.items():
        if x is None or not len(x):
            continue
        if np.shape(x)[1:] != pool.x.shape[1:]:
            raise DataError(f"the {name} set's cycles are {tuple(np.shape(x)[1:])}, the pool's {pool.x.shape[1:]}: "
                            "restrict both to one sensor set before the disjointness check")
        other = np.asarray(x, np.float64).reshape(len(x), -1)
        osig = other.sum(1)
        order = np.argsort(osig)
        lo = np.searchsorted(osig[order], sig - tol, side="left")
        hi = np.searchsorted(osig[order], sig + tol, side="right")
        for i in np.flatnonzero(hi > lo):
            cand = order[lo[i]:hi[i]]
            close = np.abs(other[cand] - mine[i]).max(1) <= SAME_CYCLE_ATOL
            if close.any():
                j = int(cand[np.argmax(close)])
                raise DataError(f"unlabelled pool cycle {i} (subject {int(pool.subject[i])}) is cycle {j} of the {name} "
                                f"set (every input within {SAME_CYCLE_ATOL:g}): held-out IMU must not be trained on")


__all__ = ["UnlabelledCycles", "NO_SPLIT", "SAME_CYCLE_ATOL", "pool_fingerprint", "check_disjoint"]
