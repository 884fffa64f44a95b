"""Every loss term of PDC-KD (paper §3.3–3.5, App. B–C; docs/design.md §5), one function each.

    L_total = L_data + α·L_KD + β·L_Fisher + δ·L_subspace + γ·L_phy                   (eq. 10)

Shapes: torques ``(B, T, J)`` in N·m/kg; Gram matrices ``(D, D)`` with D = D_anchor = 256.
Teacher-side quantities (``pred_t``, ``G_T``, ``P_T``, Fisher weights, teacher features) come from a
frozen network, so every function detaches them: gradients only ever reach the student (and the
physics parameters, see :mod:`pdckd.core.physics`).

Physics loss: :func:`pdckd.core.physics.physics_loss` (eq. 9 / A3), which needs the physics operator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
from torch import nn

from pdckd.errors import DataError, TrainingError

__all__ = [
    "data_loss", "kd_loss", "gram", "gram_alignment_loss", "fisher_gram_loss", "subspace_projector",
    "subspace_loss", "subspace_floor", "FitNetsRegressor", "fitnets_loss", "LossWeights", "total_loss",
    "check_finite", "TERM_WEIGHT",
]


def _same_shape(a: torch.Tensor, b: torch.Tensor, what: str) -> None:
    if a.shape != b.shape:
        raise DataError(f"{what}: shapes differ, {tuple(a.shape)} vs {tuple(b.shape)}")


def _torque_mse(a: torch.Tensor, b: torch.Tensor, what: str) -> torch.Tensor:
    """(1/BT) Σ_i Σ_t ‖a(i,t) − b(i,t)‖²₂: squared L2 over joints, mean over batch and time."""
    _same_shape(a, b, what)
    if a.ndim != 3:
        raise DataError(f"{what}: expected torques (B, T, J), got shape {tuple(a.shape)}")
    return (a - b).pow(2).sum(-1).mean()


# --------------------------------------------------------------------------- output-level terms
def data_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Supervised term, paper eq. 11: L_data = (1/BT) Σ_i Σ_t ‖τ_GT(i,t) − τ_S(i,t)‖²₂.

    ``pred``, ``target``: (B, T, J). The squared norm sums over the J joints; the 1/BT normalisation
    makes the gradient scale independent of batch size and sequence length (§3.5).
    """
    return _torque_mse(pred, target, "data_loss(pred, target)")


def kd_loss(pred_s: torch.Tensor, pred_t: torch.Tensor) -> torch.Tensor:
    """Output-response distillation, paper eq. 12: L_KD = (1/BT) Σ_i Σ_t ‖τ_T(i,t) − τ_S(i,t)‖²₂.

    ``pred_t`` is the frozen teacher's prediction and is detached.
    """
    return _torque_mse(pred_s, pred_t.detach(), "kd_loss(pred_s, pred_t)")


# --------------------------------------------------------------------------- anchor-space geometry
def gram(W: torch.Tensor) -> torch.Tensor:
    """Gram matrix in the anchor space, paper eq. 1: G = Φ(W) = W Wᵀ.

    ``W`` is a torch ``Linear.weight``, i.e. (out, in) = (D_anchor, hidden), so G is
    (D_anchor, D_anchor) for the teacher's W_T and the student's W_S alike, whatever their hidden
    sizes — this is what makes the heterogeneous weights comparable (§3.3.1).
    """
    if W.ndim != 2:
        raise DataError(f"gram: expected a 2-D weight (D_anchor, hidden), got shape {tuple(W.shape)}")
    return W @ W.T  # (D, D)


def _check_grams(G_S: torch.Tensor, G_T: torch.Tensor, what: str) -> None:
    _same_shape(G_S, G_T, what)
    if G_S.ndim != 2 or G_S.shape[0] != G_S.shape[1]:
        raise DataError(f"{what}: Gram matrices must be square (D, D), got {tuple(G_S.shape)}")


def gram_alignment_loss(G_S: torch.Tensor, G_T: torch.Tensor) -> torch.Tensor:
    """Parameter-manifold alignment, paper eq. 2: L_align = ‖G_S − G_T‖²_F.

    Not part of eq. 10 by itself; it is the un-weighted form of :func:`fisher_gram_loss`
    (identical to it when every F_kk = 1).
    """
    _check_grams(G_S, G_T, "gram_alignment_loss(G_S, G_T)")
    return (G_S - G_T.detach()).pow(2).sum()


def fisher_gram_loss(G_S: torch.Tensor, G_T: torch.Tensor, fisher_diag: torch.Tensor) -> torch.Tensor:
    """Fisher-weighted Gram alignment, paper eq. 4: L_Fisher = Σ_k F_kk ‖G_S[k] − G_T[k]‖²₂.

    G[k] is row k of the Gram matrix (the correlations of anchor direction k with all others) and
    F_kk the teacher's Fisher sensitivity of anchor dimension k (eq. 3, :mod:`pdckd.core.fisher`,
    normalised there to mean 1 so that β keeps the meaning it has for the un-weighted eq. 2).
    """
    _check_grams(G_S, G_T, "fisher_gram_loss(G_S, G_T, F)")
    if fisher_diag.shape != (G_S.shape[0],):
        raise DataError(f"fisher_gram_loss: fisher_diag must be ({G_S.shape[0]},), got {tuple(fisher_diag.shape)}")
    row_err = (G_S - G_T.detach()).pow(2).sum(dim=1)  # (D,)
    return (fisher_diag.detach().to(row_err.dtype) * row_err).sum()


def subspace_projector(G_T: torch.Tensor, k: int) -> torch.Tensor:
    """Orthogonal projector onto the teacher's top-k principal subspace, paper eq. 5: P_T = U_k U_kᵀ.

    U_k are the first k left singular vectors of G_T (for the symmetric PSD G_T, SVD and
    eigendecomposition coincide). Computed in float64 for accuracy and returned in G_T's dtype.
    """
    if G_T.ndim != 2 or G_T.shape[0] != G_T.shape[1]:
        raise DataError(f"subspace_projector: G_T must be square (D, D), got {tuple(G_T.shape)}")
    D = G_T.shape[0]
    if not (isinstance(k, int) and 1 <= k <= D):
        raise ValueError(f"subspace_projector: k must be an int in [1, {D}], got {k!r}")
    if not torch.isfinite(G_T).all():
        raise DataError("subspace_projector: G_T contains NaN/inf")
    U, _, _ = torch.linalg.svd(G_T.detach().double())  # singular values sorted descending
    Uk = U[:, :k]  # (D, k)
    return (Uk @ Uk.T).to(G_T.dtype)  # (D, D)


def subspace_loss(G_S: torch.Tensor, G_T: torch.Tensor, P_T: torch.Tensor) -> torch.Tensor:
    """Principal-subspace alignment, paper eq. 6, literally: L_subspace = ‖P_T G_S P_T − G_T‖²_F.

    Relation to the "projected" form ‖P_T (G_S − G_T) P_T‖²_F. For ANY orthogonal projector P
    (P = Pᵀ = P²), with A = P(G_S − G_T)P and E = P G_T P − G_T,

        ‖P G_S P − G_T‖² = ‖A + E‖² = ‖A‖² + ‖E‖² + 2⟨A, E⟩,   ⟨A, E⟩ = ⟨G_S − G_T, P E P⟩ = 0

    because P E P = P G_T P − P G_T P = 0. Hence the literal loss equals the projected loss plus the
    constant ‖G_T − P G_T P‖²_F (see :func:`subspace_floor`), which does not depend on G_S: both
    forms have the same gradient with respect to the student.

    * If G_T lies in the top-k subspace (rank G_T ≤ k, so P G_T P = G_T), the constant is 0 and the
      two forms are identical.
    * If it does not (k < rank G_T), the constant is the teacher's spectral tail Σ_{i>k} σ_i(G_T)²
      (for P built from G_T's own singular vectors): the literal loss can never go below it, so its
      logged value has a floor > 0 and only its decrease is meaningful. Note also that the loss
      constrains only P G_S P; the part of G_S outside the teacher's subspace is left to L_Fisher.
    """
    _check_grams(G_S, G_T, "subspace_loss(G_S, G_T, P_T)")
    _same_shape(G_S, P_T, "subspace_loss(G_S, P_T)")
    P = P_T.detach()
    return (P @ G_S @ P - G_T.detach()).pow(2).sum()


def subspace_floor(G_T: torch.Tensor, P_T: torch.Tensor) -> torch.Tensor:
    """The G_S-independent constant ‖G_T − P_T G_T P_T‖²_F by which eq. 6 exceeds the projected form."""
    _same_shape(G_T, P_T, "subspace_floor(G_T, P_T)")
    return (G_T - P_T @ G_T @ P_T).pow(2).sum()


# --------------------------------------------------------------------------- FitNets baseline
class FitNetsRegressor(nn.Module):
    """FitNets hint regressor (Romero et al. 2015; paper Table 6 baseline): a learnable linear map
    from the student's hidden features (B, T, H) to the teacher's anchor features (B, T, D)."""

    def __init__(self, student_dim: int, teacher_dim: int):
        super().__init__()
        self.student_dim, self.teacher_dim = int(student_dim), int(teacher_dim)
        self.linear = nn.Linear(self.student_dim, self.teacher_dim)

    def forward(self, h_s: torch.Tensor) -> torch.Tensor:
        if h_s.shape[-1] != self.student_dim:
            raise DataError(f"FitNetsRegressor: expected last dim {self.student_dim}, got {tuple(h_s.shape)}")
        return self.linear(h_s)  # (B, T, D)


def fitnets_loss(regressor: FitNetsRegressor, h_s: torch.Tensor, z_t: torch.Tensor) -> torch.Tensor:
    """FitNets hint loss: L_hint = mean over (B, T, D) of (r(h_S) − z_T)², i.e. the element-wise MSE.

    The element mean (not a sum over D) keeps the term's scale independent of the anchor width.
    ``z_t`` (teacher anchor features) is detached; gradients reach the student and the regressor.
    """
    pred = regressor(h_s)
    _same_shape(pred, z_t, "fitnets_loss(regressor(h_s), z_t)")
    return (pred - z_t.detach()).pow(2).mean()


# --------------------------------------------------------------------------- total objective
@dataclass(frozen=True)
class LossWeights:
    """Weights of eq. 10 (paper App. C.2) plus the two terms outside eq. 10.

    ``align`` weighs eq. 2 when used on its own; with F normalised to mean 1, eq. 2 is eq. 4 with
    uniform weights, so β is its natural weight. ``hint`` weighs the FitNets baseline's hint loss;
    the paper gives no value, 1.0 is FitNets' own stage-1 choice of an un-weighted hint.
    """

    alpha: float = 1.0  # L_KD
    beta: float = 0.01  # L_Fisher
    delta: float = 0.005  # L_subspace
    gamma: float = 0.1  # L_phy
    align: float = 0.01  # L_align (eq. 2), not in eq. 10
    hint: float = 1.0  # FitNets hint (baseline), not in eq. 10

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"LossWeights.{f.name} must be a finite number >= 0, got {v!r}")


#: term name (the key used in the dict given to :func:`total_loss`) -> LossWeights field (None: 1)
TERM_WEIGHT: dict[str, str | None] = {
    "data": None, "kd": "alpha", "fisher": "beta", "subspace": "delta", "phy": "gamma",
    "align": "align", "hint": "hint",
}


def check_finite(terms: dict[str, torch.Tensor]) -> None:
    """Raise :class:`TrainingError` naming the first term (in dict order) that is NaN or ±inf."""
    for name, v in terms.items():
        if not bool(torch.isfinite(v.detach()).all()):
            raise TrainingError(f"loss term {name!r} is not finite ({v.detach().flatten()[:4].tolist()}); "
                                "stopping instead of training on it")


def total_loss(terms: dict[str, torch.Tensor], weights: LossWeights = LossWeights(), *,
               check: bool = True) -> torch.Tensor:
    """Paper eq. 10: L_total = L_data + α·L_KD + β·L_Fisher + δ·L_subspace + γ·L_phy (+ extras).

    ``terms`` maps names of :data:`TERM_WEIGHT` to scalar tensors; absent terms are simply not part
    of the objective (e.g. variant M0 passes only ``data``). ``data`` is required, an unknown name is
    an error (a typo must not silently drop a term), and with ``check`` a non-finite term raises
    :class:`TrainingError` naming it.
    """
    unknown = [k for k in terms if k not in TERM_WEIGHT]
    if unknown:
        raise KeyError(f"unknown loss term(s) {unknown}; expected names from {list(TERM_WEIGHT)}")
    if "data" not in terms:
        raise KeyError("total_loss needs the 'data' term (eq. 11)")
    for k, v in terms.items():
        if v.ndim != 0:
            raise DataError(f"loss term {k!r} must be a scalar tensor, got shape {tuple(v.shape)}")
    if check:
        check_finite(terms)
    total = terms["data"]
    for k, v in terms.items():
        if k != "data":
            total = total + getattr(weights, TERM_WEIGHT[k]) * v
    return total
