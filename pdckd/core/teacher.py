"""The time–frequency teacher (paper §3.1; docs/design.md §4).

    raw IMU (B, T, 24) --normalise--> CWT |W| (B, 24, S, T) --2-D residual CNN over scale x time
    (scale downsampled, time kept)--> (B, C', S', T) --flatten scale, Linear--> (B, T, D)
    (+ linear embedding of the normalised signal, + sinusoidal positions)
    --pre-norm self-attention blocks over time--> feat (B, T, D)
    --W_T = proj--> anchor z (B, T, 256) --head--> torque (B, T, 3)

Why the signal skip: the Morlet wavelet has (almost) zero mean and the scalogram keeps only
magnitudes, so each channel's sign and its in-cycle mean are gone from the CWT image — and those
carry segment orientation (the gravity vector in the accelerometers), i.e. the static part of the
joint moments. One Linear (24 -> D) of the normalised signal, added to the CNN tokens, gives them
back for ~D*24 parameters. ``signal_skip=False`` gives the pure scalogram teacher.

Why our own attention block: ``nn.MultiheadAttention``'s inference fast path and the CPU kernel of
``F.scaled_dot_product_attention`` are invisible to ``torch.utils.flop_counter`` (measured: they
count 0 FLOPs), so the FLOP figures of pdckd.core.flops would silently drop the attention. The block
below is the same computation (q k^T / sqrt(d_h), softmax, @ v, output projection) written with
plain matmuls, which behave identically in training and inference and are counted.

``proj`` is W_T (``Linear(d_model, anchor_dim)``, weight (256, D)); ``head`` maps the anchor
space to the joints with nothing in between, as the student's adapter/head pair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import nn

from pdckd.errors import DataError
from pdckd.schema import N_CHANNELS, N_JOINTS

from .cwt import CWT, CWTConfig
from .device import region
from .normalization import InputNormalization


@dataclass(frozen=True)
class TeacherConfig:
    n_channels: int = N_CHANNELS
    n_joints: int = N_JOINTS
    anchor_dim: int = 256
    cwt: CWTConfig = field(default_factory=CWTConfig)
    stem_width: int = 16
    stem_stride: int = 2  #: stride of the stem along the scale axis (time is never strided)
    widths: tuple[int, ...] = (16, 32)  #: one stage per width; its first block halves the scale axis
    blocks_per_stage: int = 1
    d_model: int = 64
    n_heads: int = 4
    n_layers: int = 1
    ffn_mult: int = 2
    dropout: float = 0.1
    signal_skip: bool = True

    def __post_init__(self) -> None:
        # asdict() -> torch.save -> TeacherConfig(**d) must round-trip: rebuild nested/tuple fields.
        if isinstance(self.cwt, dict):
            object.__setattr__(self, "cwt", CWTConfig(**self.cwt))
        if not isinstance(self.cwt, CWTConfig):
            raise ValueError(f"cwt must be a CWTConfig or dict, got {type(self.cwt).__name__}")
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        ints = {k: getattr(self, k) for k in ("n_channels", "n_joints", "anchor_dim", "stem_width", "stem_stride",
                                              "blocks_per_stage", "d_model", "n_heads", "n_layers", "ffn_mult")}
        bad = [k for k, v in ints.items() if not isinstance(v, int) or v < 1]
        if bad or not self.widths or min(self.widths) < 1:
            raise ValueError(f"teacher sizes must be positive ints: {bad or 'widths'}")
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model={self.d_model} must be divisible by n_heads={self.n_heads}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")

    def scale_sizes(self) -> list[int]:
        """Length of the scale axis after the stem and after each stage (3x3 convs, padding 1)."""
        sizes = [math.ceil(self.cwt.n_scales / self.stem_stride)]
        for _ in self.widths:
            sizes.append(math.ceil(sizes[-1] / 2))
        return sizes


def _conv3(cin: int, cout: int, stride_s: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, kernel_size=3, stride=(stride_s, 1), padding=1, bias=False)


class ResBlock(nn.Module):
    """Basic residual block over (scale, time): 3x3 conv-BN-ReLU-3x3 conv-BN + shortcut, ReLU."""

    def __init__(self, cin: int, cout: int, stride_s: int = 1):
        super().__init__()
        self.conv1, self.bn1 = _conv3(cin, cout, stride_s), nn.BatchNorm2d(cout)
        self.conv2, self.bn2 = _conv3(cout, cout), nn.BatchNorm2d(cout)
        self.shortcut = nn.Identity()
        if cin != cout or stride_s != 1:  # 1x1 projection when the shape changes
            self.shortcut = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=(stride_s, 1), bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, S, T) -> (B, C', S', T)
        h = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(h)) + self.shortcut(x))


class SelfAttention(nn.Module):
    """Multi-head self-attention over time with explicit matmuls (counted by flop_counter).
    No dropout on the attention weights: it costs a (B, h, T, T) random mask per layer (a
    noticeable share of a default-preset step, measured:
    docs/results/2026-12-17_docstring_measurements.md#pdckdcoreteacher) for little regularisation
    at this size; the block's residual branches carry dropout instead."""

    def __init__(self, d_model: int, n_heads: int):
        super().__init__()
        self.n_heads, self.d_head = n_heads, d_model // n_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.out = nn.Linear(d_model, d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.n_heads, self.d_head).permute(2, 0, 3, 1, 4)  # 3 x (B, h, T, dh)
        att = (q @ k.transpose(-1, -2)) * (self.d_head ** -0.5)  # (B, h, T, T)
        att = att.softmax(dim=-1)
        return self.out((att @ v).transpose(1, 2).reshape(b, t, d))  # (B, T, D)


class AttentionBlock(nn.Module):
    """Pre-norm transformer block: x + Attn(LN x), then x + FFN(LN x) with a GELU FFN."""

    def __init__(self, d_model: int, n_heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(d_model), nn.LayerNorm(d_model)
        self.attn = SelfAttention(d_model, n_heads)
        self.ffn = nn.Sequential(nn.Linear(d_model, ffn_mult * d_model), nn.GELU(), nn.Dropout(dropout),
                                 nn.Linear(ffn_mult * d_model, d_model))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, T, D)
        x = x + self.drop(self.attn(self.ln1(x)))
        return x + self.drop(self.ffn(self.ln2(x)))


def sinusoidal_positions(t: int, d: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(T, D) fixed sin/cos positional encoding (Vaswani et al. 2017); needs no parameters."""
    pos = torch.arange(t, device=device, dtype=torch.float64)[:, None]
    freq = torch.exp(-math.log(10000.0) * torch.arange(0, d, 2, device=device, dtype=torch.float64) / d)
    pe = torch.zeros(t, d, device=device, dtype=torch.float64)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq)[:, : d // 2]
    return pe.to(dtype)


class Teacher(InputNormalization):
    def __init__(self, cfg: TeacherConfig = TeacherConfig()):
        super().__init__(cfg.n_channels)
        self.cfg = cfg
        self.cwt = CWT(cfg.cwt)
        self.stem = nn.Sequential(_conv3(cfg.n_channels, cfg.stem_width, cfg.stem_stride),
                                  nn.BatchNorm2d(cfg.stem_width), nn.ReLU())
        blocks, cin = [], cfg.stem_width
        for w in cfg.widths:
            for i in range(cfg.blocks_per_stage):
                blocks.append(ResBlock(cin, w, stride_s=2 if i == 0 else 1))
                cin = w
        self.cnn = nn.Sequential(*blocks)
        self.collapse = nn.Linear(cfg.widths[-1] * cfg.scale_sizes()[-1], cfg.d_model)  # scale axis -> token
        self.signal = nn.Linear(cfg.n_channels, cfg.d_model) if cfg.signal_skip else None
        self.blocks = nn.ModuleList(AttentionBlock(cfg.d_model, cfg.n_heads, cfg.ffn_mult, cfg.dropout)
                                    for _ in range(cfg.n_layers))
        self.norm = nn.LayerNorm(cfg.d_model)
        self.proj = nn.Linear(cfg.d_model, cfg.anchor_dim)  # W_T, weight (D_anchor, D)
        self.head = nn.Linear(cfg.anchor_dim, cfg.n_joints)

    def _check(self, x: torch.Tensor) -> None:
        if x.ndim != 3 or x.shape[-1] != self.cfg.n_channels:
            raise DataError(f"teacher input must be (B, T, {self.cfg.n_channels}), got {tuple(x.shape)}")
        if not x.is_floating_point():
            raise DataError(f"teacher input must be float, got {x.dtype}")
        if not torch.isfinite(x).all():
            raise DataError("teacher input contains NaN or inf")

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, C) raw -> (B, T, D) per-time-step features before W_T."""
        self._check(x)
        xn = self.normalize(x)  # (B, T, C)
        dev = x.device
        w = self.cwt(xn)  # (B, C, S, T), float32 (pdckd.core.device: dtype policy)
        with region("teacher.cnn", dev):  # bf16 under amp
            img = self.cnn(self.stem(w))  # (B, C', S', T)
        img = img.float()
        b, c, s, t = img.shape[0], int(img.shape[1]), int(img.shape[2]), int(img.shape[3])  # batch stays symbolic
        tok = self.collapse(img.permute(0, 3, 1, 2).reshape(b, t, c * s))  # (B, T, D)
        if self.signal is not None:
            tok = tok + self.signal(xn)
        tok = tok + sinusoidal_positions(t, self.cfg.d_model, tok.device, tok.dtype)
        with region("teacher.attention", dev):  # bf16 under amp
            for blk in self.blocks:
                tok = blk(tok)
        return self.norm(tok.float())  # (B, T, D), float32

    def forward_all(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """feat (B,T,D), anchor activations z = W_T feat (B,T,256), torque y (B,T,J)."""
        feat = self.features(x)
        z = self.proj(feat)
        return {"feat": feat, "z": z, "y": self.head(z)}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.proj(self.features(x)))  # (B, T, J)


def _cwt(n_scales: int, **kw) -> CWTConfig:
    return CWTConfig(n_scales=n_scales, **kw)


#: Presets (sizes: ``python -m pdckd.core.flops``).
#: ``paper``: Table 2 of the paper — 31.48 M parameters (paper 32.24 M) and 3335 M MACs without the
#: CWT (paper 3257 M "FLOPs", which are MACs: see pdckd/core/flops.py); 115 scales.
#: ``default``: 0.08 M parameters, 44.8 MFLOPs per cycle (15.7 of them the CWT matmul); a few
#: CPU-minutes of training. Chosen over a 24-scale, 2-block variant that cost more per step and was
#: no more accurate on the synthetic data of 2026-12-12 (step times and validation R²:
#: docs/results/2026-12-17_docstring_measurements.md#pdckdcoreteacher).
#: ``quick``: seconds, for tests.
#: ``large``: the ≥ 1.5 M-parameter teacher of issue 11, the ``default`` training preset's teacher
#: since 2026-12-15 (shipped as models/teacher_large.pt; pdckd.core.config): 2.03 M parameters
#: (95.4 % fewer in the hidden-128 student), 591
#: MFLOPs per cycle (31 of them the CWT), 32 scales, three residual stages (32/64/128 channels) and
#: two 256-wide attention blocks. Chosen by measurement among four candidates of 1.5-2.0 M
#: parameters (docs/results/2026-12-15_issue11_software.md, "Large-teacher candidate"): it has the most scales and
#: attention width per second of training step; a 1.52 M attention-heavy variant missed the 94 %
#: reduction and a CNN-heavy 1.71 M one cost 1.5x the FLOPs.
TEACHER_PRESETS: dict[str, TeacherConfig] = {
    "quick": TeacherConfig(cwt=_cwt(8), stem_width=8, stem_stride=2, widths=(8,), d_model=32, n_heads=2,
                           n_layers=1, ffn_mult=2, dropout=0.0),
    "default": TeacherConfig(cwt=_cwt(16), stem_width=16, stem_stride=2, widths=(16, 32), d_model=64,
                             n_heads=4, n_layers=1, ffn_mult=2, dropout=0.1),
    "large": TeacherConfig(cwt=_cwt(32), stem_width=32, stem_stride=2, widths=(32, 64, 128), d_model=256,
                           n_heads=8, n_layers=2, ffn_mult=4, dropout=0.1),
    "paper": TeacherConfig(cwt=_cwt(115), stem_width=16, stem_stride=2, widths=(16, 32, 64), blocks_per_stage=1,
                           d_model=800, n_heads=8, n_layers=4, ffn_mult=4, dropout=0.1),
}


def teacher_preset(name: str) -> TeacherConfig:
    if name not in TEACHER_PRESETS:
        raise ValueError(f"unknown teacher preset {name!r}; expected one of {tuple(TEACHER_PRESETS)}")
    return TEACHER_PRESETS[name]
