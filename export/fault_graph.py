"""The fault detector's per-cycle quantities as an extra output of the model's own ONNX graph (issue 26).

    imu (B, 101, 24) --[the model's nodes, untouched]--> torque (B, 101, 3)
        +--[~30 nodes appended here, named fault.*]--> fault_quantities (B, 79 + 40 + 303)
                                                         = [feats, phys, torque flattened]

Why: at one cycle per call the detector's numpy quantities (pdckd.runtime.faults.quantities) cost
~100-200 µs against the hidden-64 model's ~180-300 µs (shared 2-core machine), and a second
onnxruntime session pays tens of µs of fixed overhead per call (a probe of the detector as its own
graph was slower than numpy). Appended to the model's graph the same arithmetic runs inside the
*same* ``session.run``: an onnxruntime node on these small tensors costs ~0.5-1.5 µs against a
numpy call's ~1-3 µs, and the big steps (the cumulative sum, the covariance, the reductions) run as
single kernels. The runtime keeps only the fitted part in numpy (FaultDetector.check: the score's
product, one comparison over [physics, torque] against the limits and the envelope). The torque is
appended to the output so that comparison is one call.

Contract (tested in tests/export/test_fault_graph.py; checked at export by :func:`check_fused`):

* the appended nodes only read the graph's input and its torque output; no existing node,
  initializer or output changes, so ``torque`` is computed by the same kernels on the same values:
  bitwise equal to the graph without them (not merely within the export's 1e-4 N*m/kg budget);
* FUSED_OUTPUT equals ``[quantities(x).feats, quantities(x).phys, torque]`` (nominal cycle duration,
  as the runtime uses it) within RTOL / ATOL below: both are float32 computations of the same
  expressions from the same index tables, in another summation order;
* the graph carries no fitted number (only selection matrices, the integration step and floors):
  refitting ``fault_detector.json`` (pdckd.export.detector) never needs a new graph. The manifest's
  model entry names the output and its features version (``fault_output``); the runtime uses it only
  when that version is its own, else computes the quantities in numpy.

Costs measured while building it (onnxruntime 1.32, batch 1, one thread): a cumulative sum as a
(T, T) product or a product with N = 7 output columns ran 2-4x slower than CumSum plus a product
with N = 101; reductions along the contiguous axis ~4x faster than along axis 1, hence Z built
transposed. Session options (memory arena, memory pattern, optimisation level) changed nothing.
"""

from __future__ import annotations

import logging

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from pdckd.runtime import fault_quantities as F

log = logging.getLogger(__name__)

OUTPUT = F.FUSED_OUTPUT
FEATURES_VERSION = F.FEATURES_VERSION
PREFIX = "fault."  #: every appended node, initializer and intermediate value is named fault.* (no "/": the
#: runtime's protobuf walker reports a tensor as <graph path>/<name>)


class _G:
    """A tiny graph builder: appends nodes and initializers to ``graph`` under PREFIX names."""

    def __init__(self, graph: onnx.GraphProto, opset: int):
        self.g, self.n, self.opset = graph, 0, opset
        taken = {v for node in graph.node for v in (*node.input, *node.output)} | {i.name for i in graph.initializer}
        if any(name.startswith(PREFIX) for name in taken):
            raise ValueError(f"graph already has {PREFIX}* names: the detector's quantities are fused in already")

    def const(self, value, dtype=np.float32) -> str:
        name = f"{PREFIX}c{len(self.g.initializer)}"
        self.g.initializer.append(numpy_helper.from_array(np.asarray(value, dtype), name))
        return name

    def ints(self, value) -> str:
        return self.const(value, np.int64)

    def index(self, value) -> str:
        """Gather indices as int32 (half the bytes of int64; every index < 2^31)."""
        return self.const(value, np.int32)

    def selection(self, value) -> str:
        """A float32 matrix of small integers (the 0/+-1/2 selection matrices) stored as int8 and cast
        back: a quarter of the bytes, exact (every entry is an integer in int8's range), and free at
        run time (onnxruntime folds a Cast of an initializer when it builds the session)."""
        v = np.asarray(value, np.float32)
        if not (np.abs(v) <= 127).all() or not np.array_equal(v, np.round(v)):
            raise ValueError("selection(): entries must be integers in -127..127")
        return self.op("Cast", self.const(v.astype(np.int8), np.int8), to=TensorProto.FLOAT)

    def op(self, op_type: str, *inputs: str, out: str | None = None, **attrs) -> str:
        self.n += 1
        out = out or f"{PREFIX}{op_type.lower()}{self.n}"
        self.g.node.append(helper.make_node(op_type, list(inputs), [out], name=f"{PREFIX}{op_type}{self.n}", **attrs))
        return out

    def reduce(self, op_type: str, data: str, axis: int, keepdims: int = 0) -> str:
        """Reduce* over one axis: axes an attribute up to opset 17, an input from 18."""
        if self.opset >= 18:
            return self.op(op_type, data, self.ints([axis]), keepdims=keepdims)
        return self.op(op_type, data, axes=[axis], keepdims=keepdims)

    def take(self, data: str, idx) -> str:
        """data (B, N)[:, idx]"""
        return self.op("Gather", data, self.index(idx), axis=1)


def append_fault_outputs(model: onnx.ModelProto, input_name: str = "imu", torque_name: str = "torque") -> onnx.ModelProto:
    """A copy of ``model`` (a cycle graph: input ``input_name`` (B, 101, 24) float32 in the model's
    channel order and frames, output ``torque_name`` (B, 101, J)) with the output FUSED_OUTPUT
    (B, 79 + 40 + 101 * J) float32 appended: [quantities(x).feats, quantities(x).phys, torque
    flattened] at the nominal cycle duration, from the same index tables as the numpy reference
    (pdckd.runtime.faults). Opset 13 or later (the export's 17..20)."""
    opset = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), None)
    if opset is None or opset < 13:
        raise ValueError(f"append_fault_outputs: the graph's opset {opset} is below 13")
    if {i.name for i in model.graph.input} != {input_name} or torque_name not in {o.name for o in model.graph.output}:
        raise ValueError(f"append_fault_outputs: expected a graph with the one input {input_name!r} and the output "
                         f"{torque_name!r}")
    m = onnx.ModelProto()
    m.CopyFrom(model)
    g = _G(m.graph, opset)
    T, K = F.SEQ_LEN, F._K
    dt = np.float32(F.NOMINAL_CYCLE_S / (T - 1))
    # Z^T (B, 31, T) = [x^T; (W * dt)^T cumsum(x^T)]: built transposed, so the reductions run along the
    # contiguous axis and the covariance is Zc Zc^T (measured: reductions along axis 1 ~4x slower;
    # a cumulative sum as a (T, T) product, or a product with N = 7 columns, 2-4x slower than this)
    xt = g.op("Transpose", input_name, perm=[0, 2, 1])  # (B, 24, T)
    th = g.op("MatMul", g.const((F._W * dt).T), g.op("CumSum", xt, g.ints(2)))  # (B, 7, T) rad since the start
    zt = g.op("Concat", xt, th, axis=1)  # (B, 31, T)
    mu3 = g.reduce("ReduceMean", zt, 2, keepdims=1)  # (B, 31, 1)
    zc = g.op("Sub", zt, mu3)  # centred: the covariance has no cancellation
    cov = g.op("Mul", g.op("MatMul", zc, g.op("Transpose", zc, perm=[0, 2, 1])), g.const(1.0 / T))  # (B, 31, 31)
    # big, as (B, 31, 3 + 31 + T) rows [mean, max, min, covariance row, Z^T row] flattened in one Reshape
    big = g.op("Reshape", g.op("Concat", mu3, g.reduce("ReduceMax", zt, 2, keepdims=1),
                               g.reduce("ReduceMin", zt, 2, keepdims=1), cov, zt, axis=2),
               g.ints([0, F.BIG]))  # (B, BIG), quantities()' big
    # from_big, stage for stage
    u = g.take(big, F.U_INDEX)  # (B, 126)
    sv = g.op("Sqrt", g.op("Max", g.op("MatMul", g.op("Concat", g.op("Mul", u, u), u, axis=1), g.selection(F._SB)),
                           g.const(F._FB)))  # (B, 27)
    den = g.op("Max", g.op("MatMul", g.op("Concat", g.op("Mul", g.take(sv, F._P), g.take(sv, F._Q)), u, axis=1),
                           g.selection(F._SC)), g.const(F._FC))
    t = g.op("Div", g.take(u, F._NUM), den)  # (B, 13)
    fp = g.op("MatMul", g.op("Concat", u, sv, t, g.op("Atan", t), axis=1), g.selection(F._SD))  # (B, 79 + 40)
    flat_torque = g.op("Flatten", torque_name, axis=1)  # (B, T * J)
    g.op("Concat", fp, flat_torque, axis=1, out=OUTPUT)
    J = _torque_joints(model, torque_name)
    m.graph.output.append(helper.make_tensor_value_info(OUTPUT, TensorProto.FLOAT,
                                                        ["batch", F.N_FEATS + len(F.PHYS_COLUMNS) + T * J]))
    log.info("fused the fault detector's quantities into the graph: %d nodes", g.n)
    return m


def _torque_joints(model: onnx.ModelProto, torque_name: str) -> int:
    out = next(o for o in model.graph.output if o.name == torque_name)
    dims = out.type.tensor_type.shape.dim
    if len(dims) != 3 or not dims[2].HasField("dim_value"):
        raise ValueError(f"append_fault_outputs: output {torque_name!r} must be (batch, T, J) with a fixed J")
    return int(dims[2].dim_value)


#: fused vs numpy quantities, per element: |fused - numpy| <= ATOL + RTOL * |numpy|. Both are float32
#: computations of the same expressions in a different summation order (onnxruntime's GEMM and
#: reductions vs numpy's): over 101 samples the rounding reaches ~1e-6 of the summed magnitudes, so
#: values that cancel to ~0 (a cycle-mean rate, a net rotation) differ by ~1e-6 absolute and large
#: second moments (~1e3 (m/s^2)^2) by ~1e-6 relative. 1e-4 of either is 100x that, and far below any
#: difference a threshold could notice (the score threshold sits ~10 whitened units from a clean
#: cycle's score; the physics limits are tens of percent wide).
RTOL, ATOL = 1e-4, 1e-4


def output_entry(seq_sig: dict) -> dict:
    """The manifest's ``fault_output`` record of a fused cycle graph (the runtime reads it)."""
    T, J = seq_sig["outputs"][0]["shape"][1:]
    n = F.N_FEATS + len(F.PHYS_COLUMNS) + T * J
    return {"name": OUTPUT, "features_version": FEATURES_VERSION, "shape": ["batch", n],
            "layout": f"[quantities().feats ({F.N_FEATS}), quantities().phys ({len(F.PHYS_COLUMNS)}), "
                      f"torque flattened ({T} x {J})], nominal cycle duration {F.NOMINAL_CYCLE_S} s"}


def check_fused(fused, plain, x: np.ndarray, batch: int = 256) -> dict:
    """The fused graph's contract on cycles x (N, T, 24): ``fused`` / ``plain`` onnxruntime sessions of
    the graph with and without the appended nodes. Torque bitwise equal; FUSED_OUTPUT equal to
    [quantities(x).feats, .phys, torque] within RTOL/ATOL, and finite. Returns the record the
    export's parity report keeps (``passed``, ``failures``: what failed, in words)."""
    name = plain.get_inputs()[0].name
    yf, qf, yp = [], [], []
    for i in range(0, len(x), batch):
        xb = np.ascontiguousarray(x[i:i + batch], np.float32)
        a, b = fused.run(["torque", OUTPUT], {name: xb})
        yf.append(a), qf.append(b), yp.append(plain.run(["torque"], {name: xb})[0])
    yf, qf, yp = np.concatenate(yf), np.concatenate(qf), np.concatenate(yp)
    q = F.quantities(x)
    ref = np.concatenate([q.feats, q.phys, yp.reshape(len(x), -1)], axis=1)
    err = np.abs(qf.astype(np.float64) - ref)
    excess = err / (ATOL + RTOL * np.abs(ref.astype(np.float64)))  # <= 1 passes
    failures = []
    bitwise = bool(np.array_equal(yf, yp))
    if not bitwise:
        failures.append(f"torque differs from the unfused graph's (max |diff| {float(np.abs(yf - yp).max()):.3g} N*m/kg)")
    if not np.isfinite(qf).all():
        failures.append(f"{int((~np.isfinite(qf)).sum())} non-finite quantities")
    elif excess.max() > 1:
        k = np.unravel_index(int(excess.argmax()), excess.shape)
        failures.append(f"quantity column {k[1]} of cycle {k[0]}: {float(qf[k]):.6g} vs numpy {float(ref[k]):.6g} "
                        f"(tolerance {ATOL:g} + {RTOL:g} x |numpy|)")
    return {"cycles": int(len(x)), "torque_bitwise_equal": bitwise, "rtol": RTOL, "atol": ATOL,
            "max_abs": float(err.max()), "max_over_tolerance": float(excess.max()), "passed": not failures,
            "failures": failures}


def strip_fault_outputs(model: onnx.ModelProto) -> onnx.ModelProto:
    """The graph without the appended nodes: the model alone (the bench times it beside the fused one)."""
    m = onnx.ModelProto()
    m.CopyFrom(model)
    keep = [n for n in m.graph.node if not n.name.startswith(PREFIX)]
    inits = [i for i in m.graph.initializer if not i.name.startswith(PREFIX)]
    outs = [o for o in m.graph.output if o.name != OUTPUT]
    del m.graph.node[:], m.graph.initializer[:], m.graph.output[:]
    m.graph.node.extend(keep), m.graph.initializer.extend(inits), m.graph.output.extend(outs)
    return m
