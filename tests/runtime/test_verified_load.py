"""What onnxruntime loads is what was verified: bytes read once, hashed, the same bytes loaded;
models with external data refused; every .onnx carries its contract in metadata_props.

The external-data walker (pdckd.runtime.modelbytes, a hand-written protobuf reader, since the
runtime may not import onnx) is checked against onnx's own API, an independent implementation.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import external_data_helper, helper, numpy_helper

from pdckd import schema
from pdckd.paths import SHIPPED_MODELS
from pdckd.runtime import ModelLoadError, StepModel, StepsModel, TorqueEstimator
from pdckd.runtime.manifest import resolve, sha256_file
from pdckd.runtime.modelbytes import WireError, external_tensors
from pdckd.runtime.session import DEFAULT, make_session
from pdckd.runtime.steps import run_tapes

SHIPPED = SHIPPED_MODELS


def _onnx_external(model: onnx.ModelProto) -> list[str]:
    """onnx's own view: every tensor (subgraphs included) whose data lives outside the file."""
    return sorted(t.name for t in external_data_helper._get_all_tensors(model)
                  if external_data_helper.uses_external_data(t))


def _names(found: list[str]) -> list[str]:
    return sorted(n.rsplit("/", 1)[-1] for n in found)


@pytest.mark.parametrize("name", ["student.onnx", "student_int8.onnx", "student_step.onnx", "student_steps.onnx"])
def test_walker_agrees_with_onnx_on_shipped_and_externalised_models(tmp_path, name):
    path = SHIPPED / name
    assert external_tensors(path.read_bytes()) == [] == _onnx_external(onnx.load(str(path)))
    # the same model with every tensor >= 0 bytes moved to a side file, subgraphs (int8: Scan body) included
    m = onnx.load(str(path))
    onnx.save_model(m, str(tmp_path / name), save_as_external_data=True, all_tensors_to_one_file=True,
                    location="w.data", size_threshold=0)
    ext = onnx.load(str(tmp_path / name), load_external_data=False)
    expect = _onnx_external(ext)
    assert expect, "onnx moved nothing: the check would be vacuous"
    assert _names(external_tensors((tmp_path / name).read_bytes())) == expect


def test_walker_finds_external_tensors_in_constant_nodes_and_subgraphs():
    ext = numpy_helper.from_array(np.zeros(2, np.float32), "w_ext")
    external_data_helper.set_external_data(ext, location="w.bin")
    ext.data_location = onnx.TensorProto.EXTERNAL
    ext.ClearField("raw_data")
    inner = helper.make_graph([helper.make_node("Constant", [], ["c"], value=ext)], "body", [],
                              [helper.make_tensor_value_info("c", onnx.TensorProto.FLOAT, [2])])
    outer = helper.make_graph([helper.make_node("If", ["cond"], ["c"], then_branch=inner, else_branch=inner)], "g",
                              [helper.make_tensor_value_info("cond", onnx.TensorProto.BOOL, [])],
                              [helper.make_tensor_value_info("c", onnx.TensorProto.FLOAT, [2])],
                              [numpy_helper.from_array(np.zeros(3, np.float32), "inline")])
    found = external_tensors(helper.make_model(outer).SerializeToString())
    assert found == ["subgraph/w_ext", "subgraph/w_ext"]  # then and else branch


def test_walker_rejects_truncated_bytes():
    data = (SHIPPED / "student.onnx").read_bytes()
    with pytest.raises(WireError):
        external_tensors(data[: len(data) // 2])


def test_estimator_refuses_a_model_with_external_data(copied_artifacts):
    d = copied_artifacts
    m = onnx.load(str(d / "student.onnx"))
    onnx.save_model(m, str(d / "student.onnx"), save_as_external_data=True, location="student.onnx.data",
                    size_threshold=0)
    man = json.loads((d / "manifest.json").read_text())
    man["models"]["fp32"]["sha256"] = sha256_file(d / "student.onnx")  # the hash matches: only the data is outside
    (d / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(ModelLoadError, match=r"tensor\(s\) stored in external data files .*self-contained"):
        TorqueEstimator(d, variant="fp32")


def test_session_is_built_from_the_verified_bytes_not_the_path(copied_artifacts):
    """Swap the file between verification and session creation: the session must still run the
    verified model (it never reopens the path)."""
    d = copied_artifacts
    _, mf = resolve(d, "fp32")
    other = onnx.load(str(d / "student.onnx"))
    w = next(i for i in other.graph.initializer if i.name.endswith("head.bias") or "bias" in i.name)
    arr = numpy_helper.to_array(w).copy() + 10.0  # a different model: every torque +10-ish
    w.CopyFrom(numpy_helper.from_array(arr, w.name))
    onnx.save_model(other, str(d / "student.onnx"))
    sess = make_session(mf, DEFAULT)
    x = np.zeros((1, schema.SEQ_LEN, schema.N_CHANNELS), np.float32)
    want = ort.InferenceSession(mf.data, providers=["CPUExecutionProvider"]).run(None, {"imu": x})[0]
    swapped = ort.InferenceSession(str(d / "student.onnx"), providers=["CPUExecutionProvider"]).run(None, {"imu": x})[0]
    got = sess.run(None, {"imu": x})[0]
    assert np.array_equal(got, want) and not np.allclose(got, swapped)
    with pytest.raises(ModelLoadError, match="sha256 mismatch"):  # and a fresh load sees the swap
        TorqueEstimator(d, variant="fp32")


def test_every_onnx_carries_its_contract_in_metadata_props():
    man = json.loads((SHIPPED / "manifest.json").read_text())
    for variant, entry in man["models"].items():
        meta = ort.InferenceSession(str(SHIPPED / entry["file"]), providers=["CPUExecutionProvider"]) \
            .get_modelmeta().custom_metadata_map
        assert meta["pdckd.variant"] == variant
        assert json.loads(meta["pdckd.channels"]) == man["channels"] == list(schema.CHANNELS)
        assert json.loads(meta["pdckd.channel_units"]) == man["channel_units"]
        assert json.loads(meta["pdckd.joints"]) == man["joints"]
        assert meta["pdckd.torque_units"] == man["torque_units"] == "N*m/kg"
        assert int(meta["pdckd.seq_len"]) == man["seq_len"] and float(meta["pdckd.sample_rate_hz"]) == 200.0
        fs = json.loads(meta["pdckd.full_scale"])
        assert fs["acc_g"] == pytest.approx(16.0) and fs["gyro_deg_s"] == pytest.approx(2000.0)
        assert fs["acc_m_s2"] == man["full_scale"]["acc_m_s2"]
        assert meta["pdckd.source_checkpoint_sha256"] == man["source_checkpoint"]["sha256"]
        assert meta["pdckd.source_checkpoint_sha256"] == sha256_file(SHIPPED / "student.pt")


def test_steps_model_rows_equal_the_step_model_bitwise(tiny_artifacts):
    """Ragged rows, some from a carried state, some from zero, several runs carrying the state ==
    one step-model call per step (rtol = atol = 0: same GRU op and weights, rows independent)."""
    d = tiny_artifacts
    steps, step = StepsModel(d), StepModel(d)
    rng = np.random.default_rng(3)
    tapes = [steps.tape() for _ in range(4)]
    hs = [step.initial_state(1) for _ in tapes]
    for run in range(3):  # three ticks
        want = []
        for k, tp in enumerate(tapes):
            ys = []
            for seg in range(2):
                if (seg == 1 and k % 2) or (run == 1 and k == 2 and seg == 0):  # heel strikes: zero state
                    tp.reset()
                    hs[k] = step.initial_state(1)
                for _ in range(int(rng.integers(0 if k == 3 else 1, 6))):  # tape 3 may have no step at all
                    x = rng.normal(0, 3, schema.N_CHANNELS).astype(np.float32)
                    tp.add(x)
                    y, hs[k] = step.step(x, hs[k])
                    ys.append(y)
            want.append(np.stack(ys) if ys else np.empty((0, schema.N_JOINTS), np.float32))
        got = run_tapes(steps, tapes)
        for k, tp in enumerate(tapes):
            assert np.array_equal(got[k], want[k]), (run, k)
            assert np.array_equal(tp.h, hs[k][:, 0]), (run, k)


def test_old_manifest_is_refused_with_the_reexport_command(tmp_path, tiny_artifacts):
    d = Path(shutil.copytree(tiny_artifacts, tmp_path / "a"))
    man = json.loads((d / "manifest.json").read_text())
    man["format_version"] = 1
    for k in ("full_scale", "input_stats"):
        man.pop(k)
    (d / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(ModelLoadError, match=r"format_version 1; this runtime reads version 2 .* `pdckd-export"):
        TorqueEstimator(d)
