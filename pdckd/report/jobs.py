"""Running ``pdckd-report``'s specs: the job bodies (teacher, student run, costs) and a process pool in
which one crashing job cannot take the others down.

Each job runs in its own process, forked from a forkserver that has torch imported but never ran a
torch op (fork after OpenMP threads exist can hang); a fresh process per job also makes its peak
RSS (``getrusage``) that job's own figure. A job writes its output to ``log.txt`` and its outcome
to ``job.json`` in its directory (pdckd.report.protocol's layout); a process that dies without an
outcome is recorded as failed with the tail of its log. Besides training, a run job evaluates what
the tables need beyond train.run's metrics (``extras.json``: per activity, noise sensitivity,
learned physics, curves).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import resource
import signal
import sys
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pdckd.core.config import TrainConfig
from pdckd.io import atomic_copy, atomic_write_json
from pdckd.schema import ACTIVITIES

from .protocol import EXTRAS_VERSION, NOISE_SEED, NOISE_SIGMAS, load_data, read_json, teacher_dir, teacher_done

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------- measurements


def _status_mb(field: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def rss_mb() -> float | None:
    """Current resident set size of this process, MB (Linux /proc; None elsewhere)."""
    return _status_mb("VmRSS:")


_PEAK_RESET = False  # reset_peak_rss() succeeded: the peak counts from then on (VmHWM), not from process start


def reset_peak_rss() -> bool:
    """Start this process's peak-RSS count afresh, for a process that runs several jobs one after
    another (a Ray worker) so that each job's peak is its own. Linux ≥ 4.0: writing ``5`` to
    ``/proc/self/clear_refs`` resets VmHWM. False where that is not possible (the peak is then the
    process's since its start; ``job.json`` says which: ``peak_rss_scope``)."""
    global _PEAK_RESET
    try:
        with open("/proc/self/clear_refs", "w") as f:  # a kernel control file, not an output: no atomic write
            f.write("5")
        _PEAK_RESET = True
    except OSError:
        pass
    return _PEAK_RESET


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (since :func:`reset_peak_rss` if it was
    reset), MB (Linux reports ru_maxrss in KiB)."""
    if _PEAK_RESET and (v := _status_mb("VmHWM:")) is not None:
        return v
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def curve_indices(activity: np.ndarray) -> list[tuple[str, int]]:
    """Test cycles shown as torque curves: the first test cycle of each activity present."""
    out = []
    for a, name in enumerate(ACTIVITIES):
        idx = np.flatnonzero(activity == a)
        if idx.size:
            out.append((name, int(idx[0])))
    return out


def per_activity(pred: np.ndarray, cycles) -> dict[str, dict]:
    """``evaluate`` on each activity's test cycles (PCE's rigid body fitted per activity subset)."""
    from pdckd.core.metrics import evaluate

    res = {}
    for a, name in enumerate(ACTIVITIES):
        m = cycles.activity == a
        if m.any():
            res[name] = {"n_cycles": int(m.sum()),
                         **evaluate(pred[m], cycles.y[m], x=cycles.x[m], duration=cycles.duration[m],
                                    channels=cycles.channels)}
    return res


def noise_sensitivity(student, cycles, sigmas=NOISE_SIGMAS, seed: int = NOISE_SEED) -> dict:
    """Table A4: x + σ·std_c·ε at inference, ε ~ N(0, 1) per sample and channel, std_c the student's
    training-split std of channel c (its normalisation), so σ is in normalised units.

    PCE uses the design Φ of the CLEAN IMU: it then changes only through the prediction, the way
    RMSE does (a noisy Φ would mix the noise of the check into the quantity checked).
    """
    import torch

    from pdckd.core.metrics import evaluate
    from pdckd.core.train import predict

    std = student.in_std.detach().numpy().astype(np.float64)  # (C,)
    eps = np.random.default_rng(seed).standard_normal(cycles.x.shape)  # (N, T, C)
    rows = []
    for s in sigmas:
        xn = (cycles.x + s * eps * std).astype(np.float32)
        pred = predict(student, torch.from_numpy(xn)).numpy()
        m = evaluate(pred, cycles.y, x=cycles.x, duration=cycles.duration, channels=cycles.channels)
        rows.append({"sigma": float(s), **{k: m[k] for k in ("r2", "rmse", "pce", "peak_error_mean")}})
    return {"sigmas": [float(s) for s in sigmas], "seed": seed, "rows": rows,
            "pce_design": "clean IMU (noise enters through the prediction only)"}


# ----------------------------------------------------------------------------------- job bodies


def _teacher_job(cfg: TrainConfig, data_path: str, fp: str, tdir: str, device: str = "cpu") -> dict:
    import torch

    from pdckd.core.device import select_device
    from pdckd.core.flops import count_params
    from pdckd.core.metrics import evaluate
    from pdckd.core.config import teacher_seed_of
    from pdckd.core.train import get_teacher, predict

    d = Path(tdir)
    data = load_data(data_path)
    t0 = time.perf_counter()
    teacher, tinfo = get_teacher(cfg, data, d, progress=False, fp=fp, device=select_device(device))
    if tinfo.get("reused") and Path(tinfo["reused"]) != d / "teacher.pt":  # shipped teacher: share a copy
        atomic_copy(Path(tinfo["reused"]), d / "teacher.pt")
    te = data.select("test")
    pred = predict(teacher, torch.from_numpy(te.x)).numpy()  # (N, T, J)
    idx = curve_indices(te.activity)
    info = {"teacher_key": cfg.teacher_key(), "data_fingerprint": fp, "seed": teacher_seed_of(cfg.to_dict()),
            "teacher_preset": cfg.teacher_preset, "teacher_epochs": cfg.teacher_epochs,
            "train_seconds": tinfo["train_seconds"], "reused": tinfo["reused"], "params": count_params(teacher),
            "test": evaluate(pred, te.y, x=te.x, duration=te.duration, channels=te.channels),
            "per_activity": per_activity(pred, te),
            "curves": {"cycles": [{"activity": a, "index": i, "pred": pred[i]} for a, i in idx]},
            "wall_seconds": time.perf_counter() - t0, "peak_rss_mb": peak_rss_mb()}
    atomic_write_json(d / "info.json", info)
    return {"trained": tinfo["reused"] is None}


def _run_job(cfg: TrainConfig, data_path: str, fp: str, rdir: str, tdir: str, desc: dict, device: str = "cpu",
             extras: bool = True, *, start_rss: float | None = None) -> dict:
    """One student run in ``rdir`` with the seed's teacher from ``tdir`` (hard-linked in); ``extras``:
    also the evaluations pdckd-report's tables need (``extras.json``; pdckd-bench pareto needs none)."""
    from pdckd.core import train
    from pdckd.core.device import select_device

    d = Path(rdir)
    data = load_data(data_path)
    trained = False
    if not (d / "metrics.json").is_file():
        t_teacher = Path(tdir) / "teacher.pt"
        if t_teacher.is_file() and not (d / "teacher.pt").exists():
            _link(t_teacher, d / "teacher.pt")
        t0 = time.perf_counter()
        metrics = train.run(cfg, data, d, data_desc=desc, progress=False, device=select_device(device))
        atomic_write_json(d / "resources.json", {"peak_rss_mb": peak_rss_mb(), "start_rss_mb": start_rss,
                                           "wall_seconds": time.perf_counter() - t0, "pid": os.getpid(),
                                           "torch_threads": _torch_threads()})
        trained = True
        if metrics["teacher"].get("reused") is None:
            log.warning("run %s trained its own teacher (shared teacher missing or stale)", d.name)
    if extras:
        atomic_write_json(d / "extras.json", compute_extras(data, d))
    return {"trained": trained}


def compute_extras(data, d: Path) -> dict:
    """Evaluations beyond train.run's: per activity, noise sensitivity, learned physics, curves."""
    import torch

    from pdckd.core.checkpoint import load_student
    from pdckd.core.train import predict

    student, ck = load_student(d / "student.pt")
    te = data.select("test")
    pred = predict(student, torch.from_numpy(te.x)).numpy()  # (N, T, J)
    phys = ck.get("physics") or {}
    return {"version": EXTRAS_VERSION,
            "per_activity": per_activity(pred, te),
            "noise": noise_sensitivity(student, te),
            "physics": {k: phys[k] for k in ("variant", "I", "L", "g", "inertia_scale", "eps") if k in phys},
            "curves": {"cycles": [{"activity": a, "index": i, "pred": pred[i]} for a, i in curve_indices(te.activity)]}}


def _costs_job(student_ckpt: str, teacher_ckpt: str, data_path: str, fp: str, cdir: str,
               bench: dict | None, threads: int) -> dict:
    """Table 2: params and FLOPs (two methods each, pdckd.core.flops), latency and FPS from pdckd.bench
    on the exported student (onnxruntime) and on both models in PyTorch."""
    from pdckd.bench.backends import load_teacher_module
    from pdckd.core.checkpoint import load_student
    from pdckd.core.flops import model_cost

    d = Path(cdir)
    student, _ = load_student(student_ckpt)
    teacher = load_teacher_module(Path(teacher_ckpt))
    res: dict[str, Any] = {"student_checkpoint": student_ckpt, "teacher_checkpoint": teacher_ckpt,
                           "cost": {"teacher": model_cost(teacher, name="teacher").to_dict(),
                                    "student": model_cost(student, name="student").to_dict()},
                           "export_error": None, "bench_error": None, "latency": {}, "bench_settings": bench}
    if bench is not None:
        model_dir = None
        try:
            from pdckd.export.errors import ParityError
            from pdckd.export.pipeline import ExportConfig, run_export

            data = load_data(data_path)
            for quant in ("dynamic", "none"):
                ecfg = ExportConfig(quantize=quant, threads=threads, plot=False, force=True, max_val_cycles=64,
                                    latency_runs=max(10, bench["runs"] // 10), latency_warmup=3)
                try:
                    run_export(student_ckpt, d / "models", data, cfg=ecfg)
                    res["export_quantize"] = quant
                    break
                except ParityError as e:
                    # int8's accuracy budget is relative to fp32: an undertrained student can miss it, and
                    # Table 2 needs the fp32 graph's latency anyway; say so and export fp32 only
                    if quant == "none":
                        raise
                    res["export_note"] = f"int8 variant failed its parity budget, exported fp32 only: {_first_line(e)}"
                    log.warning("%s", res["export_note"])
            model_dir = d / "models"
        except Exception as e:  # latency of the PyTorch models is still worth having: say why ONNX is missing
            res["export_error"] = _first_line(e)
            log.warning("export failed: %s", res["export_error"])
        try:
            from pdckd.bench import harness

            out = harness.run(model_dir, Path(student_ckpt), Path(teacher_ckpt), harness.BenchSettings(**bench),
                              workdir=d / "work")
            atomic_write_json(d / "bench.json", out.doc)
            for name, e in out.doc["latency"].items():
                b1 = e.get("batch1") or {}
                res["latency"][name] = {
                    "model": e["model"], "engine": e["engine"], "unit": e["unit"], "status": e["status"],
                    "reason": e.get("reason"), "n": b1.get("n"), "p10_us": b1.get("p10_us"), "p50_us": b1.get("p50_us"),
                    "p90_us": b1.get("p90_us"), "p99_us": b1.get("p99_us"),
                    "per_cycle_p50_us": b1.get("per_cycle_p50_us", b1.get("p50_us")),
                    "throughput_items_per_s": (e.get("throughput") or {}).get("items_per_s")}
            res["machine"] = out.doc.get("machine")
        except Exception as e:
            res["bench_error"] = _first_line(e)
            log.warning("bench failed: %s", res["bench_error"])
    atomic_write_json(d / "costs.json", res)
    return {}


_JOB_BODIES: dict[str, Callable[..., dict]] = {"teacher": _teacher_job, "run": _run_job, "costs": _costs_job}


def child_main(kind: str, job_dir: str, args: tuple, threads: int) -> None:
    """Entry point of a job's process: output to ``log.txt``, outcome to ``job.json``."""
    status = run_in_dir(kind, job_dir, args, threads)
    sys.stdout.flush()
    sys.stderr.flush()
    if status["status"] != "ok":
        raise SystemExit(1)  # multiprocessing turns it into the exit code, after its own clean-up


def run_in_dir(kind: str, job_dir: str, args: tuple, threads: int, *, restore_output: bool = False) -> dict:
    """Run one job body in this process with its output going to ``job_dir/log.txt``; write its
    outcome (status, error and traceback if it raised, wall time, peak RSS) to ``job_dir/job.json``
    and return it. Never raises for the job's own failure (KeyboardInterrupt included).

    ``restore_output``: give this process its stdout/stderr back afterwards (a Ray worker, which
    outlives the job; the local pool's process exits after it)."""
    d = Path(job_dir)
    d.mkdir(parents=True, exist_ok=True)
    scope = "job" if restore_output and reset_peak_rss() else "process"  # a fresh process: its peak is the job's
    start_rss = rss_mb()
    logf = open(d / "log.txt", "a", buffering=1)
    saved = (os.dup(1), os.dup(2)) if restore_output else None
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(logf.fileno(), 1)
    os.dup2(logf.fileno(), 2)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr, force=True)
    t0 = time.perf_counter()
    try:
        import torch
        from threadpoolctl import threadpool_limits

        torch.set_num_threads(threads)
        kw = {"start_rss": start_rss} if kind == "run" else {}
        # BLAS/OpenMP pools at ``threads`` here too, not only through BLAS_ENV: a forkserver started
        # earlier in the caller keeps its environment, and a BLAS pool of another size sums in another
        # order (the teacher's last float bits then differ between the local pool and a Ray task)
        with threadpool_limits(limits=threads):
            out = _JOB_BODIES[kind](*args, **kw)
        status = {"status": "ok", **out}
    except BaseException as e:  # report every failure, KeyboardInterrupt included
        traceback.print_exc()
        status = {"status": "failed", "error": _first_line(e), "traceback": traceback.format_exc()}
    status.update(wall_seconds=time.perf_counter() - t0, peak_rss_mb=peak_rss_mb(), start_rss_mb=start_rss,
                  pid=os.getpid(), threads=threads, peak_rss_scope=scope if restore_output else "job")
    atomic_write_json(d / "job.json", status)
    sys.stdout.flush()
    sys.stderr.flush()
    if saved is not None:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
    logf.close()
    return status


# ----------------------------------------------------------------------------------- the pool


@dataclass
class Job:
    name: str
    kind: str  # "teacher" | "run" | "costs"
    dir: Path
    args: tuple
    estimate_s: float = 0.0  # for ordering: the longest jobs start first
    target: Callable | None = None  # tests only: run this instead of child_main
    target_args: tuple = ()
    history: tuple[str, int] | None = None  # (history file in dir, total epochs): progress of a long job
    # for executors that schedule a graph (pdckd.report.ray_exec); the local pool runs jobs in the order given
    deps: tuple[str, ...] = ()  # names of jobs whose output directories this job reads (its seed's teacher)
    inputs: tuple[Path, ...] = ()  # files it reads that no job of this call writes (the staged data, a cached teacher)

    def epochs_done(self) -> int | None:
        if self.history is None:
            return None
        try:
            return len(read_json(self.dir / self.history[0]))
        except (OSError, ValueError):  # not written yet, or being replaced right now
            return 0


def teacher_jobs(out: Path, teachers: dict[int, TrainConfig], fp: str, data_path: Path, device: str, *,
                 estimate_s: float, history: bool) -> tuple[list[Job], dict[int, str]]:
    """The teacher jobs of a study (``pdckd-report``, ``pdckd-bench pareto``): one per teacher directory
    still to train, not one per seed, so a teacher that several seeds share (``--teacher-seed``) trains
    once. ``teachers``: {seed: a config of that seed}. Returns (jobs, {seed: the name of the job that
    trains, or trained, its teacher}); ``history``: the jobs report their epochs (progress)."""
    jobs, names, by_dir = [], {}, {}
    for s, c in teachers.items():
        td = teacher_dir(out, c)
        if td not in by_dir:
            by_dir[td] = f"teacher/seed{s}"
            if not teacher_done(out, c, fp):
                jobs.append(Job(by_dir[td], "teacher", td, (c, str(data_path), fp, str(td), device),
                                estimate_s=estimate_s, inputs=(data_path,),
                                history=("teacher_history.json", c.teacher_epochs) if history else None))
        names[s] = by_dir[td]
    return jobs, names


@dataclass
class Outcome:
    name: str
    status: str  # "ok" | "failed"
    error: str | None = None
    wall_seconds: float | None = None
    record: dict = field(default_factory=dict)


#: BLAS pools of numpy/scipy: a multi-threaded OpenBLAS makes PCE's small lstsq fits far slower on a
#: loaded 2-core machine (measured: docs/results/2026-12-17_docstring_measurements.md#pdckdreportjobs),
#: so the jobs get ``threads``
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _context(threads: int):
    """The forkserver context. Started here, with the BLAS thread variables set for it (the jobs
    inherit them); the caller's environment is restored afterwards. A server already running (an
    earlier call in this process) keeps the settings it started with."""
    from multiprocessing import forkserver

    ctx = mp.get_context("forkserver")
    # preloaded in the server: each job then forks with torch and pdckd imported (fast start) but
    # with no torch thread pool created yet (safe to fork)
    # (torch._dynamo: the first AdamW imports it, 2-3 s per process otherwise)
    ctx.set_forkserver_preload(["torch", "torch._dynamo", "torch.optim", "scipy.signal", "scipy.stats", "pdckd.core.train",
                                "pdckd.core.metrics", "pdckd.core.checkpoint", "pdckd.core.flops", "pdckd.report.jobs"])
    saved = {k: os.environ.get(k) for k in BLAS_ENV}
    os.environ.update({k: str(threads) for k in BLAS_ENV})
    try:
        forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return ctx


def _death_message(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"worker process killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"worker process killed by signal {-code}"
    return f"worker process exited with code {code} without reporting an outcome"


def log_tail(d: Path, n: int = 8) -> str:
    try:
        return "\n".join((d / "log.txt").read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def execute(jobs: list[Job], workers: int, threads: int, *, bar=None,
            on_done: Callable[[Outcome], None] | None = None) -> dict[str, Outcome]:
    """Run ``jobs``, at most ``workers`` at a time, each in its own process. A job that raises or
    whose process dies is recorded as failed; the others go on. Ctrl-C stops every job it started."""
    ctx = _context(threads)
    pending = deque(sorted(jobs, key=lambda j: -j.estimate_s))
    running: dict[int, tuple[Job, Any]] = {}
    results: dict[str, Outcome] = {}
    try:
        while pending or running:
            while pending and len(running) < max(1, workers):
                job = pending.popleft()
                job.dir.mkdir(parents=True, exist_ok=True)
                (job.dir / "job.json").unlink(missing_ok=True)  # never read a previous attempt's outcome
                target, targs = (job.target, job.target_args) if job.target else (child_main, (job.kind, str(job.dir), job.args, threads))
                p = ctx.Process(target=target, args=targs, name=f"pdckd-report:{job.name}", daemon=True)
                p.start()
                running[p.sentinel] = (job, p)
            ready = mp_wait(list(running), timeout=5.0)
            if bar is not None and not ready:  # long jobs: show where each running one is
                bar.set_postfix_str(", ".join(f"{j.name} {j.epochs_done()}/{j.history[1]} ep" if j.history else j.name
                                              for j, _ in running.values()), refresh=True)
            for s in ready:
                job, p = running.pop(s)
                p.join()
                oc = _outcome(job, p.exitcode)
                results[job.name] = oc
                if oc.status != "ok":
                    log.warning("%s failed: %s", job.name, oc.error)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(f"last: {job.name} {oc.status}", refresh=True)
                if on_done is not None:
                    on_done(oc)
    except BaseException:
        for job, p in running.values():
            p.terminate()
        for job, p in running.values():
            p.join(5)
        raise
    return results


def _outcome(job: Job, code: int | None) -> Outcome:
    st = job.dir / "job.json"
    if st.is_file():
        try:
            rec = read_json(st)
        except ValueError:
            rec = {"status": "failed", "error": f"{st}: unreadable outcome file"}
        return Outcome(job.name, rec.get("status", "failed"), rec.get("error"), rec.get("wall_seconds"), rec)
    tail = log_tail(job.dir)
    msg = _death_message(code)
    if not (job.dir / "log.txt").is_file() and job.target is None:
        # child_main never ran: the process died while unpickling the job or importing the caller's
        # __main__ (forkserver re-imports it: a script must guard its work with if __name__ == "__main__")
        msg += " (it died before the job started: is the calling script's __main__ import-safe?)"
    return Outcome(job.name, "failed", msg, None, {"log_tail": tail, "exitcode": code})


# ----------------------------------------------------------------------------------- helpers


def _torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def _first_line(e: BaseException, limit: int = 400) -> str:
    """``Type: message`` on one line (a multi-line message, e.g. ParityError's list, joined by '; ')."""
    s = "; ".join(line.strip() for line in str(e).splitlines() if line.strip())
    s = s if len(s) <= limit else s[:limit - 1] + "…"
    return f"{type(e).__name__}: {s}" if s else type(e).__name__


def _link(src: Path, dst: Path) -> None:
    """Share the seed's teacher: a hard link (no copy of the weights), a copy where links fail.
    Safe to share: training replaces files with os.replace (a new inode), never writes in place."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        atomic_copy(src, dst)
