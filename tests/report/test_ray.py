"""--executor ray (pdckd.report.ray_exec) on a local Ray with 2 CPUs: quick-preset runs as tasks give the
local executor's metrics bit for bit, files come back to the driver when no filesystem is shared, a
killed task is retried once and then reported while the rest goes on, and a rerun reuses what finished.

One Ray for the module (starting one costs ~10 s here); each task is a fresh worker process (~3 s of
imports on this machine). Runs: hidden 8, 1 epoch, the quick teacher with 1 epoch.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import ray

from pdckd.report import pareto
from pdckd.report import ray_exec as rx
from pdckd.report.jobs import Job

FRONT = dict(hiddens=[8], variants=["M0", "M3"], seeds=[0], preset="quick", epochs=1, data_spec="synthetic",
             teacher_epochs=1, threads=1)  # the pools of the Ray tasks (--threads 1): the same arithmetic
CLI = ["--hidden", "8", "--variants", "M0", "M3", "--seeds", "1", "--preset", "quick", "--epochs", "1",
       "--teacher-epochs", "1", "--runs", "20", "--threads", "1", "--executor", "ray"]


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """A local Ray with 2 CPUs for the module; ray_exec.execute uses it (and leaves it running). Its
    workers at the test's priority, as ray_exec.connect starts a local Ray (its docstring: why)."""
    os.environ.setdefault("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


def _metrics(d: Path) -> dict:
    return json.loads((d / "metrics.json").read_text())


class _Killer(threading.Thread):
    """SIGKILLs the worker of a run's task when its task.json shows one of the listed attempts."""

    def __init__(self, plan: dict[Path, set[int]]):
        super().__init__(daemon=True)
        self.plan, self.killed, self.stop = plan, [], threading.Event()

    def run(self):
        while not self.stop.is_set():
            for d, attempts in self.plan.items():
                try:
                    t = json.loads((d / "task.json").read_text())
                except (OSError, ValueError):
                    continue
                if t["attempt"] in attempts and all((k[0], k[1]) != (d, t["attempt"]) for k in self.killed):
                    try:
                        os.kill(t["pid"], signal.SIGKILL)
                        self.killed.append((d, t["attempt"], t["pid"]))
                    except ProcessLookupError:  # finished already: the test then fails on the counts
                        pass
            time.sleep(0.02)


@pytest.fixture(scope="module")
def study(tmp_path_factory, local_ray):
    """The same two runs (M0, M3 at hidden 8, seed 0) three ways:

    * ``local``: the local executor (pdckd.report.pareto.train_fronts, in this process);
    * ``first``: ``pdckd-bench pareto --executor ray`` with M0's first attempt killed (so it is
      retried) and both of M3's attempts killed (so it is reported missing);
    * ``second``: the same command again, its tasks forced to work in their node's scratch copy as
      on a cluster without a shared filesystem (the driver writes what they return)."""
    tmp = tmp_path_factory.mktemp("ray")
    local = pareto.train_fronts(out=tmp / "local", **FRONT)
    out = tmp / "p"
    m0, m3 = out / "seed0" / "M0" / "h8", out / "seed0" / "M3" / "h8"
    killer = _Killer({m0: {1}, m3: {1, 2}})
    killer.start()
    cap = pytest.MonkeyPatch()
    o, e = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            rc1 = pareto.main([*CLI, "--out", str(out), "--json", str(tmp / "a.json")])
    finally:
        killer.stop.set()
        killer.join()
    first = {"rc": rc1, "killed": killer.killed, "out": o.getvalue(), "err": e.getvalue(), "doc": json.loads((tmp / "a.json").read_text()),
             "m0_task": json.loads((m0 / "task.json").read_text()), "m0_mtime": (m0 / "metrics.json").stat().st_mtime_ns,
             "m3_done": (m3 / "metrics.json").exists()}
    real = rx.execute
    cap.setattr(rx, "execute", lambda *a, **kw: real(*a, **{**kw, "shared_fs": False}))
    o, e = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            rc2 = pareto.main([*CLI, "--out", str(out), "--json", str(tmp / "b.json")])
    finally:
        cap.undo()
    second = {"rc": rc2, "doc": json.loads((tmp / "b.json").read_text()), "out": o.getvalue(), "err": e.getvalue()}
    yield {"local": local, "out": out, "m0": m0, "m3": m3, "first": first, "second": second}
    shutil.rmtree(rx.scratch_dir(rx.study_id(out.resolve())), ignore_errors=True)


def test_ray_tasks_give_the_local_executors_metrics(study):
    """Same seed, data and thread count: the same arithmetic, so the test metrics are equal exactly
    (no tolerance), for the run retried in place (M0) and the one run in scratch (M3)."""
    for v, d in (("M0", study["m0"]), ("M3", study["m3"])):
        a, b = _metrics(study["local"][(v, 8, 0)]), _metrics(d)
        assert sorted(a) == sorted(b), v
        assert a["test"] == b["test"] and a["by_condition"] == b["by_condition"] and a["run_key"] == b["run_key"], v
    r2 = {r["variant"]: r["r2_by_seed"] for r in study["second"]["doc"]["fronts"]}
    # the fronts' accuracy is the external population's (issue 20), the run's own metrics' number
    ext = {v: _metrics(study["local"][(v, 8, 0)])["external"]["student"]["r2"] for v in ("M0", "M3")}
    assert r2 == {v: {"0": float(np.mean(ext[v]))} for v in ("M0", "M3")}


def test_a_killed_task_is_retried_once_then_reported_while_the_study_goes_on(study):
    f = study["first"]
    assert sorted((d.parent.name, a) for d, a, _ in f["killed"]) == [("M0", 1), ("M3", 1), ("M3", 2)]
    assert f["rc"] == 1  # fronts written, a run missing
    (miss,) = f["doc"]["accuracy"]["missing"]
    assert (miss["variant"], miss["hidden"], miss["seed"], miss["attempts"]) == ("M3", 8, 0, 2)
    assert "WorkerCrashedError" in miss["error"] and "after 2 attempts" in miss["error"]
    assert [(r["variant"], r["hidden"]) for r in f["doc"]["fronts"]] == [("M0", 8)]  # built without M3
    assert f["m0_task"]["attempt"] == 2 and f["m0_task"]["shared_fs"] is True  # retried, in place
    assert not f["m3_done"]
    assert "MISSING M3 hidden 8 seed 0 (2 attempt(s)): WorkerCrashedError" in f["out"]
    assert "failed 1" in f["err"]  # the driver's one bar: done / total, running, failed


def test_the_rerun_reuses_finished_runs_and_ships_files_without_a_shared_filesystem(study):
    s, out = study["second"], study["out"]
    assert s["rc"] == 0 and s["doc"]["accuracy"]["missing"] == []
    assert "1 of 2 runs and 0 teacher(s) to train" in s["err"]  # M0 and the seed's teacher reused
    assert (study["m0"] / "metrics.json").stat().st_mtime_ns == study["first"]["m0_mtime"]  # reused, not retrained
    task = json.loads((study["m3"] / "task.json").read_text())
    assert task["attempt"] == 1 and task["shared_fs"] is False  # ran in scratch; the driver wrote its files
    assert (study["m3"] / "student.pt").is_file() and (study["m3"] / "job.json").is_file()
    # one teacher for the seed, trained once by its own task (first pass); both runs hold a link to it:
    # M0 linked in place, M3's came back from its scratch copy as a link, not 2 MB of bytes
    (tdir,) = (out / "teachers").iterdir()
    ino = (tdir / "teacher.pt").stat().st_ino
    assert [(d / "teacher.pt").stat().st_ino for d in (study["m0"], study["m3"])] == [ino, ino]
    # the scratch copy keeps only inputs (data, teacher) for later tasks on the node, no run files
    scratch = rx.scratch_dir(rx.study_id(out.resolve()))
    assert not [p for p in (scratch / "seed0").rglob("*") if p.is_file()]


def test_a_job_that_raises_is_retried_then_reported_with_its_error_and_blocks_its_dependents(tmp_path):
    """A body that raises (a bad argument list: TypeError) runs twice, then its error and log come
    back; a job depending on it never runs and says why; an independent job still finishes."""
    root = tmp_path.resolve()
    bad = Job("teacher/seed0", "teacher", root / "t", ("too", "few"))
    dep = Job("run/seed0", "run", root / "r", ("x",), deps=("teacher/seed0",))
    other = Job("other", "run", root / "o", ("too", "few", "args"))
    res = rx.execute([dep, bad, other], root=root, threads=1)
    assert res["teacher/seed0"].status == "failed" and res["teacher/seed0"].error.startswith("TypeError")
    assert res["teacher/seed0"].record["attempts"] == 2 and "Traceback" in res["teacher/seed0"].record["traceback"]
    assert res["run/seed0"].error.startswith("not run: teacher/seed0 failed (TypeError")
    assert res["run/seed0"].record["attempts"] == 0 and not (root / "r").exists()
    assert res["other"].status == "failed" and res["other"].record["attempts"] == 2


def test_a_cluster_that_cannot_fit_one_task_is_refused(tmp_path):
    with pytest.raises(rx.ExecutorError, match="no Ray node has the 3 CPU"):
        rx.execute([Job("a", "run", tmp_path / "a", ())], root=tmp_path, threads=3)
    with pytest.raises(rx.ExecutorError, match="1 GPU"):
        rx.execute([Job("a", "run", tmp_path / "a", ())], root=tmp_path, threads=1, device="cuda")


def test_returned_files_are_written_with_the_done_markers_last(tmp_path, monkeypatch):
    """A driver killed while writing a run's files must never leave metrics.json without the files
    it vouches for: store() writes it (and the other done-checked files) after everything else."""
    written = []
    monkeypatch.setattr(rx, "atomic_write_bytes", lambda p, b: written.append(Path(p).name))
    rx.store(tmp_path, {"r/metrics.json": ("bytes", b"{}"), "r/student.pt": ("bytes", b"x"),
                        "r/student_history.json": ("bytes", b"[]"), "r/log.txt": ("bytes", b"")})
    assert written == ["log.txt", "student_history.json", "student.pt", "metrics.json"]


@pytest.mark.slow
def test_pdckd_report_on_ray_runs_every_job_as_a_task(tmp_path):
    """pdckd-report --executor ray, quick preset, 1 seed (7 runs + a teacher, ~2.5 min on the loaded
    2-core machine): every run ok, each ran as a Ray task (task.json), one teacher for the seed."""
    from pdckd.report.cli import main

    out = tmp_path / "r"
    rc = main(["--preset", "quick", "--seeds", "1", "--student-epochs", "1", "--teacher-epochs", "1", "--bench", "off",
               "--no-progress", "--executor", "ray", "--out", str(out)])
    assert rc == 0
    R = json.loads((out / "report.json").read_text())
    assert R["executor"]["name"] == "ray" and len(R["runs"]) == 7
    assert {(r["status"], r["attempts"]) for r in R["runs"].values()} == {("ok", 1)}
    assert len(list((out / "teachers").iterdir())) == 1
    for r in R["runs"].values():
        assert json.loads((out / r["dir"] / "task.json").read_text())["name"] == r["name"]
