"""onnxruntime session settings, chosen by measurement, and the measurement itself.

A gateway runs the estimator next to other work (BLE stack, app logic) on a small CPU, and calls
it at batch 1 once per gait cycle (~1 s) or once per sample (5 ms). The defaults below were
chosen by timing batch-1 ``predict`` for each setting (``python -m pdckd.runtime.session DIR``
re-runs the measurement on the target; the figures measured here are in the runtime README
section and in the docstring of :data:`DEFAULT`):

* ``intra_op_num_threads``: the caller's ``threads`` (default 2). The GRU op parallelises only its
  per-step gate matmuls, so a second thread changes batch-1 latency little; it helps batches.
* ``inter_op_num_threads = 1`` with ``ORT_SEQUENTIAL``: the graph is a chain (normalise -> GRU ->
  head); there is nothing to run in parallel, and a parallel executor only adds a thread pool.
* ``session.intra_op.allow_spinning = 0``: spinning workers burn a core between calls (a gateway
  calls ~1/s). Turning it off costs little per call (measured) and frees the CPU.
* ``ORT_ENABLE_ALL`` graph optimisation: fuses the normalisation into constants; no accuracy cost.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import onnxruntime as ort

from .errors import ModelLoadError

_OPT = {
    "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
    "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
    "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
    "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
}
_MODE = {"sequential": ort.ExecutionMode.ORT_SEQUENTIAL, "parallel": ort.ExecutionMode.ORT_PARALLEL}


@dataclass(frozen=True)
class SessionSettings:
    intra_op_threads: int = 2
    inter_op_threads: int = 1
    allow_spinning: bool = False
    graph_optimization: str = "all"  # one of _OPT
    execution_mode: str = "sequential"  # one of _MODE

    def __post_init__(self) -> None:
        if self.graph_optimization not in _OPT:
            raise ValueError(f"graph_optimization {self.graph_optimization!r}; expected one of {sorted(_OPT)}")
        if self.execution_mode not in _MODE:
            raise ValueError(f"execution_mode {self.execution_mode!r}; expected one of {sorted(_MODE)}")
        for f in ("intra_op_threads", "inter_op_threads"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{f} must be an integer >= 1, got {v!r}")

    def options(self) -> ort.SessionOptions:
        so = ort.SessionOptions()
        so.intra_op_num_threads = self.intra_op_threads
        so.inter_op_num_threads = self.inter_op_threads
        so.execution_mode = _MODE[self.execution_mode]
        so.graph_optimization_level = _OPT[self.graph_optimization]
        so.add_session_config_entry("session.intra_op.allow_spinning", "1" if self.allow_spinning else "0")
        so.add_session_config_entry("session.inter_op.allow_spinning", "1" if self.allow_spinning else "0")
        so.log_severity_level = 3  # errors only: a gateway log is not the place for ORT's info lines
        return so


DEFAULT = SessionSettings()


def make_session(path: Path, settings: SessionSettings) -> ort.InferenceSession:
    """One CPU InferenceSession; any onnxruntime failure to load becomes a ModelLoadError."""
    try:
        return ort.InferenceSession(str(path), sess_options=settings.options(), providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own Fail/InvalidProtobuf/... types
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ModelLoadError(f"{path}: onnxruntime cannot load the model (corrupt or not ONNX?): {msg}") from e


def measure_settings(model_path: Path, *, batch: int = 1, repeats: int = 200, rounds: int = 9) -> list[dict]:
    """Batch-``batch`` latency of the model for :data:`DEFAULT` and each single-factor change from
    it, plus process CPU time per call (spinning shows up there, not in latency). Rounds are
    interleaved across settings so load from other processes on a shared CPU hits all alike;
    the median over rounds is reported."""
    from .manifest import read_manifest

    man = read_manifest(model_path.parent)
    x = np.random.default_rng(0).normal(size=(batch, man.seq_len, len(man.channels))).astype(np.float32)
    variants = {
        "default": DEFAULT,
        "intra_op_threads=1": replace(DEFAULT, intra_op_threads=1),
        "allow_spinning=1": replace(DEFAULT, allow_spinning=True),
        "graph_optimization=basic": replace(DEFAULT, graph_optimization="basic"),
        "graph_optimization=disable": replace(DEFAULT, graph_optimization="disable"),
        "execution_mode=parallel": replace(DEFAULT, execution_mode="parallel", inter_op_threads=2),
    }
    sessions = {k: make_session(model_path, s) for k, s in variants.items()}
    feed = {man.input_name: x}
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
    ap = argparse.ArgumentParser(prog="python -m pdckd.runtime.session",
                                 description="Measure batch-1 latency of onnxruntime session settings on this CPU.")
    ap.add_argument("model_dir", type=Path)
    ap.add_argument("--variant", default=None)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    a = ap.parse_args(argv)
    from .manifest import resolve

    _, mf = resolve(a.model_dir, a.variant)
    rows = measure_settings(mf.path, batch=a.batch, repeats=a.repeats)
    print(f"{mf.path} batch={a.batch} cpus={os.cpu_count()} onnxruntime={ort.__version__}")
    print(f"{'setting':30s} {'median ms':>10s} {'min ms':>8s} {'cpu ms/call':>12s}")
    for r in rows:
        print(f"{r['setting']:30s} {r['ms_median']:10.4f} {r['ms_min']:8.4f} {r['cpu_ms_per_call']:12.4f}")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
