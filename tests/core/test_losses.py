"""Loss terms of PDC-KD against plain numpy evaluations of the paper's formulas (§3.3–3.5)."""

import dataclasses

import numpy as np
import pytest
import torch

from pdckd.core import losses as L
from pdckd.errors import DataError, TrainingError
from pdckd.core.student import Student, StudentConfig

# float64 throughout unless stated: torch and numpy evaluate the same sums in a different order,
# so agreement is to ~1e-12 relative; rtol 1e-10 / atol 1e-10 leaves margin but catches any
# formula error (a wrong sum/mean or a missing term changes results at the 1e-2..1e0 level).
RTOL, ATOL = 1e-10, 1e-10


def rng(seed=0):
    return np.random.default_rng(seed)


def t64(a):
    return torch.tensor(a, dtype=torch.float64)


def test_data_and_kd_loss_match_eq_11_12():
    r = rng()
    a, b = r.normal(size=(4, 7, 3)), r.normal(size=(4, 7, 3))
    want = np.mean(np.sum((a - b) ** 2, axis=-1))  # (1/BT) Σ_i Σ_t ‖·‖²₂, sum over joints
    np.testing.assert_allclose(float(L.data_loss(t64(a), t64(b))), want, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(float(L.kd_loss(t64(a), t64(b))), want, rtol=RTOL, atol=ATOL)


def test_kd_loss_does_not_backprop_into_the_teacher():
    s = torch.randn(2, 5, 3, requires_grad=True)
    t = torch.randn(2, 5, 3, requires_grad=True)
    L.kd_loss(s, t).backward()
    assert s.grad is not None and s.grad.abs().sum() > 0
    assert t.grad is None


def test_torque_losses_reject_bad_shapes():
    with pytest.raises(DataError, match="shapes differ"):
        L.data_loss(torch.zeros(2, 5, 3), torch.zeros(2, 5, 2))
    with pytest.raises(DataError, match=r"\(B, T, J\)"):
        L.data_loss(torch.zeros(5, 3), torch.zeros(5, 3))


@pytest.mark.parametrize("hidden", [16, 40])
def test_gram_of_linear_weights_is_anchor_by_anchor(hidden):
    lin = torch.nn.Linear(hidden, 256).double()
    G = L.gram(lin.weight)
    W = lin.weight.detach().numpy()
    assert G.shape == (256, 256)
    np.testing.assert_allclose(G.detach().numpy(), W @ W.T, rtol=RTOL, atol=ATOL)


def _grams(D=12, hs=5, ht=9, seed=0):
    r = rng(seed)
    WS, WT = r.normal(size=(D, hs)), r.normal(size=(D, ht))
    return WS @ WS.T, WT @ WT.T


def test_gram_alignment_matches_eq_2():
    GS, GT = _grams()
    want = np.linalg.norm(GS - GT, "fro") ** 2
    np.testing.assert_allclose(float(L.gram_alignment_loss(t64(GS), t64(GT))), want, rtol=RTOL, atol=ATOL)


def test_fisher_gram_loss_matches_eq_4_row_by_row():
    GS, GT = _grams()
    F = rng(1).uniform(0.1, 3.0, size=GS.shape[0])
    want = sum(F[k] * np.sum((GS[k] - GT[k]) ** 2) for k in range(GS.shape[0]))
    np.testing.assert_allclose(float(L.fisher_gram_loss(t64(GS), t64(GT), t64(F))), want, rtol=RTOL, atol=ATOL)
    # with F ≡ 1 it is eq. 2
    np.testing.assert_allclose(float(L.fisher_gram_loss(t64(GS), t64(GT), torch.ones(12, dtype=torch.float64))),
                               np.linalg.norm(GS - GT, "fro") ** 2, rtol=RTOL, atol=ATOL)
    with pytest.raises(DataError, match="fisher_diag"):
        L.fisher_gram_loss(t64(GS), t64(GT), torch.ones(5))


def _numpy_projector(GT, k):
    lam, U = np.linalg.eigh(GT)  # ascending
    Uk = U[:, np.argsort(lam)[::-1][:k]]
    return Uk @ Uk.T


@pytest.mark.parametrize("k", [1, 4, 9])
def test_subspace_projector_matches_numpy_eigenvectors(k):
    _, GT = _grams()
    P = L.subspace_projector(t64(GT), k).numpy()
    np.testing.assert_allclose(P, _numpy_projector(GT, k), rtol=1e-8, atol=1e-9)  # eigvecs: ~1e-12 here
    np.testing.assert_allclose(P @ P, P, rtol=0, atol=1e-10)
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-12)
    assert abs(np.trace(P) - k) < 1e-9


def test_subspace_projector_rejects_bad_k():
    _, GT = _grams()
    for k in (0, 13, 2.5):
        with pytest.raises(ValueError, match="k must be"):
            L.subspace_projector(t64(GT), k)


def test_subspace_loss_matches_eq_6_literally():
    GS, GT = _grams()
    P = _numpy_projector(GT, 4)
    want = np.linalg.norm(P @ GS @ P - GT, "fro") ** 2
    got = L.subspace_loss(t64(GS), t64(GT), t64(P))
    np.testing.assert_allclose(float(got), want, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("teacher_rank,k", [(9, 4), (9, 9), (3, 5)])
def test_subspace_identity_literal_minus_projected_is_constant_in_GS(teacher_rank, k):
    """‖P G_S P − G_T‖² − ‖P (G_S − G_T) P‖² = ‖G_T − P G_T P‖² = Σ_{i>k} λ_i(G_T)², for every G_S."""
    _, GT = _grams(ht=teacher_rank)
    P = L.subspace_projector(t64(GT), k)
    lam = np.sort(np.linalg.eigvalsh(GT))[::-1]
    tail = float(np.sum(lam[k:] ** 2))
    diffs = []
    for seed in range(5):
        GS = t64(_grams(seed=10 + seed, hs=2 + seed)[0])
        literal = L.subspace_loss(GS, t64(GT), P)
        projected = ((P @ (GS - t64(GT)) @ P) ** 2).sum()
        diffs.append(float(literal - projected))
    # the constant is 0 iff G_T lies in the top-k subspace (rank ≤ k); else the spectral tail
    scale = float(np.sum(lam ** 2))
    np.testing.assert_allclose(diffs, tail, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(float(L.subspace_floor(t64(GT), P)), tail, rtol=1e-9, atol=1e-9 * scale)
    if teacher_rank <= k:
        assert tail < 1e-9 * scale
    else:
        assert tail > 1e-3 * scale  # a real floor: the logged loss can never reach 0


def test_subspace_literal_and_projected_have_the_same_gradient():
    _, GT = _grams()
    P = L.subspace_projector(t64(GT), 3)
    GS = t64(_grams(seed=4)[0]).requires_grad_(True)
    (g1,) = torch.autograd.grad(L.subspace_loss(GS, t64(GT), P), GS)
    (g2,) = torch.autograd.grad(((P @ (GS - t64(GT)) @ P) ** 2).sum(), GS)
    np.testing.assert_allclose(g1.numpy(), g2.numpy(), rtol=1e-9, atol=1e-9 * float(g2.abs().max()))


def test_fitnets_regressor_and_hint_loss():
    torch.manual_seed(0)
    reg = L.FitNetsRegressor(6, 10).double()
    h = torch.randn(3, 4, 6, dtype=torch.float64, requires_grad=True)
    z = torch.randn(3, 4, 10, dtype=torch.float64, requires_grad=True)
    loss = L.fitnets_loss(reg, h, z)
    Wr, br = reg.linear.weight.detach().numpy(), reg.linear.bias.detach().numpy()
    want = np.mean((h.detach().numpy() @ Wr.T + br - z.detach().numpy()) ** 2)
    np.testing.assert_allclose(float(loss.detach()), want, rtol=RTOL, atol=ATOL)
    loss.backward()
    assert h.grad.abs().sum() > 0 and reg.linear.weight.grad.abs().sum() > 0 and z.grad is None
    with pytest.raises(DataError, match="last dim 6"):
        reg(torch.zeros(2, 3, 5, dtype=torch.float64))


def test_loss_weights_defaults_are_the_papers_and_frozen():
    w = L.LossWeights()
    assert (w.alpha, w.beta, w.delta, w.gamma) == (1.0, 0.01, 0.005, 0.1)  # App. C.2
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.alpha = 2.0
    with pytest.raises(ValueError, match="gamma"):
        L.LossWeights(gamma=-1.0)
    with pytest.raises(ValueError, match="beta"):
        L.LossWeights(beta=float("nan"))


def test_total_loss_is_eq_10():
    terms = {k: torch.tensor(v, dtype=torch.float64) for k, v in
             dict(data=1.5, kd=2.0, fisher=30.0, subspace=40.0, phy=5.0).items()}
    w = L.LossWeights(alpha=0.5, beta=0.2, delta=0.1, gamma=3.0)
    want = 1.5 + 0.5 * 2.0 + 0.2 * 30.0 + 0.1 * 40.0 + 3.0 * 5.0
    np.testing.assert_allclose(float(L.total_loss(terms, w)), want, rtol=RTOL, atol=ATOL)
    assert float(L.total_loss({"data": terms["data"]})) == 1.5  # M0: labels only
    hint = {"data": terms["data"], "hint": torch.tensor(2.0, dtype=torch.float64)}
    np.testing.assert_allclose(float(L.total_loss(hint, L.LossWeights(hint=0.25))), 2.0, rtol=RTOL, atol=ATOL)


def test_total_loss_refuses_unknown_or_missing_terms():
    with pytest.raises(KeyError, match="physics"):
        L.total_loss({"data": torch.tensor(1.0), "physics": torch.tensor(1.0)})
    with pytest.raises(KeyError, match="data"):
        L.total_loss({"kd": torch.tensor(1.0)})
    with pytest.raises(DataError, match="scalar"):
        L.total_loss({"data": torch.ones(3)})


def test_check_finite_names_the_first_non_finite_term():
    terms = {"data": torch.tensor(1.0), "fisher": torch.tensor(float("inf")), "phy": torch.tensor(float("nan"))}
    with pytest.raises(TrainingError, match="'fisher'"):
        L.check_finite(terms)
    with pytest.raises(TrainingError, match="'fisher'"):
        L.total_loss(terms)
    L.check_finite({"data": torch.tensor(0.0)})  # finite: no error


def test_all_structural_terms_reach_the_student_adapter():
    torch.manual_seed(0)
    s = Student(StudentConfig(hidden=8, anchor_dim=16))
    WT = torch.randn(16, 20) * 0.1
    GT = L.gram(WT)
    P = L.subspace_projector(GT, 4)
    GS = L.gram(s.adapter.weight)
    terms = {"data": L.data_loss(s(torch.randn(2, 101, 24)), torch.randn(2, 101, 3)),
             "fisher": L.fisher_gram_loss(GS, GT, torch.ones(16)), "subspace": L.subspace_loss(GS, GT, P)}
    L.total_loss(terms).backward()
    assert s.adapter.weight.grad.abs().sum() > 0 and s.gru.weight_ih_l0.grad.abs().sum() > 0
