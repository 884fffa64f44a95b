"""Parameter and FLOP counts, each two independent ways that must agree (docs/design.md §6).

What is counted (one convention for everything in pdckd):

- FLOPs = 2 x multiply-accumulates of the matrix products: Linear, Conv2d, the GRU's input and
  recurrent gate matmuls, and attention's q k^T and (softmax) @ v. This is exactly what
  ``torch.utils.flop_counter.FlopCounterMode`` counts (its registry holds mm / addmm / bmm /
  convolution / attention kernels), so the two methods are comparable like for like.
- Excluded: bias adds, normalisation (BatchNorm, LayerNorm), activations, softmax, the GRU's gate
  nonlinearities and elementwise mixing, residual adds, input normalisation. They are O(size of
  activations), not O(weights x positions), and both methods leave them out.
- The teacher's CWT front-end: with ``method="matmul"`` (default) it is one GEMM against the
  precomputed operator, which flop_counter counts, so it is part of ``flops`` (analytic:
  pdckd.core.cwt.matmul_flops, breakdown key ``"cwt"``). With ``method="fft"`` flop_counter cannot see
  FFTs; then ``cwt_flops`` is the estimate pdckd.core.cwt.fft_flops and is *not* in ``flops``
  (``cwt_in_flops`` says which). The paper treats the CWT as preprocessing (the teacher takes
  ``x_cwt``, Algorithm A1): ``network_flops`` / ``network_macs`` leave it out and are the numbers
  to set beside Table 2.
- Counts are per forward pass of one 101-step cycle (batch 1) unless a batch is given.

The paper's Table 2 ("FLOPs (M)": teacher 3257.21 for 32.24 M parameters, student 45.27 for
0.45 M) is ~101 x the parameter count for both models — one multiply-accumulate per weight per
time step — so its "FLOPs" are MACs (the thop/ptflops convention). ``ModelCost.macs`` gives ours
in that unit, which is the one to compare with the paper.

Independent methods:

- params: ``count_params`` sums ``p.numel()``; ``analytic_params`` uses each layer's
  hyper-parameters (in/out features, kernel size, hidden size ...) and refuses unknown layers.
- FLOPs: ``count_flops`` runs a forward pass under FlopCounterMode; ``analytic_flops`` derives
  every layer's output size from its stride/padding/kernel and the input length, and applies the
  formulas above. fvcore is no alternative here: it counts 0 for RNNs; flop_counter counts GRU
  matmuls exactly (docs/design.md §8).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from pdckd.schema import SEQ_LEN

from .cwt import CWT, fft_flops, matmul_flops
from .student import Student, StudentConfig
from .teacher import TEACHER_PRESETS, AttentionBlock, ResBlock, SelfAttention, Teacher


@dataclass(frozen=True)
class ModelCost:
    name: str
    params: int  #: count_params
    params_analytic: int
    flops: int  #: FlopCounterMode, 2 x MACs, one cycle
    flops_analytic: int
    seq_len: int = SEQ_LEN
    cwt_flops: int = 0  #: FLOPs of the CWT front-end (0 for models without one)
    cwt_in_flops: bool = False  #: True when cwt_flops is part of flops (matmul method)
    breakdown: dict[str, int] = field(default_factory=dict)  #: analytic FLOPs per part

    @property
    def macs(self) -> int:
        """Multiply-accumulates: the unit of the paper's Table 2 "FLOPs"."""
        return self.flops // 2

    @property
    def network_flops(self) -> int:
        """FLOPs without the CWT preprocessing (the paper's scope)."""
        return self.flops - (self.cwt_flops if self.cwt_in_flops else 0)

    @property
    def network_macs(self) -> int:
        return self.network_flops // 2

    @property
    def agree(self) -> bool:
        return self.params == self.params_analytic and self.flops == self.flops_analytic

    def to_dict(self) -> dict:
        return {**asdict(self), "macs": self.macs, "network_flops": self.network_flops,
                "network_macs": self.network_macs, "agree": self.agree}


# ---------------------------------------------------------------- parameters


def count_params(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameter elements (buffers such as normalisation stats are not parameters)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def _leaf_params(m: nn.Module) -> int:
    if isinstance(m, nn.Linear):
        return m.in_features * m.out_features + (m.out_features if m.bias is not None else 0)
    if isinstance(m, nn.Conv2d):
        kh, kw = m.kernel_size
        return m.out_channels * (m.in_channels // m.groups) * kh * kw + (m.out_channels if m.bias is not None else 0)
    if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d)):
        return 2 * m.num_features if m.affine else 0
    if isinstance(m, nn.LayerNorm):
        n = math.prod(m.normalized_shape)
        return (n + (n if m.bias is not None else 0)) if m.elementwise_affine else 0
    if isinstance(m, nn.GRU):
        dirs = 2 if m.bidirectional else 1
        total = 0
        for layer in range(m.num_layers):
            n_in = m.input_size if layer == 0 else m.hidden_size * dirs
            per_dir = 3 * m.hidden_size * (n_in + m.hidden_size) + (6 * m.hidden_size if m.bias else 0)
            total += dirs * per_dir
        return total
    own = sum(p.numel() for p in m.parameters(recurse=False))
    if own:
        raise TypeError(f"analytic_params: no formula for {type(m).__name__} with parameters")
    return 0


def analytic_params(model: nn.Module) -> int:
    """Parameters from layer hyper-parameters; an unknown layer holding parameters raises."""
    return sum(_leaf_params(m) for m in model.modules())


# ---------------------------------------------------------------- FLOPs, counted


def count_flops(model: nn.Module, example_input: torch.Tensor) -> int:
    """FLOPs of one forward pass on ``example_input`` (whatever its batch), by FlopCounterMode.
    Runs in eval mode without grad (BatchNorm statistics untouched) and restores the mode."""
    was_training = model.training
    model.eval()
    try:
        counter = FlopCounterMode(display=False)
        with torch.no_grad(), counter:
            model(example_input)
    finally:
        model.train(was_training)
    return int(counter.get_total_flops())


# ---------------------------------------------------------------- FLOPs, analytic


def _linear(m: nn.Linear, rows: int) -> int:
    return 2 * rows * m.in_features * m.out_features


def _conv2d(m: nn.Conv2d, batch: int, hw: tuple[int, int]) -> tuple[int, tuple[int, int]]:
    out = tuple((n + 2 * p - d * (k - 1) - 1) // s + 1
                for n, p, d, k, s in zip(hw, m.padding, m.dilation, m.kernel_size, m.stride))
    kh, kw = m.kernel_size
    flops = 2 * batch * out[0] * out[1] * m.out_channels * (m.in_channels // m.groups) * kh * kw
    return flops, out


def _gru(m: nn.GRU, batch: int, steps: int) -> int:
    dirs = 2 if m.bidirectional else 1
    total = 0
    for layer in range(m.num_layers):
        n_in = m.input_size if layer == 0 else m.hidden_size * dirs
        # input gates x W_ih^T (3H x in) and recurrent gates h W_hh^T (3H x H), every step
        total += dirs * 2 * batch * steps * 3 * m.hidden_size * (n_in + m.hidden_size)
    return total


def _attention_block(blk: AttentionBlock, batch: int, t: int) -> dict[str, int]:
    att: SelfAttention = blk.attn
    if att.n_heads * att.d_head != att.qkv.in_features:
        raise ValueError("attention heads x head size must equal d_model")
    rows = batch * t
    return {
        "qkv": _linear(att.qkv, rows),
        "scores": 2 * batch * att.n_heads * t * t * att.d_head,  # q k^T
        "mix": 2 * batch * att.n_heads * t * t * att.d_head,  # softmax(.) v
        "out": _linear(att.out, rows),
        "ffn": sum(_linear(m, rows) for m in blk.ffn if isinstance(m, nn.Linear)),
    }


def _teacher(model: Teacher, batch: int, t: int) -> dict[str, int]:
    cwt = model.cwt.cfg
    parts: dict[str, int] = {"cwt": matmul_flops(cwt, t, batch * model.cfg.n_channels) if cwt.method == "matmul" else 0}
    hw = (cwt.n_scales, t)
    conv = next(m for m in model.stem if isinstance(m, nn.Conv2d))
    parts["stem"], hw = _conv2d(conv, batch, hw)
    cnn = 0
    for blk in model.cnn:
        if not isinstance(blk, ResBlock):
            raise TypeError(f"analytic_flops: unexpected CNN block {type(blk).__name__}")
        f1, out = _conv2d(blk.conv1, batch, hw)
        f2, out2 = _conv2d(blk.conv2, batch, out)
        fs = 0
        for m in blk.shortcut.modules() if isinstance(blk.shortcut, nn.Sequential) else ():
            if isinstance(m, nn.Conv2d):
                fs, _ = _conv2d(m, batch, hw)
        cnn += f1 + f2 + fs
        hw = out2
    parts["cnn"] = cnn
    if hw[1] != t:
        raise ValueError(f"teacher CNN changed the time axis: {t} -> {hw[1]}")
    if model.collapse.in_features != model.cnn[-1].conv2.out_channels * hw[0]:
        raise ValueError("collapse layer does not match the CNN output shape")
    rows = batch * t
    parts["collapse"] = _linear(model.collapse, rows)
    parts["signal"] = _linear(model.signal, rows) if model.signal is not None else 0
    att = {}
    for blk in model.blocks:
        for k, v in _attention_block(blk, batch, t).items():
            att[k] = att.get(k, 0) + v
    parts.update({f"attn_{k}": v for k, v in att.items()})
    parts["proj"] = _linear(model.proj, rows)
    parts["head"] = _linear(model.head, rows)
    return parts


def analytic_breakdown(model: nn.Module, seq_len: int = SEQ_LEN, batch: int = 1) -> dict[str, int]:
    """Analytic FLOPs per part for a (batch, seq_len, channels) input."""
    if isinstance(model, Teacher):
        return _teacher(model, batch, seq_len)
    if isinstance(model, nn.GRU):
        return {"gru": _gru(model, batch, seq_len)}
    if isinstance(model, nn.Linear):
        return {"linear": _linear(model, batch * seq_len)}
    gru, head = getattr(model, "gru", None), getattr(model, "head", None)
    if isinstance(model, Student) or (isinstance(gru, nn.GRU) and isinstance(head, nn.Linear)):
        parts = {"gru": _gru(gru, batch, seq_len)}
        adapter = getattr(model, "adapter", None)
        if adapter is not None:
            parts["adapter"] = _linear(adapter, batch * seq_len)
        parts["head"] = _linear(head, batch * seq_len)
        return parts
    raise TypeError(f"analytic_flops: no shape model for {type(model).__name__} "
                    "(supported: Teacher, Student or any module with .gru/.head, nn.GRU, nn.Linear)")


def analytic_flops(model: nn.Module, seq_len: int = SEQ_LEN, batch: int = 1) -> int:
    return sum(analytic_breakdown(model, seq_len, batch).values())


def example_input(model: nn.Module, seq_len: int = SEQ_LEN, batch: int = 1) -> torch.Tensor:
    n_in = model.cfg.n_channels if hasattr(model, "cfg") else model.input_size if isinstance(model, nn.GRU) else model.in_features
    g = torch.Generator().manual_seed(0)
    return torch.randn(batch, seq_len, n_in, generator=g)


def model_cost(model: nn.Module, seq_len: int = SEQ_LEN, name: str | None = None) -> ModelCost:
    """Both counts of parameters and FLOPs for one cycle, plus the separate CWT estimate."""
    cwt = next((m for m in model.modules() if isinstance(m, CWT)), None)
    n_ch = model.cfg.n_channels if hasattr(model, "cfg") else 0
    in_flops = cwt is not None and cwt.cfg.method == "matmul"
    cwt_flops = 0 if cwt is None else (matmul_flops if in_flops else fft_flops)(cwt.cfg, seq_len, n_ch)
    return ModelCost(
        name=name or type(model).__name__,
        params=count_params(model),
        params_analytic=analytic_params(model),
        flops=count_flops(model, example_input(model, seq_len)),
        flops_analytic=analytic_flops(model, seq_len),
        seq_len=seq_len,
        cwt_flops=cwt_flops,
        cwt_in_flops=in_flops,
        breakdown=analytic_breakdown(model, seq_len),
    )


# ---------------------------------------------------------------- achieved FLOP rate of a training step


@dataclass(frozen=True)
class StepRate:
    """Measured training steps of one model: FLOPs per step (forward + backward, counted) and time."""

    name: str
    device: str
    amp: bool
    batch: int
    params: int
    flops_per_step: int  #: FlopCounterMode over forward + backward of one step (the optimiser is elementwise: 0)
    seconds: tuple[float, ...]  #: wall time of each timed step (forward, backward, clip, AdamW)

    @property
    def median_s(self) -> float:
        return float(sorted(self.seconds)[len(self.seconds) // 2])

    @property
    def rate(self) -> float:
        """Achieved FLOP/s = flops_per_step / median step time."""
        return self.flops_per_step / self.median_s

    def to_dict(self) -> dict:
        return {**asdict(self), "median_s": self.median_s, "rate_flops_per_s": self.rate}


def expected_seconds(flops_per_step: float, rate: float, epochs: int, n_train: int, batch: int) -> float:
    """Training time predicted from a FLOP rate: T = E · ⌈N / B⌉ · F_step / R (evaluation excluded)."""
    return epochs * math.ceil(n_train / batch) * flops_per_step / rate


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    elif device.type == "mps":
        torch.mps.synchronize()


def train_step_rate(model: nn.Module, *, batch: int = 64, steps: int = 5, warmup: int = 1,
                    device: torch.device | str = "cpu", amp: bool = False, name: str | None = None,
                    seq_len: int = SEQ_LEN) -> StepRate:
    """Time ``steps`` training steps (data loss, clip, AdamW) of ``model`` on random cycles.

    Args:
        model: a Teacher, a Student, or any module mapping (B, T, C) to (B, T, J); moved to ``device``.
        batch: cycles per step (the preset's batch size for a training-time estimate).
        steps, warmup: timed steps, and untimed ones before them (allocator, kernel selection).
        amp: bf16 autocast of the AUTOCAST_REGIONS (pdckd.core.device), as ``pdckd-train --amp``.

    Raises:
        ValueError: ``batch`` or ``steps`` < 1.
    """
    from .device import amp_enabled
    from .losses import data_loss

    if batch < 1 or steps < 1 or warmup < 0:
        raise ValueError(f"batch and steps must be >= 1 and warmup >= 0, got {batch}, {steps}, {warmup}")
    device = torch.device(device)
    model = model.to(device).train()
    x = example_input(model, seq_len, batch).to(device)  # (B, T, C)
    with torch.no_grad():
        y = torch.randn_like(model.eval()(x).float())  # (B, T, J) targets of the right shape
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        data_loss(model(x), y).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()

    with amp_enabled(amp):
        counter = FlopCounterMode(display=False)
        with counter:
            opt.zero_grad(set_to_none=True)
            data_loss(model(x), y).backward()
        flops = int(counter.get_total_flops())
        for _ in range(warmup):
            step()
        times = []
        for _ in range(steps):
            _sync(device)
            t0 = time.perf_counter()
            step()
            _sync(device)
            times.append(time.perf_counter() - t0)
    return StepRate(name or type(model).__name__, str(device), bool(amp), batch, count_params(model), flops, tuple(times))


def _rate_main(args) -> int:
    from .config import PRESETS
    from .device import resolve_amp, select_device

    device = select_device(args.device)
    amp = resolve_amp(args.amp, device)
    torch.set_num_threads(args.threads)
    cfg = PRESETS[args.train_preset]
    if args.student_hidden:
        model, name, epochs = Student(StudentConfig(hidden=args.student_hidden)), f"student/H{args.student_hidden}", cfg.student_epochs
    else:
        model, name, epochs = Teacher(TEACHER_PRESETS[args.teacher]), f"teacher/{args.teacher}", cfg.teacher_epochs
    epochs = args.epochs or epochs
    batch = args.batch or cfg.batch_size
    r = train_step_rate(model, batch=batch, steps=args.steps, warmup=args.warmup, device=device, amp=amp, name=name)
    per_epoch = math.ceil(args.n_train / batch) * r.median_s
    print(f"{name} on {r.device} (bf16 autocast {'on' if amp else 'off'}, {torch.get_num_threads()} threads): "
          f"{r.params:,} params, batch {batch}")
    print(f"  FLOPs per training step (fwd+bwd, counted): {r.flops_per_step / 1e9:.3f} GFLOP")
    print(f"  step time: median {r.median_s * 1e3:.1f} ms, min {min(r.seconds) * 1e3:.1f} ms, "
          f"max {max(r.seconds) * 1e3:.1f} ms over {len(r.seconds)} steps")
    print(f"  achieved rate R = {r.rate / 1e9:.2f} GFLOP/s")
    print(f"  epoch of {args.n_train} cycles ({math.ceil(args.n_train / batch)} steps): {per_epoch:.1f} s; "
          f"{epochs} epochs: {epochs * per_epoch / 60:.1f} min (T = E·⌈N/B⌉·F_step/R, evaluation excluded)")
    if args.json:
        from pdckd.io import atomic_write_json

        doc = {**r.to_dict(), "n_train": args.n_train, "epochs": epochs, "seconds_per_epoch": per_epoch,
               "expected_seconds": expected_seconds(r.flops_per_step, r.rate, epochs, args.n_train, batch),
               "torch": torch.__version__, "threads": torch.get_num_threads()}
        atomic_write_json(args.json, doc)
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m pdckd.core.flops``: both counts for every teacher preset and students H = 64/128/256.
    ``--rate``: the achieved FLOP/s of training steps on this device, and the training time it implies."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m pdckd.core.flops", description=main.__doc__)
    ap.add_argument("--skip-paper", action="store_true", help="leave out the 32 M-parameter paper teacher")
    g = ap.add_argument_group("--rate: measured training-step FLOP rate")
    g.add_argument("--rate", action="store_true", help="time training steps instead of listing counts")
    g.add_argument("--teacher", default="default", choices=tuple(TEACHER_PRESETS), help="teacher preset to time")
    g.add_argument("--student-hidden", type=int, default=None, help="time a GRU student of this size instead")
    g.add_argument("--train-preset", default="default", choices=("quick", "default", "paper"),
                   help="training preset whose batch size and epochs the estimate uses")
    g.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:N, mps (pdckd.core.device)")
    g.add_argument("--amp", default="auto", choices=("auto", "on", "off"))
    g.add_argument("--batch", type=int, default=None, help="cycles per step (default: the training preset's)")
    g.add_argument("--steps", type=int, default=5, help="timed steps (default 5)")
    g.add_argument("--warmup", type=int, default=1)
    g.add_argument("--epochs", type=int, default=None, help="epochs for the estimate (default: the preset's)")
    g.add_argument("--n-train", type=int, default=2304, help="training cycles per epoch (default 2304)")
    g.add_argument("--threads", type=int, default=2)
    g.add_argument("--json", default=None, help="write the measurement here")
    args = ap.parse_args(argv)
    if args.rate:
        from pdckd.errors import PdckdError

        try:
            return _rate_main(args)
        except (PdckdError, ValueError) as e:
            print(f"python -m pdckd.core.flops: error: {e}", file=sys.stderr)
            return 2
    models = [(f"teacher/{k}", Teacher(v)) for k, v in TEACHER_PRESETS.items() if not (args.skip_paper and k == "paper")]
    models += [(f"student/H{h}", Student(StudentConfig(hidden=h))) for h in (64, 128, 256)]
    print(f"{'model':16} {'params':>11} {'params(an.)':>11} {'MFLOPs':>10} {'MFLOPs(an.)':>11} "
          f"{'MMACs':>9} {'net MMACs':>9} {'CWT MFLOPs':>10} agree")
    for name, m in models:
        c = model_cost(m, name=name)
        print(f"{name:16} {c.params:>11,} {c.params_analytic:>11,} {c.flops / 1e6:>10.2f} {c.flops_analytic / 1e6:>11.2f} "
              f"{c.macs / 1e6:>9.2f} {c.network_macs / 1e6:>9.2f} {c.cwt_flops / 1e6:>10.2f} {c.agree}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
