"""int8 quantisation of the MatMul-form GRU (gru_ops) with onnxruntime's quantiser.

Modes (each choice below was measured; the figures:
docs/results/2026-12-17_docstring_measurements.md#pdckdexportquantize; re-measure every variant
side by side with ``python -m pdckd.export.sweep CHECKPOINT``):

- ``dynamic`` (default): ``quantize_dynamic``, int8 weights, activations quantised per call
  (``DynamicQuantizeLinear`` + ``MatMulInteger``, fused by onnxruntime into
  ``DynamicQuantizeMatMul``). Applied to the ``scan`` form with ``EnableSubgraph`` so the recurrent
  ``W_hh`` inside the Scan body is quantised once: the file is several times smaller than fp32. On the
  ``unrolled`` form the 101 written-out steps cost ~1800 nodes of graph structure, so the file is
  barely smaller than fp32 although every weight is int8.
- Weight scales are per output channel by default: on a hidden-128 student, per-tensor scales
  raised the worst joint's RMSE beyond the 2 % budget (parity.Budget), per-channel stayed within
  it, for a few per cent more bytes. ``head_int8=False`` keeps the 3 x H head in fp32 (+1.1 KB at
  H = 128) and cut the error further: the head's rounding reaches the output directly.
- Weights use 7 of their 8 bits (``reduce_range``), on every machine: onnxruntime's u8s8 int8
  kernels on AVX2 / AVX-512 CPUs without VNNI add pairs of u8×s8 products in int16 and saturate
  (onnxruntime's quantization guide: reduce-range "is designed for the U8S8 format on AVX2 and
  AVX512 (non-VNNI) machines to mitigate saturation issues"). An artifact is exported once and runs
  on gateways of either kind: on an AVX2-only CPU, full-range int8 raised the tiny test student's
  RMSE over fp32 beyond the 2 % budget; 7-bit weights cost VNNI machines one bit of weight
  resolution.
- ``static``: ``quantize_static`` in QDQ format with MinMax calibration on training cycles, MatMul
  nodes only (quantising the gate element-wise ops too made the recurrence less accurate and the
  graph larger). onnxruntime's static quantiser does not descend into a Scan body (measured: the
  body's MatMul stays fp32), so static uses the ``unrolled`` form.
"""

from __future__ import annotations

import contextlib
import logging
import tempfile
from pathlib import Path

import numpy as np
import onnx

from .errors import ExportError

log = logging.getLogger(__name__)

QUANT_MODES = ("dynamic", "static", "none")
#: the GRU form each mode needs (see the module docstring for why)
FORM_FOR_MODE = {"dynamic": "scan", "static": "unrolled"}


class _DropPreprocessHint(logging.Filter):
    """onnxruntime's quantiser logs on the root logger: a generic 'consider pre-processing' hint on every
    call, and one line per tensor it leaves unquantised on purpose (graph inputs, Scan state)."""

    NOISE = ("pre-processing before quantization", "Quantization parameters for tensor")

    def filter(self, record: logging.LogRecord) -> bool:
        return not any(n in record.getMessage() for n in self.NOISE)


@contextlib.contextmanager
def _quiet_root():
    f = _DropPreprocessHint()
    logging.root.addFilter(f)
    try:
        yield
    finally:
        logging.root.removeFilter(f)


HEAD_NODE = "head_matmul"  # the folded head's MatMul in gru_ops graphs


def _excluded(head_int8: bool) -> list[str]:
    return [] if head_int8 else [HEAD_NODE]


def quantize_dynamic_int8(fp32: onnx.ModelProto, out_path: Path, *, per_channel: bool = True,
                          head_int8: bool = True) -> Path:
    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory(dir=out_path.parent, prefix=".quant-") as tmp, _quiet_root():
        src = Path(tmp) / "fp32.onnx"
        onnx.save_model(fp32, str(src))
        try:
            quantize_dynamic(src, out_path, weight_type=QuantType.QInt8, per_channel=per_channel,
                             reduce_range=True,  # no u8s8 saturation on non-VNNI CPUs (module docstring)
                             op_types_to_quantize=["MatMul"], nodes_to_exclude=_excluded(head_int8),
                             extra_options={"EnableSubgraph": True})
        except Exception as e:
            raise ExportError(f"dynamic int8 quantisation failed: {type(e).__name__}: {e}") from e
    return out_path


def _cycle_reader(x: np.ndarray, input_name: str, batch: int = 16):
    """A CalibrationDataReader over raw training cycles, in small batches."""
    from onnxruntime.quantization import CalibrationDataReader

    class _Reader(CalibrationDataReader):
        def __init__(self):
            self._feeds = [{input_name: np.ascontiguousarray(x[i:i + batch], np.float32)} for i in range(0, len(x), batch)]
            self._it = iter(self._feeds)

        def get_next(self):
            return next(self._it, None)

        def rewind(self):
            self._it = iter(self._feeds)

    return _Reader()


def quantize_static_int8(fp32: onnx.ModelProto, out_path: Path, calib_x: np.ndarray, *, input_name: str = "imu",
                         per_channel: bool = True, head_int8: bool = True) -> Path:
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    if calib_x.ndim != 3 or len(calib_x) == 0:
        raise ExportError(f"static quantisation needs calibration cycles (N, T, C), got shape {calib_x.shape}")
    with tempfile.TemporaryDirectory(dir=out_path.parent, prefix=".quant-") as tmp, _quiet_root():
        src = Path(tmp) / "fp32.onnx"
        onnx.save_model(fp32, str(src))
        try:
            quantize_static(src, out_path, _cycle_reader(calib_x, input_name), quant_format=QuantFormat.QDQ,
                            op_types_to_quantize=["MatMul"], nodes_to_exclude=_excluded(head_int8), per_channel=per_channel,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, reduce_range=True,
                            calibrate_method=CalibrationMethod.MinMax)
        except Exception as e:
            raise ExportError(f"static int8 quantisation failed: {type(e).__name__}: {e}") from e
    return out_path


def int8_weight_names(model: onnx.ModelProto) -> dict[str, str]:
    """{initializer name: graph or subgraph it lives in} for every int8/uint8 initializer, subgraphs included."""
    out: dict[str, str] = {}

    def walk(g: onnx.GraphProto):
        for t in g.initializer:
            if t.data_type in (onnx.TensorProto.INT8, onnx.TensorProto.UINT8):
                out[t.name] = g.name
        for n in g.node:
            for a in n.attribute:
                if a.type == onnx.AttributeProto.GRAPH:
                    walk(a.g)
                for sg in a.graphs:
                    walk(sg)

    walk(model.graph)
    return out
