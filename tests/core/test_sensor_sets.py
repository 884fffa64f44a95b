"""Sensor subsets through the torch core, the export and the runtime, and the CI-sized stand-in of
the paper's cross-dataset validation: a 3-IMU student trained on our synthetic set, tested on a
population of another generator seed written in the Dataset B layout and imported through the
shipped map."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pdckd.core.augment import AugmentConfig, augment_imu
from pdckd.core.metrics import evaluate, r2
from pdckd.core.physics import PhysicsModel, physics_loss
from pdckd.schema import CHANNELS, JOINTS
from pdckd.sensors import channels_of

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
from release_layouts import generator_trial, write_dataset_b_trial  # noqa: E402

THREE = channels_of("pelvis,thigh,shank")


def _imu(n=4, seed=0) -> torch.Tensor:
    """(n, 101, 24) float64 raw units with gait-like rates (gyro +-3 rad/s) and gravity on y."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, 101)[None, :, None]
    x = torch.sin(2 * torch.pi * (1 + 2 * torch.rand(n, 1, 24, generator=g)) * t + torch.rand(n, 1, 24, generator=g))
    x = 3.0 * x  # m/s^2 and rad/s alike
    return (x + torch.tensor([9.81 if c.endswith("acc_y") else 0.0 for c in CHANNELS])).double()


def test_physics_on_a_subset_is_the_full_operator_on_the_joints_it_has():
    x, d = _imu(), torch.full((4,), 1.1, dtype=torch.float64)
    full, sub = PhysicsModel(), PhysicsModel(channels=THREE)
    with torch.no_grad():  # non-trivial parameters, the same in both
        for p in full.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(1), dtype=p.dtype))
    sub.load_state_dict(full.state_dict())
    assert sub.joints == ("hip", "knee")
    tau_f, tau_s = full(x, d), sub(x[..., :18], d)  # (4, 101, 3), (4, 101, 2)
    assert tau_s.shape == (4, 101, 2)
    # float64 throughout; the subset runs the same ops on fewer joints: equal to round-off
    torch.testing.assert_close(tau_s, tau_f[..., :2], rtol=1e-12, atol=1e-12)
    y = torch.randn(4, 101, 3, dtype=torch.float64)
    torch.testing.assert_close(sub.physics_loss(y, tau_s), physics_loss(y[..., :2], tau_s), rtol=0, atol=0)
    assert sub.state()["physics_joints"] == ["hip", "knee"] and "physics_joints" not in full.state()
    # PCE likewise: the ankle has no rigid-body model without a foot IMU
    m = evaluate(y.numpy(), y.numpy(), x=x[..., :18].numpy(), duration=d.numpy(), channels=THREE)
    assert m["pce"][2] is None and m["pce_joints"] == ["hip", "knee"] and m["pce"][0] is not None
    m_full = evaluate(y.numpy(), y.numpy(), x=x.numpy(), duration=d.numpy())
    np.testing.assert_allclose(m["pce"][:2], m_full["pce"][:2], rtol=1e-9)


def test_augmentation_remounts_each_imu_of_a_subset_rigidly():
    x = _imu(3).float()[..., :18]
    y = augment_imu(x, AugmentConfig(max_deg=20.0, acc_bias=0.0, gyro_bias=0.0), torch.Generator().manual_seed(0))
    assert y.shape == x.shape and not torch.allclose(y, x)
    for s in range(3):  # a rotation keeps every sensor's |acc| and |gyro| (float32 round-off)
        for k in (0, 3):
            sl = slice(6 * s + k, 6 * s + k + 3)
            torch.testing.assert_close(y[..., sl].norm(dim=-1), x[..., sl].norm(dim=-1), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="6 x n_imus"):
        augment_imu(x[..., :10], AugmentConfig())


def test_three_imu_student_trained_on_synthetic_tested_on_a_dataset_b_layout_population(tmp_path):
    """Train 18 channels -> import another population through the shipped Dataset B map -> score per
    activity (pdckd.report.cross_dataset) -> export -> the runtime gives the same torques."""
    from dataclasses import replace

    from pdckd.core.checkpoint import load_student
    from pdckd.core.config import make_config
    from pdckd.core.train import predict, run
    from pdckd.data.source import import_directory, load_cycles
    from pdckd.data.synthetic import resample_cycles
    from pdckd.export.parity import Budget
    from pdckd.export.pipeline import ExportConfig, run_export
    from pdckd.report.cross_dataset import _score, load_test_data
    from pdckd.runtime import InvalidInputError, TorqueEstimator

    cfg = replace(make_config("quick", teacher_epochs=1, student_epochs=2))
    data, desc = load_cycles("synthetic", size="quick", sensors="pelvis,thigh,shank")
    assert data.x.shape[-1] == 18 and desc["fingerprint"].endswith("+pelvis,thigh,shank")
    m = run(cfg, data, tmp_path / "run", data_desc=desc, progress=False)
    assert m["sensors"]["physics_joints"] == ["hip", "knee"] and m["sensors"]["no_physics_term"] == {"ankle": "no foot IMU"}
    assert m["test"]["student"]["pce"][2] is None and m["teacher"]["reused"] is None  # no 24-channel teacher reused
    student, ck = load_student(tmp_path / "run" / "student.pt")
    assert ck["channels"] == list(THREE) and student.cfg.n_channels == 18

    # the other population: generator seed 7 (the training set is seed 0), as Dataset B releases it
    root = tmp_path / "B"
    trials = {"treadmill": generator_trial("treadmill", subject=0), "stair_ascent": generator_trial("stair_ascent", 1)}
    for a, tr in trials.items():
        write_dataset_b_trial(root, tr, a, subject="AB06")
    cycles, _ = import_directory("scherpereel2023", root, progress=False)
    cycles.save(tmp_path / "B.npz")
    ext, _ = load_test_data(str(tmp_path / "B.npz"), data)
    res = _score(student, ext)
    cols = [CHANNELS.index(c) for c in THREE]
    for a, tr in trials.items():
        # scored on the imported cycles = scored on the generator's own strides (the layout round trip
        # loses nothing but the few ms of the 20 N heel-strike threshold): R² within 0.03
        gx = resample_cycles(tr["t"], tr["imu"][:, cols], tr["heel_strikes"]).astype(np.float32)
        gy = resample_cycles(tr["t"], tr["torque"], tr["heel_strikes"])
        direct = r2(predict(student, torch.from_numpy(gx)).numpy(), gy)
        assert res[a]["n_cycles"] == len(gy)
        np.testing.assert_allclose(res[a]["r2"], direct, rtol=0, atol=0.03)
    assert res["all"]["pce"][2] is None

    out = run_export(tmp_path / "run" / "student.pt", tmp_path / "export", data,
                     cfg=ExportConfig(latency_runs=20, plot=False, default_variant="fp32", reference_cycles=1,
                                      budget=Budget(int8_min_compression=1.0))).out
    man = json.loads((out / "manifest.json").read_text())
    assert man["channels"] == list(THREE) and man["inputs"][0]["shape"] == ["batch", 101, 18]
    assert "detector" not in man and man["sensors"]["physics_joints"] == ["hip", "knee"]
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(out / man["models"]["fp32"]["file"])).metadata_props}
    assert json.loads(meta["pdckd.channels"]) == list(THREE)
    est = TorqueEstimator(out)
    tau = est.predict(ext.x[:4])
    np.testing.assert_allclose(tau, predict(student, torch.from_numpy(ext.x[:4])).numpy(), rtol=0, atol=1e-4)
    with pytest.raises(InvalidInputError, match="24 channels.*expected 18"):
        est.predict(np.zeros((101, 24), np.float32))
    assert set(JOINTS) == set(est.joints)
