"""The torch CWT against PyWavelets and against the closed-form response to a sinusoid."""

from dataclasses import replace

import numpy as np
import pytest
import pywt
import torch

from pdckd.core.cwt import CWT, CWTConfig, fft_flops, matmul_flops
from pdckd.errors import DataError

T = 101
# Scales 4, 20, 100 samples (f = 25, 5, 1 cycles^-1 at fs = 100): 8a is an integer for each.
# PyWavelets samples its integrated wavelet on a grid that starts at the support bound -8, so for
# other scales its wavelet centre falls between samples (a sub-sample shift of frac(8a), up to one
# sample): that is a property of pywt's discretisation, not of the transform, and is avoided here.
PYWT_CFG = dict(n_scales=3, f_min=1.0, f_max=25.0, norm="l2", output="complex")
NP_MODE = {"reflect": "reflect", "symmetric": "symmetric", "periodic": "wrap"}


def _signals(seed=0, n=3):
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 100.0
    smooth = np.stack([np.sin(2 * np.pi * 2 * t + 0.3), np.cos(2 * np.pi * 7 * t) * t, 0.5 + t ** 2], 1)
    return np.concatenate([rng.standard_normal((T, n)), smooth], 1)  # (T, n+3): noise and smooth


def _pywt(sig, cfg, padding, precision):
    """pywt.cwt of each column; non-zero paddings by explicit np.pad beyond the kernel support."""
    pad = 0 if padding == "zero" else int(8 * cfg.scales().max()) + T  # pywt support is [-8a, 8a]
    data = sig.T if pad == 0 else np.pad(sig.T, ((0, 0), (pad, pad)), mode=NP_MODE[padding])
    ref, _ = pywt.cwt(data, cfg.scales(), cfg.wavelet_name, precision=precision)  # (S, n, T+2pad)
    return ref[:, :, pad:pad + T].transpose(1, 0, 2)  # (n, S, T)


@pytest.mark.parametrize("padding", ["zero", "reflect", "symmetric", "periodic"])
def test_matches_pywavelets(padding):
    cfg = CWTConfig(padding=padding, **PYWT_CFG)
    sig = _signals()
    ref = _pywt(sig, cfg, padding, precision=20)
    for method in ("matmul", "fft"):
        ours = CWT(replace(cfg, method=method)).transform(torch.tensor(sig[None]))[0].numpy()  # (C, S, T)
        _assert_close_to_pywt(ours, ref, cfg, f"padding {padding}, method {method}")


def _assert_close_to_pywt(ours, ref, cfg, what):
    # Tolerance = pywt's own discretisation error, not ours: pywt floors its sample positions onto a
    # grid of step d = 16 / 2^precision, so each integrated-wavelet tap is off by ~a*d relative;
    # measured ~4 a d, allowed 8 a d (a=100: 1.2e-2, a=4: 4.9e-4) of the scale's peak |W|. rtol=0
    # since the error is additive per tap. test_pywt_error_is_pywt_discretisation shows that this
    # residual shrinks as pywt's precision grows, i.e. pywt converges to our result.
    d = 16.0 / 2 ** 20
    for s, a in enumerate(cfg.scales()):
        peak = np.abs(ref[:, s]).max()
        np.testing.assert_allclose(ours[:, s], ref[:, s], rtol=0, atol=8 * a * d * peak,
                                   err_msg=f"scale {a}, {what}")


def test_pywt_error_is_pywt_discretisation():
    cfg = CWTConfig(padding="zero", **PYWT_CFG)
    sig = _signals(seed=1)
    ours = CWT(cfg).transform(torch.tensor(sig[None]))[0].numpy()
    err = {p: np.abs(ours - _pywt(sig, cfg, "zero", p)).max(axis=(0, 2)) for p in (16, 20)}
    # First-order convergence of pywt's grid error: 16x finer grid -> ~16x smaller; require >= 6x
    # at every scale (measured 9-16x), so the remaining gap cannot be an error of ours.
    assert np.all(err[20] * 6 < err[16]), (err[16], err[20])


@pytest.mark.parametrize("norm", ["l1", "l2"])
def test_sinusoid_closed_form_at_log_spaced_scales(norm):
    """Periodic mode, cos with k0 whole periods in T: W[n] = sum over e^{+-i w n} of conj(H(+-nu))
    with H(nu) = sqrt(a) sum_j psi^(a(nu+j)) Box(nu+j) (Poisson summation of the cell-averaged
    taps), psi^(xi) = exp(-pi^2 B (xi-C)^2), Box(nu) = (e^{2 pi i nu} - 1)/(2 pi i nu)."""
    cfg = CWTConfig(n_scales=9, f_min=1.3, f_max=31.0, padding="periodic", norm=norm, output="complex",
                    bandwidth=1.2, center=1.1)
    k0 = np.array([3, 11, 26])
    n = np.arange(T)
    x = np.cos(2 * np.pi * k0[None, :] * n[:, None] / T)  # (T, 3)
    ours = CWT(cfg).transform(torch.tensor(x[None]))[0].numpy()  # (3, S, T)

    def H(nu, a):
        tot = 0
        for j in range(-3, 4):
            v = nu + j
            box = (np.exp(2j * np.pi * v) - 1) / (2j * np.pi * v)
            tot = tot + np.exp(-np.pi ** 2 * cfg.bandwidth * (a * v - cfg.center) ** 2) * box
        return np.sqrt(a) * tot * (1 / np.sqrt(a) if norm == "l1" else 1)

    for c, k in enumerate(k0):
        nu = k / T
        for s, a in enumerate(cfg.scales()):
            exact = 0.5 * (np.exp(2j * np.pi * nu * n) * np.conj(H(nu, a)) + np.exp(-2j * np.pi * nu * n) * np.conj(H(-nu, a)))
            # float64 throughout; the only approximations are the 16-point Gauss-Legendre cell
            # integrals (~1e-13) and the kernel cut at envelope 1e-12: atol 1e-9, rtol 0.
            np.testing.assert_allclose(ours[c, s], exact, rtol=0, atol=1e-9, err_msg=f"k0={k} a={a}")


@pytest.mark.parametrize("padding", ["zero", "reflect", "symmetric", "periodic"])
def test_matmul_operator_equals_fft_path(padding):
    x = torch.tensor(np.stack([_signals(s) for s in range(2)]))  # (2, T, 6) float64
    cfg = CWTConfig(n_scales=11, padding=padding, output="complex")
    a = CWT(replace(cfg, method="matmul")).transform(x)
    b = CWT(replace(cfg, method="fft")).transform(x)
    # same linear map, float64 both ways: rounding only (~1e-15 of |W| ~ 1)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-12)
    t5 = CWT(replace(cfg, method="matmul")).transform(x[:, :57])  # another length: its own operator
    torch.testing.assert_close(t5, CWT(replace(cfg, method="fft")).transform(x[:, :57]), rtol=0, atol=1e-12)


def test_magnitude_outputs_batching_float32_and_layout():
    cfg = CWTConfig(n_scales=7, output="complex")
    x64 = torch.tensor(np.stack([_signals(s) for s in range(4)]))  # (4, T, 6)
    w = CWT(cfg).transform(x64)
    assert w.shape == (4, 6, 7, T) and w.dtype == torch.complex128
    single = CWT(cfg).transform(x64[2:3])
    torch.testing.assert_close(single[0], w[2], rtol=0, atol=1e-12)  # batched == one by one
    w32 = CWT(cfg).transform(x64.float())
    # float32 FFTs of O(1) data: ~1e-6 relative; rtol 1e-4/atol 1e-5 leaves margin, not more.
    torch.testing.assert_close(w32, w.to(torch.complex64), rtol=1e-4, atol=1e-5)
    mag = CWT(CWTConfig(n_scales=7, output="magnitude"))(x64)
    logm = CWT(CWTConfig(n_scales=7, output="log_magnitude"))(x64)
    eps = cfg.eps
    # exact formulas of the documented outputs (float64: tolerances are rounding only)
    torch.testing.assert_close(mag, (w.abs() ** 2 + eps ** 2).sqrt(), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(logm, mag.log(), rtol=1e-12, atol=1e-12)
    # the frequency axis runs high -> low, as pywt's ascending scales
    f = cfg.frequencies()
    assert f[0] == pytest.approx(cfg.f_max) and f[-1] == pytest.approx(cfg.f_min) and np.all(np.diff(f) < 0)


def test_l1_norm_is_flat_across_scales():
    """Under l1 a unit cosine at each analysed frequency gives |W| = |Box(nu)|/2 at every scale:
    no sqrt(a) growth (the point of l1 for a CNN input). fs = 101 makes each f whole periods in
    T, so periodic mode is exact; the mirror-frequency term is ~exp(-59), negligible."""
    cfg = CWTConfig(n_scales=5, f_min=2.0, f_max=32.0, fs=101.0, padding="periodic", norm="l1",
                    output="magnitude", eps=1e-9)
    n = np.arange(T)
    for s, f in enumerate(cfg.frequencies()):
        x = np.cos(2 * np.pi * f * n / cfg.fs)[None, :, None]
        mag = CWT(cfg)(torch.tensor(x))[0, 0, s].numpy()
        nu = f / cfg.fs
        box = abs((np.exp(2j * np.pi * nu) - 1) / (2j * np.pi * nu))
        # float64 rounding and quadrature only: rtol 1e-6, atol 0.
        np.testing.assert_allclose(mag, 0.5 * box, rtol=1e-6, atol=0, err_msg=f"f={f}")


@pytest.mark.parametrize("method", ["matmul", "fft"])
def test_differentiable(method):
    cfg = CWTConfig(n_scales=3, f_min=2.0, f_max=10.0, output="log_magnitude", method=method)
    x = torch.randn(2, 16, 2, dtype=torch.float64, requires_grad=True, generator=torch.Generator().manual_seed(0))
    # finite differences in float64 against autograd: gradcheck's usual tolerances
    assert torch.autograd.gradcheck(CWT(cfg), (x,), eps=1e-6, atol=1e-5, rtol=1e-4)


def test_bad_config_and_input():
    with pytest.raises(ValueError, match="Nyquist"):
        CWTConfig(f_max=50.0)
    with pytest.raises(ValueError, match="padding"):
        CWTConfig(padding="mirror")
    with pytest.raises(ValueError, match="method"):
        CWTConfig(method="direct")
    with pytest.raises(ValueError, match="f_min"):
        CWTConfig(f_min=0.0)
    m = CWT()
    with pytest.raises(DataError, match=r"\(B, T, C\)"):
        m(torch.zeros(101, 24))
    with pytest.raises(DataError, match="float"):
        m(torch.zeros(1, 101, 24, dtype=torch.int64))


def test_fft_flops_formula():
    # periodic, T = 8 -> L = 8: FFT 5*8*3 = 120; per scale 6*8 multiply + 120 inverse FFT;
    # log-magnitude 5 per coefficient: 120 + 2*(48+120) + 2*8*5 = 536 per channel.
    cfg = CWTConfig(n_scales=2, padding="periodic")
    assert fft_flops(cfg, 8, 3) == 3 * 536
    assert matmul_flops(cfg, 8, 3) == 3 * 2 * 8 * (2 * 2 * 8)  # (3, 8) @ (8, 2*S*T)
