"""ONNX graphs of the export: structure (no adapter), checker, fixed time axis, step model, MatMul-form
GRU equivalence, int8 quantisation of the recurrent weights."""

from collections import Counter

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from pdckd.export import gru_ops, onnx_export, parity, quantize
from pdckd.export.errors import ExportError
from pdckd.export.fold import FoldedStudent, folded_weights
from pdckd.core.student import Student, StudentConfig

ANCHOR = 256


def _folded(hidden=16, layers=1, seed=0):
    torch.manual_seed(seed)
    s = Student(StudentConfig(hidden=hidden, layers=layers, anchor_dim=ANCHOR)).eval()
    s.set_normalization(torch.randn(24) * 3, torch.rand(24) * 4 + 0.5)
    return s, FoldedStudent(s)


def _x(n=3, t=101, seed=1):
    return (np.random.default_rng(seed).normal(size=(n, t, 24)) * 4 + 1).astype(np.float32)


def _ops(graph: onnx.GraphProto) -> Counter:
    """Op counts of a graph including every subgraph (Scan bodies)."""
    c = Counter()
    for n in graph.node:
        c[n.op_type] += 1
        for a in n.attribute:
            if a.type == onnx.AttributeProto.GRAPH:
                c.update(_ops(a.g))
    return c


def _torch(module, x):
    with torch.no_grad():
        return module(torch.from_numpy(x)).numpy()


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    s, f = _folded()
    d = tmp_path_factory.mktemp("seq")
    m = onnx_export.export_sequence(f, opset=17, seq_len=101)
    onnx_export.save_inline(m, d / "student.onnx")
    return s, f, d / "student.onnx"


def test_fp32_graph_has_no_adapter_and_one_head_matmul(seq):
    s, f, path = seq
    m = onnx_export.check_onnx(path, expect={
        "inputs": [{"name": "imu", "shape": ["batch", 101, 24], "dtype": "float32"}],
        "outputs": [{"name": "torque", "shape": ["batch", 101, 3], "dtype": "float32"}]})
    ops = _ops(m.graph)
    assert ops["GRU"] == 1
    assert ops["MatMul"] + ops["Gemm"] == 1, f"exactly one hidden->3 layer after the GRU, got {dict(ops)}"
    inits = {i.name: tuple(i.dims) for i in m.graph.initializer}
    head = [n for n in m.graph.node if n.op_type in ("MatMul", "Gemm")][0]
    assert sorted(inits[n] for n in head.input if n in inits) in ([(16, 3)], [(3, 16)])
    assert not [k for k, d in inits.items() if ANCHOR in d], "a 256-wide (anchor) initializer survived the fold"
    assert ops["Sub"] >= 1 and ops["Div"] >= 1  # normalisation lives in the graph


def test_fp32_weights_inline_and_raw_units(seq, tmp_path):
    s, f, path = seq
    assert list(path.parent.iterdir()) == [path], "no external .onnx.data file"
    m = onnx.load(str(path), load_external_data=False)
    assert all(t.data_location != onnx.TensorProto.EXTERNAL for t in m.graph.initializer)
    x = _x(5)
    y = parity.run_sequence(parity.session(path), x)
    # tol: ORT's fused GRU kernel vs PyTorch's on raw-unit input, float32 rounding (~1e-7 seen); 1e-5 = 10x under budget
    np.testing.assert_allclose(y, _torch(s, x), rtol=1e-5, atol=1e-5)


def test_time_axis_is_fixed_and_enforced_batch_dynamic(seq):
    _, _, path = seq
    sess = parity.session(path)
    for b in (1, 7):
        assert sess.run(None, {"imu": _x(b)})[0].shape == (b, 101, 3)
    with pytest.raises(ort.capi.onnxruntime_pybind11_state.InvalidArgument):
        sess.run(None, {"imu": _x(1, t=100)})


def test_step_model_rolled_equals_sequence_model(seq, tmp_path):
    _, f, path = seq
    step = onnx_export.export_step(f, opset=17)
    onnx_export.save_inline(step, tmp_path / "step.onnx")
    onnx_export.check_onnx(tmp_path / "step.onnx", expect={
        "inputs": [{"name": "imu", "shape": ["batch", 24], "dtype": "float32"},
                   {"name": "h_in", "shape": [1, "batch", 16], "dtype": "float32"}],
        "outputs": [{"name": "torque", "shape": ["batch", 3], "dtype": "float32"},
                    {"name": "h_out", "shape": [1, "batch", 16], "dtype": "float32"}]})
    x = _x(4)
    rolled = parity.roll_step(parity.session(tmp_path / "step.onnx"), x, layers=1, hidden=16)
    full = parity.run_sequence(parity.session(path), x)
    # tol: the same GRU kernel one step at a time vs over the sequence: float32 rounding only
    np.testing.assert_allclose(rolled, full, rtol=1e-5, atol=1e-6)


def test_reference_evaluator_agrees(seq):
    s, _, path = seq
    x = _x(2)
    y = parity.run_reference(onnx.load(str(path)), x)
    # tol: numpy (float32) reference implementation vs PyTorch; rounding only
    np.testing.assert_allclose(y, _torch(s, x), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("form", gru_ops.FORMS)
@pytest.mark.parametrize("layers", [1, 2])
def test_matmul_gru_equals_pytorch(form, layers, tmp_path):
    s, f = _folded(hidden=12, layers=layers)
    m = gru_ops.build_matmul_gru(folded_weights(f), form=form)
    onnx_export.save_inline(m, tmp_path / "mm.onnx")
    onnx_export.check_onnx(tmp_path / "mm.onnx")
    ops = _ops(m.graph)
    assert ops["GRU"] == 0 and ops["MatMul"] >= 2
    x = _x(3)
    y = parity.run_sequence(parity.session(tmp_path / "mm.onnx"), x)
    # tol: same arithmetic as PyTorch's GRU, different summation order: float32 rounding only
    np.testing.assert_allclose(y, _torch(s, x), rtol=1e-5, atol=1e-5)


def _recurrent_weight_names(model: onnx.ModelProto) -> list[tuple[str, int]]:
    out = []

    def walk(g):
        out.extend((t.name, t.data_type) for t in g.initializer if "W_hh" in t.name)
        for n in g.node:
            for a in n.attribute:
                if a.type == onnx.AttributeProto.GRAPH:
                    walk(a.g)
    walk(model.graph)
    return out


def test_dynamic_int8_quantises_the_recurrent_weights(tmp_path):
    s, f = _folded(hidden=16)
    mm = gru_ops.build_matmul_gru(folded_weights(f), form="scan")
    q = quantize.quantize_dynamic_int8(mm, tmp_path / "q.onnx")
    m = onnx_export.check_onnx(q)
    ops = _ops(m.graph)
    assert ops["MatMulInteger"] == 3 and ops["DynamicQuantizeLinear"] == 3, dict(ops)  # input proj, W_hh, head
    assert ops["MatMul"] == 0, "every MatMul must be quantised"
    assert m.ir_version == 8, "opset 17's IR version, loadable by older onnxruntime releases"
    body = [n for n in m.graph.node if n.op_type == "Scan"][0].attribute
    body_ops = _ops([a for a in body if a.name == "body"][0].g)
    assert body_ops["MatMulInteger"] == 1, "the recurrent h W_hh^T inside the Scan body must be int8"
    rec = _recurrent_weight_names(m)
    assert ("scan0_gru0_W_hh_T_quantized", onnx.TensorProto.INT8) in rec
    assert not [n for n, t in rec if t == onnx.TensorProto.FLOAT and n.endswith("W_hh_T")], "fp32 W_hh left behind"
    x = _x(3)
    y8 = parity.run_sequence(parity.session(q), x)
    y = _torch(s, x)
    # tol: int8 weights (scale ~ max|w|/127) and per-call uint8 activations on an untrained model with O(0.3)
    # outputs give errors ~1e-2; 0.05 catches a broken graph (errors O(output)) without flaking on rounding
    assert np.abs(y8 - y).max() < 0.05 and np.abs(y8 - y).max() > 0  # quantised: close, but not identical


@pytest.mark.parametrize("hidden", [32, 64, 128])
def test_scan_int8_weight_matrices_are_over_3x_smaller_at_every_size(hidden, tmp_path):
    # size does not depend on training, so an untrained student is representative. The parity check is on
    # the weight matrices: the file ratio falls with size (a Scan graph's fixed structure), see parity.py
    s, f = _folded(hidden=hidden)
    fp32 = onnx_export.export_sequence(f, opset=17, seq_len=101)
    q = quantize.quantize_dynamic_int8(gru_ops.build_matmul_gru(folded_weights(f), form="scan"), tmp_path / "q.onnx",
                                       head_int8=False)
    m8 = onnx.load(str(q))
    g = 3 * hidden  # gate rows
    # fp32: W_ih (1, 3H, 24), W_hh (1, 3H, H), head (H, 3) in float32; int8: the two GRU matrices in int8, head fp32
    assert parity.matrix_bytes(fp32) == 4 * (g * 24 + g * hidden + hidden * 3)
    assert parity.matrix_bytes(m8) == g * 24 + g * hidden + 4 * hidden * 3, "the Scan body's W_hh must be counted"
    assert parity.matrix_bytes(fp32) / parity.matrix_bytes(m8) >= 3.5


def test_unrolled_graph_is_large_which_is_why_scan_is_the_default():
    # documents the measured reason for FORM_FOR_MODE: 101 written-out steps cost >1000 nodes
    _, f = _folded(hidden=8)
    m = gru_ops.build_matmul_gru(folded_weights(f), form="unrolled")
    assert len(m.graph.node) > 1000 and _ops(m.graph)["MatMul"] == 102  # 1 input proj + 100 recurrent + head
    assert quantize.FORM_FOR_MODE["dynamic"] == "scan"


def test_static_qdq_quantises_matmuls(tmp_path):
    s, f = _folded(hidden=8)
    mm = gru_ops.build_matmul_gru(folded_weights(f), form="unrolled")
    q = quantize.quantize_static_int8(mm, tmp_path / "q.onnx", _x(8, seed=3))
    m = onnx_export.check_onnx(q)
    ops = _ops(m.graph)
    assert ops["QuantizeLinear"] > 0 and ops["DequantizeLinear"] > 0
    assert quantize.int8_weight_names(m), "static QDQ must store int8 weights"
    x = _x(2)
    # tol: see the dynamic test; static activation ranges come from 8 calibration cycles of the same distribution
    assert np.abs(parity.run_sequence(parity.session(q), x) - _torch(s, x)).max() < 0.1


def test_check_onnx_rejects_bad_files(tmp_path, seq):
    _, f, path = seq
    (tmp_path / "junk.onnx").write_bytes(b"not an onnx file at all")
    with pytest.raises(ExportError, match="cannot be read back"):
        onnx_export.check_onnx(tmp_path / "junk.onnx")
    with pytest.raises(ExportError, match="I/O signature"):
        onnx_export.check_onnx(path, expect={"inputs": [], "outputs": []})
    m = onnx.load(str(path))
    onnx.save_model(m, str(tmp_path / "ext.onnx"), save_as_external_data=True, all_tensors_to_one_file=True,
                    location="ext.onnx.data", size_threshold=0)
    with pytest.raises(ExportError, match="outside the file"):
        onnx_export.check_onnx(tmp_path / "ext.onnx")
    with pytest.raises(ExportError, match="opset"):
        onnx_export.check_onnx(path, min_opset=99)


def test_fp32_head_option_quantises_only_the_gru(tmp_path):
    _, f = _folded(hidden=16)
    mm = gru_ops.build_matmul_gru(folded_weights(f), form="scan")
    m = onnx_export.check_onnx(quantize.quantize_dynamic_int8(mm, tmp_path / "q.onnx", head_int8=False))
    ops = _ops(m.graph)
    assert ops["MatMulInteger"] == 2 and ops["MatMul"] == 1  # input projection + W_hh int8; head fp32
    head = [n for n in m.graph.node if n.name == quantize.HEAD_NODE]
    assert head and head[0].op_type == "MatMul"
    assert {t.name: t.data_type for t in m.graph.initializer}["head_W_T"] == onnx.TensorProto.FLOAT


@pytest.mark.parametrize("opset", [18, 20])
def test_other_opsets_export_and_check(opset, tmp_path):
    s, f = _folded(hidden=8)
    for name, m in {"seq": onnx_export.export_sequence(f, opset=opset, seq_len=101),
                    "step": onnx_export.export_step(f, opset=opset),
                    "mm": gru_ops.build_matmul_gru(folded_weights(f), form="scan", opset=opset)}.items():
        onnx_export.save_inline(m, tmp_path / f"{name}.onnx")
        assert onnx_export.check_onnx(tmp_path / f"{name}.onnx").opset_import[0].version == opset
    x = _x(2)
    # tol: float32 rounding only, as for opset 17
    np.testing.assert_allclose(parity.run_sequence(parity.session(tmp_path / "mm.onnx"), x), _torch(s, x), rtol=1e-5, atol=1e-5)
