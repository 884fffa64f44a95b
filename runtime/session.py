"""onnxruntime session settings, chosen by measurement (``python -m pdckd.runtime.tune DIR``).

A gateway runs the estimator next to other work (radio stack, app logic) on a small CPU and calls
it at batch 1: once per gait cycle (~1 s), and in per-sample mode once per radio packet (the
steps model, pdckd.runtime.steps; MultiStreamEstimator batches many wearers into one call).
Each setting below was chosen from single-factor changes, measured twice on the shared 2-core
development machine (interleaved rounds, median of 9). The first measurement (2026-12-12, when
the default had 2 intra-op threads) is in
docs/results/2026-12-17_docstring_measurements.md#pdckdruntimesession; the re-measurement that set
today's default (2026-12-15, issue 14, ``python -m pdckd.runtime.tune``) is in
docs/results/2026-12-15_gateway.md ("Thread default") and docs/results/2026-12-15_tune_*.json.

* ``intra_op_num_threads`` = 1 by default (issue 14). A second thread never
  helped at batch 1 (the GRU parallelises only its small per-step gate matmuls) and costs badly
  when the CPU is shared, which a gateway's always is (radio stack, app).
  Retune on your device: ``python -m pdckd.runtime.tune MODEL_DIR [--batch N] [--variant steps]``,
  then pass ``threads=`` (or ``settings=``) to the estimators.
* ``inter_op_num_threads = 1`` with ``ORT_SEQUENTIAL``: the graph is a chain (normalise -> GRU ->
  head); the parallel executor only added a thread pool (slower in both measurements).
* ``session.intra_op.allow_spinning = 0``: spinning did not lower the latency, and with 2 intra-op
  threads it raised the CPU time per call; a gateway calls ~1/s, so spinning workers would only
  burn a core.
* ``ORT_ENABLE_ALL`` graph optimisation: no measurable difference on this small graph (within
  noise), no accuracy cost; kept for larger models.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import onnxruntime as ort

from .errors import ModelLoadError
from .manifest import ModelFile

_OPT = {
    "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
    "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
    "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
    "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
}
_MODE = {"sequential": ort.ExecutionMode.ORT_SEQUENTIAL, "parallel": ort.ExecutionMode.ORT_PARALLEL}


@dataclass(frozen=True)
class SessionSettings:
    intra_op_threads: int = 1  # measured: see the module docstring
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


    def with_threads(self, intra_op_threads: int) -> "SessionSettings":
        """These settings with another intra-op thread count (the one knob callers vary)."""
        return replace(self, intra_op_threads=intra_op_threads)


DEFAULT = SessionSettings()


def make_session(model: ModelFile, settings: SessionSettings) -> ort.InferenceSession:
    """One CPU InferenceSession built from ``model.data``, the bytes whose sha256 the manifest
    check verified (never by reopening the path: the file could change in between); any
    onnxruntime failure to load becomes a ModelLoadError naming the file."""
    if not model.data:
        raise ModelLoadError(f"{model.path}: no verified model bytes; load model files through read_manifest()/resolve()")
    return open_session(model.data, settings, name=str(model.path))


def open_session(source: bytes | str | os.PathLike, settings: SessionSettings = DEFAULT, *,
                 name: str | None = None) -> ort.InferenceSession:
    """A CPU InferenceSession under ``settings``: the one way pdckd builds sessions (runtime, the
    export's parity and latency checks, the bench), so every figure is measured as the runtime runs.

    Args:
        source: model bytes, or a path (for files not yet in a manifest: the export's staging).
        name: how errors name the model (default: the path, or "<in-memory model>").

    Raises:
        ModelLoadError: onnxruntime cannot load the model.
    """
    src = source if isinstance(source, bytes) else os.fspath(source)
    name = name or ("<in-memory model>" if isinstance(source, bytes) else str(src))
    try:
        return ort.InferenceSession(src, sess_options=settings.options(), providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own Fail/InvalidProtobuf/... types
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ModelLoadError(f"{name}: onnxruntime cannot load the model (corrupt or not ONNX?): {msg}") from e
