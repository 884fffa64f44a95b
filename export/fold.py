"""Fold the student's adapter ``W_S`` and head into one hidden -> joints linear layer.

The student computes ``y = W_head (W_S h + b_S) + b_head``; nothing non-linear sits between the two
layers, so ``y = (W_head W_S) h + (W_head b_S + b_head)`` exactly (docs/design.md §4). The
product is formed in float64 and rounded once to float32, so the folded layer is the exact
algebraic fold up to a single float32 rounding per weight. The adapter exists only for training
(Gram alignment in the anchor space); the deployed graph never contains it.

Input normalisation stays in the model (``in_mean``/``in_std`` buffers), so every artifact made
from a folded student takes raw physical units.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from pdckd.core.student import Student


def fold_head(student: Student) -> tuple[torch.Tensor, torch.Tensor]:
    """Return (W (J, H), b (J,)) float32 with ``W h + b == head(adapter(h))`` up to float32 rounding."""
    w_s = student.adapter.weight.detach().double()  # (D, H)
    b_s = student.adapter.bias.detach().double()  # (D,)
    w_h = student.head.weight.detach().double()  # (J, D)
    b_h = student.head.bias.detach().double()  # (J,)
    w = w_h @ w_s  # (J, H)
    b = w_h @ b_s + b_h  # (J,)
    return w.float(), b.float()


class FoldedStudent(nn.Module):
    """raw IMU (B, T, C) -> normalise -> GRU -> one Linear(H, J) -> torque (B, T, J)."""

    def __init__(self, student: Student):
        super().__init__()
        cfg = student.cfg
        self.hidden, self.layers, self.n_channels, self.n_joints = cfg.hidden, cfg.layers, cfg.n_channels, cfg.n_joints
        self.register_buffer("in_mean", student.in_mean.detach().clone())
        self.register_buffer("in_std", student.in_std.detach().clone())
        self.gru = copy.deepcopy(student.gru)
        self.head = nn.Linear(cfg.hidden, cfg.n_joints)
        w, b = fold_head(student)
        with torch.no_grad():
            self.head.weight.copy_(w)
            self.head.bias.copy_(b)
        self.eval()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.gru((x - self.in_mean) / self.in_std)  # (B, T, H)
        return self.head(h)  # (B, T, J)


class StepStudent(nn.Module):
    """One time step with explicit state: imu (B, C), h_in (L, B, H) -> torque (B, J), h_out (L, B, H).

    Shares its parameters with the FoldedStudent it wraps, so rolling it over a cycle from a zero
    state is the same computation as the sequence model.
    """

    def __init__(self, folded: FoldedStudent):
        super().__init__()
        self.folded = folded
        self.eval()

    def forward(self, imu: torch.Tensor, h_in: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.folded
        x = ((imu - f.in_mean) / f.in_std).unsqueeze(1)  # (B, 1, C)
        h, h_out = f.gru(x, h_in)  # (B, 1, H), (L, B, H)
        return f.head(h.squeeze(1)), h_out  # (B, J), (L, B, H)


@dataclass(frozen=True)
class GRULayerWeights:
    """One GRU layer in PyTorch's layout: gates stacked (r, z, n) along the first axis."""

    w_ih: np.ndarray  # (3H, C_in)
    w_hh: np.ndarray  # (3H, H)
    b_ih: np.ndarray  # (3H,)
    b_hh: np.ndarray  # (3H,)


@dataclass(frozen=True)
class FoldedWeights:
    """Every number of a folded student as float32 numpy arrays (input to the hand-built graphs)."""

    in_mean: np.ndarray  # (C,)
    in_std: np.ndarray  # (C,)
    layers: tuple[GRULayerWeights, ...]
    head_w: np.ndarray  # (J, H)
    head_b: np.ndarray  # (J,)

    @property
    def hidden(self) -> int:
        return int(self.layers[0].w_hh.shape[1])

    @property
    def n_channels(self) -> int:
        return int(self.in_mean.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.head_w.shape[0])


def folded_weights(folded: FoldedStudent) -> FoldedWeights:
    def a(t: torch.Tensor) -> np.ndarray:
        return t.detach().cpu().numpy().astype(np.float32, copy=True)

    g = folded.gru
    layers = tuple(
        GRULayerWeights(
            w_ih=a(getattr(g, f"weight_ih_l{k}")),
            w_hh=a(getattr(g, f"weight_hh_l{k}")),
            b_ih=a(getattr(g, f"bias_ih_l{k}")),
            b_hh=a(getattr(g, f"bias_hh_l{k}")),
        )
        for k in range(g.num_layers)
    )
    return FoldedWeights(a(folded.in_mean), a(folded.in_std), layers, a(folded.head.weight), a(folded.head.bias))
