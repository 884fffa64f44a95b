"""``student_steps.onnx``: many GRU steps of many streams in one onnxruntime call.

    imu (time, batch, C) raw units, seq_lens (batch,) int32, h_in (layers, batch, H)
        --> torque (time, batch, J) N*m/kg, h_out (layers, batch, H)

Why a second step model: a gateway's per-sample path costs per *call*, not per step. Most of a
call of the one-step model is onnxruntime's per-call overhead, not arithmetic (measured:
docs/results/2026-12-15_gateway.md, "Per-sample path"), so the runtime collects the phase-grid steps of a push (and, for many wearers, of every wearer in a
tick) and runs them as rows of one call. Rows have their own length (``seq_lens``; steps past a
row's length are padding and their outputs are meaningless) and their own initial state, so a
row can start from the zero state at a heel strike while another continues.

The graph is the ONNX ``GRU`` op with exactly the weights the single-step model uses (torch's
(r, z, n) gates reordered to ONNX's (z, r, h), ``linear_before_reset=1``, as torch.onnx writes
them), so a row of ``k`` steps gives bitwise what ``k`` calls of ``student_step.onnx`` give
(verified at export as one of the fp32 parity paths, and tested).
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from .fold import FoldedWeights

INPUTS = ("imu", "seq_lens", "h_in")
OUTPUTS = ("torque", "h_out")


def _zrn(a: np.ndarray, h: int) -> np.ndarray:
    """torch's gate blocks (r, z, n) along axis 0 -> ONNX's (z, r, h)."""
    r, z, n = a[:h], a[h:2 * h], a[2 * h:]
    return np.concatenate([z, r, n], axis=0)


def signature(layers: int, hidden: int, n_channels: int, n_joints: int) -> dict:
    """The I/O signature as check_onnx / the manifest write it."""
    return {"inputs": [{"name": "imu", "shape": ["time", "batch", n_channels], "dtype": "float32"},
                       {"name": "seq_lens", "shape": ["batch"], "dtype": "int32"},
                       {"name": "h_in", "shape": [layers, "batch", hidden], "dtype": "float32"}],
            "outputs": [{"name": "torque", "shape": ["time", "batch", n_joints], "dtype": "float32"},
                        {"name": "h_out", "shape": [layers, "batch", hidden], "dtype": "float32"}]}


def build_steps_model(w: FoldedWeights, *, opset: int, producer_version: str) -> onnx.ModelProto:
    """The multi-step, multi-row GRU graph of a folded student (see module docstring)."""
    h, c, j, L = w.hidden, w.n_channels, w.n_joints, len(w.layers)
    inits = [numpy_helper.from_array(w.in_mean.astype(np.float32), "in_mean"),
             numpy_helper.from_array(w.in_std.astype(np.float32), "in_std"),
             numpy_helper.from_array(np.ascontiguousarray(w.head_w.T, np.float32), "head_wt"),  # (H, J)
             numpy_helper.from_array(w.head_b.astype(np.float32), "head_b"),
             numpy_helper.from_array(np.array([1], np.int64), "axis1")]
    nodes = [helper.make_node("Sub", ["imu", "in_mean"], ["x_c"]),
             helper.make_node("Div", ["x_c", "in_std"], ["x_0"])]  # (T, B, C), as the step model normalises
    seq, h_outs = "x_0", []
    for k, lw in enumerate(w.layers):
        inits += [numpy_helper.from_array(_zrn(lw.w_ih, h)[None], f"W{k}"),  # (1, 3H, C_in)
                  numpy_helper.from_array(_zrn(lw.w_hh, h)[None], f"R{k}"),  # (1, 3H, H)
                  numpy_helper.from_array(np.concatenate([_zrn(lw.b_ih, h), _zrn(lw.b_hh, h)])[None], f"B{k}"),
                  numpy_helper.from_array(np.array([k], np.int64), f"s{k}"),
                  numpy_helper.from_array(np.array([k + 1], np.int64), f"e{k}")]
        if L == 1:
            h0 = "h_in"
        else:
            h0 = f"h_in{k}"
            nodes.append(helper.make_node("Slice", ["h_in", f"s{k}", f"e{k}"], [h0]))  # (1, B, H)
        nodes.append(helper.make_node("GRU", [seq, f"W{k}", f"R{k}", f"B{k}", "seq_lens", h0], [f"y{k}", f"hn{k}"],
                                      hidden_size=h, linear_before_reset=1))  # (T, 1, B, H), (1, B, H)
        nodes.append(helper.make_node("Squeeze", [f"y{k}", "axis1"], [f"seq{k}"]))  # (T, B, H)
        seq = f"seq{k}"
        h_outs.append(f"hn{k}")
    if L == 1:
        nodes.append(helper.make_node("Identity", [h_outs[0]], ["h_out"]))
    else:
        nodes.append(helper.make_node("Concat", h_outs, ["h_out"], axis=0))  # (L, B, H)
    nodes += [helper.make_node("MatMul", [seq, "head_wt"], ["t_raw"]),  # (T, B, J)
              helper.make_node("Add", ["t_raw", "head_b"], ["torque"])]
    ins = [helper.make_tensor_value_info("imu", TensorProto.FLOAT, ["time", "batch", c]),
           helper.make_tensor_value_info("seq_lens", TensorProto.INT32, ["batch"]),
           helper.make_tensor_value_info("h_in", TensorProto.FLOAT, [L, "batch", h])]
    outs = [helper.make_tensor_value_info("torque", TensorProto.FLOAT, ["time", "batch", j]),
            helper.make_tensor_value_info("h_out", TensorProto.FLOAT, [L, "batch", h])]
    graph = helper.make_graph(nodes, "pdckd_student_steps", ins, outs, inits)
    ops = [helper.make_opsetid("", opset)]
    model = helper.make_model(graph, opset_imports=ops, producer_name="pdckd.export", producer_version=producer_version)
    model.ir_version = helper.find_min_ir_version_for(ops)  # as torch.onnx writes it (opset 17: IR 8)
    return model


def roll_steps(sess, x: np.ndarray, layers: int, hidden: int, chunk: int = 7) -> np.ndarray:
    """Run the steps model over whole cycles from the zero state, a few steps per call with rows of
    unequal length (as a gateway's ticks produce them: row i takes 1 + (i + call) % chunk steps),
    carrying each row's state between calls: (N, T, C) -> (N, T, J)."""
    n, t_len, c = x.shape
    h = np.zeros((layers, n, hidden), np.float32)  # (L, N, H)
    out = np.zeros((n, t_len, int(sess.get_outputs()[0].shape[-1])), np.float32)
    pos = np.zeros(n, np.int64)  # next time index per row
    call = 0
    while (act := np.flatnonzero(pos < t_len)).size:
        lens = np.minimum(1 + (act + call) % chunk, t_len - pos[act])  # (A,) >= 1
        xs = np.zeros((int(lens.max()), act.size, c), np.float32)  # (T', A, C), zero padding
        for r, i in enumerate(act):
            xs[:lens[r], r] = x[i, pos[i]: pos[i] + lens[r]]
        y, h[:, act] = sess.run(None, {"imu": xs, "seq_lens": lens.astype(np.int32),
                                       "h_in": np.ascontiguousarray(h[:, act])})
        for r, i in enumerate(act):
            out[i, pos[i]: pos[i] + lens[r]] = y[:lens[r], r]
        pos[act] += lens
        call += 1
    return out
