"""One benchmark run: cold start, in-run parity, interleaved batch-1 latency, batch-32 throughput.

The result is a plain dict (the JSON document, see schema.py) plus the raw per-call samples (for the
PNG); nothing here prints. Order of work:

1. discover backends (skipped ones keep their reason);
2. cold start of each available backend, ``cold_repeats`` times: runner creation + first call;
3. parity in-run: every backend's output on one fixed batch against the PyTorch model of the same
   checkpoint (the truth the artifacts were exported from), or against onnxruntime fp32 without one;
4. batch-1 latency: all backends interleaved (timing.run_interleaved); slow backends (the teacher)
   get fewer runs so they fit ``slow_budget_s``, and their ``n`` says so;
5. the gate's pairs (``pairs``, gate.GATE_PAIRS): each pair of backends timed again on its own,
   alternating call by call, so the two halves of a gated ratio see the same moments of the host;
6. batch-32 throughput, interleaved the same way.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from pdckd import timing
from pdckd.schema import CHANNELS

from .backends import (
    Backend,
    OrtStepRunner,
    discover,
    make_inputs,
    ort_session_settings,
)
from .machine import load_average, machine_record

log = logging.getLogger(__name__)

SCHEMA = "pdckd-bench"
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class BenchSettings:
    threads: int = 2
    runs: int = 1000  # timed batch-1 calls per backend (>= 1000 in full mode)
    warmup: int = 100  # untimed calls per backend before timing (also sizes the run plan)
    rounds: int = 20  # interleaving blocks
    batch: int = 32  # throughput batch size
    batch_runs: int = 100
    cold_repeats: int = 5
    slow_budget_s: float = 60.0  # max seconds of timed batch-1 calls for any one backend
    min_runs: int = 30  # a backend is never timed fewer times than this
    seed: int = 0
    mode: str = "full"

    @classmethod
    def quick(cls, threads: int = 2) -> "BenchSettings":
        """CI mode: 200 runs per backend, short enough to run on every CI job (duration measured:
        docs/results/2026-12-17_docstring_measurements.md#pdckdbenchharness)."""
        return cls(threads=threads, runs=200, warmup=20, rounds=10, batch_runs=15, cold_repeats=2,
                   slow_budget_s=1.0, min_runs=20, mode="quick")

    def __post_init__(self) -> None:
        for f in ("threads", "runs", "rounds", "batch", "batch_runs", "cold_repeats", "min_runs"):
            if int(getattr(self, f)) < 1:
                raise ValueError(f"BenchSettings.{f} must be >= 1, got {getattr(self, f)!r}")
        if self.warmup < 0 or self.slow_budget_s <= 0:
            raise ValueError("BenchSettings: warmup must be >= 0 and slow_budget_s > 0")


@dataclass
class RunResult:
    doc: dict  # the JSON document
    samples_ns: dict[str, np.ndarray]  # batch-1 per-call samples per backend


def _first_line(e: BaseException) -> str:
    s = str(e).strip()
    return f"{type(e).__name__}: {s.splitlines()[0]}" if s else type(e).__name__


def _sample_feeder(x1: np.ndarray) -> Callable[[Callable], Callable[[], object]]:
    """Step backends: each timed call feeds the next of the cycle's 101 samples, (1, 24) each."""
    samples = [np.ascontiguousarray(x1[:, t]) for t in range(x1.shape[1])]

    def bind(runner):
        i = [0]

        def call():
            y = runner(samples[i[0]])
            i[0] = (i[0] + 1) % len(samples)
            return y

        return call

    return bind


def cold_start(backend: Backend, x1: np.ndarray, repeats: int):
    """(runner of the last repeat, record). Session part = ``make()``, first call = one batch-1 call."""
    feed = np.ascontiguousarray(x1[:, 0]) if backend.unit == "sample" else x1
    sess_ms, first_ms, runner = [], [], None
    for _ in range(repeats):
        runner = None
        t0 = timing.now_ns()
        runner = backend.make()
        t1 = timing.now_ns()
        runner(feed)
        t2 = timing.now_ns()
        sess_ms.append((t1 - t0) / 1e6)
        first_ms.append((t2 - t1) / 1e6)
    total = [a + b for a, b in zip(sess_ms, first_ms)]
    rec = {"repeats": repeats, "session_ms": float(np.median(sess_ms)), "first_call_ms": float(np.median(first_ms)),
           "total_ms": float(np.median(total)), "total_ms_first": float(total[0]), "total_ms_max": float(max(total))}
    return runner, rec


def _parity(outputs: dict[str, np.ndarray], backends: dict[str, Backend]) -> dict[str, dict]:
    """max |y - y_ref| (N*m/kg) per backend; reference = the PyTorch model of the same weights."""
    res: dict[str, dict] = {}
    for name, y in outputs.items():
        model = backends[name].model
        ref = {"student": ("student.torch_eager", "student.ort_fp32"),
               "teacher": ("teacher.torch_eager",), "reference": ("reference.numpy_gru",),
               "pinned": ("pinned.ort_fp32",)}[model]
        ref_name = next((r for r in ref if r in outputs and r != name), None)
        if ref_name is None:
            continue
        d = np.abs(y.astype(np.float64) - outputs[ref_name].astype(np.float64))
        res[name] = {"against": ref_name, "max_abs": float(d.max()), "mean_abs": float(d.mean())}
    return res


def run(model_dir: Path | None, checkpoint: Path | None, teacher: Path | None, settings: BenchSettings,
        *, workdir: Path | None = None, progress: Callable[[str], None] | None = None,
        with_teacher_onnx: bool = True, pinned: dict[str, dict] | None = None,
        pairs: tuple[tuple[str, str], ...] = ()) -> RunResult:
    say = progress or (lambda msg: log.info("%s", msg))
    machine = machine_record(settings.threads)
    backends, manifest = discover(model_dir, checkpoint, teacher, settings.threads, workdir,
                                  with_teacher_onnx=with_teacher_onnx, pinned=pinned)
    by_name = {b.name: b for b in backends}
    x1 = make_inputs(1, settings.seed)
    xb = make_inputs(settings.batch, settings.seed + 1)
    xp = make_inputs(4, settings.seed + 2)
    # a model on a sensor subset (pdckd.sensors) reads its own channels of the same 24-channel inputs;
    # the reference yardsticks keep all 24
    sub = [CHANNELS.index(c) for c in manifest.get("channels", CHANNELS)]
    full = len(sub) == len(CHANNELS)

    def feed(name: str, x: np.ndarray) -> np.ndarray:
        return x if full or by_name[name].model == "reference" else np.ascontiguousarray(x[..., sub])
    latency: dict[str, dict] = {}
    runners: dict[str, object] = {}

    for b in backends:
        entry = {"model": b.model, "engine": b.engine, "unit": b.unit,
                 "artifact": str(b.artifact) if b.artifact else None, "status": "skipped",
                 "reason": b.skip_reason, **({"info": b.info} if b.info else {})}
        latency[b.name] = entry
        if not b.available:
            continue
        say(f"cold start {b.name}")
        try:
            runners[b.name], entry["cold_start"] = cold_start(b, feed(b.name, x1), settings.cold_repeats)
        except Exception as e:  # one broken backend must not hide the others' figures: record why
            log.warning("%s failed at cold start: %s", b.name, _first_line(e))
            entry.update(status="failed", reason=f"cold start failed: {_first_line(e)}")
            continue
        if b.engine == "openvino":
            entry["info"] = {**entry.get("info", {}), "inference_precision": runners[b.name].precision}
        entry.update(status="ok", reason=None)

    # parity on the same fixed batch, every backend
    outputs: dict[str, np.ndarray] = {}
    for name, r in list(runners.items()):
        try:
            y = r.run_cycle(feed(name, xp)) if isinstance(r, OrtStepRunner) else r(feed(name, xp))
            if not np.all(np.isfinite(y)):
                raise FloatingPointError("non-finite output for finite input")
            outputs[name] = np.asarray(y)
        except Exception as e:
            latency[name].update(status="failed", reason=f"parity call failed: {_first_line(e)}")
            runners.pop(name)
    for name, p in _parity(outputs, by_name).items():
        latency[name]["parity"] = p

    # batch-1 latency, interleaved; runs per backend fitted to the budget from a short pre-timing
    calls = {n: (_sample_feeder(feed(n, x1))(r) if by_name[n].unit == "sample" else (lambda r=r, f=feed(n, x1): r(f)))
             for n, r in runners.items()}
    plan = {}
    for n, fn in calls.items():
        est_ns = np.median([timing.time_once_ns(fn) for _ in range(3)])
        plan[n] = int(min(settings.runs, max(settings.min_runs, settings.slow_budget_s * 1e9 / max(est_ns, 1.0))))
    say(f"batch-1 latency: {sum(plan.values())} timed calls over {len(calls)} backends, interleaved")
    samples = timing.run_interleaved(calls, plan, rounds=settings.rounds, warmup=settings.warmup)
    for n, s in samples.items():
        st = timing.summarize(s)
        latency[n]["batch1"] = st.to_dict()
        if by_name[n].unit == "sample":
            latency[n]["batch1"]["per_cycle_p50_us"] = st.p50_us * x1.shape[1]

    # the gate's pairs, timed alone and call by call (A, B, B, A, ...): a block of 20 calls per
    # backend in a round of a dozen backends left each half ~0.2 s apart, long enough for the host's
    # fast and slow modes to differ between the halves of one pair (docs/results/2026-12-21_gate_pinned.md)
    pair_rec: dict[str, dict] = {}
    for a, b in pairs:
        if a not in calls or b not in calls:
            continue
        n_pair = min(plan[a], plan[b])
        ps = timing.run_interleaved({a: calls[a], b: calls[b]}, n_pair, rounds=n_pair, warmup=min(10, settings.warmup))
        pair_rec[f"{a}/{b}"] = {"runs": n_pair, "num": timing.summarize(ps[a]).to_dict(),
                                "den": timing.summarize(ps[b]).to_dict()}
    if pair_rec:
        say(f"gate pairs: {len(pair_rec)} x 2 x {max(v['runs'] for v in pair_rec.values())} calls, alternating")

    # batch-B throughput
    step_b = {n: np.ascontiguousarray(feed(n, xb)[:, 0]) for n in runners if by_name[n].unit == "sample"}
    bcalls = {}
    for n, r in runners.items():
        f = step_b[n] if n in step_b else feed(n, xb)
        bcalls[n] = lambda r=r, f=f: r(f)
    bplan = {}
    for n, fn in bcalls.items():
        fn()  # a new shape: OpenVINO compiles for it on this call, and it must not count as its cost
        est_ns = np.median([timing.time_once_ns(fn) for _ in range(2)])
        bplan[n] = int(min(settings.batch_runs, max(3, settings.slow_budget_s * 1e9 / 4 / max(est_ns, 1.0))))
    say(f"batch-{settings.batch} throughput: {sum(bplan.values())} timed calls, interleaved")
    bsamples = timing.run_interleaved(bcalls, bplan, rounds=min(settings.rounds, 5),
                                      warmup=min(3, settings.warmup))
    for n, s in bsamples.items():
        st = timing.summarize(s)
        latency[n]["throughput"] = {"batch": settings.batch, "n": st.n, "p50_ms_per_batch": st.p50_us / 1e3,
                                    "items_per_s": settings.batch / (st.p50_us / 1e6),
                                    "item": by_name[n].unit}

    machine["load_average_end"] = load_average()
    if "torch" in sys.modules:
        machine["threads"]["torch_intra_op"] = sys.modules["torch"].get_num_threads()
    machine["threads"]["onnxruntime_session"] = ort_session_settings(settings.threads)
    doc = {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "mode": settings.mode,
        "settings": asdict(settings),
        "machine": machine,
        "timer": {"clock": "time.perf_counter_ns", "resolution_ns": timing.timer_resolution_ns(),
                  "percentiles": timing.PERCENTILE_METHOD, "interleaved": True, "gc_disabled": True},
        "model": _model_record(model_dir, manifest, checkpoint, teacher),
        "latency": latency,
        "pairs": pair_rec,
        "parity_manifest": manifest.get("parity"),
    }
    return RunResult(doc=doc, samples_ns=samples)


def _model_record(model_dir, manifest: dict, checkpoint, teacher) -> dict:
    return {
        "dir": str(model_dir) if model_dir else None,
        "hidden": manifest.get("hidden"),
        "channels": len(manifest.get("channels", CHANNELS)),
        "layers": manifest.get("layers"),
        "opset": manifest.get("opset"),
        "source_checkpoint": manifest.get("source_checkpoint"),
        "checkpoint": str(checkpoint) if checkpoint else None,
        "teacher": str(teacher) if teacher else None,
        "export_versions": manifest.get("versions"),
    }
