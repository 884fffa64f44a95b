"""Teacher-side precomputation for the parameter-manifold terms (paper §3.3.2–3.3.3, Alg. A1 line 3).

Fisher diagonal (eq. 3), estimated once from the frozen teacher over the training set:

    F_kk = E_{i,t}[ (∂ℓ_i / ∂z_{i,t,k})² ],     ℓ_i = Σ_t ‖τ_T(i,t) − τ_GT(i,t)‖²₂

z = the teacher's anchor-space activations (the output of ``teacher.proj`` = W_T), ℓ_i the data
loss (eq. 11) of sample i's prediction. The expectation runs over every sample AND time step. The
per-sample gradient is exact and needs one backward per batch: samples do not interact in eval mode,
so ∂(Σ_i ℓ_i)/∂z_i = ∂ℓ_i/∂z_i. Whether ℓ is summed or averaged over t and joints only rescales F,
and F is then normalised to mean 1 over k, so that β in eq. 10 weighs L_Fisher on the scale of the
un-weighted eq. 2 (Σ_k F_kk ‖·‖² = ‖G_S − G_T‖²_F when F ≡ 1).

Teacher contract (``pdckd/core/teacher.py``): ``teacher.proj`` is an ``nn.Linear`` into the anchor
space; ``teacher.forward_all(x) -> {"feat", "z", "y"}`` with z (B, T, D) its output and y (B, T, J).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from pdckd.errors import DataError, TrainingError

from .losses import gram, subspace_projector

log = logging.getLogger(__name__)

__all__ = ["teacher_fisher_diag", "TeacherGeometry", "teacher_geometry", "energy_rank"]


def _as_tensor(a, name: str) -> torch.Tensor:
    t = torch.as_tensor(np.asarray(a) if not isinstance(a, torch.Tensor) else a)
    if not t.is_floating_point():
        raise DataError(f"{name} must be floating point, got {t.dtype}")
    if not torch.isfinite(t).all():
        raise DataError(f"{name} contains NaN/inf")
    return t.float()


def teacher_fisher_diag(teacher: nn.Module, x, y, batch_size: int = 64, *, progress: bool = False) -> torch.Tensor:
    """Diagonal Fisher F (D,) of the teacher's anchor activations, normalised to mean 1 (eq. 3).

    ``x`` (N, T, 24) raw IMU and ``y`` (N, T, J) labels, numpy or torch. The teacher is run in eval
    mode with its parameters' ``requires_grad`` switched off for the duration (both restored after),
    so no parameter gradient is built or accumulated: only ∂ℓ/∂z is computed. Returns float32 on CPU.
    """
    x, y = _as_tensor(x, "x"), _as_tensor(y, "y")
    if x.ndim != 3 or y.ndim != 3 or x.shape[:2] != y.shape[:2]:
        raise DataError(f"x (N, T, C) and y (N, T, J) must share N and T, got {tuple(x.shape)} and {tuple(y.shape)}")
    if len(x) == 0:
        raise DataError("teacher_fisher_diag needs at least one training cycle")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    proj = getattr(teacher, "proj", None)
    if not isinstance(proj, nn.Module) or not hasattr(teacher, "forward_all"):
        raise TypeError("teacher must expose .proj (W_T, nn.Linear into the anchor space) and .forward_all(x)")
    try:
        device = next(teacher.parameters()).device
    except StopIteration:
        device = torch.device("cpu")

    captured: list[torch.Tensor] = []

    def make_leaf(_module, _inputs, out):  # z becomes a leaf: backward stops there, never reaching W_T
        leaf = out.detach().requires_grad_(True)
        captured.append(leaf)
        return leaf

    flags = [(p, p.requires_grad) for p in teacher.parameters()]
    was_training = teacher.training
    handle = proj.register_forward_hook(make_leaf)
    acc = None
    t0 = time.perf_counter()
    try:
        teacher.eval()
        for p, _ in flags:
            p.requires_grad_(False)
        starts = range(0, len(x), batch_size)
        for s in tqdm(starts, desc="fisher", disable=not progress, leave=False):
            xb, yb = x[s:s + batch_size].to(device), y[s:s + batch_size].to(device)
            captured.clear()
            with torch.enable_grad():
                out = teacher.forward_all(xb)
                if len(captured) != 1:
                    raise TrainingError(f"teacher.proj ran {len(captured)} times in one forward_all; expected once")
                z = captured[0]  # (B, T, D)
                if out["z"] is not z and not torch.equal(out["z"].detach(), z.detach()):
                    raise TrainingError("teacher.forward_all()['z'] is not the output of teacher.proj")
                if out["y"].shape != yb.shape:
                    raise DataError(f"teacher predicts {tuple(out['y'].shape)}, labels are {tuple(yb.shape)}")
                loss = (out["y"] - yb).pow(2).sum()  # Σ_i ℓ_i
                (g,) = torch.autograd.grad(loss, z)  # (B, T, D): g[i, t] = ∂ℓ_i/∂z_{i,t}
            sq = g.detach().double().pow(2).sum(dim=(0, 1)).cpu()  # (D,)
            acc = sq if acc is None else acc + sq
    finally:
        handle.remove()
        for p, flag in flags:
            p.requires_grad_(flag)
        teacher.train(was_training)
    fisher = acc / (x.shape[0] * x.shape[1])  # E over samples and time steps
    mean = float(fisher.mean())
    if not (np.isfinite(mean) and mean > 0):
        raise TrainingError(f"teacher Fisher diagonal has mean {mean}: cannot normalise (is the teacher's loss exactly 0?)")
    log.info("teacher Fisher diagonal: %d cycles x %d steps, D=%d, raw mean %.3e, max/mean %.2f, %.2f s",
             x.shape[0], x.shape[1], fisher.numel(), mean, float(fisher.max()) / mean, time.perf_counter() - t0)
    return (fisher / mean).float()


def energy_rank(G_T: torch.Tensor, energy: float = 0.95) -> int:
    """Smallest k whose top-k eigenvalues of the PSD G_T hold ``energy`` of its trace (Σλ = ‖W_T‖²_F)."""
    if not 0 < energy <= 1:
        raise ValueError(f"energy must be in (0, 1], got {energy}")
    lam = torch.linalg.svdvals(G_T.detach().double())
    frac = torch.cumsum(lam, 0) / lam.sum()
    return int(torch.searchsorted(frac, torch.tensor(energy, dtype=frac.dtype) - 1e-12)) + 1


@dataclass(frozen=True)
class TeacherGeometry:
    G_T: torch.Tensor  # (D, D) = W_T W_Tᵀ
    P_T: torch.Tensor  # (D, D) top-k projector
    fisher: torch.Tensor  # (D,) mean-1 Fisher diagonal
    k: int
    energy: float  # fraction of trace(G_T) inside the top-k subspace
    fisher_seconds: float
    svd_seconds: float


def teacher_geometry(teacher: nn.Module, x, y, k: int, batch_size: int = 64, *, progress: bool = False) -> TeacherGeometry:
    """Everything Algorithm A1 line 3 loads: G_T, P_T (eq. 5) and F_T (eq. 3), with their timings."""
    t0 = time.perf_counter()
    fisher = teacher_fisher_diag(teacher, x, y, batch_size, progress=progress)
    t1 = time.perf_counter()
    G_T = gram(teacher.proj.weight.detach().float().cpu())
    P_T = subspace_projector(G_T, k)
    t2 = time.perf_counter()
    energy = float(torch.trace(P_T.double() @ G_T.double()) / torch.trace(G_T.double()))
    return TeacherGeometry(G_T, P_T, fisher, k, energy, t1 - t0, t2 - t1)
