"""Teacher: shapes and contracts, normalisation, config round trip, input errors, quick training."""

import io
from dataclasses import asdict, replace

import pytest
import torch

from pdckd.errors import DataError
from pdckd.core.teacher import TEACHER_PRESETS, Teacher, TeacherConfig, teacher_preset

T = 101
QUICK = TEACHER_PRESETS["quick"]


def _x(b=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, T, 24, generator=g) * 3 + 1


def test_shapes_and_anchor_contract():
    m = Teacher(QUICK).eval()
    x = _x()
    out = m.forward_all(x)
    assert out["feat"].shape == (4, T, QUICK.d_model)
    assert out["z"].shape == (4, T, 256) and out["y"].shape == (4, T, 3)
    assert m.proj.weight.shape == (256, QUICK.d_model)  # W_T: (D_anchor, D), Gram G_T is 256 x 256
    # z = W_T feat + b and y = head(z) with nothing in between (same as the student's adapter/head)
    torch.testing.assert_close(out["z"], m.proj(out["feat"]), rtol=0, atol=0)
    torch.testing.assert_close(out["y"], m.head(out["z"]), rtol=0, atol=0)
    torch.testing.assert_close(m(x), out["y"], rtol=0, atol=0)


def test_samples_do_not_interact_in_eval():
    """Fisher precomputation relies on it (pdckd/core/fisher.py): eval-mode outputs are per sample."""
    m = Teacher(QUICK).eval()
    x = _x(5)
    with torch.no_grad():
        full = m(x)
        one = m(x[2:3])
    # float32 batched vs single GEMMs may sum in another order: ~1e-6 relative
    torch.testing.assert_close(one[0], full[2], rtol=1e-5, atol=1e-5)


def test_normalisation_is_part_of_the_model():
    m = Teacher(QUICK).eval()
    x = _x()
    mean, std = x.mean((0, 1)), x.std((0, 1))
    m.set_normalization(mean, std)
    ref = Teacher(QUICK).eval()
    ref.load_state_dict({**m.state_dict(), "in_mean": torch.zeros(24), "in_std": torch.ones(24)})
    with torch.no_grad():
        # raw units through the stored normalisation == pre-normalised input through an identity one
        torch.testing.assert_close(m(x), ref((x - mean) / std), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="24 channels"):
        m.set_normalization(torch.zeros(23), torch.ones(23))
    with pytest.raises(ValueError, match="std"):
        m.set_normalization(torch.zeros(24), torch.zeros(24))


def test_config_and_weights_round_trip_through_torch_save():
    cfg = TEACHER_PRESETS["default"]
    m = Teacher(cfg).eval()
    buf = io.BytesIO()
    torch.save({"config": asdict(cfg), "state_dict": m.state_dict()}, buf)
    buf.seek(0)
    ck = torch.load(buf, weights_only=True)
    cfg2 = TeacherConfig(**ck["config"])  # what pdckd/core/train.py does
    assert cfg2 == cfg and isinstance(cfg2.widths, tuple)
    m2 = Teacher(cfg2).eval()
    m2.load_state_dict(ck["state_dict"], strict=True)
    assert not any("cwt" in k for k in ck["state_dict"])  # the CWT operator is derived, not stored
    x = _x(2)
    with torch.no_grad():
        torch.testing.assert_close(m2(x), m(x), rtol=0, atol=0)


def test_bad_input_and_config():
    m = Teacher(QUICK)
    with pytest.raises(DataError, match="24"):
        m(torch.zeros(2, T, 23))
    with pytest.raises(DataError, match="NaN"):
        x = _x(1)
        x[0, 5, 3] = float("nan")
        m(x)
    with pytest.raises(DataError, match="float"):
        m(torch.zeros(1, T, 24, dtype=torch.int32))
    with pytest.raises(ValueError, match="divisible"):
        replace(QUICK, d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="unknown teacher preset"):
        teacher_preset("huge")


def test_signal_skip_restores_sign():
    """|CWT| cannot tell x from -x (design note in teacher.py); the signal skip can."""
    x = _x(2)
    x = x - x.mean(1, keepdim=True)
    for skip in (False, True):
        m = Teacher(replace(QUICK, signal_skip=skip)).eval()
        with torch.no_grad():
            same = torch.allclose(m(x), m(-x), rtol=0, atol=1e-6)
        assert same is (not skip)


def test_every_parameter_gets_a_gradient():
    m = Teacher(QUICK).train()
    m(_x(3)).square().mean().backward()
    missing = [n for n, p in m.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing


def test_quick_preset_learns_in_seconds():
    """A smooth, signed target from the inputs (the kind of map the teacher must learn)."""
    torch.manual_seed(0)  # one torch thread: tests/conftest.py's autouse _one_torch_thread
    m = Teacher(QUICK)
    x = _x(32, seed=1)
    kernel = torch.ones(1, 1, 9) / 9
    smooth = torch.nn.functional.conv1d(x[:, :, :3].transpose(1, 2).reshape(-1, 1, T), kernel, padding=4)
    y = smooth.reshape(32, 3, T).transpose(1, 2) + 0.3 * x[:, :, 3:6]  # (B, T, 3)
    m.set_normalization(x.mean((0, 1)), x.std((0, 1)))
    opt = torch.optim.AdamW(m.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = (m(x) - y).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    # 40 full-batch steps: measured 0.17-0.22 of the initial loss (seeds 0-2); require < 0.4
    assert losses[-1] < 0.4 * losses[0], losses[::10]


def test_presets_are_configs():
    assert set(TEACHER_PRESETS) == {"quick", "default", "large", "paper"}
    assert TEACHER_PRESETS["paper"].cwt.n_scales == 115  # the paper's scale count
    for cfg in TEACHER_PRESETS.values():
        assert cfg.anchor_dim == 256 and cfg.n_joints == 3 and cfg.n_channels == 24


def test_large_preset_is_the_issue_11_candidate():
    from pdckd.core.flops import count_params
    from pdckd.core.student import Student, StudentConfig

    n_t = count_params(Teacher(TEACHER_PRESETS["large"]))
    n_s = count_params(Student(StudentConfig(hidden=128)))
    assert n_t >= 1_500_000 and 1 - n_s / n_t >= 0.94, (n_t, n_s)  # issue 11: ≥ 1.5 M, ≥ 94 % reduction
    assert n_t * 4 <= 25e6  # float32 weights fit the 25 MB budget of models/
    assert count_params(Teacher(TEACHER_PRESETS["default"])) == 79_747  # the shipped default is unchanged


def test_exports_to_onnx_with_dynamic_batch(tmp_path):
    """pdckd.bench exports the teacher with the legacy exporter; the CWT operator becomes a constant."""
    ort = pytest.importorskip("onnxruntime")
    import warnings

    m = Teacher(QUICK).eval()
    path = tmp_path / "teacher.onnx"
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # tracer warnings about the input checks
        torch.onnx.export(m, (_x(2),), str(path), input_names=["imu"], output_names=["torque"],
                          dynamic_axes={"imu": {0: "batch"}, "torque": {0: "batch"}}, opset_version=17, dynamo=False)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = _x(3, seed=4)
    with torch.no_grad():
        ref = m(x).numpy()
    # float32 in both runtimes, different kernels/summation order: ~1e-6 measured
    assert abs(sess.run(None, {"imu": x.numpy()})[0] - ref).max() < 1e-4
