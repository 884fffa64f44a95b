"""The folded student as an ONNX graph of MatMul and element-wise ops, so its weights can be quantised.

onnxruntime's quantiser cannot quantise the ONNX ``GRU`` op (it handles LSTM only); written as
MatMuls, every weight matrix (input projection, recurrent ``W_hh``, head) becomes a MatMul with an
initializer that ``quantize_dynamic`` / ``quantize_static`` turn into int8.

PyTorch GRU semantics (gate order r, z, n; ONNX ``linear_before_reset=1``)::

    gi_t = x_t W_ih^T + b_ih                    (all T steps in ONE MatMul, before the recurrence)
    gh_t = h_{t-1} W_hh^T + b_hh                (one MatMul per step)
    r, z = sigmoid(gi_t[:2H] + gh_t[:2H])
    n    = tanh(gi_t[2H:] + r * gh_t[2H:])
    h_t  = n + z * (h_{t-1} - n)                (== (1 - z) n + z h_{t-1})

Two forms of the recurrence:

- ``unrolled``: the fixed ``seq_len`` steps written out. With h_0 = 0 the first step needs no
  recurrent MatMul (h_0 W_hh^T = 0), so it is computed from the biases alone.
- ``scan``: one ONNX ``Scan`` over the time axis with the step as its body (time axis dynamic
  inside; the graph input still declares ``seq_len``).

Layers > 1 stack: each layer's (B, T, H) output is the next layer's input sequence.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from .fold import FoldedWeights, GRULayerWeights

FORMS = ("unrolled", "scan")


class _Graph:
    """Small helper to emit nodes with unique names."""

    def __init__(self, prefix: str = ""):
        self.nodes: list[onnx.NodeProto] = []
        self.inits: list[onnx.TensorProto] = []
        self._n = 0
        self.prefix = prefix

    def name(self, stem: str) -> str:
        self._n += 1
        return f"{self.prefix}{stem}_{self._n}"

    def init(self, stem: str, value: np.ndarray) -> str:
        n = f"{self.prefix}{stem}"
        self.inits.append(numpy_helper.from_array(np.ascontiguousarray(value), n))
        return n

    def op(self, op_type: str, inputs: list[str], n_out: int = 1, stem: str | None = None, **attrs) -> list[str]:
        base = self.name(stem or op_type.lower())
        outs = [f"{base}_o{i}" if n_out > 1 else base for i in range(n_out)]
        self.nodes.append(helper.make_node(op_type, inputs, outs, name=base, **attrs))
        return outs

    def op1(self, op_type: str, inputs: list[str], stem: str | None = None, **attrs) -> str:
        return self.op(op_type, inputs, 1, stem, **attrs)[0]


def _cell(g: _Graph, gi_rz: str, gi_n: str, h_prev: str | None, c: dict[str, str]) -> str:
    """Emit one GRU step (``c``: the layer's initializer names from _layer_consts).

    ``h_prev=None`` means h_{t-1} = 0. Returns the name of h_t (B, H).
    """
    if h_prev is None:
        # h_{t-1} = 0: gh = b_hh, so no recurrent MatMul is needed
        gh_rz, gh_n = c["b_hh_rz"], c["b_hh_n"]
    else:
        gh = g.op1("Add", [g.op1("MatMul", [h_prev, c["whT"]], stem="rec_matmul"), c["b_hh"]])  # (B, 3H)
        gh_rz, gh_n = g.op("Split", [gh, c["split_hh"]], 2, axis=-1)  # (B, 2H), (B, H)
    rz = g.op1("Sigmoid", [g.op1("Add", [gi_rz, gh_rz])])  # (B, 2H)
    r, z = g.op("Split", [rz, c["split_rz"]], 2, axis=-1)  # (B, H) each
    n = g.op1("Tanh", [g.op1("Add", [gi_n, g.op1("Mul", [r, gh_n])])])  # (B, H)
    if h_prev is None:
        return g.op1("Sub", [n, g.op1("Mul", [z, n])])  # (1 - z) n
    return g.op1("Add", [n, g.op1("Mul", [z, g.op1("Sub", [h_prev, n])])])


def _layer_consts(g: _Graph, lw: GRULayerWeights, k: int, *, first_step: bool) -> dict[str, str]:
    """Initializers of one layer; ``first_step`` adds the split biases the h_0 = 0 step uses."""
    h = lw.w_hh.shape[1]
    c = {
        "whT": g.init(f"gru{k}_W_hh_T", lw.w_hh.T.astype(np.float32)),  # (H, 3H)
        "b_hh": g.init(f"gru{k}_b_hh", lw.b_hh.astype(np.float32)),  # (3H,)
        "split_hh": g.init(f"gru{k}_split_rz_n", np.array([2 * h, h], np.int64)),
        "split_rz": g.init(f"gru{k}_split_r_z", np.array([h, h], np.int64)),
        "b_hh_rz": "", "b_hh_n": "",
    }
    if first_step:
        c["b_hh_rz"] = g.init(f"gru{k}_b_hh_rz", lw.b_hh[: 2 * h].astype(np.float32))  # (2H,)
        c["b_hh_n"] = g.init(f"gru{k}_b_hh_n", lw.b_hh[2 * h:].astype(np.float32))  # (H,)
    return c


def _input_projection(g: _Graph, seq: str, lw: GRULayerWeights, k: int) -> str:
    """gi = seq W_ih^T + b_ih for every time step at once: (B, T, C_in) -> (B, T, 3H)."""
    wiT = g.init(f"gru{k}_W_ih_T", lw.w_ih.T.astype(np.float32))  # (C_in, 3H)
    b_ih = g.init(f"gru{k}_b_ih", lw.b_ih.astype(np.float32))  # (3H,)
    return g.op1("Add", [g.op1("MatMul", [seq, wiT], stem=f"gru{k}_in_matmul"), b_ih])


def _unrolled_layer(g: _Graph, seq: str, lw: GRULayerWeights, k: int, seq_len: int) -> str:
    c = _layer_consts(g, lw, k, first_step=True)
    h = lw.w_hh.shape[1]
    gi = _input_projection(g, seq, lw, k)  # (B, T, 3H)
    gi_rz_all, gi_n_all = g.op("Split", [gi, c["split_hh"]], 2, axis=-1)  # (B, T, 2H), (B, T, H)
    hs: list[str] = []
    h_prev: str | None = None
    for t in range(seq_len):
        idx = g.init(f"t{t}", np.array(t, np.int64)) if k == 0 else f"t{t}"  # scalar index, shared by layers
        gi_rz = g.op1("Gather", [gi_rz_all, idx], axis=1)  # (B, 2H)
        gi_n = g.op1("Gather", [gi_n_all, idx], axis=1)  # (B, H)
        h_prev = _cell(g, gi_rz, gi_n, h_prev, c)
        hs.append(h_prev)
    flat = g.op1("Concat", hs, axis=1)  # (B, T*H)
    shape = g.init(f"gru{k}_seq_shape", np.array([0, seq_len, h], np.int64))  # 0 = keep batch
    return g.op1("Reshape", [flat, shape], stem=f"gru{k}_out")  # (B, T, H)


def _scan_body(lw: GRULayerWeights, k: int) -> onnx.GraphProto:
    """Scan body: state h (B, H); scan inputs gi_rz_t (B, 2H), gi_n_t (B, H) -> new state h_t, scan output h_t.

    The recurrent weights live in the body (its own initializers) so onnxruntime's quantiser, with
    ``EnableSubgraph``, finds and quantises them there.
    """
    b = _Graph(prefix=f"scan{k}_")
    c = _layer_consts(b, lw, k, first_step=False)
    hh = lw.w_hh.shape[1]
    h_in, gi_rz, gi_n = f"scan{k}_h_in", f"scan{k}_gi_rz_t", f"scan{k}_gi_n_t"
    h_t = _cell(b, gi_rz, gi_n, h_in, c)
    h_out = b.op1("Identity", [h_t], stem="h_state")  # a Scan body output cannot be listed twice
    h_scan = b.op1("Identity", [h_t], stem="h_scan")
    f = TensorProto.FLOAT
    return helper.make_graph(
        b.nodes, f"gru{k}_step",
        [helper.make_tensor_value_info(h_in, f, ["batch", hh]),
         helper.make_tensor_value_info(gi_rz, f, ["batch", 2 * hh]),
         helper.make_tensor_value_info(gi_n, f, ["batch", hh])],
        [helper.make_tensor_value_info(h_out, f, ["batch", hh]), helper.make_tensor_value_info(h_scan, f, ["batch", hh])],
        initializer=b.inits,
    )


def _scan_layer(g: _Graph, seq: str, lw: GRULayerWeights, k: int, batch_of: str) -> str:
    hh = lw.w_hh.shape[1]
    gi = _input_projection(g, seq, lw, k)  # (B, T, 3H)
    split = g.init(f"gru{k}_split_gi", np.array([2 * hh, hh], np.int64))
    gi_rz, gi_n = g.op("Split", [gi, split], 2, axis=-1)  # (B, T, 2H), (B, T, H): split once, not per step
    h0_shape = g.op1("Concat", [batch_of, g.init(f"gru{k}_H", np.array([hh], np.int64))], axis=0)
    h0 = g.op1("ConstantOfShape", [h0_shape], value=numpy_helper.from_array(np.zeros(1, np.float32)))  # (B, H) zeros
    _, hs = g.op("Scan", [h0, gi_rz, gi_n], 2, stem=f"gru{k}_scan", body=_scan_body(lw, k), num_scan_inputs=2,
                 scan_input_axes=[1, 1], scan_output_axes=[1])
    return hs  # (B, T, H)


def build_matmul_gru(weights: FoldedWeights, *, form: str = "unrolled", seq_len: int = 101,
                     opset: int = 17, input_name: str = "imu", output_name: str = "torque") -> onnx.ModelProto:
    """The folded sequence model ``imu (batch, seq_len, C) -> torque (batch, seq_len, J)`` without a GRU op."""
    if form not in FORMS:
        raise ValueError(f"unknown GRU form {form!r}; expected one of {FORMS}")
    g = _Graph()
    mean = g.init("in_mean", weights.in_mean.astype(np.float32))
    std = g.init("in_std", weights.in_std.astype(np.float32))
    seq = g.op1("Div", [g.op1("Sub", [input_name, mean]), std], stem="normalise")  # (B, T, C)
    batch_of = None
    if form == "scan":
        batch_of = g.op1("Slice", [g.op1("Shape", [input_name]), g.init("i0", np.array([0], np.int64)),
                                   g.init("i1", np.array([1], np.int64))])
    for k, lw in enumerate(weights.layers):
        seq = (_unrolled_layer(g, seq, lw, k, seq_len) if form == "unrolled"
               else _scan_layer(g, seq, lw, k, batch_of))
    w = g.init("head_W_T", weights.head_w.T.astype(np.float32))  # (H, J): the folded adapter+head
    b = g.init("head_b", weights.head_b.astype(np.float32))
    g.nodes.append(helper.make_node("MatMul", [seq, w], ["head_matmul"], name="head_matmul"))
    g.nodes.append(helper.make_node("Add", ["head_matmul", b], [output_name], name="head_add"))
    f = TensorProto.FLOAT
    graph = helper.make_graph(
        g.nodes, f"pdckd_student_matmul_{form}",
        [helper.make_tensor_value_info(input_name, f, ["batch", seq_len, weights.n_channels])],
        [helper.make_tensor_value_info(output_name, f, ["batch", seq_len, weights.n_joints])],
        initializer=g.inits,
    )
    opsets = [helper.make_opsetid("", opset)]
    model = helper.make_model(graph, opset_imports=opsets, producer_name="pdckd.export")
    # the lowest IR version the opset allows (8 for opset 17), as the torch exporter writes: onnx's
    # default (the newest IR) would make the file unloadable by older onnxruntime releases
    model.ir_version = helper.find_min_ir_version_for(opsets)
    return model
