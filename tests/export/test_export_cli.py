"""``pdckd-export`` end to end on a small trained student, and every failure path (issue 4)."""

import json
import os
import pathlib
import sys

import numpy as np
import onnx
import pytest
import torch

from pdckd.core.checkpoint import save_student
from pdckd.export import cli, fold
from pdckd.export.manifest import sha256_file, verify_hashes
from pdckd.schema import CHANNELS, JOINTS
from pdckd.core.student import Student, StudentConfig

HIDDEN = 16  # tiny_checkpoint's size (tests/conftest.py)
# A tiny model's file is mostly graph structure, so the >= 3x size criterion (met at the default
# hidden 128, see tests/export/test_graphs.py) cannot hold here; everything else keeps its real budget.
FAST = ["--latency-runs", "20", "--no-plot", "--min-compression", "1.0"]


@pytest.fixture(scope="module")
def trained(tiny_checkpoint):
    """The session's hidden-16 student trained for ~1-2 s to R^2 ~ 0.97 (so the int8 accuracy budget is
    meaningful) and the cycles it was trained on (its checkpoint names them): (ckpt, data .npz). Read only."""
    return tiny_checkpoint.ckpt, tiny_checkpoint.data


def run(argv, capsys):
    rc = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture(scope="module")
def exported(trained, tmp_path_factory):
    ckpt, _ = trained
    out = tmp_path_factory.mktemp("exp") / "onnx"
    rc = cli.main([str(ckpt), "--out", str(out), "--json", *FAST])
    assert rc == 0
    return out, json.loads((out / "manifest.json").read_text())


def test_export_writes_verified_artifacts(exported, trained):
    out, man = exported
    ckpt, _ = trained
    assert sorted(p.name for p in out.iterdir()) == ["fault_detector.json", "manifest.json", "student.onnx",
                                                     "student_int8.onnx", "student_step.onnx", "student_steps.onnx"]
    assert man["detector"]["file"] == "fault_detector.json" and man["detector"]["format"] == "pdckd-fault-detector"
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")], "staging directory left behind"
    assert man["format"] == "pdckd-onnx" and man["format_version"] == 2
    assert man["models"]["steps"]["lengths"] == "seq_lens" and man["models"]["steps"]["state"]["shape"] == [1, "batch", HIDDEN]
    assert man["full_scale"]["acc_g"] == pytest.approx(16.0) and man["full_scale"]["gyro_deg_s"] == pytest.approx(2000.0)
    st = man["input_stats"]
    assert len(st["mean"]) == len(st["std"]) == len(CHANNELS) and min(st["std"]) > 0
    tr = st["ood_score"]["train"]
    assert 0 < tr["p50"] <= tr["p99"] <= tr["p999"] <= tr["max"] and tr["cycles"] > 0
    assert man["channels"] == list(CHANNELS) and man["joints"] == list(JOINTS) and man["torque_units"] == "N*m/kg"
    assert man["seq_len"] == 101 and man["opset"] == 17 and man["hidden"] == HIDDEN and man["layers"] == 1
    assert man["inputs"] == [{"name": "imu", "shape": ["batch", 101, 24], "dtype": "float32"}]
    assert man["outputs"] == [{"name": "torque", "shape": ["batch", 101, 3], "dtype": "float32"}]
    assert man["models"]["step"]["state"]["shape"] == [1, "batch", HIDDEN]
    assert man["source_checkpoint"]["sha256"] == sha256_file(ckpt)
    assert set(man["versions"]) >= {"pdckd", "torch", "onnx", "onnxruntime"}
    assert man["default_variant"] in man["models"] and man["default_rule"]
    for key, entry in man["models"].items():
        f = out / entry["file"]
        assert entry["sha256"] == sha256_file(f) and entry["bytes"] == f.stat().st_size, key
        assert entry["ir_version"] == 8, key  # opset 17's IR version in every artifact
    assert verify_hashes(out, man) == []
    q = man["models"]["int8"]["quantization"]
    assert q["mode"] == "dynamic" and "scan0_gru0_W_hh_T_quantized" in q["int8_initializers"]
    m = onnx.load(str(out / "student_int8.onnx"))
    body = [a.g for n in m.graph.node if n.op_type == "Scan" for a in n.attribute if a.name == "body"][0]
    assert [n.op_type for n in body.node].count("MatMulInteger") == 1  # the shipped file's recurrence is int8
    assert {t.name: t.data_type for t in body.initializer}["scan0_gru0_W_hh_T_quantized"] == onnx.TensorProto.INT8


def test_parity_figures_recorded_and_within_budget(exported):
    _, man = exported
    par = man["parity"]
    assert par["passed"] and not par["mismatches"] and par["n_val_cycles"] == 24
    paths = par["fp32_vs_pytorch_unfolded"]
    assert set(paths) == {"pytorch_folded", "onnxruntime_fp32", "onnx_reference_evaluator", "step_model_rolled",
                          "steps_model_ragged_rows", "matmul_scan_fp32"}
    for name, r in paths.items():
        assert len(r["max_abs"]) == 3 and max(r["max_abs"]) <= 1e-4, name
    assert min(par["accuracy_vs_labels"]["fp32"]["r2"]) > 0.9, "the fixture model must be trained"
    i8 = par["int8"]
    assert i8["passed"] and max(i8["rmse_increase_rel"]) <= 0.02 and max(i8["r2_drop"]) <= 0.005
    for v in ("fp32", "int8", "step"):
        lat = man["variants"][v]["latency"]
        assert lat["runs"] == 20 and 0 < lat["p50_ms"] <= lat["p99_ms"]


def test_table_output_and_existing_dir_needs_force(exported, trained, capsys):
    out, man = exported
    ckpt, _ = trained
    before = {p.name: sha256_file(p) for p in out.iterdir()}
    rc, _, err = run([ckpt, "--out", out, *FAST], capsys)
    assert rc == 2 and "--force" in err and "left unchanged" in err
    assert {p.name: sha256_file(p) for p in out.iterdir()} == before
    rc, text, _ = run([ckpt, "--out", out, "--force", "--quantize", "none", *FAST], capsys)
    assert rc == 0
    for s in ("student.onnx", "onnx_reference_evaluator", "default_variant: fp32", "verification: passed"):
        assert s in text
    new = json.loads((out / "manifest.json").read_text())
    assert set(new["models"]) == {"fp32", "step", "steps"} and not (out / "student_int8.onnx").exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_default_out_is_the_checkpoint_dir_and_other_files_are_never_touched(trained, tmp_path, capsys):
    ckpt, data = trained
    d = tmp_path / "models"
    d.mkdir()
    (d / "student.pt").write_bytes(ckpt.read_bytes())
    (d / "notes.txt").write_text("mine")
    keep = {n: sha256_file(d / n) for n in ("student.pt", "notes.txt")}
    rc, _, _ = run([d / "student.pt", "--data", data, *FAST], capsys)  # no --out: beside the checkpoint
    assert rc == 0 and (d / "manifest.json").is_file() and (d / "student_int8.onnx").is_file()
    rc, _, err = run([d / "student.pt", "--data", data, *FAST], capsys)
    assert rc == 2 and "--force" in err  # a previous export is never replaced silently
    rc, _, _ = run([d / "student.pt", "--data", data, "--force", "--quantize", "none", *FAST], capsys)
    assert rc == 0 and not (d / "student_int8.onnx").exists(), "stale artifact of the previous export left"
    man = json.loads((d / "manifest.json").read_text())
    assert set(man["models"]) == {"fp32", "step", "steps"} and verify_hashes(d, man) == []
    assert {n: sha256_file(d / n) for n in keep} == keep
    assert sorted(p.name for p in d.iterdir()) == ["fault_detector.json", "manifest.json", "notes.txt", "student.onnx",
                                                   "student.pt", "student_step.onnx", "student_steps.onnx"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "staging directory left behind"


def test_parity_failure_lists_every_mismatch_and_leaves_nothing(trained, tmp_path, capsys, monkeypatch):
    ckpt, _ = trained
    real = fold.fold_head

    def broken(student):  # a wrong fold: every exported fp32 path must now disagree with PyTorch
        w, b = real(student)
        return w, b + 1e-3
    monkeypatch.setattr(fold, "fold_head", broken)
    out = tmp_path / "out"
    rc, text, _ = run([ckpt, "--out", out, "--json", *FAST], capsys)
    assert rc == 1
    res = json.loads(text)
    assert res["ok"] is False and res["error"] == "ParityError"
    failed = {m.split(":")[0] for m in res["mismatches"]}
    assert failed == {"pytorch_folded", "onnxruntime_fp32", "onnx_reference_evaluator", "step_model_rolled",
                      "steps_model_ragged_rows", "matmul_scan_fp32"}
    assert not out.exists() and not list(tmp_path.iterdir()), "no artifacts may be left behind"


def test_int8_budget_failures_are_all_listed(trained, tmp_path, capsys):
    ckpt, _ = trained
    out = tmp_path / "out"
    rc, _, err = run([ckpt, "--out", out, "--latency-runs", "5", "--no-plot", "--int8-rmse-rel", "-1",
                      "--min-compression", "1000"], capsys)
    assert rc == 1 and "ParityError" in err
    for j in JOINTS:
        assert f"int8 {j}: RMSE" in err
    assert "smaller than fp32" in err and not out.exists()


class _Payload:
    """Unpickling this would create a file: weights_only loading must refuse before running it."""

    def __init__(self, sentinel):
        self.sentinel = sentinel

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.sentinel),))


def _bad_checkpoints(d: pathlib.Path, good: pathlib.Path) -> dict:
    raw = good.read_bytes()
    (d / "empty.pt").write_bytes(b"")
    (d / "truncated.pt").write_bytes(raw[: len(raw) // 2])
    (d / "corrupt.pt").write_bytes(os.urandom(4096))
    torch.save({"format": "pdckd-student", "payload": _Payload(d / "PWNED")}, d / "pickle.pt")
    torch.save({"weights": torch.zeros(3)}, d / "wrongkeys.pt")
    ck = torch.load(good, weights_only=True)
    ck2 = dict(ck, state_dict={k.replace("gru.", "rnn."): v for k, v in ck["state_dict"].items()})
    torch.save(ck2, d / "wrongstate.pt")
    torch.save(dict(ck, format_version=99), d / "future.pt")
    torch.save(dict(ck, state_dict={k: v * float("nan") if k == "head.bias" else v for k, v in ck["state_dict"].items()}),
               d / "nan.pt")
    torch.save(dict(ck, seq_len=100), d / "seqlen.pt")
    return {"missing.pt": "not found", "empty.pt": "empty", "truncated.pt": "truncated or corrupt",
            # random bytes are not a zip, so torch tries a legacy pickle and weights_only refuses it
            "corrupt.pt": "not a torch checkpoint", "pickle.pt": "unsafe pickle", "wrongkeys.pt": "missing keys",
            "wrongstate.pt": "state_dict does not match", "future.pt": "unsupported format_version",
            "nan.pt": "non-finite", "seqlen.pt": "seq_len 100"}


def test_bad_checkpoints_are_refused(trained, tmp_path, capsys):
    ckpt, data = trained
    for name, needle in _bad_checkpoints(tmp_path, ckpt).items():
        out = tmp_path / f"out_{name}"
        rc, _, err = run([tmp_path / name, "--out", out, "--data", data, *FAST], capsys)
        assert rc == 2 and "CheckpointError" in err and needle in err, (name, err)
        assert not out.exists()
    assert not (tmp_path / "PWNED").exists(), "the pickle payload ran"


def test_bad_output_dirs_are_refused(trained, tmp_path, capsys):
    ckpt, _ = trained
    (tmp_path / "afile").write_text("x")
    cases = {tmp_path / "afile": "not a directory", tmp_path / "afile" / "sub": "cannot create parent"}
    if sys.platform.startswith("linux"):
        cases[pathlib.Path("/proc/pdckd-export-test")] = "cannot create a staging directory"  # unwritable even for root
    for out, needle in cases.items():
        rc, _, err = run([ckpt, "--out", out, *FAST], capsys)
        assert rc == 2 and "OutputDirError" in err and needle in err, (out, err)
    if os.geteuid() != 0:  # root ignores permission bits
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            rc, _, err = run([ckpt, "--out", ro / "out", *FAST], capsys)
            assert rc == 2 and "not writable" in err
        finally:
            ro.chmod(0o700)


def test_bad_options_and_missing_data(trained, tmp_path, capsys):
    ckpt, data = trained
    for bad in ("16", "30"):
        rc, _, err = run([ckpt, "--out", tmp_path / "o1", "--opset", bad, *FAST], capsys)
        assert rc == 2 and "supported opsets are 17..20" in err
    s = Student(StudentConfig(hidden=4))
    save_student(tmp_path / "nodata.pt", s)
    rc, _, err = run([tmp_path / "nodata.pt", "--out", tmp_path / "o2", *FAST], capsys)
    assert rc == 2 and "--data" in err
    rc, _, err = run([ckpt, "--out", tmp_path / "o3", "--data", tmp_path / "none.npz", *FAST], capsys)
    assert rc == 2 and "DataError" in err and "not found" in err
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("o")]


def test_full_scale_options_reach_manifest_metadata_and_runtime(trained, tmp_path):
    import onnxruntime as ort

    from pdckd.runtime import InvalidInputError, TorqueEstimator

    ckpt, _ = trained
    out = tmp_path / "fs"
    assert cli.main([str(ckpt), "--out", str(out), "--json", *FAST, "--acc-full-scale-g", "8",
                     "--gyro-full-scale-dps", "1000"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["full_scale"]["acc_g"] == pytest.approx(8.0) and man["full_scale"]["gyro_deg_s"] == pytest.approx(1000.0)
    meta = ort.InferenceSession(str(out / "student_steps.onnx")).get_modelmeta().custom_metadata_map
    assert json.loads(meta["pdckd.full_scale"])["acc_m_s2"] == pytest.approx(8 * 9.80665)
    x = np.zeros((101, len(CHANNELS)), np.float32)
    x[7, CHANNELS.index("foot_acc_z")] = 9 * 9.80665  # within a 16 g sensor, beyond this 8 g one
    with pytest.raises(InvalidInputError, match="sample 7, channel 'foot_acc_z'"):
        TorqueEstimator(out).predict(x)


def test_bad_full_scale_option_is_refused(trained, tmp_path, capsys):
    ckpt, _ = trained
    assert cli.main([str(ckpt), "--out", str(tmp_path / "bad"), "--acc-full-scale-g", "0"]) == 2
    assert "--acc-full-scale-g" in capsys.readouterr().err and not (tmp_path / "bad").exists()
