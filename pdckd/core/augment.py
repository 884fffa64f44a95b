"""Training-time augmentation: new sensor-to-segment misalignments and biases per cycle.

With ~16 training subjects, each IMU's mounting rotation and bias are nearly a subject ID: a network
fed the raw signals learns them and generalises poorly to new wearers (validation R² of a
labels-only GRU-128 rose at every joint with ±10° rotations + biases; measured:
docs/results/2026-12-17_docstring_measurements.md#pdckdcoreaugment). Re-mounting each sensor by a random small rotation
(applied to its accelerometer and gyroscope alike, as a physical re-mount would) and adding a
random constant bias teaches invariance to exactly that nuisance. The torque label does not
change under a sensor re-mount, so labels — and cached teacher outputs on the clean cycle — stay
valid targets for the augmented input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from pdckd.schema import N_CHANNELS, SEGMENTS


@dataclass(frozen=True)
class AugmentConfig:
    max_deg: float = 10.0  #: re-mount rotation about a uniform random axis, angle uniform in ±max_deg
    acc_bias: float = 0.3  #: sd of the added constant accelerometer bias, m/s^2
    gyro_bias: float = 0.03  #: sd of the added constant gyroscope bias, rad/s

    @property
    def enabled(self) -> bool:
        return self.max_deg > 0 or self.acc_bias > 0 or self.gyro_bias > 0


def random_rotations(n: int, max_deg: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """(n, 3, 3) rotation matrices (Rodrigues), axis uniform on the sphere, angle uniform in ±max_deg."""
    axis = torch.randn(n, 3, generator=generator)
    axis = axis / axis.norm(dim=1, keepdim=True).clamp_min(1e-12)
    ang = (torch.rand(n, generator=generator) * 2 - 1) * math.radians(max_deg)
    K = torch.zeros(n, 3, 3)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K = K - K.transpose(1, 2)
    eye = torch.eye(3).expand(n, 3, 3)
    return eye + torch.sin(ang)[:, None, None] * K + (1 - torch.cos(ang))[:, None, None] * (K @ K)


def augment_imu(x: torch.Tensor, cfg: AugmentConfig, generator: torch.Generator | None = None) -> torch.Tensor:
    """x (B, T, C) raw units -> re-mounted, re-biased copy (B, T, C). Channel layout: schema.CHANNELS
    (C = 24) or a sensor subset of it (pdckd.sensors: whole IMUs, six channels each, same order), so
    each IMU is rotated as one rigid body. For 24 channels the draws are those of the four-IMU layout."""
    if x.ndim != 3 or x.shape[-1] % 6 or not 6 <= x.shape[-1] <= N_CHANNELS:
        raise ValueError(f"augment_imu needs (B, T, 6 x n_imus) with 1..{len(SEGMENTS)} IMUs, got {tuple(x.shape)}")
    B, T, C = x.shape
    S = C // 6
    v = x.reshape(B, T, S, 2, 3)  # (B, T, segment, acc|gyro, xyz)
    # drawn on the CPU generator (same draws on every device), then moved: (B, S, 3, 3)
    R = random_rotations(B * S, cfg.max_deg, generator).reshape(B, S, 3, 3).to(device=x.device, dtype=x.dtype)
    v = torch.einsum("bsij,btskj->btski", R, v)
    bias = torch.randn(B, 1, S, 2, 3, generator=generator).to(device=x.device, dtype=x.dtype)
    bias = bias * torch.tensor([cfg.acc_bias, cfg.gyro_bias], dtype=x.dtype, device=x.device).view(1, 1, 1, 2, 1)
    return (v + bias).reshape(B, T, C)
