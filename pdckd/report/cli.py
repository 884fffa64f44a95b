"""``pdckd-report``: the paper's experiment protocol on our data, as ``report.md`` + ``report.json``.

    pdckd-report --preset {quick,default,paper} --seeds N --out DIR [--workers N] [--threads T]
                 [--data synthetic|CYCLES.npz|CAMARGO_DIR] [--student-epochs E] [--teacher-epochs E]
                 [--bench auto|full|quick|tiny|off] [--sensors pelvis,thigh,shank] [--test-data B.npz]
                 [--no-progress] [--executor local|ray] [--address auto|HOST:PORT] [--device cpu|cuda|auto]

Runs (pdckd.report.protocol; run by pdckd.report.jobs): one teacher per seed, then seven student
configurations per seed (M0–M3, M3 with naïve physics, Larger Student, FitNets), in parallel
processes (``--executor local``, the default) or as Ray tasks (``--executor ray``:
pdckd.report.ray_exec; each run one task of ``--threads`` CPUs, a run waits for its seed's teacher
task); then one cost/latency job, in a local process under either executor (it times latency on
this machine). Finished runs are cached under DIR/runs/<config hash>/ and never retrained; a
failed run is reported and retried on the next invocation; the others always finish. Tables:
pdckd.report.tables; figures: pdckd.report.figures; report.md: pdckd.report.document.

Exit status: 0 report written and every run finished; 1 report written but some runs failed;
2 bad input (nothing run).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pdckd.io import atomic_write_text

from .document import build_report
from .errors import ReportError
from .jobs import Job, Outcome, execute, log_tail, teacher_jobs
from .protocol import (
    GROUPS,
    RunSpec,
    extras_done,
    protocol,
    read_json,
    run_dir,
    run_done,
    stage_data,
    teacher_dir,
    teacher_done,
)

log = logging.getLogger(__name__)

SCHEMA = "pdckd-report"
SCHEMA_VERSION = 1
BENCH_MODES = ("auto", "full", "quick", "tiny", "off")
EXECUTORS = ("local", "ray")


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def bench_settings(mode: str, preset: str, threads: int) -> dict | None:
    """pdckd.bench settings per --bench mode; ``auto`` = tiny for the quick preset, full otherwise."""
    from pdckd.bench.harness import BenchSettings

    if mode == "auto":
        mode = "tiny" if preset == "quick" else "full"
    if mode == "off":
        return None
    if mode == "full":
        s = BenchSettings(threads=threads)
    elif mode == "quick":
        s = BenchSettings.quick(threads=threads)
    else:  # a few seconds: enough to see an order of magnitude, not for a latency claim
        s = BenchSettings(threads=threads, runs=30, warmup=3, rounds=3, batch_runs=3, cold_repeats=1,
                          slow_budget_s=0.3, min_runs=5, mode="tiny")
    return asdict(s)


# ------------------------------------------------------------------------------------- collect


def _history(d: Path) -> list[dict]:
    p = d / "student_history.json"
    if not p.is_file():
        return []
    return [{k: h.get(k) for k in ("epoch", "seconds", "lr", "loss", "val")} for h in read_json(p)]


def _collect_run(out: Path, sp: RunSpec, outcomes: dict, cached: set, blocked: dict[int, str]) -> dict:
    d = run_dir(out, sp)
    rec: dict[str, Any] = {"name": sp.name, "group": sp.group, "seed": sp.seed, "run_key": sp.key,
                           "dir": str(d.relative_to(out)), "cached": sp.name in cached, "config": sp.cfg.to_dict()}
    oc = outcomes.get(sp.name)
    if oc is not None and "attempts" in oc.record:  # Ray: every start of this run's task (2 = retried once)
        rec["attempts"] = oc.record["attempts"]
    if (d / "metrics.json").is_file() and extras_done(out, sp):
        m = read_json(d / "metrics.json")
        rec.update(status="ok", error=None, test=m["test"], external=m.get("external"), timing=m["timing"],
                   best_epoch=m.get("best_epoch"),
                   n_cycles=m.get("n_cycles"), teacher_reused=m.get("teacher", {}).get("reused"),
                   extras=read_json(d / "extras.json"),
                   resources=read_json(d / "resources.json") if (d / "resources.json").is_file() else None,
                   history=_history(d))
        return rec
    oc = outcomes.get(sp.name)
    if oc is not None:
        rec.update(status="failed", error=oc.error, log_tail=oc.record.get("log_tail") or log_tail(d))
    else:
        rec.update(status="failed", error=blocked.get(sp.seed, "not run"))
    return rec


def _collect_teacher(out: Path, cfg, fp: str, outcome) -> dict:
    d = teacher_dir(out, cfg)
    if teacher_done(out, cfg, fp):
        return {"status": "ok", "dir": str(d.relative_to(out)), **read_json(d / "info.json")}
    return {"status": "failed", "dir": str(d.relative_to(out)),
            "error": outcome.error if outcome else "not run", "log_tail": log_tail(d)}


def _student_params(specs: list[RunSpec]) -> dict[str, int]:
    from pdckd.core.flops import count_params
    from pdckd.core.student import Student

    out = {}
    for sp in specs:
        if sp.group not in out:
            out[sp.group] = count_params(Student(sp.cfg.student))
    return out


# ------------------------------------------------------------------------------------- run


def generate(out: str | os.PathLike, preset: str, seeds: int, *, workers: int = 1, threads: int | None = None,
             data: str = "synthetic", student_epochs: int | None = None, teacher_epochs: int | None = None,
             bench: str = "auto", progress: bool = True, echo: Callable[[str], None] = print,
             sizes: tuple[int, ...] = (), teacher_preset: str | None = None, sensors: str | None = None,
             test_data: str | None = None, executor: str = "local", address: str | None = None,
             device: str = "cpu", teacher_seed: int | None = None) -> dict:
    """Plan, run what is not cached, and write DIR/report.md, DIR/report.json, DIR/figures/*.png.

    ``sizes``: extra student sizes for the table "KD gain vs student size" (M0 and M3 at each);
    ``teacher_preset``: teacher architecture instead of the preset's (e.g. ``large``);
    ``sensors``: train every run on this sensor subset (``"pelvis,thigh,shank"``; pdckd.sensors);
    ``test_data``: also score every model on this other dataset, per activity (pdckd.report.cross_dataset);
    ``executor``: ``local`` (worker processes here, ``workers`` × ``threads``) or ``ray`` (one Ray task
    of ``threads`` CPUs per job, default 1, on the cluster at ``address`` or a local Ray with this
    machine's cores; ``workers`` is then Ray's business); ``device``: where each run trains
    (``cuda``: one GPU per Ray task); ``teacher_seed``: every seed's students distil the teacher of
    this seed (e.g. 0, the shipped one: one teacher instead of one per seed; the seeds then vary the
    students only, and the teacher's rows hold one teacher)."""
    from tqdm.auto import tqdm

    from pdckd.data.source import load_cycles

    t_start = time.perf_counter()
    if seeds < 1:
        raise ReportError(f"--seeds must be >= 1, got {seeds}")
    if bench not in BENCH_MODES:
        raise ReportError(f"--bench {bench!r}: expected one of {BENCH_MODES}")
    if executor not in EXECUTORS:
        raise ReportError(f"--executor {executor!r}: expected one of {EXECUTORS}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cores = available_cores()
    if workers < 1 or (threads is not None and threads < 1):
        raise ReportError("--workers and --threads must be >= 1")
    if executor == "ray":  # Ray packs tasks by their CPUs; the cluster's nodes, not this machine, bound them
        out = out.resolve()  # task arguments name paths under it (pdckd.report.ray_exec relocates them)
        threads = threads or 1
    elif workers > cores:
        echo(f"pdckd-report: {workers} workers on {cores} cores: using {cores} (workers × threads ≤ cores)")
        workers = cores
    if executor == "local" and (threads is None or workers * threads > cores):
        if threads is not None:
            echo(f"pdckd-report: {workers} × {threads} threads exceeds {cores} cores: using {max(1, cores // workers)}")
        threads = max(1, cores // workers)
    seed_list = list(range(seeds))
    if teacher_preset is not None:
        from pdckd.core.teacher import teacher_preset as _check_teacher_preset

        try:
            _check_teacher_preset(teacher_preset)
        except ValueError as e:
            raise ReportError(str(e)) from e
    specs = protocol(preset, seed_list, student_epochs=student_epochs, teacher_epochs=teacher_epochs,
                        sizes=tuple(sizes), teacher_preset=teacher_preset, teacher_seed=teacher_seed)
    cycles, desc = load_cycles(data, size=specs[0].cfg.data_size, sensors=sensors)
    ext = None
    if test_data is not None:  # loaded before any training: a bad file or a missing sensor fails now
        from .cross_dataset import load_test_data

        ext, ext_desc = load_test_data(test_data, cycles)
    data_path, fp = stage_data(cycles, out, desc)
    teacher_cfg = {s: next(sp.cfg for sp in specs if sp.seed == s) for s in seed_list}
    for sp in specs:  # the sharing of teachers rests on this: say so loudly if config.py ever changes it
        if sp.cfg.teacher_key() != teacher_cfg[sp.seed].teacher_key():
            raise ReportError(f"{sp.name}: its teacher differs from its seed's other runs; cannot share one")

    cached = {sp.name for sp in specs if run_done(out, sp, fp)}
    t_jobs, tnames = teacher_jobs(out, teacher_cfg, fp, data_path, device, estimate_s=1.0, history=True)
    todo = [sp for sp in specs if not (sp.name in cached and extras_done(out, sp))]
    bset = bench_settings(bench, preset, min(2, cores))
    n_cost = 1
    echo(_plan_text(preset, seeds, specs, cached, todo, t_jobs, workers, threads, cores, out, fp, desc, bset,
                    executor, address, device))
    est = _estimate(out, specs, cached, todo, workers)
    if est:
        echo(est)

    bar = tqdm(total=len(t_jobs) + len(todo) + n_cost, desc="pdckd-report", unit="job", disable=not progress,
               dynamic_ncols=True)
    outcomes: dict[str, Outcome] = {}
    try:
        if executor == "ray":  # teachers and runs as one graph: a run starts once its seed's teacher is done
            outcomes.update(_ray_jobs(out, todo, t_jobs, teacher_cfg, tnames, data_path, fp, desc, threads, device, address,
                                      cores, bar))
        else:
            outcomes.update(execute(t_jobs, workers, threads, bar=bar))
        blocked = {}
        for s, c in teacher_cfg.items():
            if not teacher_done(out, c, fp):
                oc = outcomes.get(tnames[s])
                blocked[s] = f"not run: the teacher of seed {s} failed ({oc.error if oc else 'not run'})"
        if executor == "ray":
            for n in [n for n, oc in outcomes.items() if oc.record.get("blocked_by")]:
                del outcomes[n]  # never ran: reported as blocked by its seed's teacher, as the local path does
        else:
            r_jobs, skipped = [], 0
            for sp in todo:
                if sp.seed in blocked:
                    skipped += 1
                    continue
                r_jobs.append(_run_job_of(out, sp, data_path, fp, desc, device))
            bar.update(skipped)
            outcomes.update(execute(r_jobs, workers, threads, bar=bar))
        costs = _costs(out, specs, teacher_cfg, fp, data_path, bset, threads=min(2, cores), bar=bar, outcomes=outcomes)
    finally:
        bar.close()

    R = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
         "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
         "preset": preset, "seeds": seed_list, "groups": list(GROUPS),
         "sizes": sorted({*map(int, sizes), specs[0].cfg.student.hidden}) if sizes else [],
         "base_hidden": specs[0].cfg.student.hidden, "teacher_preset": specs[0].cfg.teacher_preset, "teacher_seed": teacher_seed,
         "epochs": {"student": specs[0].cfg.student_epochs, "teacher": specs[0].cfg.teacher_epochs},
         "data": {**desc, "fingerprint": fp, "file": str(data_path.relative_to(out))},
         "n_cycles": {s: int((cycles.split == i).sum()) for i, s in enumerate(("train", "val", "test"))},
         "machine": {"cores": cores, "workers": workers, "threads_per_worker": threads},
         "executor": {"name": executor, "address": address, "device": device},
         "runs": {sp.name: _collect_run(out, sp, outcomes, cached, blocked) for sp in specs},
         "teachers": {s: _collect_teacher(out, c, fp, outcomes.get(tnames[s])) for s, c in teacher_cfg.items()},
         "costs": costs}
    R["params"] = {**_student_params(specs),
                   "teacher": next((t["params"] for t in R["teachers"].values() if t.get("status") == "ok"), None)}
    if ext is not None:
        from .cross_dataset import evaluate_cross_dataset

        R["cross_dataset"] = evaluate_cross_dataset(out, specs, ext, ext_desc)
    R["wall_seconds"] = time.perf_counter() - t_start
    R["jobs_run_now"] = sorted(outcomes)
    md = build_report(R, out, cycles.select("test"))
    atomic_write_text(out / "report.md", md)
    atomic_write_text(out / "report.json", json.dumps(_clean(R), indent=1, allow_nan=False))
    failed = [n for n, r in R["runs"].items() if r["status"] != "ok"]
    echo(f"\nwrote {out / 'report.md'} and {out / 'report.json'}  ({len(specs) - len(failed)}/{len(specs)} runs ok, "
         f"{len(outcomes)} job(s) run now, {R['wall_seconds']:.0f} s)")
    for n in failed:
        echo(f"  FAILED {n}: {R['runs'][n]['error']}")
    for n, r in R["runs"].items():
        if r.get("attempts", 0) > 1 and r["status"] == "ok":
            echo(f"  retried {n}: ok on attempt {r['attempts']}")
    tally = R["claims_tally"]
    echo("claims: " + ", ".join(f"{v} {k}" for k, v in tally.items()))
    return {"report": out / "report.md", "json": out / "report.json", "failed": failed, "jobs_run": R["jobs_run_now"]}


def _run_job_of(out: Path, sp: RunSpec, data_path: Path, fp: str, desc: dict, device: str, deps: tuple = (),
                inputs: tuple = ()) -> Job:
    d, td = run_dir(out, sp), teacher_dir(out, sp.cfg)
    return Job(sp.name, "run", d, (sp.cfg, str(data_path), fp, str(d), str(td), {**desc, "fingerprint": fp}, device),
               estimate_s=_weight(sp), history=("student_history.json", sp.cfg.student_epochs), deps=deps,
               inputs=inputs)


def _ray_jobs(out: Path, todo: list[RunSpec], t_jobs: list[Job], teacher_cfg: dict, tnames: dict[int, str],
              data_path: Path, fp: str,
              desc: dict, threads: int, device: str, address: str | None, cores: int, bar) -> dict[str, Outcome]:
    """Every teacher and run still to do as one graph of Ray tasks (pdckd.report.ray_exec)."""
    from .ray_exec import execute as ray_execute

    pending = {j.name for j in t_jobs}
    r_jobs = []
    for sp in todo:
        tname = tnames[sp.seed]
        cached_teacher = () if tname in pending else (teacher_dir(out, teacher_cfg[sp.seed]) / "teacher.pt",)
        r_jobs.append(_run_job_of(out, sp, data_path, fp, desc, device, deps=(tname,) if tname in pending else (),
                                  inputs=(data_path, *cached_teacher)))
    return ray_execute([*t_jobs, *r_jobs], root=out, threads=threads, device=device, address=address,
                       num_cpus=cores, bar=bar)


def _weight(sp: RunSpec) -> float:
    """Relative cost, only to start the longest runs first (better packing of the pool)."""
    return {"larger": 4.0, "M3": 1.3, "M3-naive": 1.3, "M2": 1.2, "fitnets": 1.1}.get(sp.group, 1.0)


def _costs(out: Path, specs, teacher_cfg, fp: str, data_path: Path, bset: dict | None, *, threads: int, bar,
           outcomes: dict) -> dict:
    """Table 2's job on the lowest-seed finished M3 run, alone (no training beside it), cached by key."""
    m3 = sorted((sp for sp in specs if sp.group == "M3" and run_done(out, sp, fp) and extras_done(out, sp)),
                key=lambda sp: sp.seed)
    if not m3 or not teacher_done(out, teacher_cfg[m3[0].seed], fp):
        bar.update(1)
        return {"status": "failed", "error": "no finished M3 run with its teacher"}
    sp = m3[0]
    tdir = teacher_dir(out, sp.cfg)
    key = hashlib.sha256(json.dumps({"run": sp.key, "teacher": sp.cfg.teacher_key(), "bench": bset, "threads": threads},
                                    sort_keys=True).encode()).hexdigest()[:16]
    d = out / "costs" / key
    if not (d / "costs.json").is_file():
        job = Job("costs", "costs", d, (str(run_dir(out, sp) / "student.pt"), str(tdir / "teacher.pt"),
                                          str(data_path), fp, str(d), bset, threads))
        outcomes.update(execute([job], 1, threads, bar=bar))
    else:
        bar.update(1)
    if (d / "costs.json").is_file():
        return {"status": "ok", "run": sp.name, "dir": str(d.relative_to(out)), **read_json(d / "costs.json")}
    oc = outcomes.get("costs")
    return {"status": "failed", "run": sp.name, "error": oc.error if oc else "not run", "log_tail": log_tail(d)}


def _plan_text(preset, seeds, specs, cached, todo, t_jobs, workers, threads, cores, out, fp, desc, bset,
               executor="local", address=None, device="cpu") -> str:
    groups = list(dict.fromkeys(sp.group for sp in specs))
    cfg = specs[0].cfg
    lines = [f"pdckd-report plan: preset {preset}, {seeds} seed(s) × {len(groups)} configurations ({', '.join(groups)}) "
             f"= {len(specs)} student runs + {len({teacher_dir(out, sp.cfg) for sp in specs})} teacher(s) + 1 cost/latency job"
             + (f" (every seed's students distil the teacher of seed {cfg.teacher_seed})" if cfg.teacher_seed is not None else ""),
             f"  epochs: student {cfg.student_epochs}, teacher {cfg.teacher_epochs} (the same for every configuration)",
             f"  data: {desc.get('source')} {desc.get('size', desc.get('path', ''))} (fingerprint {fp})",
             f"  cached: {len(cached)} run(s) finished before; to run now: {len(t_jobs)} teacher(s), {len(todo)} run(s)",
             (f"  parallel: {workers} worker process(es) × {threads} torch thread(s) on {cores} core(s); "
              if executor == "local" else
              f"  parallel: Ray tasks of {threads} CPU(s) each, device {device}, on "
              f"{'the cluster at ' + address if address else 'a local Ray with ' + str(cores) + ' core(s)'}; ")
             + f"latency bench: {bset['mode'] + ', ' + str(bset['threads']) + ' thread(s)' if bset else 'off'}",
             f"  output: {out}"]
    return "\n".join(lines)


def _estimate(out: Path, specs, cached, todo, workers) -> str | None:
    """Time still needed, from the wall time of runs of the same plan already finished here."""
    walls: dict[str, list[float]] = {}
    for sp in specs:
        p = run_dir(out, sp) / "resources.json"
        if sp.name in cached and p.is_file():
            walls.setdefault(sp.group, []).append(read_json(p)["wall_seconds"])
    if not todo:
        return None
    if not walls:
        return "  estimate: no finished run of this plan yet; the progress bar's ETA becomes meaningful after the first runs"
    every = [w for v in walls.values() for w in v]
    need = sum(np.mean(walls.get(sp.group, every)) for sp in todo)
    return f"  estimate: ≈{need / max(1, workers) / 60:.1f} min for the runs (from {len(every)} finished run(s) here)"


# ------------------------------------------------------------------------------------- io


def _clean(o):
    """JSON-safe: NaN/inf → null, numpy → Python, tuples → lists, int keys → str."""
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, np.generic):
        return _clean(o.item())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, Path):
        return str(o)
    return o


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pdckd-report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", required=True, choices=("quick", "default", "paper"),
                   help="quick: seconds per run (CI); default: the README's training (hours for the whole report on 2 cores)")
    p.add_argument("--seeds", type=int, default=3, help="number of seeds (0..N-1), each a full set of runs")
    p.add_argument("--out", required=True, type=Path, help="report directory (runs cached in it; rerun to resume)")
    p.add_argument("--workers", type=int, default=1, help="runs in parallel (capped at the number of cores; "
                   "local executor only)")
    p.add_argument("--threads", type=int, default=None, help="torch threads per run (default: cores // workers; "
                   "with --executor ray the CPUs of each task, default 1)")
    p.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="local: worker processes here (default); ray: one Ray task per run (pip install 'pdckd[cluster]')")
    p.add_argument("--address", default=None, help="with --executor ray: an existing cluster (auto or HOST:PORT); "
                   "default: start a local Ray with this machine's cores")
    p.add_argument("--device", default="cpu", help="where each run trains: cpu (default), cuda, cuda:N or auto "
                   "(with --executor ray, cuda asks one GPU per task)")
    p.add_argument("--data", default="synthetic", help="'synthetic', a GaitCycles .npz, or a Camargo CSV folder")
    p.add_argument("--student-epochs", type=int, default=None, help="override the preset's, for every configuration")
    p.add_argument("--teacher-epochs", type=int, default=None, help="override the preset's")
    p.add_argument("--bench", default="auto", choices=BENCH_MODES,
                   help="latency measurement of Table 2: auto = tiny for quick, full otherwise; off = params/FLOPs only")
    p.add_argument("--sizes", type=int, nargs="+", default=(),
                   help="also train M0 and M3 at these student sizes (e.g. 16 32 64 128) for the table "
                        "'KD gain vs student size'")
    p.add_argument("--teacher-preset", default=None, help="teacher architecture instead of the preset's (e.g. large)")
    p.add_argument("--sensors", default=None,
                   help="train every run on these IMUs only, e.g. pelvis,thigh,shank (Dataset B has no foot IMU)")
    p.add_argument("--test-data", default=None,
                   help="also evaluate every model on this other dataset (a GaitCycles .npz such as pdckd-data import's, "
                        "or a Camargo folder), per activity: the section 'Cross-dataset'")
    p.add_argument("--teacher-seed", type=int, default=None,
                   help="every seed's students distil the teacher of this seed (e.g. 0: the shipped one; "
                        "one teacher instead of one per seed)")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from pdckd.errors import PdckdError

    try:
        res = generate(args.out, args.preset, args.seeds, workers=args.workers, threads=args.threads, data=args.data,
                       student_epochs=args.student_epochs, teacher_epochs=args.teacher_epochs, bench=args.bench,
                       progress=not args.no_progress, sizes=tuple(args.sizes), teacher_preset=args.teacher_preset,
                       sensors=args.sensors, test_data=args.test_data, executor=args.executor,
                       address=args.address, device=args.device, teacher_seed=args.teacher_seed)
    except (PdckdError, ValueError) as e:
        print(f"pdckd-report: error: {e}", file=sys.stderr)
        return 2
    return 1 if res["failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
