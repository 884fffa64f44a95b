"""Export the folded student (sequence and single-step models) to ONNX, and check ONNX files.

Exporter choice (torch 2.13, docs/design.md §8; export times measured:
docs/results/2026-12-17_docstring_measurements.md#pdckdexportonnx_export): the TorchScript-based
exporter (``dynamo=False``) is used.

- It writes nn.GRU as ONE ONNX ``GRU`` op (onnxruntime's fused kernel, the fastest form), keeps the
  axes we declare dynamic and nothing else, and exports in a fraction of a second.
- The dynamo exporter took a large share of the 60 s budget of a whole export for the same model,
  specialised the output's time axis to the example's length even when asked for a dynamic one,
  and by default writes weights to an external ``.onnx.data`` file.

The legacy exporter prints a deprecation notice in torch 2.13; its warnings are captured and logged
at debug level, not shown to users (they are known: the notice, tracer warnings from nn.GRU's own
argument checks, and a note on variable-length GRU batches, which do not apply: no packing).

Sequence length: the sequence artifacts declare a fixed time axis of ``seq_len`` (101, one gait
cycle resampled) and a dynamic batch; onnxruntime rejects any other length, so the manifest's
``seq_len`` is enforced by the graph itself. The step model has no time axis: streaming users roll it.
"""

from __future__ import annotations

import io
import logging
import warnings
from pathlib import Path

import onnx
import torch

from .errors import ExportError
from .fold import FoldedStudent, StepStudent

log = logging.getLogger(__name__)

MIN_OPSET = 17
MAX_OPSET = 20  # the TorchScript exporter's maximum in torch 2.13 (torch.onnx._constants)
SEQ_INPUT, SEQ_OUTPUT = "imu", "torque"
STEP_INPUTS, STEP_OUTPUTS = ("imu", "h_in"), ("torque", "h_out")


def _torch_export(module: torch.nn.Module, args: tuple, input_names, output_names, dynamic_axes, opset: int) -> onnx.ModelProto:
    buf = io.BytesIO()
    with warnings.catch_warnings(record=True) as caught, torch.no_grad():
        warnings.simplefilter("always")
        try:
            torch.onnx.export(module, args, buf, dynamo=False, opset_version=opset, input_names=list(input_names),
                              output_names=list(output_names), dynamic_axes=dynamic_axes, do_constant_folding=True)
        except Exception as e:  # the exporter raises many types; all mean "cannot export"
            raise ExportError(f"torch.onnx.export failed at opset {opset}: {type(e).__name__}: {e}") from e
    for w in caught:
        log.debug("torch.onnx.export: %s: %s", w.category.__name__, str(w.message).splitlines()[0])
    model = onnx.load_from_string(buf.getvalue())
    model.producer_name, model.producer_version = "pdckd.export", _pdckd_version()
    return model


def _pdckd_version() -> str:
    from pdckd import __version__

    return __version__


def export_sequence(folded: FoldedStudent, *, opset: int, seq_len: int, batch_example: int = 2) -> onnx.ModelProto:
    """imu (batch, seq_len, C) float32 raw units -> torque (batch, seq_len, J) N*m/kg, with one ONNX GRU op."""
    x = torch.zeros(batch_example, seq_len, folded.n_channels)
    return _torch_export(folded, (x,), [SEQ_INPUT], [SEQ_OUTPUT],
                         {SEQ_INPUT: {0: "batch"}, SEQ_OUTPUT: {0: "batch"}}, opset)


def export_step(folded: FoldedStudent, *, opset: int, batch_example: int = 2) -> onnx.ModelProto:
    """imu (batch, C), h_in (layers, batch, H) -> torque (batch, J), h_out (layers, batch, H)."""
    step = StepStudent(folded)
    x = torch.zeros(batch_example, folded.n_channels)
    h = torch.zeros(folded.layers, batch_example, folded.hidden)
    axes = {"imu": {0: "batch"}, "h_in": {1: "batch"}, "torque": {0: "batch"}, "h_out": {1: "batch"}}
    return _torch_export(step, (x, h), STEP_INPUTS, STEP_OUTPUTS, axes, opset)


def save_inline(model: onnx.ModelProto, path: str | Path) -> Path:
    """Write one self-contained .onnx file (weights inline, never an external .data file)."""
    path = Path(path)
    onnx.save_model(model, str(path), save_as_external_data=False)
    return path


def _shape_of(vi: onnx.ValueInfoProto) -> list:
    return [d.dim_param if d.dim_param else (d.dim_value if d.HasField("dim_value") else None)
            for d in vi.type.tensor_type.shape.dim]


def io_signature(model: onnx.ModelProto) -> dict[str, list[dict]]:
    """{"inputs": [{"name","shape","dtype"}...], "outputs": [...]} as declared by the graph."""
    def sig(vis):
        return [{"name": v.name, "shape": _shape_of(v),
                 "dtype": onnx.helper.tensor_dtype_to_np_dtype(v.type.tensor_type.elem_type).name} for v in vis]

    inits = {i.name for i in model.graph.initializer}
    return {"inputs": sig([v for v in model.graph.input if v.name not in inits]), "outputs": sig(model.graph.output)}


def check_onnx(path: str | Path, *, expect: dict[str, list[dict]] | None = None, min_opset: int = MIN_OPSET) -> onnx.ModelProto:
    """Full ONNX checker + strict shape inference; weights inline; opset; optional I/O signature.

    Raises ExportError naming the file and the problem.
    """
    path = Path(path)
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as e:
        raise ExportError(f"{path.name}: cannot be read back as ONNX: {e}") from e
    external = [t.name for t in model.graph.initializer if t.data_location == onnx.TensorProto.EXTERNAL]
    if external:
        raise ExportError(f"{path.name}: weights stored outside the file ({external[:3]}...); expected inline")
    opset = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), None)
    if opset is None or opset < min_opset:
        raise ExportError(f"{path.name}: default-domain opset {opset}, need >= {min_opset}")
    try:
        onnx.checker.check_model(model, full_check=True)
        inferred = onnx.shape_inference.infer_shapes(model, check_type=True, strict_mode=True)
    except Exception as e:  # ValidationError, InferenceError
        raise ExportError(f"{path.name}: ONNX checker / shape inference failed: {e}") from e
    if expect is not None:
        got = io_signature(inferred)
        if got != expect:
            raise ExportError(f"{path.name}: I/O signature {got} differs from the expected {expect}")
    return model
