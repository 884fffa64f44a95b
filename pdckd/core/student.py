"""The GRU student (paper §3.2, docs/design.md §4).

    raw IMU (B, T, 24) --normalise--> GRU (24 -> H) --W_S adapter--> anchor (B, T, D) --head--> (B, T, 3)

The adapter ``W_S`` exists so the student's parameters can be compared with the teacher's
projection ``W_T`` in the shared anchor space (Gram alignment, §3.3). Adapter and head are both
linear with nothing between them, so export folds them into one H -> 3 layer (pdckd.export.fold).
Input normalisation (training-split mean/std per channel) is stored as buffers, so the model and
every artifact made from it take raw physical units.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from pdckd.schema import N_CHANNELS, N_JOINTS

from .normalization import InputNormalization


@dataclass(frozen=True)
class StudentConfig:
    n_channels: int = N_CHANNELS
    hidden: int = 128
    layers: int = 1
    anchor_dim: int = 256
    n_joints: int = N_JOINTS


class Student(InputNormalization):
    def __init__(self, cfg: StudentConfig = StudentConfig()):
        super().__init__(cfg.n_channels)
        self.cfg = cfg
        self.gru = nn.GRU(cfg.n_channels, cfg.hidden, num_layers=cfg.layers, batch_first=True)
        self.adapter = nn.Linear(cfg.hidden, cfg.anchor_dim)  # W_S, weight (D, H)
        self.head = nn.Linear(cfg.anchor_dim, cfg.n_joints)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.gru(self.normalize(x))  # (B, T, H)
        return h

    def forward_all(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Every intermediate the losses need: hidden h (B,T,H), anchor z (B,T,D), torque y (B,T,J)."""
        h = self.features(x)
        z = self.adapter(h)
        return {"h": h, "z": z, "y": self.head(z)}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.adapter(self.features(x)))  # (B, T, J)
