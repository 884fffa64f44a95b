"""Measure onnxruntime session settings on this CPU: ``python -m pdckd.runtime.tune MODEL_DIR``.

Times the model at a given batch for :data:`pdckd.runtime.session.DEFAULT` and for each
single-factor change from it (intra-op threads, spinning, graph optimisation, execution mode),
and reports wall latency and process CPU time per call. Run it on the gateway you deploy to: the
defaults were chosen from these figures on a 2-core machine (docs/results/2026-12-15_gateway.md).
``--variant steps --batch N`` measures the per-sample model as a MultiStreamEstimator with N
wearers calls it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import onnxruntime as ort

from pdckd.io import atomic_write_json

from .manifest import ModelFile, resolve
from .session import DEFAULT, make_session


def _feed(session, batch: int, steps: int, rng) -> dict:
    """Every input at its graph shape: the symbolic time axis (steps model) = ``steps``, every other
    symbolic axis (the batch) = ``batch``; integer inputs (the steps model's row lengths) = ``steps``."""
    feed = {}
    for i in session.get_inputs():
        shape = [d if isinstance(d, int) else (steps if d == "time" else batch) for d in i.shape]
        feed[i.name] = np.full(shape, steps, np.int32) if "int" in i.type else rng.normal(size=shape).astype(np.float32)
    return feed


def measure_settings(model: ModelFile, *, batch: int = 1, repeats: int = 200, rounds: int = 9,
                     steps: int = 5) -> list[dict]:
    """Batch-``batch`` latency of the model for :data:`DEFAULT` and each single-factor change from
    it, plus process CPU time per call (spinning shows up there, not in latency). Rounds are
    interleaved across settings so load from other processes on a shared CPU hits all alike;
    the median over rounds is reported."""
    other = 2 if DEFAULT.intra_op_threads == 1 else 1  # the thread count the default does not use
    variants = {
        "default": DEFAULT,
        f"intra_op_threads={other}": replace(DEFAULT, intra_op_threads=other),
        "allow_spinning=1": replace(DEFAULT, allow_spinning=True),
        "graph_optimization=basic": replace(DEFAULT, graph_optimization="basic"),
        "graph_optimization=disable": replace(DEFAULT, graph_optimization="disable"),
        "execution_mode=parallel": replace(DEFAULT, execution_mode="parallel", inter_op_threads=2),
    }
    sessions = {k: make_session(model, s) for k, s in variants.items()}
    rng = np.random.default_rng(0)
    feed = _feed(sessions["default"], batch, steps, rng)  # whole-cycle, step and steps models alike
    wall = {k: [] for k in variants}
    cpu = {k: [] for k in variants}
    for sess in sessions.values():
        for _ in range(20):
            sess.run(None, feed)
    for _ in range(rounds):
        for k, sess in sessions.items():
            c0, t0 = time.process_time(), time.perf_counter()
            for _ in range(repeats):
                sess.run(None, feed)
            wall[k].append((time.perf_counter() - t0) / repeats * 1e3)
            cpu[k].append((time.process_time() - c0) / repeats * 1e3)
    return [{"setting": k, **asdict(s), "ms_median": statistics.median(wall[k]), "ms_min": min(wall[k]),
             "cpu_ms_per_call": statistics.median(cpu[k])} for k, s in variants.items()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pdckd.runtime.tune",
                                 description="Measure batch-1 latency of onnxruntime session settings on this CPU.")
    ap.add_argument("model_dir", type=Path)
    ap.add_argument("--variant", default=None)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--steps", type=int, default=5, help="steps model: grid steps per call (5 = a 50 ms packet)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    a = ap.parse_args(argv)
    _, mf = resolve(a.model_dir, a.variant)
    rows = measure_settings(mf, batch=a.batch, repeats=a.repeats, steps=a.steps)
    print(f"{mf.path} batch={a.batch} cpus={os.cpu_count()} onnxruntime={ort.__version__}")
    print(f"{'setting':30s} {'median ms':>10s} {'min ms':>8s} {'cpu ms/call':>12s}")
    for r in rows:
        print(f"{r['setting']:30s} {r['ms_median']:10.4f} {r['ms_min']:8.4f} {r['cpu_ms_per_call']:12.4f}")
    if a.json:
        atomic_write_json(a.json, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
