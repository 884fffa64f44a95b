"""Sensor-to-segment calibration from quiet standing and walking (numpy only).

A real sensor is strapped on with an unknown orientation; the models were trained on sensors whose
axes lie within about 10 degrees of their segment's (the synthetic frames, docs/contracts.md:
x anterior, y along the segment towards its proximal joint (foot: dorsal), z to the subject's
right = the sagittal rotation axis). :class:`Calibration` finds, per sensor, the rotation ``R``
(3 x 3, sensor -> segment: ``v_segment = R @ v_sensor``) that undoes the mounting, from

- **quiet standing**: the accelerometer reads +g along the world's up axis, which in upright
  standing is the segment's y axis: ``R`` maps the mean standing acceleration onto +y;
- **walking**: thigh, shank and foot rotate mostly in the sagittal plane, so the principal axis of
  their gyroscope signal (largest variance) is the segment's z axis. It is orthogonalised against
  the gravity direction (z is horizontal in standing) and its sign fixed by the joint conventions
  of pdckd (+z rate = thigh swinging forward / hip flexion, shank's distal end forward, toes up):
  the shank's mid-swing peak is its largest positive rate (the convention the runtime's heel-strike
  detector relies on), the thigh's swing (hip flexion) is faster than its stance extension, and the
  foot rotates with the shank (their rates correlate positively over a stride).
- the pelvis rotates about all three axes by similar small amounts, so its gyroscope has no
  dominant axis. Its heading comes from the accelerometer instead, from the part of its horizontal
  acceleration (perpendicular to standing gravity) that repeats every *step*. Each step brakes and
  propels the body, so the anterior-posterior acceleration is mostly at the even harmonics of the
  stride. The sway alternates sides, so the medio-lateral one is mostly at the odd harmonics.
  Averaging the signal with itself half a stride later keeps the even harmonics only
  (:func:`_even_harmonics`; the stride is the autocorrelation period of the shank's sagittal rate,
  :func:`_stride_samples`), and the principal axis of what is left is x.

  Why (2026-12-22): the principal axis of the whole horizontal acceleration mixes in the sway. Over
  22 synthetic subjects (level walk, generator v10) its heading error had a median of 3.1° and a
  maximum of 25.5° (v9: 80.4°). The step-periodic part gives a median of 0.9° and a maximum of 2.8°
  (docs/results/2026-12-22_calibration_pelvis.md). The sign cannot be told from a symmetric
  oscillation: it is taken as the direction nearer the sensor's own +x (a pelvis sensor mounted
  within 90 degrees of its nominal heading).

What standing cannot see: a segment's sagittal tilt in the standing posture (a knee flexed by a few
degrees) looks like a mounting rotation about z and is calibrated away with it, so ``R`` matches
the true mounting rotation up to that posture angle (measured in docs/results/2026-12-15_calibration.md).
The walking window must be level walking (on stairs the shank's stance rotation can exceed its swing).

Fitted once per wearer and session (``StreamingEstimator.calibrate``), saved as JSON, re-applied to
every sample. Raises :class:`CalibrationError` (a ``PdckdRuntimeError``) when the windows cannot
support a calibration: a sensor moving during "standing", no gait in "walking", a gravity reading
far from 9.81 m/s^2 (units?), a sagittal axis parallel to gravity.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from pdckd.io import atomic_write_json

from .errors import PdckdRuntimeError

GRAVITY = 9.80665
SEGMENTS = ("pelvis", "thigh", "shank", "foot")
#: pdckd's channel order (pdckd.schema.CHANNELS; repeated here: the runtime imports nothing of pdckd.data)
CHANNELS = tuple(f"{s}_{k}_{a}" for s in SEGMENTS for k in ("acc", "gyro") for a in "xyz")
FORMAT, VERSION = "pdckd-calibration", 1

STILL_GYRO = 0.35  # rad/s: mean |omega| above this is not quiet standing (walking reaches 3-10)
STILL_ACC_SD = 0.6  # m/s^2: sd of |acc| above this is not quiet standing
GRAVITY_TOL = 1.5  # m/s^2: standing |acc| must be 9.81 +- this (else units or a free-falling sensor)
MIN_GAIT_VAR = 0.05  # (rad/s)^2: a walking window whose largest gyro variance is below this has no gait
MIN_TILT_DEG = 45.0  # the sagittal axis must be at least this far from gravity


class CalibrationError(PdckdRuntimeError, ValueError):
    """The standing/walking windows cannot support a calibration; the message names the sensor and why."""


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _principal(v: np.ndarray) -> tuple[np.ndarray, float]:
    """(unit principal axis, its variance) of samples v (n, 3)."""
    w, vec = np.linalg.eigh(np.cov(v.T))
    return vec[:, -1], float(w[-1])


def _stride_samples(rate: np.ndarray, rate_hz: float) -> int:
    """The stride period (samples) of a sagittal rate: its autocorrelation's highest peak at lags of
    0.6-2.5 s (the strides of walking). CalibrationError if the window holds fewer than two strides
    of that range."""
    lo = int(0.6 * rate_hz)
    hi = min(int(2.5 * rate_hz), rate.size // 2)  # a lag needs two periods in the window to be trusted
    if hi <= lo:
        raise CalibrationError(f"calibration: the walking window ({rate.size} samples) is too short to find the "
                               f"stride period (need >= {2 * lo + 2}, two strides)")
    r = rate - rate.mean()
    n = 1 << int(np.ceil(np.log2(2 * r.size)))  # zero-padded FFT: linear, not circular, correlation
    f = np.fft.rfft(r, n)
    ac = np.fft.irfft(f * np.conj(f), n)[: r.size]
    return lo + int(np.argmax(ac[lo:hi]))


def _even_harmonics(x: np.ndarray, period: int) -> np.ndarray:
    """(m - h, 3): ``x`` averaged with itself half a period later (h = period // 2), which cancels the
    odd harmonics of a ``period``-periodic signal and keeps the even ones."""
    h = period // 2
    return 0.5 * (x[:-h] + x[h:])


def rotation_angle_deg(r: np.ndarray) -> float:
    """Angle (deg) of a rotation matrix: arccos((trace - 1) / 2), clipped for round-off."""
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def _frame(up: np.ndarray, z_dir: np.ndarray) -> np.ndarray:
    """Rows x, y, z of the segment frame in sensor coordinates: y = up, z = z_dir made orthogonal to y."""
    y = _unit(up)
    z = _unit(z_dir - (z_dir @ y) * y)
    return np.stack([np.cross(y, z), y, z])  # (3, 3): R with v_seg = R @ v_sensor


@dataclass(frozen=True)
class Calibration:
    """Per-sensor rotations sensor -> segment; :meth:`apply` rotates samples in pdckd's channel order."""

    rotations: dict[str, np.ndarray]  # segment -> (3, 3), v_segment = R @ v_sensor
    channels: tuple[str, ...] = CHANNELS

    def __post_init__(self) -> None:
        for seg in SEGMENTS:
            r = self.rotations.get(seg)
            if r is None or np.shape(r) != (3, 3):
                raise CalibrationError(f"calibration: rotation of {seg!r} missing or not 3x3")
            r = np.asarray(r, np.float64)
            if not (np.allclose(r @ r.T, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0):
                raise CalibrationError(f"calibration: rotation of {seg!r} is not a proper rotation matrix")
        missing = [c for c in CHANNELS if c not in self.channels]
        if missing:
            raise CalibrationError(f"calibration: channels {missing} missing from {self.channels}")
        # (column indices (3,), R (3, 3)) per sensor triple, computed once: apply() runs on every pushed block
        plan = [(np.array([self.channels.index(f"{seg}_{k}_{a}") for a in "xyz"]),
                 np.asarray(self.rotations[seg], np.float64)) for seg in SEGMENTS for k in ("acc", "gyro")]
        object.__setattr__(self, "_plan", plan)

    @classmethod
    def identity(cls, channels: Sequence[str] = CHANNELS) -> "Calibration":
        return cls({s: np.eye(3) for s in SEGMENTS}, tuple(channels))

    @classmethod
    def fit(cls, standing: np.ndarray, walking: np.ndarray, channels: Sequence[str] = CHANNELS,
            rate_hz: float = 200.0) -> "Calibration":
        """Fit from a quiet-standing window and a level-walking window (module docstring).

        Args:
            standing: (n, C) samples, m/s^2 and rad/s, in ``channels`` order; at least 0.5 s at 200 Hz
                is plenty (only the mean acceleration is used).
            walking: (m, C) samples of level walking: a few strides (5-10 s).
            channels: the channel names of the columns (default pdckd's order).
            rate_hz: the samples' rate (the stride period is searched in seconds); the default is
                pdckd's 200 Hz, so a caller with another rate must pass it.
        Raises:
            CalibrationError: naming the sensor: moving while "standing", gravity not ~9.81 m/s^2,
                no gait in the walking window, a sagittal axis near gravity.
        """
        ch = tuple(channels)
        standing, walking = np.asarray(standing, np.float64), np.asarray(walking, np.float64)
        for name, a in (("standing", standing), ("walking", walking)):
            if a.ndim != 2 or a.shape[1] != len(ch) or a.shape[0] < 20:
                raise CalibrationError(f"calibration: {name} window has shape {a.shape}; expected (>= 20, {len(ch)})")
            if not np.isfinite(a).all():
                raise CalibrationError(f"calibration: {name} window holds NaN/inf samples")
        idx = {(s, k): [ch.index(f"{s}_{k}_{a}") for a in "xyz"] for s in SEGMENTS for k in ("acc", "gyro")}
        rot: dict[str, np.ndarray] = {}
        ups = {}
        for seg in SEGMENTS:
            acc, gyr = standing[:, idx[seg, "acc"]], standing[:, idx[seg, "gyro"]]
            moving = float(np.linalg.norm(gyr - gyr.mean(0), axis=1).mean())
            sd = float(np.linalg.norm(acc, axis=1).std())
            if moving > STILL_GYRO or sd > STILL_ACC_SD:
                raise CalibrationError(f"calibration: {seg} sensor is not still in the standing window "
                                       f"(mean |omega - bias| {moving:.2f} rad/s, sd |acc| {sd:.2f} m/s^2; "
                                       f"limits {STILL_GYRO}, {STILL_ACC_SD})")
            g = acc.mean(0)
            if abs(np.linalg.norm(g) - GRAVITY) > GRAVITY_TOL:
                raise CalibrationError(f"calibration: {seg} accelerometer reads |g| = {np.linalg.norm(g):.2f} "
                                       f"in standing, not {GRAVITY:.2f} +- {GRAVITY_TOL} m/s^2 (units?)")
            ups[seg] = _unit(g)
        wg = {seg: walking[:, idx[seg, "gyro"]] for seg in SEGMENTS}
        for seg in ("shank", "thigh", "foot"):  # shank first: the foot's sign is taken relative to it
            axis, var = _principal(wg[seg])
            if var < MIN_GAIT_VAR:
                raise CalibrationError(f"calibration: {seg} gyroscope barely moves in the walking window "
                                       f"(largest variance {var:.3g} (rad/s)^2 < {MIN_GAIT_VAR}): no gait?")
            tilt = float(np.degrees(np.arccos(min(1.0, abs(axis @ ups[seg])))))
            if tilt < MIN_TILT_DEG:
                raise CalibrationError(f"calibration: {seg} gyroscope's principal axis is {tilt:.0f} deg from "
                                       f"gravity (< {MIN_TILT_DEG:g}): not a sagittal rotation")
            rate = wg[seg] @ axis  # (m,) rate about the candidate axis
            if seg == "foot":
                flip = np.corrcoef(rate, wg["shank"] @ rot["shank"][2])[0, 1] < 0
            else:  # forward swing (shank mid-swing, hip flexion) is the largest rate of the stride
                flip = np.percentile(rate, 99) < -np.percentile(rate, 1)
            rot[seg] = _frame(ups[seg], -axis if flip else axis)
        period = _stride_samples(wg["shank"] @ rot["shank"][2], rate_hz)  # shank's sagittal rate
        wa = _even_harmonics(walking[:, idx["pelvis", "acc"]], period)  # (m - h, 3) step-periodic part
        up = ups["pelvis"]
        horiz = wa - np.outer(wa @ up, up)  # (m - h, 3) its horizontal part
        ant, var = _principal(horiz)
        if var < 1e-3:
            raise CalibrationError("calibration: the pelvis accelerometer shows no horizontal motion in the "
                                   "walking window: no gait?")
        ant = -ant if ant[0] < 0 else ant  # sign: nearer the sensor's own +x (module docstring)
        rot["pelvis"] = _frame(up, np.cross(ant, up))  # z = x cross y
        return cls(rot, ch)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Rotate samples (..., C) from sensor to segment frames (acc and gyro of each sensor)."""
        x = np.asarray(x)
        out = np.array(x, dtype=np.result_type(x.dtype, np.float32), copy=True)
        for i, r in self._plan:
            out[..., i] = x[..., i].astype(np.float64) @ r.T  # row-wise v_seg = R v_sensor
        return out

    def angles_deg(self) -> dict[str, float]:
        """Rotation angle each sensor is corrected by (deg)."""
        return {s: rotation_angle_deg(np.asarray(self.rotations[s])) for s in SEGMENTS}

    # ---- persistence --------------------------------------------------------------------------
    def to_json(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "channels": list(self.channels),
                "rotations": {s: np.asarray(self.rotations[s]).tolist() for s in SEGMENTS},
                "angles_deg": {s: round(a, 3) for s, a in self.angles_deg().items()}}

    @classmethod
    def from_json(cls, d: dict, where: str = "calibration") -> "Calibration":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise CalibrationError(f"{where}: not a pdckd calibration (format {d.get('format') if isinstance(d, dict) else d!r})")
        if d.get("version") != VERSION:
            raise CalibrationError(f"{where}: calibration format version {d.get('version')!r}; this runtime reads {VERSION}")
        try:
            rot = {s: np.array(d["rotations"][s], dtype=np.float64) for s in SEGMENTS}
            return cls(rot, tuple(d["channels"]))
        except (KeyError, TypeError, ValueError) as e:
            raise CalibrationError(f"{where}: malformed calibration: {e}") from e

    def save(self, path: str | os.PathLike) -> Path:
        """Write JSON atomically (temp file + rename: a crash never leaves a half-written calibration)."""
        return atomic_write_json(path, self.to_json(), indent=1)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Calibration":
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise CalibrationError(f"{path}: cannot read calibration: {e}") from e
        return cls.from_json(d, str(path))
