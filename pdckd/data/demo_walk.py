"""The runtime's shipped demo walk: a few seconds of one physics-based synthetic stream.

A runtime-only install (numpy + onnxruntime) cannot run the generator, and shaped noise
(:func:`pdckd.runtime.demo.demo_stream`) is no demo of a torque estimator: the shipped model reads it
as hip peaks of ~3 N·m/kg and the fault detector rightly calls it suspect. So the README snippet and
``python -m pdckd.runtime.replay --write-demo`` read ``runtime/demo_walk.npz``: the first
:data:`DEMO_SECONDS` of the level-walk stream of the default set's first test-split subject — a
person no shipped model trained on — quiet standing, gait initiation, then steady strides, in raw
sensor units and the manifest's channel order.

The file is made here (``pdckd-data demo-walk``) and checked against the generator by the tests, so
it changes exactly when the generator's output does.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pdckd.errors import DataError
from pdckd.io import atomic_savez
from pdckd.schema import ACTIVITIES, CHANNELS, SAMPLE_RATE_HZ

DEMO_SECONDS = 20.0
DEMO_ACTIVITY = "level_walk"


def demo_walk_arrays(size: str = "default", seed: int = 0) -> tuple[np.ndarray, np.ndarray, dict]:
    """(t (M,) float64 s from 0, x (M, 24) float32 raw units, meta) of the demo walk.

    Raises:
        DataError: the set has no test-split subject with a level-walk stream.
    """
    from .cache import load_or_generate
    from .dataset import SPLITS

    data = load_or_generate(size, seed, None, progress=False)[0]
    c, act = data.cycles, ACTIVITIES.index(DEMO_ACTIVITY)
    test = np.unique(c.subject[(c.split == SPLITS.index("test")) & (c.activity == act)])
    if test.size == 0:
        raise DataError(f"the {size} set of seed {seed} has no test-split subject walking {DEMO_ACTIVITY}")
    subj = int(test.min())
    k = next(i for i, s in enumerate(data.streams) if s.subject == subj and s.activity == act)
    s = data.streams[k]
    n = min(s.t.size, int(round(DEMO_SECONDS * SAMPLE_RATE_HZ)))
    meta = {"generator_key": data.config.key(), "size": size, "seed": seed, "subject": subj,
            "activity": DEMO_ACTIVITY, "stream": k, "split": "test", "mass_kg": float(s.mass),
            "seconds": n / SAMPLE_RATE_HZ, "channels": list(CHANNELS),
            "heel_strikes_s": [float(h - s.t[0]) for h in s.heel_strikes if h < s.t[n - 1]]}
    return s.t[:n] - s.t[0], s.imu[:n].astype(np.float32), meta


def write_demo_walk(path: str | Path, size: str = "default", seed: int = 0) -> Path:
    """Write the demo walk as ``.npz`` (``t``, ``x``, ``meta`` as a JSON string; no pickle), atomically."""
    t, x, meta = demo_walk_arrays(size, seed)
    return atomic_savez(path, t=t, x=x, meta=np.array(json.dumps(meta, sort_keys=True)))
