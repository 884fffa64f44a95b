"""``--executor ray``: a study's jobs (teachers, student runs) as Ray tasks, on this machine or a cluster.

The studies (``pdckd-report``, ``pdckd-bench pareto``) are many independent trainings; this module
hands them to Ray, the scheduler ML clusters already run, instead of the local process pool of
:mod:`pdckd.report.jobs`. The job bodies, the run directories and their done-checks are the same
for both executors; only where a job runs and how its files come back differ.

Contract of :func:`execute`:

* **One job, one task.** Each :class:`~pdckd.report.jobs.Job` is one Ray task asking for
  ``num_cpus=threads`` and, for ``device`` cuda (or auto on a cluster with GPUs), one GPU, so Ray
  packs runs onto the nodes. CPU tasks reuse Ray's worker processes (a fresh one took ~5 s to start
  and import torch on the 2-core machine at load 4, ~18 s at load 12); each job sets its own torch
  threads, limits the BLAS/OpenMP pools to them (threadpoolctl) and starts its peak-RSS count afresh
  (:func:`pdckd.report.jobs.reset_peak_rss`). GPU tasks get a fresh process each (``max_calls=1``),
  so no CUDA context outlives its run.
* **Dependencies.** A job's ``deps`` (the seed's teacher) are passed as the result of the task that
  trains them, so Ray starts a run only after its teacher finished, and a teacher is trained by one
  task only, never twice in parallel. A failed teacher fails its runs without running them
  (recorded as "not run: ..."), the other seeds go on.
* **Files, with or without a shared filesystem.** The driver writes a marker with a random token
  into the study directory. A task that finds that marker at the same path sees the driver's
  filesystem and works in place (the run directories of the local executor, resumable in place).
  A task that does not works in a scratch copy on its node (``$TMPDIR/pdckd-ray/<study id>/``,
  same relative layout): the files it reads (``Job.inputs``: the staged data, a cached teacher) are
  shipped through Ray's object store, and the files it writes come back to the driver in its
  result; the driver writes them atomically into the run directory, the done-marking files
  (``metrics.json``, ``info.json``, ...) last, so a killed driver never leaves a run that looks done
  but is not. A file the task hard-linked to an input (the seed's teacher) comes back as a link.
  Paths recorded inside the outputs (e.g. ``metrics.json``'s ``teacher.reused``) then name the
  scratch copy.
* **Failures.** A task that raises or whose worker dies is retried once (``max_retries=1``,
  ``retry_exceptions=True``); a retry in place resumes from the run's training state. After the
  second failure the job is an :class:`~pdckd.report.jobs.Outcome` with status ``failed`` and the
  error, and the other jobs go on. Every start is counted (``Outcome.record["attempts"]``) and each
  attempt writes ``task.json`` (attempt, pid, node) into its directory.
* **Progress.** One tqdm bar on the driver: jobs done / total, and running / failed in its postfix
  (a small actor counts the starts; Ray itself does not tell a driver when a task starts).

Reruns: the callers skip every job whose directory is done before calling :func:`execute`, so
killing the driver and running the same command again reuses every finished run.

This is the only module of pdckd that imports ray (``tests/test_layers.py``), and only inside its
functions: nothing imports it unless a study runs with ``--executor ray``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import socket
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any, Callable

from pdckd.io import atomic_write_bytes, atomic_write_json, sha256_file

from .errors import ExecutorError
from .jobs import Job, Outcome, _first_line, _link, log_tail, run_in_dir
from .protocol import read_json

log = logging.getLogger(__name__)

#: the driver's marker in the study directory; a task that reads the driver's token there shares its filesystem
MARKER = ".pdckd-ray-driver.json"
#: a failed or killed task runs once more, then it is reported
MAX_RETRIES = 1
#: files the done-checks look at (pdckd.report.protocol, pdckd.report.pareto): the driver writes them last
DONE_LAST = ("teacher.pt", "student.pt", "resources.json", "extras.json", "info.json", "metrics.json", "job.json")


class JobFailed(Exception):
    """A job body failed inside its task (raised so that Ray retries it); carries what the driver reports."""

    def __init__(self, error: str, log_tail: str = "", traceback: str | None = None):
        super().__init__(error, log_tail, traceback)
        self.error, self.log_tail, self.traceback = error, log_tail, traceback

    def __str__(self) -> str:
        return self.error


class _Rel:
    """A path argument under the study directory, resolved on the node (in place or in its scratch copy)."""

    def __init__(self, rel: str):
        self.rel = rel

    def __repr__(self) -> str:
        return f"_Rel({self.rel!r})"


# ----------------------------------------------------------------------------------- the driver


def import_ray():
    """ray, or :class:`ExecutorError` naming the extra that installs it."""
    try:
        import ray
    except ModuleNotFoundError as e:
        raise ExecutorError(f"--executor ray needs the optional dependency {e.name!r}: "
                            "pip install 'pdckd[cluster]'") from None
    return ray


def gpus_per_task(ray, device: str) -> int:
    """1 for ``cuda``/``cuda:N``; for ``auto`` 1 where the cluster has GPUs; else 0."""
    device = str(device).lower()
    if device.startswith("cuda"):
        return 1
    if device == "auto":
        return 1 if ray.cluster_resources().get("GPU", 0) >= 1 else 0
    return 0


def check_capacity(ray, cpus: int, gpus: int) -> dict:
    """The cluster's nodes, or :class:`ExecutorError` if no node can ever run one task (Ray would
    wait forever for an infeasible task instead of failing it)."""
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    fits = [n for n in nodes if n["Resources"].get("CPU", 0) >= cpus and n["Resources"].get("GPU", 0) >= gpus]
    if not fits:
        have = ", ".join(f"{n.get('NodeManagerAddress')}: {n['Resources'].get('CPU', 0):g} CPU, "
                         f"{n['Resources'].get('GPU', 0):g} GPU" for n in nodes) or "no live node"
        raise ExecutorError(f"no Ray node has the {cpus} CPU(s) and {gpus} GPU(s) one run asks for (--threads, "
                            f"--device): {have}")
    return {"nodes": len(nodes), "cpus": sum(n["Resources"].get("CPU", 0) for n in nodes),
            "gpus": sum(n["Resources"].get("GPU", 0) for n in nodes)}


def connect(address: str | None, num_cpus: int | None = None):
    """Join the cluster at ``address`` (``auto`` or ``HOST:PORT``), or start a local Ray with
    ``num_cpus``; an already connected driver (e.g. a test's) is used as is.

    Returns (ray, started): ``started`` tells whether this call connected (and must disconnect)."""
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                          "logging_level": logging.WARNING, "configure_logging": False}
    try:
        if address:
            ray.init(address=address, **kw)
        else:
            # Ray lowers its workers' priority by 15 (to nice 19 from a nice-10 shell) to keep its own
            # daemons responsive; on a machine shared with other work that starves the runs (a quick
            # run's task waited minutes for CPU here, load 11 on 2 cores). The runs are the work: the
            # local Ray's workers keep the driver's priority, as the local executor's processes do.
            os.environ.setdefault("RAY_worker_niceness", "0")
            ray.init(num_cpus=num_cpus, **kw)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        raise ExecutorError(f"cannot start or reach {where}: {_first_line(e)}") from e
    return ray, True


def study_id(root: Path) -> str:
    """Names the study's scratch folder on every node: the driver's host and the study's path."""
    return hashlib.sha256(f"{socket.gethostname()}:{root.resolve()}".encode()).hexdigest()[:16]


def scratch_dir(sid: str) -> Path:
    return Path(tempfile.gettempdir()) / "pdckd-ray" / sid


def execute(jobs: list[Job], *, root: Path, threads: int, device: str = "cpu", address: str | None = None,
            num_cpus: int | None = None, bar=None, on_done: Callable[[Outcome], None] | None = None,
            shared_fs: bool | None = None) -> dict[str, Outcome]:
    """Run ``jobs`` as Ray tasks (module docstring: the contract) and return their outcomes by name.

    Args:
        jobs: every path in their ``args``, ``dir`` and ``inputs`` lies under ``root``; ``deps``
            name jobs of this list (a dependency not in it must be done, its files among ``inputs``).
        root: the study directory on the driver.
        threads: CPUs of each task (its torch threads and BLAS pools).
        device: ``cpu``, ``cuda``/``cuda:N`` (one GPU per task) or ``auto``.
        address: an existing cluster (``auto`` or ``HOST:PORT``); None: a local Ray with ``num_cpus``.
        bar: a tqdm bar advanced once per finished job, its postfix running / failed.
        shared_fs: None (default) lets each task find out (the marker); True/False forces it (tests).

    Raises:
        ExecutorError: ray is missing, the cluster cannot be reached or cannot fit one task.
    """
    root = Path(root).resolve()
    names = {j.name for j in jobs}
    for j in jobs:
        missing = [n for n in j.deps if n not in names]
        if missing:
            log.debug("%s: dependencies %s are done already (their files are inputs)", j.name, missing)
    if not jobs:
        return {}
    ray, started = connect(address, num_cpus)
    token = uuid.uuid4().hex
    try:
        gpus = gpus_per_task(ray, device)
        check_capacity(ray, threads, gpus)
        atomic_write_json(root / MARKER, {"token": token, "host": socket.gethostname(), "pid": os.getpid(),
                                          "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        return _run(ray, jobs, root, threads, device, gpus, token, bar, on_done, shared_fs)
    finally:
        (root / MARKER).unlink(missing_ok=True)
        if started:
            ray.shutdown()


def _run(ray, jobs, root, threads, device, gpus, token, bar, on_done, shared_fs) -> dict[str, Outcome]:
    progress = ray.remote(num_cpus=0)(_Progress).remote()
    task = ray.remote(max_calls=1)(_task_main) if gpus else ray.remote(_task_main)
    puts: dict[Path, tuple[str, Any]] = {}  # one object per input file, shared by every task that reads it
    refs: dict[str, Any] = {}
    by_ref: dict[Any, Job] = {}
    sid = study_id(root)
    for j in _ordered(jobs):
        inputs = {}
        for p in j.inputs:
            p = Path(p).resolve()
            if p not in puts:
                data = p.read_bytes()
                puts[p] = (hashlib.sha256(data).hexdigest(), ray.put(data))
            inputs[_rel(p, root, j)] = (puts[p][0], [puts[p][1]])  # in a list: Ray does not fetch it unless asked
        spec = {"name": j.name, "kind": j.kind, "dir": _rel(j.dir, root, j), "args": _relocate(j.args, root),
                "threads": threads, "device": device, "root": str(root), "token": token, "scratch": sid,
                "shared_fs": shared_fs, "inputs": inputs, "progress": progress}
        deps = [refs[n] for n in j.deps if n in refs]
        ref = task.options(name=j.name, num_cpus=threads, num_gpus=gpus, max_retries=MAX_RETRIES,
                           retry_exceptions=True).remote(spec, *deps)
        refs[j.name] = ref
        by_ref[ref] = j
    results: dict[str, Outcome] = {}
    failed = 0
    pending = dict(by_ref)
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=2.0)
            for ref in ready:
                j = pending.pop(ref)
                oc = _outcome(ray, ref, j, root)
                results[j.name] = oc
                if oc.status != "ok":
                    failed += 1
                    log.warning("%s failed: %s", j.name, oc.error)
                if bar is not None:
                    bar.update(1)
                if on_done is not None:
                    on_done(oc)
            if bar is not None:
                starts = ray.get(progress.snapshot.remote())
                running = sum(1 for j in pending.values() if j.name in starts)
                bar.set_postfix_str(f"running {running}, failed {failed}", refresh=True)
        starts = ray.get(progress.snapshot.remote())
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    by_name = {j.name: j for j in jobs}
    for name, oc in results.items():
        oc.record["attempts"] = len(starts.get(name, []))
        oc.record["starts"] = starts.get(name, [])
        bad = [d for d in by_name[name].deps if d in results and results[d].status != "ok"]
        if oc.status != "ok" and bad:  # failed because its dependency did: it never ran
            oc.error = f"not run: {bad[0]} failed ({results[bad[0]].error})"
            oc.record["blocked_by"] = bad[0]
    return results


def _outcome(ray, ref, job: Job, root: Path) -> Outcome:
    """The job's outcome from its task's result; its returned files written into the study directory."""
    try:
        res = ray.get(ref)
    except ray.exceptions.RayTaskError as e:
        cause = getattr(e, "cause", None)
        if isinstance(cause, JobFailed):
            return Outcome(job.name, "failed", cause.error, None,
                           {"log_tail": cause.log_tail or log_tail(job.dir), "traceback": cause.traceback})
        return Outcome(job.name, "failed", _first_line(cause or e), None, {"log_tail": log_tail(job.dir)})
    except ray.exceptions.RayError as e:  # the worker died (killed, out of memory), the node died, cancelled
        return Outcome(job.name, "failed", f"{_first_line(e)} (after {1 + MAX_RETRIES} attempts)", None,
                       {"log_tail": log_tail(job.dir)})
    store(root, res.pop("files", {}))
    return Outcome(job.name, "ok", None, res.get("wall_seconds"), res)


def store(root: Path, files: dict[str, tuple[str, Any]]) -> None:
    """Write a task's returned files under ``root``, atomically, the done-marking ones last.

    ``files``: {path relative to root: ("bytes", content) | ("link", path relative to root of the
    file it is a hard link of)}."""
    def order(rel: str) -> tuple[int, str]:
        name = Path(rel).name
        return (DONE_LAST.index(name) + 1 if name in DONE_LAST else 0, rel)

    for rel in sorted(files, key=order):
        kind, content = files[rel]
        dst = root / rel
        if kind == "link":
            dst.unlink(missing_ok=True)
            _link(root / content, dst)
        else:
            atomic_write_bytes(dst, content)


def _ordered(jobs: list[Job]) -> list[Job]:
    """Dependencies first (a job's deps are submitted before it), else the order given, longest first."""
    by = {j.name: j for j in jobs}
    out, seen = [], set()

    def visit(j, path=()):
        if j.name in seen:
            return
        if j.name in path:
            raise ExecutorError(f"jobs depend on each other in a circle: {' -> '.join((*path, j.name))}")
        for d in j.deps:
            if d in by:
                visit(by[d], (*path, j.name))
        seen.add(j.name)
        out.append(j)

    for j in sorted(jobs, key=lambda j: -j.estimate_s):
        visit(j)
    return out


def _rel(p, root: Path, job: Job) -> str:
    p = Path(p).resolve()
    try:
        return p.relative_to(root).as_posix()
    except ValueError:
        raise ExecutorError(f"{job.name}: {p} is outside the study directory {root}; a task on another "
                            "node could not find it") from None


def _relocate(args, root: Path):
    """Absolute path arguments under ``root`` -> :class:`_Rel` (resolved on the node); others unchanged
    (the callers build their jobs from the resolved study directory)."""
    out = []
    for a in args:
        if isinstance(a, (str, Path)) and os.path.isabs(a):
            try:
                out.append(_Rel(Path(a).resolve().relative_to(root).as_posix()))
                continue
            except (ValueError, OSError):
                pass
        out.append(a)
    return tuple(out)


# ----------------------------------------------------------------------------------- the task


class _Progress:
    """The starts of every job (one entry per attempt), for the driver's bar and the attempt count."""

    def __init__(self):
        self.starts: dict[str, list[dict]] = {}

    def start(self, name: str, pid: int, node: str) -> int:
        self.starts.setdefault(name, []).append({"pid": pid, "node": node, "time": time.time()})
        return len(self.starts[name])

    def snapshot(self) -> dict[str, list[dict]]:
        return self.starts


def shares_root(root: Path, token: str) -> bool:
    """Does this process see the driver's study directory (its marker, with this run's token)?"""
    try:
        return read_json(root / MARKER).get("token") == token
    except (OSError, ValueError, AttributeError):
        return False


def _task_main(spec: dict, *deps: dict) -> dict:
    """One job in a Ray worker: in place on a shared filesystem, else in the node's scratch copy."""
    import ray

    node = socket.gethostname()
    attempt = ray.get(spec["progress"].start.remote(spec["name"], os.getpid(), node))
    root = Path(spec["root"])
    shared = shares_root(root, spec["token"]) if spec["shared_fs"] is None else bool(spec["shared_fs"])
    base = root if shared else scratch_dir(spec["scratch"])
    d = base / spec["dir"]
    d.mkdir(parents=True, exist_ok=True)
    atomic_write_json(d / "task.json", {"name": spec["name"], "attempt": attempt, "max_attempts": 1 + MAX_RETRIES,
                                        "pid": os.getpid(), "node": node, "shared_fs": shared,
                                        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    shipped: dict[tuple[int, str], str] = {}  # (size, sha256) of each file given to the job -> its path
    if not shared:
        for rel, (sha, box) in spec["inputs"].items():
            p = base / rel
            if not (p.is_file() and sha256_file(p) == sha):  # the same bytes already here (an earlier task): reuse
                atomic_write_bytes(p, ray.get(box[0]))
            shipped[(p.stat().st_size, sha)] = rel
        for dep in deps:
            got = {rel: c for rel, c in dep.get("files", {}).items() if c[0] == "bytes"}
            for rel, (_, content) in got.items():
                sha = hashlib.sha256(content).hexdigest()
                if not ((base / rel).is_file() and sha256_file(base / rel) == sha):  # a task beside it wrote it already
                    atomic_write_bytes(base / rel, content)
                shipped[(len(content), sha)] = rel
    args = tuple(str(base / a.rel) if isinstance(a, _Rel) else a for a in spec["args"])
    from threadpoolctl import threadpool_limits

    # BLAS/OpenMP pools at the task's CPUs (the local pool sets BLAS_ENV before its processes start; a
    # runtime_env with those variables would cost every worker a start through Ray's runtime-env agent)
    with threadpool_limits(limits=spec["threads"]):
        status = run_in_dir(spec["kind"], str(d), args, spec["threads"], restore_output=True)
    if status["status"] != "ok":
        raise JobFailed(status.get("error") or "failed", log_tail(d), status.get("traceback"))
    files = {}
    if not shared:
        files = _collect(d, base, shipped)
        shutil.rmtree(d, ignore_errors=True)  # the driver holds them now; a failed attempt's files stay for the retry
    return {**status, "attempt": attempt, "node": node, "shared_fs": shared, "files": files}


def _collect(d: Path, base: Path, shipped: dict[tuple[int, str], str]) -> dict[str, tuple[str, Any]]:
    """Every file the job left in ``d`` (relative to ``base``): its bytes, or, where it has the bytes
    of a file the job was given (the teacher it hard-linked), a link to that file."""
    sizes = {size for size, _ in shipped}
    out = {}
    for p in sorted(d.rglob("*")):
        if not p.is_file():
            continue
        rel = p.relative_to(base).as_posix()
        size = p.stat().st_size
        src = shipped.get((size, sha256_file(p))) if size in sizes else None
        out[rel] = ("link", src) if src is not None and src != rel else ("bytes", p.read_bytes())
    return out

