"""Demo IMU streams for trying the runtime where only ``pip install pdckd`` (numpy + onnxruntime) is
installed: ``python -m pdckd.runtime.replay --write-demo demo.csv``.

:func:`demo_walk` is the one to show a person: 20 s of a physics-based synthetic walker (standing,
gait initiation, steady strides) shipped beside this module as ``demo_walk.npz`` and made by
``pdckd-data demo-walk`` (:mod:`pdckd.data.demo_walk`, which says which subject and why).

:func:`demo_stream` is load, not gait, for the gateway benches that need many wearers of any length.
Not physics (pdckd.data simulates gait from inverse dynamics; that needs the ``train`` extra): a
periodic, noisy 200 Hz signal per channel shaped like walking where the runtime looks at it. The
shank's sagittal gyro (the heel-strike detector's channel) has a mid-swing peak near 80 % of each
stride, a trough at heel strike and a smaller stance bump; thigh and foot follow it with other
gains and lags; the accelerometers read gravity on their y axes plus stride-periodic components.
Stride durations vary from stride to stride around ``cycle_s``; every value lies well inside the
sensors' full scale. Deterministic for a given seed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pdckd.errors import DataError
from pdckd.schema import CHANNELS, GRAVITY, N_CHANNELS, SAMPLE_RATE_HZ

#: the shipped physics-based demo walk (``pdckd-data demo-walk`` writes it)
DEMO_WALK = Path(__file__).with_name("demo_walk.npz")


def demo_walk(path: str | Path | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """(t (M,) float64 s from 0, x (M, 24) float32 raw units in pdckd's channel order, meta).

    ``meta`` names the generator key, subject (a test-split subject of the default set), activity,
    body mass and the true heel strikes (s).

    Raises:
        DataError: the file is missing or its arrays are not a 200 Hz, 24-channel stream.
    """
    p = Path(path) if path is not None else DEMO_WALK
    try:
        with np.load(p, allow_pickle=False) as z:
            t, x, meta = np.asarray(z["t"], np.float64), np.asarray(z["x"]), json.loads(str(z["meta"]))
    except (OSError, KeyError, ValueError) as e:
        raise DataError(f"{p}: not a pdckd demo walk ({e})") from e
    if t.ndim != 1 or x.shape != (t.size, N_CHANNELS) or x.dtype != np.float32 or meta.get("channels") != list(CHANNELS):
        raise DataError(f"{p}: need t (M,), x (M, {N_CHANNELS}) float32 in pdckd's channel order; "
                         f"got t {t.shape}, x {x.shape} {x.dtype}")
    if t.size > 1 and not np.allclose(np.diff(t), 1.0 / SAMPLE_RATE_HZ, rtol=0, atol=1e-3 / SAMPLE_RATE_HZ):
        raise DataError(f"{p}: samples are not at {SAMPLE_RATE_HZ:g} Hz")
    return t, x, meta


def _bump(ph: np.ndarray, centre: float, width: float) -> np.ndarray:
    """Periodic gaussian over the stride phase in [0, 1)."""
    return np.exp(-((((ph - centre + 0.5) % 1.0) - 0.5) / width) ** 2)


def demo_stream(seconds: float = 30.0, *, cycle_s: float = 1.1, seed: int = 0,
                rate: float = SAMPLE_RATE_HZ) -> tuple[np.ndarray, np.ndarray]:
    """(t (M,) s from 0, x (M, 24) float32 raw units in pdckd's channel order)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / rate)
    n_strides = int(seconds / cycle_s) + 3
    dur = cycle_s * (1.0 + 0.03 * rng.standard_normal(n_strides))  # stride-to-stride variation
    edges = np.r_[0.0, np.cumsum(dur)] - rng.uniform(0, cycle_s)  # stride start times
    k = np.searchsorted(edges, t, side="right") - 1
    ph = (t - edges[k]) / dur[np.clip(k, 0, n_strides - 1)]  # (M,) stride phase in [0, 1)
    shank = 4.0 * _bump(ph, 0.80, 0.08) - 1.5 * _bump(ph, 0.02, 0.03) + 0.8 * _bump(ph, 0.35, 0.10)
    sag = {"pelvis": 0.3 * np.sin(2 * np.pi * 2 * ph), "thigh": 0.6 * np.roll(shank, 8),
           "shank": shank, "foot": 1.3 * np.roll(shank, -4)}
    x = 0.05 * rng.standard_normal((t.size, len(CHANNELS)))  # sensor noise
    for i, c in enumerate(CHANNELS):
        seg, kind, ax = c.split("_")
        if kind == "gyro":
            x[:, i] += sag[seg] if ax == "z" else 0.15 * np.sin(2 * np.pi * (ph + 0.1 * i))
        elif ax == "y":
            x[:, i] += GRAVITY + 2.0 * np.cos(2 * np.pi * 2 * ph)  # vertical bounce, twice per stride
        else:
            x[:, i] += 1.5 * np.sin(2 * np.pi * (ph + 0.05 * i))
    return t, x.astype(np.float32)
