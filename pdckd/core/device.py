"""Where training runs and in which precision: device selection and the one dtype policy.

Device (``pdckd-train --device``):

- ``auto`` picks the best available: CUDA, then Apple MPS, then the CPU.
- An explicit ``cuda`` / ``cuda:N`` / ``mps`` that this machine cannot provide raises
  :class:`DeviceError` naming the device and the reason (torch built without CUDA, no visible GPU,
  index out of range, MPS not built / not available). There is never a silent fallback to the
  CPU: a run asked for a GPU must not quietly take 100× longer.

Dtype policy — the only place it is written down (``AUTOCAST_REGIONS`` is what the code reads):

=====================================  ===========  ================================================
part                                   dtype        why
=====================================  ===========  ================================================
teacher CNN stem + residual stages     bf16 (amp)   convolutions over a normalised |CWT| image: the
                                                    bulk of the FLOPs, BatchNorm keeps activations O(1)
teacher self-attention blocks          bf16 (amp)   matmuls on LayerNorm'd tokens; softmax rows sum to
                                                    1 within bf16's 3 significant digits; the residual
                                                    stream x + f(x) stays float32 (type promotion)
teacher CWT, input normalisation,      float32      the CWT magnitude spans decades across scales;
collapse/signal tokens, final norm,                 W_T (``proj``) is what the student is aligned to
W_T (proj), head                                    (Gram/Fisher terms): kept exact
student GRU, adapter, head             float32      a recurrence accumulates rounding over 101 steps;
                                                    the deployed graph is fp32
physics operator and physics loss      float64 /    Savitzky–Golay derivatives and Newton–Euler in
                                       float32      float64 (pdckd.core.physics); autocast is switched off
                                                    inside, so bf16 never reaches it
every loss term and its reduction      float32      losses are computed on float32 outputs; the
                                                    per-epoch sums are Python floats (float64)
metrics (R², RMSE, PCE, ...)           float64      numpy, on CPU copies of the predictions
=====================================  ===========  ================================================

``amp`` (bf16 autocast of the regions above) is ``auto`` by default: on for CUDA devices that
support bf16, off on CPU and MPS — so the CPU results of the main job are bit-for-bit those of a
build without this module. ``on`` forces it (refused with a DeviceError where bf16 autocast is not
supported); ``off`` disables it.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass
from typing import Iterator

import torch

from pdckd.errors import PdckdError

log = logging.getLogger(__name__)

DEVICE_CHOICES = ("auto", "cpu", "cuda", "mps")
AMP_CHOICES = ("auto", "on", "off")
#: regions of the teacher that run under bf16 autocast when amp is on (the table above)
AUTOCAST_REGIONS = frozenset({"teacher.cnn", "teacher.attention"})
AMP_DTYPE = torch.bfloat16


class DeviceError(PdckdError, RuntimeError):
    """The requested device (or precision on it) is not available here; the message says why."""


def _cuda_reason(index: int | None) -> str | None:
    """Why CUDA device ``index`` cannot be used, or None if it can."""
    if not torch.backends.cuda.is_built():
        return f"this torch ({torch.__version__}) was built without CUDA support"
    if not torch.cuda.is_available():
        return "torch has CUDA support but no CUDA device is visible (driver missing, CUDA_VISIBLE_DEVICES empty?)"
    n = torch.cuda.device_count()
    if index is not None and not 0 <= index < n:
        return f"index {index} out of range: {n} CUDA device(s) visible"
    return None


def _mps_reason() -> str | None:
    if not torch.backends.mps.is_built():
        return f"this torch ({torch.__version__}) was built without MPS support"
    if not torch.backends.mps.is_available():
        return "MPS is built but not available (needs macOS 12.3+ on Apple silicon)"
    return None


def select_device(spec: str = "auto") -> torch.device:
    """The torch device for ``spec`` (``auto``, ``cpu``, ``cuda``, ``cuda:N``, ``mps``).

    Args:
        spec: ``auto`` = best available (CUDA > MPS > CPU); anything else is a demand.

    Raises:
        DeviceError: an explicitly requested device is not available (names it and why).
        ValueError: ``spec`` is not a device name pdckd trains on.
    """
    spec = str(spec).strip().lower()
    if spec == "auto":
        if _cuda_reason(None) is None:
            return torch.device("cuda", torch.cuda.current_device())
        if _mps_reason() is None:
            return torch.device("mps")
        return torch.device("cpu")
    kind, _, idx = spec.partition(":")
    if kind not in DEVICE_CHOICES or kind == "auto" or (idx and (kind != "cuda" or not idx.isdigit())):
        raise ValueError(f"unknown device {spec!r}; expected one of auto, cpu, cuda, cuda:N, mps")
    if kind == "cpu":
        return torch.device("cpu")
    if kind == "cuda":
        index = int(idx) if idx else None
        if (why := _cuda_reason(index)) is not None:
            raise DeviceError(f"device {spec!r} requested but not usable: {why}")
        return torch.device("cuda", index if index is not None else torch.cuda.current_device())
    if (why := _mps_reason()) is not None:
        raise DeviceError(f"device {spec!r} requested but not usable: {why}")
    return torch.device("mps")


def _bf16_autocast_reason(device: torch.device) -> str | None:
    """Why bf16 autocast should not run on ``device``, or None."""
    if device.type == "cuda":
        return None if torch.cuda.is_bf16_supported() else "this GPU has no bf16 support (needs compute capability ≥ 8.0)"
    if device.type == "cpu":
        return None  # supported; slower than fp32 without AMX/AVX512-BF16, hence off under auto
    if device.type == "mps":
        return None if torch.amp.is_autocast_available("mps") else "this torch has no MPS autocast"
    return f"no bf16 autocast for device type {device.type!r}"


def resolve_amp(spec: str, device: torch.device) -> bool:
    """Whether bf16 autocast runs: ``auto`` = on for bf16-capable CUDA only; ``on`` / ``off`` as said.

    Raises:
        DeviceError: ``on`` was asked where bf16 autocast is not supported (names the device and why).
        ValueError: ``spec`` is not one of auto/on/off.
    """
    if spec not in AMP_CHOICES:
        raise ValueError(f"unknown amp setting {spec!r}; expected one of {AMP_CHOICES}")
    why = _bf16_autocast_reason(device)
    if spec == "on" and why is not None:
        raise DeviceError(f"amp='on' (--amp on) requested on {device}: {why}")
    if spec == "auto":
        return device.type == "cuda" and why is None
    return spec == "on"


@dataclass
class _AmpState:
    enabled: bool = False


_STATE = _AmpState()


@contextlib.contextmanager
def amp_enabled(enabled: bool) -> Iterator[None]:
    """Within this block, :func:`region` autocasts the AUTOCAST_REGIONS (bf16); restored after."""
    prev, _STATE.enabled = _STATE.enabled, bool(enabled)
    try:
        yield
    finally:
        _STATE.enabled = prev


def region(name: str, device: torch.device) -> contextlib.AbstractContextManager:
    """The autocast context for a named part of a model: bf16 if amp is on and ``name`` is in
    AUTOCAST_REGIONS, else nothing (the caller's precision)."""
    if _STATE.enabled and name in AUTOCAST_REGIONS and device.type in ("cuda", "cpu", "mps"):
        return torch.autocast(device_type=device.type, dtype=AMP_DTYPE)
    return contextlib.nullcontext()


def full_precision(device: torch.device) -> contextlib.AbstractContextManager:
    """Autocast switched off (for the physics operator and losses), whatever encloses it."""
    if device.type in ("cuda", "cpu", "mps"):
        return torch.autocast(device_type=device.type, enabled=False)
    return contextlib.nullcontext()
