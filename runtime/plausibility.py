"""Is this input something a real IMU produced, and something the model was trained on?

Two questions, two answers (both from ``manifest.json``, format version 2):

* **Full scale** (:class:`FullScale`): an accelerometer cannot read beyond its range (default
  +-16 g) nor a gyroscope beyond its own (default +-2000 deg/s). A value beyond full scale is not
  a measurement: ``TorqueEstimator.predict`` refuses it with an InvalidInputError naming the
  channel and the sample; the streaming runtime reports a ``saturated`` event instead. A value *at*
  full scale is a saturated but real reading and is accepted by ``predict``.
* **Out-of-distribution score** (:class:`InputStats`): per cycle, the largest ``|x - mean| / std``
  over its samples, per channel, against the training split's per-channel statistics (the
  student's own normalisation). The manifest also records the score's distribution over the
  training cycles, so a gateway can flag a cycle whose score lies above, say, the training
  maximum: its torque is an extrapolation and should not be trusted blindly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InvalidInputError, ModelLoadError

GRAVITY = 9.80665  # m/s^2 per g (ISO 80000-3 standard gravity)
DEFAULT_ACC_G = 16.0
DEFAULT_GYRO_DPS = 2000.0


def _kind(channel: str) -> str | None:
    return "acc" if "_acc_" in channel else "gyro" if "_gyro_" in channel else None


@dataclass(frozen=True)
class FullScale:
    """Sensor ranges in the model's units: ``acc`` m/s^2, ``gyro`` rad/s (|value| <= limit)."""

    acc: float = DEFAULT_ACC_G * GRAVITY
    gyro: float = math.radians(DEFAULT_GYRO_DPS)

    def __post_init__(self) -> None:
        for k in ("acc", "gyro"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ValueError(f"FullScale.{k} must be a finite number > 0, got {v!r}")

    @classmethod
    def from_units(cls, acc_g: float = DEFAULT_ACC_G, gyro_dps: float = DEFAULT_GYRO_DPS) -> "FullScale":
        """From datasheet units: g and deg/s."""
        return cls(acc=float(acc_g) * GRAVITY, gyro=math.radians(float(gyro_dps)))

    def to_dict(self) -> dict:
        return {"acc_m_s2": self.acc, "gyro_rad_s": self.gyro, "acc_g": self.acc / GRAVITY,
                "gyro_deg_s": math.degrees(self.gyro)}

    @classmethod
    def from_manifest(cls, d, where: str) -> "FullScale":
        try:
            return cls(acc=float(d["acc_m_s2"]), gyro=float(d["gyro_rad_s"]))
        except (TypeError, KeyError, ValueError) as e:
            raise ModelLoadError(f"{where}: 'full_scale' must hold positive 'acc_m_s2' and 'gyro_rad_s', "
                                 f"got {d!r} ({e})") from None

    def limits(self, channels) -> np.ndarray:
        """(C,) float32 limit per channel; inf for channels that are neither acc nor gyro. float32
        because the check runs on the float32 array the model sees (a float64 value just beyond the
        limit that rounds onto it is at full scale, not beyond)."""
        lim = {"acc": self.acc, "gyro": self.gyro, None: np.inf}
        return np.array([lim[_kind(c)] for c in channels], np.float32)


def check_full_scale(x32: np.ndarray, limits: np.ndarray, channels, units) -> None:
    """x32 (B, T, C) float32 finite. Raises InvalidInputError naming the first (cycle, sample,
    channel) whose |value| exceeds its channel's full scale, and how many values do."""
    over = np.abs(x32) > limits  # (B, T, C)
    if not over.any():
        return
    b, t, c = (int(i) for i in np.argwhere(over)[0])
    raise InvalidInputError(
        f"x: {int(over.sum())} value(s) beyond the sensor's full scale; first: cycle {b}, sample {t}, channel "
        f"{channels[c]!r} = {float(x32[b, t, c]):.6g} {units[c]} (full scale +-{float(limits[c]):.6g} {units[c]}); "
        "no IMU reads that: wrong units, a corrupt packet, or a sensor fault (override the ranges with "
        "TorqueEstimator(..., full_scale=FullScale(...)) if the sensor's range is wider)")


@dataclass(frozen=True)
class InputStats:
    """Training-split statistics per channel and the training cycles' OOD-score distribution."""

    mean: np.ndarray  # (C,) float64, raw units
    std: np.ndarray  # (C,) float64, > 0
    train_score: dict  # quantiles of the per-cycle score over the training cycles: p50, p99, p999, max

    @classmethod
    def from_manifest(cls, d, n_channels: int, where: str) -> "InputStats":
        try:
            mean = np.asarray(d["mean"], np.float64)
            std = np.asarray(d["std"], np.float64)
            score = dict(d["ood_score"]["train"])
        except (TypeError, KeyError, ValueError) as e:
            raise ModelLoadError(f"{where}: 'input_stats' must hold 'mean', 'std' (one per channel) and "
                                 f"'ood_score': {{'train': {{...}}}} ({type(e).__name__}: {e})") from None
        if mean.shape != (n_channels,) or std.shape != (n_channels,) or not np.isfinite(mean).all() \
                or not (np.isfinite(std).all() and (std > 0).all()):
            raise ModelLoadError(f"{where}: input_stats mean/std must be {n_channels} finite values each, std > 0")
        return cls(mean=mean, std=std, train_score=score)

    def channel_scores(self, x32: np.ndarray) -> np.ndarray:
        """(B, T, C) -> (B, C): largest |x - mean| / std per cycle and channel (float32)."""
        z = np.abs((x32 - self.mean.astype(np.float32)) / self.std.astype(np.float32))  # (B, T, C)
        return z.max(axis=1)

    def scores(self, x32: np.ndarray) -> np.ndarray:
        """(B, T, C) -> (B,): the OOD score of each cycle, max over channels of channel_scores."""
        return self.channel_scores(x32).max(axis=1)
