"""onnxruntime session settings, chosen by measurement, and the measurement itself.

A gateway runs the estimator next to other work (BLE stack, app logic) on a small CPU, and calls
it at batch 1 once per gait cycle (~1 s) or once per sample (5 ms). The defaults below were
chosen by timing batch-1 ``predict`` for each setting (``python -m pdckd.runtime.tune DIR``
re-runs the measurement on the target; the figures measured here are in the runtime README
section):

* ``intra_op_num_threads``: the caller's ``threads`` (default 2). The GRU op parallelises only its
  per-step gate matmuls, so a second thread changes batch-1 latency little; it helps batches.
* ``inter_op_num_threads = 1`` with ``ORT_SEQUENTIAL``: the graph is a chain (normalise -> GRU ->
  head); there is nothing to run in parallel, and a parallel executor only adds a thread pool.
* ``session.intra_op.allow_spinning = 0``: spinning workers burn a core between calls (a gateway
  calls ~1/s). Turning it off costs little per call (measured) and frees the CPU.
* ``ORT_ENABLE_ALL`` graph optimisation: fuses the normalisation into constants; no accuracy cost.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
