"""Training: the frozen teacher first, then the PDC-KD student (paper §3.5, Algorithm A1).

    L_total = L_data + α L_KD + β L_Fisher + δ L_subspace + γ L_phy        (eq. 10)

Variants (paper Table 3): M0 = L_data; M1 = + α L_KD; M2 = + β L_Fisher + δ L_subspace;
M3 = + γ L_phy (full PDC-KD). Baselines (Table 6): ``larger`` = a 0.62 M-parameter student on
labels only; ``fitnets`` = L_data + α L_KD + a learnable-regressor hint loss on the anchor features
in place of the parameter-space terms (so the comparison isolates feature vs parameter alignment).

IMU-only pool (``cfg.unlabelled``, pdckd.data.unlabelled): every labelled batch of the student
stage is joined by as many pool cycles (drawn with replacement by the epoch's seeded generator). On
pool cycles the loss is the label-free part of PDC-KD: α·L_KD against the teacher's outputs on them,
γ·L_phy, and the structural terms, which depend on parameters only; L_data sees the labelled cycles
alone (:func:`batch_terms`). The teacher's outputs on the pool are computed once per run and cached
in the run directory (``pool_targets.pt``, keyed by the teacher key, the data identity and the pool's
rounded-value fingerprint: :func:`pool_targets`).

Physics gate (``cfg.physics_gate``, pdckd.core.gate): ``none`` is eq. 9 on every sample, ``swing``
applies it only in the swing detected from the foot gyroscope, where the rigid body holds.

Both stages are resumable: after every epoch the full state (modules, optimiser, scheduler,
history, best weights) is written atomically, and a restarted run with the same config continues
from the last finished epoch. Shuffling uses a generator seeded by (seed, epoch), so a resumed run
sees the same batches as an uninterrupted one.

Devices and processes: ``run(..., device=, amp=)`` trains on any torch device (pdckd.core.device: the
selection and the one bf16 dtype policy), the data moved there once per stage; under ``torchrun``
each stage runs in DistributedDataParallel (pdckd.core.distributed: how a batch is split, what stays
identical to one process) and only rank 0 writes files.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from pdckd.data.dataset import CONDITIONS, GaitCycles
from pdckd.data.fingerprint import data_fingerprint
from pdckd.errors import CheckpointError, DataError, TrainingError
from pdckd.io import atomic_torch_save, atomic_write_json
from pdckd.paths import SHIPPED_MODELS
from pdckd.schema import CHANNELS, JOINT_DISTAL_SEGMENT, JOINTS

from . import distributed as dist
from . import losses as L
from .augment import augment_imu
from .checkpoint import (
    TEACHER_FORMAT,
    read_checkpoint,
    save_student,
    save_teacher,
    teacher_from_checkpoint,
)
from .config import TrainConfig
from .device import amp_enabled
from .fisher import teacher_fisher_diag
from .gate import physics_term
from .metrics import by_condition, evaluate
from .physics import PhysicsModel
from .student import Student
from .teacher import TEACHER_PRESETS, Teacher

log = logging.getLogger(__name__)



def normalization_stats(x: np.ndarray, channels: tuple[str, ...] = CHANNELS) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel mean/std over cycles and time of the training split only; ``channels`` names x's columns."""
    flat = x.reshape(-1, x.shape[-1]).astype(np.float64)  # (N*T, C)
    mean, std = flat.mean(0), flat.std(0)
    if (std < 1e-8).any():
        dead = [channels[i] for i in np.flatnonzero(std < 1e-8)]
        raise ValueError(f"training data has constant channels {dead}: cannot normalise")
    return torch.tensor(mean, dtype=torch.float32), torch.tensor(std, dtype=torch.float32)


def _schedule(cfg: TrainConfig, epochs: int, steps_per_epoch: int) -> Callable[[int], float]:
    """Linear warm-up over ``warmup_epochs`` (paper App. C), then cosine decay to 5 % of lr."""
    warm = max(1, min(cfg.warmup_epochs, epochs) * steps_per_epoch)
    total = max(warm + 1, epochs * steps_per_epoch)

    def f(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        p = (step - warm) / (total - warm)
        return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, p)))

    return f


def _device_of(model: nn.Module) -> torch.device:
    p = next(model.parameters(), None)
    return p.device if p is not None else torch.device("cpu")


@torch.no_grad()
def predict(model: nn.Module, x: torch.Tensor, batch: int = 256) -> torch.Tensor:
    """Eval-mode predictions (N, T, J) as a float32 CPU tensor; ``x`` may live on any device (it is
    moved batch by batch to the model's, a no-op when the run already put it there)."""
    model.eval()
    dev = _device_of(model)
    return torch.cat([model(x[i:i + batch].to(dev)).float().cpu() for i in range(0, len(x), batch)])


class _Step(nn.Module):
    """The modules of one training stage behind a forward that runs one step's loss terms, so that
    DistributedDataParallel (which hooks a module's forward) can wrap the whole stage."""

    def __init__(self, modules: dict[str, nn.Module], step_fn):
        super().__init__()
        self.parts = nn.ModuleDict(modules)
        self.step_fn = step_fn

    def forward(self, idx: torch.Tensor, g: torch.Generator, sel: slice) -> dict[str, torch.Tensor]:
        return self.step_fn(idx, g, sel)


def _wrap_ddp(modules: dict[str, nn.Module], step_fn, device: torch.device):
    """step_fn itself in one process; a DDP-wrapped _Step under torchrun (gradients all-reduced)."""
    if not dist.active():
        return step_fn
    from torch.nn.parallel import DistributedDataParallel as DDP

    # find_unused_parameters: e.g. the physics parameters exist in M0/M1 runs but get no gradient
    wrapped = DDP(_Step(modules, step_fn), device_ids=[device.index] if device.type == "cuda" else None,
                  find_unused_parameters=True)
    return wrapped


def _fit(name: str, modules: dict[str, nn.Module], epochs: int, n_train: int, cfg: TrainConfig,
         step_fn: Callable[[torch.Tensor, torch.Generator, slice], dict[str, torch.Tensor]],
         eval_fn: Callable[[], dict], state_path: Path, progress: bool,
         device: torch.device = torch.device("cpu")) -> list[dict]:
    """Generic resumable AdamW loop. Keeps (and finally loads) the weights of the best val epoch.

    ``step_fn(idx, g, sel)``: loss terms of the cycles ``idx[sel]`` of the global batch ``idx``
    (``sel`` = this rank's shard, everything in one process; pdckd.core.distributed). Under torchrun the
    stage runs in DistributedDataParallel and only rank 0 writes the state and history files."""
    params = [p for m in modules.values() for p in m.parameters() if p.requires_grad]
    # Physics parameters are physical quantities (Cholesky factor, gravity coefficients): weight
    # decay would pull the inertia towards zero rather than regularise a network, so none there.
    groups = [{"params": [p for k, m in modules.items() if k != "physics" for p in m.parameters() if p.requires_grad]},
              {"params": [p for p in modules["physics"].parameters() if p.requires_grad] if "physics" in modules else [],
               "weight_decay": 0.0}]
    opt = torch.optim.AdamW([g for g in groups if g["params"]], lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = math.ceil(n_train / cfg.batch_size)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _schedule(cfg, epochs, steps))
    history: list[dict] = []
    best = {"score": -math.inf, "epoch": -1, "state": None}
    start = 0
    if state_path.exists():
        try:
            st = torch.load(state_path, map_location="cpu", weights_only=True)
            for k, m in modules.items():
                m.load_state_dict(st["modules"][k])
            opt.load_state_dict(st["opt"])
            sched.load_state_dict(st["sched"])
            history, best, start = st["history"], st["best"], st["epoch"] + 1
            log.info("%s: resuming after epoch %d from %s", name, start, state_path)
        except Exception as e:  # a state we cannot read is not resumed from, and says so
            raise CheckpointError(f"{state_path}: cannot resume {name} training: {e}; delete it to restart") from e
    rest = n_train % cfg.batch_size
    if dist.active() and 0 < rest < dist.world_size():
        raise TrainingError(f"{name}: the last batch of each epoch has {rest} cycle(s) for {dist.world_size()} "
                            f"processes (n_train {n_train}, batch {cfg.batch_size}); every rank needs ≥ 1: "
                            "use fewer processes or another batch size")
    run_step = _wrap_ddp(modules, step_fn, device)
    bar = tqdm(range(start, epochs), desc=f"{name}", disable=not progress or not dist.is_main(), initial=start,
               total=epochs)
    for epoch in bar:
        for m in modules.values():
            m.train()
        g = torch.Generator().manual_seed(cfg.seed * 100003 + epoch)
        perm = torch.randperm(n_train, generator=g)
        sums: dict[str, float] = {}
        t0 = time.perf_counter()
        for i in range(0, n_train, cfg.batch_size):
            idx = perm[i:i + cfg.batch_size]
            sel = dist.shard(len(idx))  # slice(0, len(idx)) in one process
            n_local = sel.stop - sel.start
            terms = run_step(idx, g, sel)
            L.check_finite(terms)
            loss = L.total_loss(terms, cfg.weights)
            opt.zero_grad(set_to_none=True)
            if dist.active():  # DDP averages over ranks: weight each rank by its share of the batch
                (loss * dist.loss_scale(n_local, len(idx))).backward()
            else:
                loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.clip_norm)
            opt.step()
            sched.step()
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach()) * n_local
            sums["total"] = sums.get("total", 0.0) + float(loss.detach()) * n_local
        sums = dist.all_reduce_sum(sums, device)  # every rank: the global epoch sums
        rec = {"epoch": epoch, "lr": sched.get_last_lr()[0], "seconds": time.perf_counter() - t0,
               "loss": {k: v / n_train for k, v in sums.items()}}
        rec.update(eval_fn())
        history.append(rec)
        score = float(np.mean(rec["val"]["r2"]))
        if score > best["score"]:
            best = {"score": score, "epoch": epoch,
                    "state": {k: {n: t.detach().cpu().clone() for n, t in m.state_dict().items()}
                              for k, m in modules.items()}}
        bar.set_postfix(loss=f"{rec['loss']['total']:.4f}", val_r2=f"{score:.3f}")
        if dist.is_main():
            atomic_torch_save({"modules": {k: m.state_dict() for k, m in modules.items()}, "opt": opt.state_dict(),
                               "sched": sched.state_dict(), "history": history, "best": best, "epoch": epoch},
                              state_path)
            atomic_write_json(state_path.with_name(f"{name}_history.json"), history)
        dist.barrier()  # no rank runs ahead of the state a restart would resume from
    if best["state"] is not None:
        for k, m in modules.items():
            m.load_state_dict(best["state"][k])
    return history


def _augmented(x: torch.Tensor, cfg: TrainConfig, g: torch.Generator) -> torch.Tensor:
    return augment_imu(x, cfg.augment, g) if cfg.augment.enabled else x


def _val_record(model: nn.Module, x: torch.Tensor, y: torch.Tensor, d: torch.Tensor,
                x_host: torch.Tensor | None = None, channels: tuple[str, ...] = CHANNELS) -> dict:
    """Validation metrics (float64, numpy). ``x`` may be on the training device; ``y``, ``d`` and
    ``x_host`` (the same cycles on the CPU, for PCE; default ``x``) are CPU tensors."""
    pred = predict(model, x).numpy()
    m = evaluate(pred, y.numpy(), x=(x if x_host is None else x_host).numpy(), duration=d.numpy(), channels=channels)
    return {"val": {"r2": m["r2"], "rmse": m["rmse"], "pce": m["pce"]}}


def _load_teacher(path: Path, key: str, fp: str, channels: tuple[str, ...] = CHANNELS) -> tuple[Teacher | None, str]:
    """(teacher, why) — the teacher at ``path`` if it was trained under ``key`` on data ``fp`` with
    input ``channels`` (a teacher of another sensor set is never reused)."""
    if not path.exists():
        return None, f"{path}: no such file"
    ck = read_checkpoint(path, expect_format=TEACHER_FORMAT)
    if tuple(ck.get("channels", ())) != tuple(channels):
        return None, f"{path}: trained on {len(ck.get('channels', ()))} channels, this run has {len(channels)}"
    if ck.get("teacher_key") != key:  # checked before building: another version's teacher is skipped, not fatal
        return None, f"{path}: trained under teacher key {ck.get('teacher_key')}, this run needs {key}"
    if ck.get("data") != fp:
        return None, f"{path}: trained on data {ck.get('data')}, this run uses {fp}"
    return teacher_from_checkpoint(ck, path), f"{path}: teacher key {key} and data {fp} match"


def _sync_batchnorm(teacher: Teacher, device: torch.device) -> nn.Module:
    """Under CUDA DDP, BatchNorm over the global batch (SyncBatchNorm); else the teacher as is.
    torch has no CPU SyncBatchNorm: with gloo each rank normalises its shard (pdckd.core.distributed)."""
    if dist.active() and device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(copy.deepcopy(teacher))  # converts in place: a copy
    if dist.active():
        log.warning("teacher BatchNorm under CPU DDP uses per-rank batch statistics (no SyncBatchNorm on CPU)")
    return teacher


def get_teacher(cfg: TrainConfig, data: GaitCycles, out: Path, progress: bool = True, fp: str | None = None,
                device: torch.device = torch.device("cpu")) -> tuple[Teacher, dict]:
    """Reuse a matching teacher (run dir, then shipped models/), else train one and save it.

    The returned info says ``reused`` (path or None) and ``reason``: why it was reused, or why
    each candidate was not — the main job prints it, since a retrain costs minutes to hours.
    ``device``: where the teacher trains and is returned; under torchrun every rank trains it
    (DDP) and rank 0 alone writes ``teacher.pt``."""
    key, fp = cfg.teacher_key(), fp or data_fingerprint(data)
    if cfg.teacher_seed is not None:  # the teacher trains (initialisation, shuffling) as a run of its own seed would
        cfg = replace(cfg, seed=cfg.teacher_seed, teacher_seed=None)
    why = []
    for cand in (out / "teacher.pt", SHIPPED_MODELS / f"teacher_{cfg.teacher_preset}.pt"):
        t, reason = _load_teacher(cand, key, fp, data.channels)
        if t is not None:
            log.info("reusing teacher: %s", reason)
            return t.to(device), {"reused": str(cand), "train_seconds": 0.0, "reason": reason}
        why.append(reason)
    log.info("training the teacher: %s", "; ".join(why))
    torch.manual_seed(cfg.seed)
    tr, va = data.select("train"), data.select("val")
    # the preset's architecture on the data's channels (a sensor subset, pdckd.sensors: fewer inputs)
    teacher = Teacher(replace(TEACHER_PRESETS[cfg.teacher_preset], n_channels=len(data.channels)))
    teacher.set_normalization(*normalization_stats(tr.x, data.channels))
    teacher = teacher.to(device)
    net = _sync_batchnorm(teacher, device)
    xt, yt = torch.from_numpy(tr.x).to(device), torch.from_numpy(tr.y).to(device)  # once per run, not per batch
    xv_host, yv, dv = torch.from_numpy(va.x), torch.from_numpy(va.y), torch.from_numpy(va.duration)
    xv = xv_host.to(device)
    t0 = time.perf_counter()
    hist = _fit("teacher", {"teacher": net}, cfg.teacher_epochs, len(tr), cfg,
                lambda idx, g, sel: {"data": L.data_loss(net(_augmented(xt[idx], cfg, g)[sel]), yt[idx][sel])},
                lambda: _val_record(net, xv, yv, dv, xv_host, data.channels), out / "teacher_state.pt", progress, device)
    secs = time.perf_counter() - t0
    if net is not teacher:  # plain BatchNorm modules again, with the trained weights and running statistics
        teacher.load_state_dict(net.state_dict())
    if dist.is_main():
        _save_teacher(out, teacher, key, fp, hist, secs, data.channels)
    dist.barrier()
    return teacher.eval(), {"reused": None, "train_seconds": secs, "reason": "; ".join(why)}


def _save_teacher(out: Path, teacher: Teacher, key: str, fp: str, hist: list[dict], secs: float,
                  channels: tuple[str, ...] = CHANNELS) -> None:
    save_teacher(out / "teacher.pt", teacher, teacher_key=key, data=fp, history=hist, train_seconds=secs,
                 channels=channels)
    (out / "teacher_state.pt").unlink(missing_ok=True)


def batch_terms(student: Student, physics: PhysicsModel, x: torch.Tensor, d: torch.Tensor, y: torch.Tensor,
                y_teacher: torch.Tensor | None, *, use_phy: bool, gate: str = "none",
                struct: Callable[[], dict[str, torch.Tensor]] | None = None,
                hint: Callable[[torch.Tensor], torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
    """The per-batch loss terms of the student stage.

    Args:
        x: (B, T, C) raw inputs (C = len(physics.channels)), the ``n = len(y)`` labelled cycles first,
            then IMU-only pool cycles.
        d: (B,) durations, s. y: (n, T, J) labels of the labelled cycles only.
        y_teacher: (B, T, J) the teacher's outputs on all B cycles, or None (no KD).
        use_phy, gate: γ·L_phy on all B cycles (pdckd.core.gate.physics_term).
        struct: the parameter-only terms (Fisher, subspace); hint: FitNets' hint on the labelled features.
    Returns:
        name -> scalar term. ``data`` is computed on ``x[:n]`` alone: no pool cycle reaches it.
    """
    n = len(y)
    o = student.forward_all(x)
    terms = {"data": L.data_loss(o["y"][:n], y)}
    if y_teacher is not None:
        terms["kd"] = L.kd_loss(o["y"], y_teacher)
    if struct is not None:
        terms.update(struct())
    if use_phy:
        # τ_S on the joints that have a physics term (all three, or those whose distal IMU is present)
        terms["phy"] = physics_term(gate, physics.on_joints(o["y"]), physics(x, d), x, physics.channels)
    if hint is not None:
        terms["hint"] = hint(o["h"][:n])
    return terms


POOL_TARGETS_FORMAT = "pdckd-pool-targets"


def pool_targets(teacher: Teacher, x_pool: torch.Tensor, out: Path, key: str | None) -> tuple[torch.Tensor, bool]:
    """(teacher outputs (N, T, J) float32 on the pool, cached?): read from ``out/pool_targets.pt`` when
    its key matches, else computed (batches of 256, eval mode) and saved there atomically (rank 0).

    ``key`` names the teacher (its key and training data) and the pool (rounded-value fingerprint),
    never raw float bytes: the same pool and teacher on another machine reuse the file. None: no
    identity known, so nothing is read or written (computed every time)."""
    path = out / "pool_targets.pt"
    if key is not None and path.exists():
        try:
            st = torch.load(path, map_location="cpu", weights_only=True)
            if st.get("format") == POOL_TARGETS_FORMAT and st.get("key") == key and st["y"].shape[0] == len(x_pool):
                return st["y"].float(), True
            log.info("%s: pool targets of another teacher or pool (key %s, need %s): recomputed", path, st.get("key"), key)
        except Exception as e:  # unreadable: recomputed, said
            log.warning("%s: unreadable pool targets (%s): recomputed", path, e)
    with torch.no_grad():
        teacher.eval()
        y = torch.cat([teacher(x_pool[i:i + 256]).float() for i in range(0, len(x_pool), 256)])  # (N, T, J)
    y = dist.broadcast(y).cpu()  # on the device (nccl needs it there), then kept on the CPU like a loaded file
    if dist.is_main() and key is not None:
        atomic_torch_save({"format": POOL_TARGETS_FORMAT, "key": key, "y": y}, path)
    return y, False


def train_student(cfg: TrainConfig, data: GaitCycles, teacher: Teacher, out: Path,
                  progress: bool = True, device: torch.device = torch.device("cpu"), pool=None,
                  pool_key: str | None = None) -> tuple[Student, PhysicsModel, dict]:
    """The student stage on ``device`` (data moved there once). Under torchrun the cached teacher
    outputs and the Fisher diagonal are rank 0's, broadcast, so every rank distils to the same
    targets (pdckd.core.distributed).

    ``pool``: IMU-only cycles (pdckd.data.unlabelled.UnlabelledCycles) trained on with the label-free
    terms (module docstring); ``pool_key`` identifies pool and teacher for the target cache."""
    torch.manual_seed(cfg.seed)
    tr, va = data.select("train"), data.select("val")
    xt, yt, dt = (torch.from_numpy(a).to(device) for a in (tr.x, tr.y, tr.duration))  # once per run
    xv_host, yv, dv = (torch.from_numpy(a) for a in (va.x, va.y, va.duration))
    xv = xv_host.to(device)
    teacher = teacher.to(device)
    student = Student(replace(cfg.student, n_channels=len(data.channels)))  # 24: the preset's config, unchanged
    student.set_normalization(*normalization_stats(tr.x, data.channels))
    student = student.to(device)
    physics = PhysicsModel(robust=cfg.physics == "robust", channels=data.channels).to(device)
    modules: dict[str, nn.Module] = {"student": student, "physics": physics}
    timing: dict[str, float] = {}
    labels_only = cfg.baseline == "larger" or cfg.variant == "M0"
    use_kd = not labels_only
    use_struct = cfg.baseline is None and cfg.variant in ("M2", "M3")
    use_phy = cfg.baseline is None and cfg.variant == "M3"

    y_teacher = z_teacher = None
    # The frozen teacher's outputs on the clean training cycles are computed once. Under re-mount
    # augmentation they are the KD target for every augmented copy of a cycle: the torque does not
    # change when a sensor is re-mounted, and the teacher's clean-input estimate is its best one.
    if use_kd:
        with torch.no_grad():
            teacher.eval()
            outs = [teacher.forward_all(xt[i:i + 256]) for i in range(0, len(xt), 256)]
            y_teacher = dist.broadcast(torch.cat([o["y"] for o in outs]).float())  # (N, T, J)
            if cfg.baseline == "fitnets":
                z_teacher = dist.broadcast(torch.cat([o["z"] for o in outs]).float())  # (N, T, D)
    if use_struct:
        t0 = time.perf_counter()
        fisher = dist.broadcast(teacher_fisher_diag(teacher, xt, yt).to(device))  # (D,)
        timing["fisher_seconds"] = time.perf_counter() - t0
        G_T = dist.broadcast(L.gram(teacher.proj.weight.detach().float().clone()))  # (D, D)
        t0 = time.perf_counter()
        P_T = L.subspace_projector(G_T, cfg.subspace_k)
        timing["svd_seconds"] = time.perf_counter() - t0
    if cfg.baseline == "fitnets":
        modules["regressor"] = L.FitNetsRegressor(cfg.student.hidden, z_teacher.shape[-1]).to(device)
    n_pool = 0 if pool is None else len(pool)
    if n_pool and labels_only:
        raise TrainingError(f"an unlabelled pool needs a label-free loss term; {cfg.variant}"
                            f"{' / ' + cfg.baseline if cfg.baseline else ''} trains on labels only")
    if n_pool:
        if np.isin(pool.split, (1, 2)).any():
            raise DataError("the unlabelled pool holds cycles of validation/test subjects: they must not be trained on")
        if pool.channels != data.channels:  # run() restricts the pool; a direct caller must too
            raise DataError(f"the unlabelled pool has sensors {list(pool.sensors)}, the training cycles "
                            f"{list(data.sensors)}: restrict it first (UnlabelledCycles.with_sensors)")
        xp = torch.from_numpy(pool.x).to(device)  # (P, T, C), once per run
        dp = torch.from_numpy(pool.duration).to(device)
        t0 = time.perf_counter()
        yp, cached = pool_targets(teacher, xp, out, pool_key)
        yp = yp.to(device)
        timing.update(pool_targets_seconds=time.perf_counter() - t0, pool_targets_cached=cached, pool_cycles=n_pool)

    def struct() -> dict[str, torch.Tensor]:
        G_S = L.gram(student.adapter.weight)
        return {"fisher": L.fisher_gram_loss(G_S, G_T, fisher), "subspace": L.subspace_loss(G_S, G_T, P_T)}

    def step(idx: torch.Tensor, g: torch.Generator, sel: slice) -> dict[str, torch.Tensor]:
        xb = _augmented(xt[idx], cfg, g)[sel]  # augment the global batch, keep this rank's shard
        if n_pool:  # as many pool cycles as labelled ones, from the same seeded generator (resumable)
            pidx = torch.randint(n_pool, (len(idx),), generator=g)
            xpb = _augmented(xp[pidx], cfg, g)[sel]
            pidx = pidx[sel]
        idx = idx[sel]
        x, d = xb, dt[idx]
        yteach = y_teacher[idx] if use_kd else None
        if n_pool:
            x, d = torch.cat([xb, xpb]), torch.cat([d, dp[pidx]])
            yteach = torch.cat([yteach, yp[pidx]]) if use_kd else None
        hint = None
        if cfg.baseline == "fitnets":
            hint = lambda h: L.fitnets_loss(modules["regressor"], h, z_teacher[idx])  # noqa: E731
        return batch_terms(student, physics, x, d, yt[idx], yteach, use_phy=use_phy, gate=cfg.physics_gate,
                           struct=struct if use_struct else None, hint=hint)

    t0 = time.perf_counter()
    hist = _fit("student", modules, cfg.student_epochs, len(tr), cfg, step,
                lambda: _val_record(student, xv, yv, dv, xv_host, data.channels), out / "student_state.pt", progress,
                device)
    timing["train_seconds"] = time.perf_counter() - t0
    return student.eval(), physics.eval(), {"history": hist, "timing": timing}


def _resolve_pool(cfg: TrainConfig, data_desc: dict | None, pool, progress: bool):
    """(pool, its description) for ``cfg.unlabelled``: the given ``pool`` (an (UnlabelledCycles, desc)
    pair, e.g. from the CLI, which also holds the --data import's NaN-moment cycles) or resolved here."""
    if cfg.unlabelled is None:
        if pool is not None:
            raise TrainingError("a pool was given but cfg.unlabelled is None: set it to the pool's SPEC, so the "
                                "run key and the checkpoint record what was trained on")
        return None, None
    if pool is not None:
        return pool
    from pdckd.data.pool import resolve_pool

    d = data_desc or {}
    return resolve_pool(cfg.unlabelled, size=d.get("size", cfg.data_size), seed=int(d.get("seed", 0)), progress=progress)


def _pool_on_channels(pool, desc: dict, data: GaitCycles):
    """The pool on the training cycles' channels: as is, restricted when it has more sensors (its
    description then says which and carries the restricted pool's fingerprint), refused otherwise.

    Raises:
        DataError: the pool lacks a sensor the training cycles have (the message names both sets).
    """
    if pool.channels == data.channels:
        return pool, desc
    missing = [s for s in data.sensors if s not in pool.sensors]
    if missing:
        raise DataError(f"--unlabelled {desc.get('spec', '')}: the pool has sensors {list(pool.sensors)}, the training "
                        f"cycles {list(data.sensors)}; it lacks {missing} (train on what both have, e.g. --sensors "
                        f"{','.join(s for s in data.sensors if s in pool.sensors) or '...'})")
    from pdckd.data.unlabelled import pool_fingerprint

    sub = pool.with_sensors(data.sensors)
    return sub, {**desc, "sensors": list(sub.sensors), "fingerprint": pool_fingerprint(sub)}


def _external_metrics(external, models: dict[str, nn.Module], channels: tuple[str, ...] = CHANNELS) -> dict:
    """metrics.json's ``external``: every metric of each model on the external population, and the
    95 % subject-bootstrap intervals of R² (pdckd.core.metrics.subject_bootstrap_r2), paired for
    teacher − student. The population is restricted to the training ``channels`` (a sensor subset:
    :meth:`GaitCycles.with_sensors`; the synthetic population always has all four IMUs)."""
    from pdckd.sensors import segments_of

    from .metrics import subject_bootstrap_r2

    c = external.cycles
    if c.channels != tuple(channels):
        c = c.with_sensors(segments_of(channels))
    preds = {name: predict(m, torch.from_numpy(c.x)).numpy() for name, m in models.items()}
    res = {name: evaluate(p, c.y, x=c.x, duration=c.duration, channels=c.channels) for name, p in preds.items()}
    ci = subject_bootstrap_r2(c.y, preds, c.subject, pairs=(("teacher", "student"),) if len(preds) > 1 else ())
    return {"population": {"fingerprint": external.fingerprint, "size": external.size,
                           "subjects": len(external.subjects), "first_subject": int(external.subjects[0]),
                           "cycles": len(c), **({} if c.channels == CHANNELS else {"sensors": list(c.sensors)})},
            **res, "r2_ci95": ci}


def run(cfg: TrainConfig, data: GaitCycles, out: str | os.PathLike, *, data_desc: dict | None = None,
        progress: bool = True, device: torch.device | str = "cpu", amp: bool = False, pool=None,
        external="auto") -> dict:
    """Teacher (reused or trained) → student → ``out/student.pt`` + ``out/metrics.json``.

    Args:
        pool: ``(UnlabelledCycles, description)`` for ``cfg.unlabelled``, or None to resolve the SPEC
            here (pdckd.data.unlabelled.resolve_pool; ``data`` needs the pair from the import).
        external: the external test population (pdckd.data.population.Population), None for none,
            or ``"auto"``: the one that belongs to ``data_desc`` (synthetic data; none for recordings).
            It is evaluated only, never trained or selected on; metrics.json reports it as ``external``
            beside ``test``.
        device: where both stages train (pdckd.core.device.select_device resolves ``auto``); the data
            are moved there once. Checkpoints are always saved with CPU tensors.
        amp: bf16 autocast of the teacher's CNN and attention (dtype policy: pdckd.core.device).
            Under torchrun (pdckd.core.distributed) every rank calls this; only rank 0 writes files.
    """
    out = Path(out)
    device = torch.device(device)
    if dist.is_main():
        out.mkdir(parents=True, exist_ok=True)
    dist.barrier()
    t_all = time.perf_counter()
    fp = data_fingerprint(data, data_desc)
    if isinstance(external, str):
        if external != "auto":
            raise ValueError(f"external must be a Population, None or 'auto', got {external!r}")
        from pdckd.data.population import external_for

        external = external_for(data_desc, progress=progress)
    if cfg.physics_gate != "none":
        from .gate import GATE_CHANNEL, has_gate_channel

        if not has_gate_channel(data.channels):
            raise TrainingError(f"--physics-gate {cfg.physics_gate} detects swing from the foot gyroscope "
                                f"({GATE_CHANNEL}); the training cycles have sensors {list(data.sensors)}, no foot "
                                "IMU: use --physics-gate none, or train on a sensor set with the foot")
    pool_cycles, pool_desc = _resolve_pool(cfg, data_desc, pool, progress)
    pool_key = None
    if pool_cycles is not None:
        from pdckd.data.unlabelled import check_disjoint

        pool_cycles, pool_desc = _pool_on_channels(pool_cycles, pool_desc, data)
        ext_x = None
        if external is not None:
            ec = external.cycles
            ext_x = (ec if ec.channels == data.channels else ec.with_sensors(data.sensors)).x
        check_disjoint(pool_cycles, {"validation": data.select("val").x, "test": data.select("test").x,
                                     "external": ext_x})
        pool_key = hashlib.sha256(json.dumps({"teacher": cfg.teacher_key(), "data": fp,
                                              "pool": pool_desc["fingerprint"]}).encode()).hexdigest()[:16]
    with amp_enabled(amp):
        teacher, tinfo = get_teacher(cfg, data, out, progress, fp=fp, device=device)
        student, physics, sinfo = train_student(cfg, data, teacher, out, progress, device, pool=pool_cycles,
                                                pool_key=pool_key)
    te = data.select("test")
    xte, yte = torch.from_numpy(te.x), te.y
    res, by_cond = {}, {}
    for name, model in (("student", student), ("teacher", teacher)):
        pred = predict(model, xte).numpy()
        res[name] = evaluate(pred, yte, x=te.x, duration=te.duration, channels=data.channels)
        if any(getattr(te, c) is not None for c in CONDITIONS) and len(te):
            by_cond[name] = by_condition(pred, yte, te)  # R² per speed bin / incline / step height
    metrics = {"config": cfg.to_dict(), "run_key": cfg.run_key(), "data": data_desc or {},
               "data_fingerprint": fp, "test": res,
               "n_cycles": {s: int((data.split == i).sum()) for i, s in enumerate(("train", "val", "test"))},
               "teacher": tinfo, "timing": {**sinfo["timing"], "total_seconds": time.perf_counter() - t_all},
               "best_epoch": int(np.argmax([np.mean(h["val"]["r2"]) for h in sinfo["history"]])),
               "runtime": {"device": str(device), "amp": bool(amp), "world_size": dist.world_size()}}
    if by_cond:
        metrics["by_condition"] = by_cond
    if data.channels != CHANNELS:  # a sensor subset: which IMUs, and which joints had a physics term
        metrics["sensors"] = {"sensors": list(data.sensors), "channels": list(data.channels),
                              "physics_joints": list(physics.joints),
                              "no_physics_term": {j: f"no {JOINT_DISTAL_SEGMENT[j]} IMU" for j in JOINTS
                                                  if j not in physics.joints}}
    if external is not None:
        metrics["external"] = _external_metrics(external, {"student": student, "teacher": teacher}, data.channels)
    if pool_desc is not None:
        metrics["unlabelled"] = pool_desc
    if dist.is_main():
        save_student(out / "student.pt", student, physics={**physics.state(), "gate": cfg.physics_gate}, metrics=metrics,
                     train={"config": cfg.to_dict(), "data": data_desc or {}}, channels=data.channels)
        atomic_write_json(out / "metrics.json", metrics)
        (out / "student_state.pt").unlink(missing_ok=True)
    dist.barrier()
    return metrics
