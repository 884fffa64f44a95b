"""Data-parallel training over several processes on torch.distributed (``torchrun``).

    torchrun --nproc_per_node=N "$(command -v pdckd-train)" --preset default --out runs/x [--device cuda]

torchrun sets RANK / WORLD_SIZE / LOCAL_RANK / MASTER_ADDR / MASTER_PORT; :func:`init_from_env`
joins the process group (``gloo`` on CPU, ``nccl`` on CUDA, one GPU per process = LOCAL_RANK).
Without those variables (a plain ``pdckd-train``) nothing is initialised and ``world_size`` is 1.

How a step is split (pdckd.core.train._fit): every rank draws the same permutation (same seeded
generator) and so the same global batch of ``batch_size`` cycles; rank r takes the r-th of
``world_size`` contiguous pieces of it (:func:`shard`). Augmentation is drawn for the whole
global batch on every rank, then sliced, so each cycle gets the same re-mount as in a
single-process run. The local loss is scaled by ``n_local · world / n_global`` before DDP averages
the gradients over ranks: the result is the gradient of the global-batch mean, also for a last
batch that does not split evenly, and parameter-only terms (Gram/Fisher/subspace) keep weight 1.

What stays identical to a single process, and what does not:

- identical up to float summation order: the GRU student, the physics parameters, KD targets and
  the Fisher diagonal (computed on rank 0 and broadcast, :func:`broadcast`), the optimiser,
  schedule, clipping (after the all-reduce every rank holds the same gradient).
- dropout masks are drawn per rank (each rank's own torch RNG), so with dropout > 0 a DDP run is an
  equally valid but different draw;
- BatchNorm (the teacher's CNN): on CUDA it is converted to SyncBatchNorm, which normalises over
  the global batch; on CPU torch has no SyncBatchNorm, so each rank normalises over its own
  shard — standard DDP behaviour, but then the teacher is not the single-process one.

Only rank 0 writes files (checkpoints, resume state, history, metrics); the others wait at a
barrier and read what rank 0 wrote.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from .device import DeviceError

log = logging.getLogger(__name__)

ENV_VARS = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


def world_size() -> int:
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def rank() -> int:
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def is_main() -> bool:
    """True on rank 0 (and in a single-process run): the one process that writes files."""
    return rank() == 0


def active() -> bool:
    return world_size() > 1


def barrier() -> None:
    if active():
        dist.barrier()


def launched_by_torchrun() -> bool:
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def backend_for(device: torch.device) -> str:
    return "nccl" if device.type == "cuda" else "gloo"


@dataclass(frozen=True)
class DistInfo:
    rank: int
    world_size: int
    local_rank: int
    backend: str | None


def init_from_env(device: torch.device) -> tuple[torch.device, DistInfo]:
    """Join the torchrun process group if WORLD_SIZE > 1; returns (this rank's device, info).

    Raises:
        DeviceError: CUDA DDP with fewer visible GPUs than LOCAL_RANK + 1, or MPS (no backend).
    """
    if not launched_by_torchrun():
        return device, DistInfo(0, 1, 0, None)
    missing = [k for k in ENV_VARS if k not in os.environ]
    if missing:
        raise DeviceError(f"WORLD_SIZE > 1 but {missing} unset: launch several processes with torchrun")
    local = int(os.environ["LOCAL_RANK"])
    if device.type == "mps":
        raise DeviceError("multi-process training on mps: torch.distributed has no MPS backend; use one process")
    if device.type == "cuda":
        n = torch.cuda.device_count()
        if local >= n:
            raise DeviceError(f"LOCAL_RANK {local} needs GPU cuda:{local}, but {n} CUDA device(s) are visible")
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
    backend = backend_for(device)
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    info = DistInfo(dist.get_rank(), dist.get_world_size(), local, backend)
    log.info("rank %d/%d on %s (%s)", info.rank, info.world_size, device, backend)
    return device, info


def shutdown() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def shard(n: int) -> slice:
    """This rank's contiguous piece of a global batch of ``n`` (sizes differ by at most 1)."""
    w, r = world_size(), rank()
    base, extra = divmod(n, w)
    start = r * base + min(r, extra)
    return slice(start, start + base + (1 if r < extra else 0))


def loss_scale(n_local: int, n_global: int) -> float:
    """Factor on the local loss so that DDP's gradient mean equals the global-batch mean."""
    return n_local * world_size() / n_global


def broadcast(t: torch.Tensor) -> torch.Tensor:
    """Rank 0's tensor on every rank (in place on the others); identity in a single process.
    Shapes and dtypes must already agree (they come from the same config)."""
    if active():
        dist.broadcast(t, src=0)
    return t


def all_reduce_sum(values: dict[str, float], device: torch.device) -> dict[str, float]:
    """Sum of per-rank scalars (e.g. loss sums for the epoch record), same order on every rank."""
    if not active():
        return values
    keys = sorted(values)
    buf = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(buf)
    return dict(zip(keys, buf.tolist()))
