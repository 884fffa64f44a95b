"""Continuous wavelet transform with the complex Morlet wavelet, in torch (teacher front-end, §3.1).

Wavelet (PyWavelets ``cmorB-C``: B = bandwidth, C = centre frequency, in wavelet units)::

    psi(u) = (pi B)^-1/2 * exp(-u^2 / B) * exp(2 pi i C u)

Scale ``a`` (in samples) looks at the frequency ``f = C * fs / a``; the scales are log-spaced
between ``f_max`` and ``f_min``. For the gait cycle, time is the normalised cycle: 101 points
span one cycle in 100 intervals, so ``fs = 100`` samples per cycle and frequencies are in
*harmonics per gait cycle* (cycles⁻¹).

Coefficients (L2 normalisation, the PyWavelets definition)::

    W[a, n] = sum_m x[m] * conj(h_a[m - n]),   h_a[k] = sqrt(a) * integral_{k/a}^{(k+1)/a} psi(u) du

i.e. each tap is the wavelet averaged over one sample interval, which is the limit PyWavelets'
``pywt.cwt`` converges to as its ``precision`` grows (its integrated-wavelet method; the tap
convention places the wavelet centre half a sample before ``n``). The cell integrals are done
with 16-point Gauss–Legendre quadrature in float64 (exact to ~1e-12 for the allowed scales).
``norm="l1"`` divides by a further ``sqrt(a)``, so a sinusoid of amplitude A gives the same
peak magnitude (~A/2) at every scale — a flatter image for a CNN than L2's sqrt(a) growth.

Edges (``padding``): a 101-point cycle is short compared with the coarse scales (at 1 cycle⁻¹
the Gaussian envelope's std is ~87 samples), so what lies beyond the ends matters:

- ``"zero"``: the signal is zero outside [0, T) — exactly what ``pywt.cwt`` computes;
- ``"reflect"``: mirror about the end samples (x[-1] = x[1]), numpy's ``reflect``;
- ``"symmetric"``: mirror including the end samples (x[-1] = x[0]), numpy's ``symmetric``;
- ``"periodic"``: wrap around with period T (note a 101-point cycle repeats heel strike at
  both ends, so its true period is 100 samples; use ``reflect`` unless you mean it).

Every mode is implemented exactly, for any scale (extensions longer than the signal repeat the
mirroring as numpy.pad does): ``reflect``/``symmetric``/``periodic`` extensions are periodic
(period 2T-2 / 2T / T), so the linear correlation with the (finite, truncated where the Gaussian
envelope drops below 1e-12) kernel equals a circular correlation of one period with the kernel
folded onto that period; ``zero`` uses an FFT length >= 2T-1, which has no wrap-around for the
T outputs. So the transform is: one FFT per channel, a multiply by the precomputed per-scale
filter spectra, one inverse FFT per scale (``method="fft"``, cost ``fft_flops``).

For a fixed length T the whole transform is one linear map R^T -> C^(S x T). ``method="matmul"``
(the default) builds that map once, in float64, by running the FFT path on the T unit impulses,
and then applies it as a single real matmul (T, 2*S*T): the same numbers (to float rounding), and
on the 2-core CPU less CPU time than the FFTs, both at the default presets' scale counts and at the
paper's 115 (measured: docs/results/2026-12-17_docstring_measurements.md#pdckdcorecwt), because a
dense GEMM beats S short inverse FFTs plus the complex multiply. It costs 4*S*T^2 FLOPs per channel (a matmul: flop_counter sees it) and an
operator of 8*S*T^2 bytes (9.4 MB for S = 115, T = 101); for long signals use ``"fft"``.
Both are batched and differentiable (matmul and torch.fft have autograd).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
import torch
from torch import nn

from pdckd.errors import DataError

PADDINGS = ("zero", "reflect", "symmetric", "periodic")
OUTPUTS = ("magnitude", "log_magnitude", "complex")
METHODS = ("matmul", "fft")
NORMS = ("l1", "l2")
#: the kernel is cut where the Gaussian envelope exp(-u^2/B) falls below this
_ENVELOPE_CUTOFF = 1e-12
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)


@dataclass(frozen=True)
class CWTConfig:
    n_scales: int = 32  #: the paper preset uses 115
    f_min: float = 1.0  #: lowest frequency, cycles⁻¹ (harmonics of the gait cycle)
    f_max: float = 30.0  #: highest frequency, cycles⁻¹; must stay below Nyquist fs/2
    fs: float = 100.0  #: samples per cycle: 101 points span one cycle in 100 intervals
    bandwidth: float = 1.5  #: B of cmorB-C
    center: float = 1.0  #: C of cmorB-C
    padding: str = "reflect"
    norm: str = "l1"
    output: str = "log_magnitude"
    eps: float = 1e-3  #: magnitude = sqrt(|W|^2 + eps^2): smooth at 0, so gradients stay finite
    method: str = "matmul"  #: "matmul" (precomputed operator) or "fft"; same result

    def __post_init__(self) -> None:
        if not isinstance(self.n_scales, int) or self.n_scales < 1:
            raise ValueError(f"n_scales must be a positive int, got {self.n_scales!r}")
        if not (self.fs > 0 and self.bandwidth > 0 and self.center > 0 and self.eps > 0):
            raise ValueError("fs, bandwidth, center and eps must all be > 0")
        if not 0 < self.f_min <= self.f_max:
            raise ValueError(f"need 0 < f_min <= f_max, got f_min={self.f_min}, f_max={self.f_max}")
        if self.n_scales > 1 and self.f_min == self.f_max:
            raise ValueError("f_min == f_max only makes sense with n_scales == 1")
        if self.f_max >= self.fs / 2:
            raise ValueError(f"f_max={self.f_max} must be below Nyquist fs/2={self.fs / 2} (aliasing)")
        for name, val, ok in (("padding", self.padding, PADDINGS), ("norm", self.norm, NORMS),
                              ("output", self.output, OUTPUTS), ("method", self.method, METHODS)):
            if val not in ok:
                raise ValueError(f"unknown {name} {val!r}; expected one of {ok}")

    @property
    def wavelet_name(self) -> str:
        """The matching PyWavelets wavelet name."""
        return f"cmor{self.bandwidth:g}-{self.center:g}"

    def frequencies(self) -> np.ndarray:
        """(S,) analysed frequencies, cycles⁻¹, from high to low (scales ascending, as pywt)."""
        return np.geomspace(self.f_max, self.f_min, self.n_scales)

    def scales(self) -> np.ndarray:
        """(S,) scales in samples, ascending: a = C * fs / f."""
        return self.center * self.fs / self.frequencies()


def morlet(u: np.ndarray, bandwidth: float, center: float) -> np.ndarray:
    """The complex Morlet wavelet psi(u) of PyWavelets' cmorB-C (float64/complex128)."""
    return (np.pi * bandwidth) ** -0.5 * np.exp(-(u ** 2) / bandwidth) * np.exp(2j * np.pi * center * u)


def morlet_taps(scale: float, bandwidth: float, center: float) -> tuple[np.ndarray, np.ndarray]:
    """Integer tap offsets k and taps h[k] = sqrt(a) * integral of psi over [k/a, (k+1)/a]."""
    u_max = math.sqrt(bandwidth * math.log(1.0 / _ENVELOPE_CUTOFF))
    kmax = int(math.ceil(u_max * scale))
    k = np.arange(-kmax, kmax, dtype=np.float64)
    half = 0.5 / scale
    u = (k + 0.5)[:, None] / scale + half * _GL_NODES[None, :]  # (K, 16) quadrature points
    cell = (morlet(u, bandwidth, center) * _GL_WEIGHTS).sum(axis=1) * half
    return k.astype(np.int64), math.sqrt(scale) * cell


def _period(padding: str, t: int) -> int:
    if padding == "zero":
        return scipy.fft.next_fast_len(2 * t - 1)
    if padding == "reflect":
        return max(2 * t - 2, 1)
    if padding == "symmetric":
        return 2 * t
    return t  # periodic


def filter_bank(cfg: CWTConfig, t: int) -> np.ndarray:
    """(S, L) complex128 spectra F_s such that W_s = ifft(fft(x_ext) * F_s)[:T] (see module doc)."""
    length = _period(cfg.padding, t)
    out = np.empty((cfg.n_scales, length), dtype=np.complex128)
    for i, a in enumerate(cfg.scales()):
        k, h = morlet_taps(float(a), cfg.bandwidth, cfg.center)
        if cfg.padding == "zero":
            keep = np.abs(k) <= t - 1  # only these taps ever meet a non-zero sample
            k, h = k[keep], h[keep]
        if cfg.norm == "l1":
            h = h / math.sqrt(a)
        folded = np.zeros(length, dtype=np.complex128)
        np.add.at(folded, k % length, h)  # fold the kernel onto one period of the extension
        # W[n] = sum_j x[j] conj(h[j - n])  =>  spectrum conj(fft(h_folded))
        out[i] = np.conj(np.fft.fft(folded))
    return out


def extend(x: torch.Tensor, padding: str) -> torch.Tensor:
    """One period of the extended signal along the last axis: (..., T) -> (..., L)."""
    t = x.shape[-1]
    if padding == "zero":
        return nn.functional.pad(x, (0, _period("zero", t) - t))
    if padding == "reflect":
        return torch.cat([x, x[..., 1:-1].flip(-1)], dim=-1)
    if padding == "symmetric":
        return torch.cat([x, x.flip(-1)], dim=-1)
    return x


def fft_flops(cfg: CWTConfig, t: int, channels: int) -> int:
    """Estimated real FLOPs of the ``fft`` method for ``channels`` signals of length t (FFTs are
    invisible to flop_counter, so pdckd.core.flops reports this separately). Counted: a complex FFT of length L
    as 5 L log2 L (the usual radix-2 estimate), a complex multiply as 6, the magnitude as 4 per
    coefficient (two squares, an add, a sqrt; +1 for the log)."""
    length = _period(cfg.padding, t)
    fft = 5 * length * math.log2(length)
    per_channel = fft + cfg.n_scales * (6 * length + fft)
    if cfg.output != "complex":
        per_channel += cfg.n_scales * t * (5 if cfg.output == "log_magnitude" else 4)
    return int(round(channels * per_channel))


def matmul_flops(cfg: CWTConfig, t: int, channels: int) -> int:
    """FLOPs of the ``matmul`` method's one GEMM: (channels, T) @ (T, 2*S*T), 2 per MAC."""
    return 2 * channels * t * 2 * cfg.n_scales * t


def _fft_apply(x: torch.Tensor, bank: torch.Tensor, padding: str) -> torch.Tensor:
    """(B, T, C) real, (S, L) spectra -> (B, C, S, T) complex coefficients."""
    t = int(x.shape[1])
    spec = torch.fft.fft(extend(x.transpose(1, 2), padding))  # (B, C, L)
    return torch.fft.ifft(spec[:, :, None, :] * bank)[..., :t]  # (B, C, S, T)


@functools.lru_cache(maxsize=16)
def _float64_tables(cfg: CWTConfig, t: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(S, L) complex128 spectra and the (T, 2*S*T) float64 operator: the FFT path applied to
    the t unit impulses. Cached per process (configs are frozen, so hashable); callers copy."""
    spectra = torch.from_numpy(filter_bank(cfg, t))
    w = _fft_apply(torch.eye(t, dtype=torch.float64)[:, :, None], spectra, cfg.padding)[:, 0]  # (T_in, S, T)
    operator = torch.stack([w.real, w.imag], dim=1).reshape(t, -1)  # (T_in, 2*S*T)
    return spectra, operator


class CWT(nn.Module):
    """(B, T, C) real signals -> (B, C, S, T) scalogram (``cfg.output``); differentiable in x."""

    def __init__(self, cfg: CWTConfig = CWTConfig()):
        super().__init__()
        self.cfg = cfg
        self._bank: dict[tuple, torch.Tensor] = {}

    def extra_repr(self) -> str:
        c = self.cfg
        return (f"{c.wavelet_name}, scales={c.n_scales} ({c.f_max:g}..{c.f_min:g} cycles^-1 at fs={c.fs:g}), "
                f"padding={c.padding}, norm={c.norm}, output={c.output}")

    def _cached(self, kind: str, t: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
        """Filter spectra (S, L) or dense operator (T, 2*S*T) for length t: derived from the
        config (never saved in a state_dict), built in float64 once per process and config
        (``_float64_tables``), then cast once per (t, device, dtype) for this module."""
        key = (kind, t, device, dtype)
        if key not in self._bank:
            spectra, operator = _float64_tables(self.cfg, t)
            self._bank[key] = (spectra if kind == "spectra" else operator).to(device=device, dtype=dtype, copy=True)
        return self._bank[key]

    def _fft(self, x: torch.Tensor) -> torch.Tensor:
        t = int(x.shape[1])
        cdtype = torch.complex128 if x.dtype == torch.float64 else torch.complex64
        return _fft_apply(x, self._cached("spectra", t, x.device, cdtype), self.cfg.padding)

    def _parts(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Real and imaginary coefficients, each (B, C, S, T)."""
        if x.ndim != 3:
            raise DataError(f"CWT input must be (B, T, C), got shape {tuple(x.shape)}")
        if not x.is_floating_point():
            raise DataError(f"CWT input must be a float tensor, got {x.dtype}")
        b, t, c = x.shape[0], int(x.shape[1]), int(x.shape[2])  # t, c fixed ints (cache key; ONNX tracing)
        if t < 2:
            raise DataError(f"CWT needs at least 2 time samples, got T={t}")
        if self.cfg.method == "fft":
            w = self._fft(x)
            return w.real, w.imag
        op = self._cached("operator", t, x.device, x.dtype)  # (T, 2*S*T)
        w = (x.transpose(1, 2) @ op).view(b, c, 2, self.cfg.n_scales, t)  # (B, C, 2, S, T)
        return w[:, :, 0], w[:, :, 1]

    def transform(self, x: torch.Tensor) -> torch.Tensor:
        """Complex coefficients: (B, T, C) -> (B, C, S, T)."""
        re, im = self._parts(x)
        return torch.complex(re, im)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.cfg.output == "complex":
            return self.transform(x)
        re, im = self._parts(x)  # (B, C, S, T) each
        power = re.square() + im.square() + self.cfg.eps ** 2
        if self.cfg.output == "magnitude":
            return power.sqrt()
        return 0.5 * power.log()  # log sqrt(|W|^2 + eps^2)
