"""Teacher Fisher diagonal (eq. 3) against brute-force per-sample autograd on a tiny stand-in teacher."""

import logging

import numpy as np
import pytest
import torch
from torch import nn

from pdckd.core import losses as L
from pdckd.errors import DataError, TrainingError
from pdckd.core.fisher import energy_rank, teacher_fisher_diag, teacher_geometry


class TinyTeacher(nn.Module):
    """Same interface as pdckd.core.teacher.Teacher: .proj (W_T) and forward_all -> {feat, z, y}.

    The head mixes time steps (a temporal conv), so ∂ℓ_i/∂z_{i,t} is not a per-time-step quantity,
    and dropout/batch-norm make eval mode matter.
    """

    def __init__(self, d_model=6, anchor=10, joints=3):
        super().__init__()
        self.enc = nn.Sequential(nn.Linear(24, d_model), nn.Tanh(), nn.Dropout(0.5))
        self.norm = nn.BatchNorm1d(d_model)
        self.proj = nn.Linear(d_model, anchor)
        self.mix = nn.Conv1d(anchor, anchor, 3, padding=1)
        self.head = nn.Linear(anchor, joints)

    def features(self, x):
        f = self.enc(x)  # (B, T, d)
        return self.norm(f.transpose(1, 2)).transpose(1, 2)

    def from_z(self, z):
        return self.head(torch.tanh(self.mix(z.transpose(1, 2)).transpose(1, 2)))

    def forward_all(self, x):
        feat = self.features(x)
        z = self.proj(feat)
        return {"feat": feat, "z": z, "y": self.from_z(z)}

    def forward(self, x):
        return self.forward_all(x)["y"]


def data(n=7, t=13, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, t, 24, generator=g), torch.randn(n, t, 3, generator=g)


def teacher(seed=0):
    torch.manual_seed(seed)
    m = TinyTeacher()
    with torch.no_grad():  # non-trivial running statistics, so eval vs train mode differ
        m.norm.running_mean.uniform_(-0.5, 0.5)
        m.norm.running_var.uniform_(0.5, 2.0)
    return m


def brute_force_fisher(model, x, y):
    """One sample at a time: F_kk = mean_{i,t} (∂ℓ_i/∂z_{i,t,k})², ℓ_i = Σ_t ‖y_i − τ_i‖², then mean 1."""
    model.eval()
    sq, count = torch.zeros(model.proj.out_features, dtype=torch.float64), 0
    for i in range(len(x)):
        with torch.no_grad():
            feat = model.features(x[i:i + 1])
        z = model.proj(feat).detach().requires_grad_(True)
        loss = ((model.from_z(z) - y[i:i + 1]) ** 2).sum()
        (g,) = torch.autograd.grad(loss, z)
        sq += g.double().pow(2).sum((0, 1))
        count += g.shape[1]
    F = sq / count
    return (F / F.mean()).float()


def test_fisher_matches_brute_force_per_sample_autograd():
    m, (x, y) = teacher(), data()
    got = teacher_fisher_diag(m, x, y, batch_size=3)
    want = brute_force_fisher(m, x, y)
    # same float32 graph, batched vs one-by-one: differences are float32 rounding (~1e-7 relative)
    np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-5, atol=1e-6)
    assert got.shape == (10,) and got.dtype == torch.float32
    np.testing.assert_allclose(float(got.mean()), 1.0, rtol=1e-6, atol=0)  # normalised to mean 1


def test_fisher_of_a_linear_head_is_analytic():
    """With y = W_h z + b: ∂ℓ/∂z_t = 2 W_hᵀ (y_t − τ_t), so F is computable in closed form in numpy."""
    torch.manual_seed(1)

    class Linear(TinyTeacher):
        def from_z(self, z):
            return self.head(z)

    m, (x, y) = Linear(), data(seed=2)
    m.eval()
    with torch.no_grad():
        pred = m(x).double().numpy()
    Wh = m.head.weight.detach().double().numpy()  # (J, D)
    g = 2 * (pred - y.double().numpy()) @ Wh  # (N, T, D)
    F = (g ** 2).mean((0, 1))
    np.testing.assert_allclose(teacher_fisher_diag(m, x, y).numpy(), F / F.mean(), rtol=1e-5, atol=1e-6)


def test_fisher_does_not_depend_on_batch_size():
    m, (x, y) = teacher(), data(n=9)
    ref = teacher_fisher_diag(m, x, y, batch_size=9)
    for bs in (1, 4, 64):
        np.testing.assert_allclose(teacher_fisher_diag(m, x, y, batch_size=bs).numpy(), ref.numpy(),
                                   rtol=1e-5, atol=1e-6)  # float32 batching order only


def test_teacher_stays_frozen_and_its_state_is_restored():
    m, (x, y) = teacher(), data()
    m.train()
    m.proj.weight.requires_grad_(True)
    m.head.bias.requires_grad_(False)
    flags = {n: p.requires_grad for n, p in m.named_parameters()}
    teacher_fisher_diag(m, x, y)
    assert all(p.grad is None for p in m.parameters()), "no parameter gradient may be built"
    assert {n: p.requires_grad for n, p in m.named_parameters()} == flags
    assert m.training and not m.proj._forward_hooks  # mode restored, hook removed


def test_fisher_accepts_numpy_and_is_timed(caplog):
    m, (x, y) = teacher(), data()
    with caplog.at_level(logging.INFO, logger="pdckd.core.fisher"):
        got = teacher_fisher_diag(m, x.numpy(), y.numpy())
    np.testing.assert_allclose(got.numpy(), teacher_fisher_diag(m, x, y).numpy(), rtol=0, atol=0)
    assert any("Fisher" in r.message and " s" in r.message for r in caplog.records)


def test_fisher_input_errors():
    m, (x, y) = teacher(), data()
    with pytest.raises(DataError, match="share N and T"):
        teacher_fisher_diag(m, x, y[:, :5])
    bad = x.clone()
    bad[0, 0, 0] = float("nan")
    with pytest.raises(DataError, match="NaN"):
        teacher_fisher_diag(m, bad, y)
    with pytest.raises(TypeError, match="proj"):
        teacher_fisher_diag(nn.Linear(24, 3), x, y)


def test_a_teacher_that_ignores_its_anchor_has_no_fisher_to_normalise():
    m, (x, y) = teacher(), data()
    with torch.no_grad():
        m.head.weight.zero_()  # y no longer depends on z: ∂ℓ/∂z ≡ 0 exactly
    with pytest.raises(TrainingError, match="mean 0"):
        teacher_fisher_diag(m, x, y)


def test_teacher_geometry_and_energy_rank():
    m, (x, y) = teacher(), data()
    geo = teacher_geometry(m, x, y, k=3)
    W = m.proj.weight.detach().numpy()
    np.testing.assert_allclose(geo.G_T.numpy(), W @ W.T, rtol=1e-5, atol=1e-6)  # float32 product
    np.testing.assert_allclose((geo.P_T @ geo.P_T).numpy(), geo.P_T.numpy(), rtol=0, atol=1e-5)
    lam = np.sort(np.linalg.eigvalsh((W @ W.T).astype(np.float64)))[::-1]
    np.testing.assert_allclose(geo.energy, lam[:3].sum() / lam.sum(), rtol=1e-4, atol=0)
    assert geo.fisher_seconds > 0 and geo.svd_seconds >= 0 and geo.k == 3
    # known spectrum 4, 3, 2, 1 (trace 10): 70 % needs 2 directions, 71 % needs 3
    G = torch.diag(torch.tensor([1.0, 4.0, 2.0, 3.0]))
    assert energy_rank(G, 0.7) == 2 and energy_rank(G, 0.71) == 3 and energy_rank(G, 1.0) == 4
    assert L.subspace_projector(G, energy_rank(G, 0.7)).trace().round() == 2
