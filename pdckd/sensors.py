"""Sensor sets: which of the four IMUs (pelvis/trunk, thigh, shank, foot) a recording or a model has.

pdckd's full input is the 24 channels of :data:`pdckd.schema.CHANNELS` (four IMUs x acc/gyro x
x/y/z). Labs and exoskeletons often wear fewer (Dataset B, Scherpereel et al. 2023, has no foot IMU;
a thigh + shank pair is common), so every stage takes any non-empty subset of the four segments. A
subset's channels are the full list with the absent segments' six channels left out, in the same
order, so a model's input is always a sub-sequence of CHANNELS and the 24-channel set is the default.
The trunk IMU of Camargo 2021 takes the pelvis slot (docs/design.md §3), so "trunk" names it too.

Pure Python (base layer): the runtime, the data layer and the torch core all use it.
"""

from __future__ import annotations

from typing import Iterable, Sequence

from pdckd.errors import DataError
from pdckd.schema import CHANNELS, JOINT_DISTAL_SEGMENT, JOINTS, SEGMENTS

#: other names for a segment's IMU (Camargo's trunk sensor sits in the pelvis slot)
ALIASES = {"trunk": "pelvis"}
ALL = tuple(SEGMENTS)


def parse_sensors(spec: str | Iterable[str]) -> tuple[str, ...]:
    """``"pelvis,thigh,shank"`` (or an iterable of names) -> the segments, in :data:`SEGMENTS` order.

    Raises:
        DataError: an unknown or repeated name, or an empty set.
    """
    names = [s.strip().lower() for s in (spec.split(",") if isinstance(spec, str) else spec)]
    names = [ALIASES.get(n, n) for n in names if n]
    bad = [n for n in names if n not in SEGMENTS]
    if bad:
        raise DataError(f"unknown sensor(s) {bad}; sensors are {', '.join(SEGMENTS)} (trunk = pelvis)")
    if len(set(names)) != len(names):
        raise DataError(f"sensor listed twice in {list(names)}")
    if not names:
        raise DataError(f"empty sensor set; name one or more of {', '.join(SEGMENTS)}")
    return tuple(s for s in SEGMENTS if s in names)


def channels_of(segments: Sequence[str]) -> tuple[str, ...]:
    """The channels of a sensor set, in model order (a sub-sequence of :data:`CHANNELS`)."""
    segs = parse_sensors(segments)
    return tuple(c for c in CHANNELS if c.split("_", 1)[0] in segs)


def segments_of(channels: Sequence[str]) -> tuple[str, ...]:
    """The sensor set whose channels are exactly ``channels`` (raises DataError otherwise: a model or
    data file must carry whole IMUs, in pdckd's order)."""
    channels = tuple(channels)
    segs = tuple(s for s in SEGMENTS if any(c.startswith(f"{s}_") for c in channels))
    if not segs or channels != channels_of(segs):
        raise DataError(f"channels {list(channels)[:6]}... are not whole IMUs in pdckd's order "
                        f"(expected a sub-sequence of {CHANNELS[0]}..{CHANNELS[-1]} with all six channels of each sensor)")
    return segs


def physics_joints(segments: Sequence[str]) -> tuple[str, ...]:
    """The joints whose distal segment's IMU is present: only these have a physics term (the
    Newton-Euler operator reads that IMU's rotation rate and gravity direction)."""
    segs = set(parse_sensors(segments))
    return tuple(j for j in JOINTS if JOINT_DISTAL_SEGMENT[j] in segs)


def is_full(channels: Sequence[str]) -> bool:
    """True for the default 24-channel set."""
    return tuple(channels) == CHANNELS
