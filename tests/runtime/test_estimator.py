"""TorqueEstimator: manifest verification, model-load errors, predict contract, thread safety."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from pdckd import schema
from pdckd.runtime import InvalidInputError, ModelLoadError, ModelOutputError, PdckdRuntimeError, TorqueEstimator
from pdckd.runtime.manifest import sha256_file


@pytest.fixture(scope="module")
def art(tiny_artifacts) -> Path:
    return tiny_artifacts


@pytest.fixture(scope="module")
def est(art) -> TorqueEstimator:
    return TorqueEstimator(art)


def _cycles(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(0, 2, (n, schema.SEQ_LEN, schema.N_CHANNELS)).astype(np.float32)


def _edit_manifest(d: Path, **changes) -> None:
    p = d / "manifest.json"
    m = json.loads(p.read_text())
    for k, v in changes.items():
        if v is None:
            m.pop(k)
        else:
            m[k] = v
    p.write_text(json.dumps(m))


def test_exposes_the_manifest_contract(est):
    assert est.channels == schema.CHANNELS
    assert est.channel_units == schema.CHANNEL_UNITS
    assert est.joints == schema.JOINTS
    assert est.units == schema.TORQUE_UNITS
    assert est.seq_len == schema.SEQ_LEN and est.sample_rate_hz == schema.SAMPLE_RATE_HZ
    assert est.variant == "fp32" and est.path.name == "student.onnx"
    # the measured default (pdckd.runtime.session): 1 intra-op thread, fastest at batch 1 on the 2-core class
    assert est.settings.intra_op_threads == 1 and est.settings.inter_op_threads == 1
    assert not est.settings.allow_spinning


def test_predict_matches_the_torch_student(art, est):
    import torch

    from pdckd.core.checkpoint import load_student

    ckpt = json.loads((art / "manifest.json").read_text())["source_checkpoint"]["path"]
    model, _ = load_student(ckpt)
    x = _cycles(5)
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    y = est.predict(x)
    assert y.dtype == np.float32 and y.shape == (5, schema.SEQ_LEN, schema.N_JOINTS)
    # fp32 ONNX GRU vs torch GRU: same maths, different kernels; observed ~1e-6, 1e-4 leaves margin
    np.testing.assert_allclose(y, ref, rtol=1e-4, atol=1e-5)


def test_single_cycle_batch_and_float64_agree(est):
    x = _cycles(3, seed=1)
    yb = est.predict(x)
    # batch vs one-at-a-time and float64 (cast to float32 inside): identical maths per row; tolerance
    # only for a possibly different GEMM blocking by batch size
    for i in range(3):
        np.testing.assert_allclose(est.predict(x[i]), yb[i], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(est.predict(x[i].astype(np.float64)), yb[i], rtol=1e-6, atol=1e-6)
    assert est.predict(x[0]).shape == (schema.SEQ_LEN, schema.N_JOINTS)


def test_body_mass_gives_newton_metres(est):
    x = _cycles(2, seed=2)
    y = est.predict(x)
    # float32 product: relative rounding only
    np.testing.assert_allclose(est.predict(x, body_mass=70.0), y * 70.0, rtol=1e-6, atol=0)
    np.testing.assert_allclose(est.predict(x, body_mass=[60, 80]), y * np.array([60, 80.0])[:, None, None],
                               rtol=1e-6, atol=0)
    np.testing.assert_allclose(est.predict(x[0], body_mass=75), y[0] * 75, rtol=1e-6, atol=0)
    for bad, what in ((0.0, "outside"), (-70.0, "outside"), (7e4, "outside"), (np.nan, "non-finite"),
                      ([60.0], "shape"), ("70", "dtype"), (True, "dtype")):
        with pytest.raises(InvalidInputError, match=what):
            est.predict(x, body_mass=bad)


@pytest.mark.parametrize("x, match", [
    (np.zeros((101, 23), np.float32), "23 channels.*expected 24"),
    (np.zeros((2, 101, 25), np.float32), "25 channels"),
    (np.zeros((100, 24), np.float32), "100 time points.*expected 101"),
    (np.zeros((2, 50, 24), np.float32), "50 time points"),
    (np.zeros((0, 101, 24), np.float32), "empty batch"),
    (np.zeros(24, np.float32), "1-D.*expected"),
    (np.zeros((1, 1, 101, 24), np.float32), "4-D"),
    (np.zeros((101, 24), np.int64), "dtype int64.*float32 or float64"),
    (np.zeros((101, 24), np.float16), "dtype float16"),
    (np.zeros((101, 24), np.complex64), "dtype complex64"),
    (np.zeros((101, 24), bool), "dtype bool"),
    ([[1.0] * 24] * 100 + [[1.0] * 3], "cannot be read|dtype object"),
    ("cycle", "dtype <U5"),
])
def test_bad_input_raises_naming_the_problem(est, x, match):
    with pytest.raises(InvalidInputError, match=match):
        est.predict(x)


@pytest.mark.parametrize("value, kind", [(np.nan, "NaN"), (np.inf, "inf"), (-np.inf, "inf")])
def test_non_finite_input_raises(est, value, kind):
    x = _cycles(2)
    x[1, 40, 7] = value
    with pytest.raises(InvalidInputError, match=rf"1 non-finite.*{kind} first at index \(1, 40, 7\)"):
        est.predict(x)


def test_concurrent_predict_equals_serial(art):
    est = TorqueEstimator(art, threads=2)
    xs = [_cycles(1 + i % 3, seed=10 + i) for i in range(24)]
    serial = [est.predict(x) for x in xs]
    results: dict[int, np.ndarray] = {}
    errors = []
    barrier = threading.Barrier(6)

    def worker(k):
        try:
            barrier.wait()
            for _ in range(3):
                for i in range(k, len(xs), 6):
                    results[(k, i)] = est.predict(xs[i])
        except Exception as e:  # surfaced below: a thread must not fail silently
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(6)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors
    assert len(results) == len(xs)
    for (k, i), y in results.items():
        # the same session, the same input, the same batch size: onnxruntime's CPU kernels are
        # deterministic, so concurrency must change nothing, not even the last bit
        np.testing.assert_array_equal(y, serial[i])


def test_int8_variant_and_onnx_path(art, est):
    q = TorqueEstimator(art, variant="int8")
    assert q.variant == "int8"
    x = _cycles(2, seed=3)
    yq, yf = q.predict(x), est.predict(x)
    assert yq.shape == yf.shape and np.isfinite(yq).all()
    # int8 weights on a random tiny model: errors of a few % of the output range, never gross
    assert np.abs(yq - yf).max() <= 0.1 * (np.abs(yf).max() + 1e-3) + 0.05
    direct = TorqueEstimator(art / "student.onnx")
    np.testing.assert_array_equal(direct.predict(x), yf)


def test_errors_share_one_base_class():
    assert issubclass(ModelLoadError, PdckdRuntimeError) and issubclass(InvalidInputError, PdckdRuntimeError)
    assert issubclass(ModelOutputError, PdckdRuntimeError) and issubclass(InvalidInputError, ValueError)


# ---- model loading ---------------------------------------------------------------------------------
def test_missing_directory_and_manifest(tmp_path):
    with pytest.raises(ModelLoadError, match="model directory not found"):
        TorqueEstimator(tmp_path / "nope")
    with pytest.raises(ModelLoadError, match="manifest not found"):
        TorqueEstimator(tmp_path)


def test_corrupt_manifest(copied_artifacts):
    d = copied_artifacts
    (d / "manifest.json").write_text('{"format": "pdckd-onnx", "format_v')
    with pytest.raises(ModelLoadError, match="not valid JSON"):
        TorqueEstimator(d)
    (d / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ModelLoadError, match="expected a JSON object"):
        TorqueEstimator(d)


@pytest.mark.parametrize("changes, match", [
    ({"format_version": 3}, r"unsupported format_version 3; this runtime reads version 2$"),
    ({"format_version": 1}, r"unsupported format_version 1; this runtime reads version 2 .*re-export the checkpoint "
                            r"with `pdckd-export CHECKPOINT --out DIR --force`"),
    ({"full_scale": None}, r"lacks required fields \['full_scale'\]"),
    ({"full_scale": {"acc_m_s2": -1, "gyro_rad_s": 3}}, r"'full_scale' must hold positive"),
    ({"input_stats": {"mean": [0] * 24, "std": [0] * 24, "ood_score": {"train": {}}}}, r"std > 0"),
    ({"format": "other"}, r"format 'other', expected 'pdckd-onnx'"),
    ({"channels": None}, r"lacks required fields \['channels'\]"),
    ({"seq_len": 100}, r"input shape .* disagrees with seq_len 100"),
    ({"default_variant": "fp16"}, r"default_variant 'fp16'"),
    ({"channels": ["a"] * 24}, r"distinct names"),
])
def test_wrong_manifest(changes, match, copied_artifacts):
    d = copied_artifacts
    _edit_manifest(d, **changes)
    with pytest.raises(ModelLoadError, match=match):
        TorqueEstimator(d)


def test_hash_mismatch_and_missing_file(copied_artifacts):
    d = copied_artifacts
    p = d / "student.onnx"
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF  # one flipped bit pattern in the weights
    p.write_bytes(bytes(b))
    with pytest.raises(ModelLoadError, match="sha256 mismatch"):
        TorqueEstimator(d)
    TorqueEstimator(d, variant="int8")  # the other files are still fine
    p.unlink()
    with pytest.raises(ModelLoadError, match="model file not found"):
        TorqueEstimator(d)


def test_corrupt_model_with_matching_hash(copied_artifacts):
    d = copied_artifacts
    p = d / "student.onnx"
    for data, match in ((b"\x08\x07not a protobuf at all", "not a well-formed ONNX protobuf"),
                        (b"\x08\x07", "onnxruntime cannot load the model")):  # a valid protobuf (ir_version 7), no graph
        p.write_bytes(data)
        m = json.loads((d / "manifest.json").read_text())
        m["models"]["fp32"]["sha256"] = sha256_file(p)
        (d / "manifest.json").write_text(json.dumps(m))
        with pytest.raises(ModelLoadError, match=match):
            TorqueEstimator(d)


def test_variant_choice_errors(art, copied_artifacts):
    with pytest.raises(ModelLoadError, match=r"no model variant 'fp16'"):
        TorqueEstimator(art, variant="fp16")
    with pytest.raises(ModelLoadError, match="per-sample model"):
        TorqueEstimator(art, variant="step")
    with pytest.raises(ModelLoadError, match="variant 'fp32' in the manifest, but variant='int8'"):
        TorqueEstimator(art / "student.onnx", variant="int8")
    d = copied_artifacts
    (d / "student.onnx").rename(d / "other.onnx")
    with pytest.raises(ModelLoadError, match="not listed in"):
        TorqueEstimator(d / "other.onnx")
    m = json.loads((d / "manifest.json").read_text())
    m["models"]["fp32"]["file"] = "../../etc/passwd"
    (d / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ModelLoadError, match="plain file name"):
        TorqueEstimator(d)


def test_graph_that_disagrees_with_the_manifest(art, copied_artifacts):
    d = copied_artifacts
    # put the step model where the whole-cycle model should be, with a matching hash
    (d / "student.onnx").write_bytes((art / "student_step.onnx").read_bytes())
    m = json.loads((d / "manifest.json").read_text())
    m["models"]["fp32"]["sha256"] = sha256_file(d / "student.onnx")
    (d / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ModelLoadError, match="disagree with the manifest"):
        TorqueEstimator(d)


def test_non_finite_model_output_is_raised_not_returned(art, copied_artifacts):
    """A model that overflows (here: divides by zero) must never hand NaN/inf to the app."""
    import onnx
    from onnx import TensorProto, helper

    d = copied_artifacts
    idx = helper.make_tensor("idx", TensorProto.INT64, [3], [0, 1, 2])
    zero = helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])
    g = helper.make_graph(
        [helper.make_node("Gather", ["imu", "idx"], ["g"], axis=2), helper.make_node("Div", ["g", "zero"], ["torque"])],
        "overflow", [helper.make_tensor_value_info("imu", TensorProto.FLOAT, ["batch", 101, 24])],
        [helper.make_tensor_value_info("torque", TensorProto.FLOAT, ["batch", 101, 3])], initializer=[idx, zero])
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)]), d / "student.onnx")
    m = json.loads((d / "manifest.json").read_text())
    m["models"]["fp32"]["sha256"] = sha256_file(d / "student.onnx")
    (d / "manifest.json").write_text(json.dumps(m))
    est = TorqueEstimator(d)
    with pytest.raises(ModelOutputError, match="non-finite torque"):
        est.predict(_cycles(1))


def test_manifest_default_variant_is_used(copied_artifacts):
    d = copied_artifacts
    _edit_manifest(d, default_variant="int8")
    est = TorqueEstimator(d)
    assert est.variant == "int8" and est.path.name == "student_int8.onnx"
    assert TorqueEstimator(d, variant="fp32").variant == "fp32"


def test_threads_setting_is_validated(art):
    assert TorqueEstimator(art, threads=1).settings.intra_op_threads == 1
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            TorqueEstimator(art, threads=bad)
