"""The sensor faults of the fault benchmark (issue 26), applied to clean gait cycles (numpy only).

Every fault takes cycles ``x`` (N, T, 24) in the model's channel order and frames and a seeded
``rng`` and returns a new (N, T, 24) float32 array; none modifies its input. What each one models:

* ``swap_thigh_shank`` / ``swap_shank_foot``: two IMUs strapped on each other's segment (or their
  channels mapped the wrong way round).
* ``thigh_rot180_z``: the thigh IMU turned 180 degrees about its z axis (upside down in the
  sagittal plane): x -> -x, y -> -y.
* ``shank_left_leg``: the shank IMU mounted the left-leg way (rotated 180 degrees about its y axis,
  so its z points medially): x -> -x, z -> -z.
* ``time_reversed``: the cycle's samples in reverse order (a buffer read backwards).
* ``gain_x2``: the shank IMU's accelerometer and gyroscope both read twice the truth (a range
  register set wrong).
* ``bias``: the shank gyroscope reads +0.25 rad/s (14 deg/s) on every axis and its accelerometer
  +1 m/s^2 on every axis (uncompensated offsets).
* ``stuck_channel``: the shank's sagittal gyro channel holds its first value for the whole cycle.
* ``dead_sensor``: all six channels of the shank IMU hold their first values.
* ``wrong_units``: every gyroscope channel in deg/s, read as rad/s (x 57.3).
* ``standing``: quiet standing: gravity on each sensor's y axis, tilted by up to 10 degrees, plus
  sensor noise (acc sd 0.05 m/s^2, gyro sd 0.01 rad/s).
* ``random_motion``: random smooth motion inside full scale: every channel a sum of three sinusoids
  of 0.5-3 Hz (acc up to +-3 g around a random gravity direction, gyro up to +-6 rad/s).

Left/right leg swaps are not in the list: the data have one (the right) leg only.
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.80665
SEGMENTS = ("pelvis", "thigh", "shank", "foot")


def _block(seg: str) -> slice:
    i = SEGMENTS.index(seg) * 6
    return slice(i, i + 6)


def _rotate(x: np.ndarray, seg: str, diag: tuple[float, float, float]) -> np.ndarray:
    y = x.copy()
    b = SEGMENTS.index(seg) * 6
    d = np.asarray(diag, np.float32)
    y[..., b:b + 3] *= d
    y[..., b + 3:b + 6] *= d
    return y


def _swap(x: np.ndarray, a: str, b: str) -> np.ndarray:
    y = x.copy()
    y[..., _block(a)], y[..., _block(b)] = x[..., _block(b)], x[..., _block(a)]
    return y


def _small_rotations(rng, n: int, max_deg: float = 10.0) -> np.ndarray:
    """(n, 3, 3) rotations about uniform random axes by up to ``max_deg`` (Rodrigues)."""
    ax = rng.normal(size=(n, 3))
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    ang = np.radians(rng.uniform(0, max_deg, n))[:, None, None]
    K = np.zeros((n, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
    K = K - K.transpose(0, 2, 1)
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def standing(x: np.ndarray, rng) -> np.ndarray:
    n, t, c = x.shape
    y = np.empty((n, t, c), np.float32)
    for s in range(4):
        g = _small_rotations(rng, n) @ np.array([0.0, GRAVITY, 0.0])  # (n, 3)
        y[..., s * 6:s * 6 + 3] = g[:, None, :] + rng.normal(0, 0.05, (n, t, 3))
        y[..., s * 6 + 3:s * 6 + 6] = rng.normal(0, 0.01, (n, t, 3))
    return y


def random_motion(x: np.ndarray, rng) -> np.ndarray:
    n, t, c = x.shape
    tt = np.linspace(0, 1.1, t)[None, :, None, None]  # s
    f = rng.uniform(0.5, 3.0, (n, 1, c, 3))
    ph = rng.uniform(0, 2 * np.pi, (n, 1, c, 3))
    amp = rng.uniform(0.2, 1.0, (n, 1, c, 3)) / 3
    z = (amp * np.sin(2 * np.pi * f * tt + ph)).sum(axis=-1)  # (n, t, c) within +-1
    acc = np.array([(i % 6) < 3 for i in range(c)])
    y = z * np.where(acc, 3 * GRAVITY, 6.0)
    g = rng.normal(size=(n, 4, 3))
    g = GRAVITY * g / np.linalg.norm(g, axis=-1, keepdims=True)
    for s in range(4):
        y[..., s * 6:s * 6 + 3] += g[:, None, s]
    return y.astype(np.float32)


def _bias(x, rng):
    y = x.copy()
    b = _block("shank").start
    y[..., b:b + 3] += 1.0
    y[..., b + 3:b + 6] += 0.25
    return y


def _stuck(x, rng):
    y = x.copy()
    i = _block("shank").start + 5  # shank_gyro_z
    y[..., i] = x[:, :1, i]
    return y


def _dead(x, rng):
    y = x.copy()
    s = _block("shank")
    y[..., s] = x[:, :1, s]
    return y


def _gain(x, rng):
    y = x.copy()
    y[..., _block("shank")] *= 2.0
    return y


def _units(x, rng):
    y = x.copy()
    for s in range(4):
        y[..., s * 6 + 3:s * 6 + 6] *= np.float32(180.0 / np.pi)
    return y


#: name -> (function, group of the issue's target: "swap_flip" >= 95 %, "nongait_units" >= 99 %, "other")
FAULTS = {
    "swap_thigh_shank": (lambda x, r: _swap(x, "thigh", "shank"), "swap_flip"),
    "swap_shank_foot": (lambda x, r: _swap(x, "shank", "foot"), "swap_flip"),
    "thigh_rot180_z": (lambda x, r: _rotate(x, "thigh", (-1, -1, 1)), "swap_flip"),
    "shank_left_leg": (lambda x, r: _rotate(x, "shank", (-1, 1, -1)), "swap_flip"),
    "time_reversed": (lambda x, r: np.ascontiguousarray(x[:, ::-1]), "swap_flip"),
    "gain_x2": (_gain, "other"),
    "bias": (_bias, "other"),
    "stuck_channel": (_stuck, "other"),
    "dead_sensor": (_dead, "other"),
    "wrong_units": (_units, "nongait_units"),
    "standing": (standing, "nongait_units"),
    "random_motion": (random_motion, "nongait_units"),
}
TARGETS = {"swap_flip": 0.95, "nongait_units": 0.99, "other": None}


def apply(name: str, x: np.ndarray, seed: int = 0) -> np.ndarray:
    """Fault ``name`` applied to cycles x (N, T, 24) -> (N, T, 24) float32 (seeded, input untouched)."""
    if name not in FAULTS:
        raise KeyError(f"unknown fault {name!r}; expected one of {sorted(FAULTS)}")
    return np.ascontiguousarray(FAULTS[name][0](np.asarray(x, np.float32), np.random.default_rng(seed)), np.float32)
