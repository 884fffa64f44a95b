"""Device selection (availability mocked), the bf16 dtype policy, and a missing device's error."""

import numpy as np
import pytest
import torch

from pdckd.core import device as D
from pdckd.core.physics import PhysicsModel, physics_loss
from pdckd.core.teacher import TEACHER_PRESETS, Teacher


def _machine(monkeypatch, *, cuda_built=False, cuda=0, mps_built=False, mps=False, bf16=True):
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: cuda_built)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda_built and cuda > 0)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: cuda)
    monkeypatch.setattr(torch.cuda, "current_device", lambda: 0)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: bf16)
    monkeypatch.setattr(torch.backends.mps, "is_built", lambda: mps_built)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: mps_built and mps)


@pytest.mark.parametrize("machine,want", [
    (dict(cuda_built=True, cuda=2, mps_built=True, mps=True), "cuda:0"),  # CUDA first
    (dict(cuda_built=True, cuda=0, mps_built=True, mps=True), "mps"),  # built but no GPU: next best
    (dict(mps_built=True, mps=False), "cpu"),
    (dict(), "cpu"),
])
def test_auto_picks_the_best_available(monkeypatch, machine, want):
    _machine(monkeypatch, **machine)
    assert str(D.select_device("auto")) == want


@pytest.mark.parametrize("spec,machine,why", [
    ("cuda", dict(), "built without CUDA"),
    ("cuda", dict(cuda_built=True, cuda=0), "no CUDA device is visible"),
    ("cuda:3", dict(cuda_built=True, cuda=2), "index 3 out of range: 2 CUDA device"),
    ("mps", dict(), "built without MPS"),
    ("mps", dict(mps_built=True), "not available"),
])
def test_an_explicit_missing_device_is_an_error_never_a_fallback(monkeypatch, spec, machine, why):
    _machine(monkeypatch, **machine)
    with pytest.raises(D.DeviceError, match=why) as e:
        D.select_device(spec)
    assert repr(spec) in str(e.value)  # names the device asked for


def test_explicit_devices_that_exist(monkeypatch):
    _machine(monkeypatch, cuda_built=True, cuda=2, mps_built=True, mps=True)
    assert str(D.select_device("cuda:1")) == "cuda:1"
    assert str(D.select_device("CPU")) == "cpu"
    assert str(D.select_device("mps")) == "mps"
    for bad in ("gpu", "cuda:x", "cpu:0", "auto:1"):
        with pytest.raises(ValueError, match="unknown device"):
            D.select_device(bad)


def test_amp_resolution(monkeypatch):
    _machine(monkeypatch, cuda_built=True, cuda=1, bf16=True)
    cuda, cpu = torch.device("cuda", 0), torch.device("cpu")
    assert D.resolve_amp("auto", cuda) is True
    assert D.resolve_amp("auto", cpu) is False  # CPU results of the main job unchanged by default
    assert D.resolve_amp("on", cpu) is True and D.resolve_amp("off", cuda) is False
    _machine(monkeypatch, cuda_built=True, cuda=1, bf16=False)
    assert D.resolve_amp("auto", cuda) is False
    with pytest.raises(D.DeviceError, match="no bf16 support"):
        D.resolve_amp("on", cuda)


def test_cli_asking_for_a_missing_gpu_fails_clearly(monkeypatch, tmp_path, capsys):
    from pdckd.cli.train import main

    _machine(monkeypatch)  # a CPU-only torch
    rc = main(["--preset", "quick", "--out", str(tmp_path / "r"), "--device", "cuda", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "device 'cuda' requested but not usable" in err and "built without CUDA" in err
    assert not (tmp_path / "r").exists(), "nothing may run (or be written) on a fallback device"


def _dtypes(teacher: Teacher, x: torch.Tensor) -> dict[str, torch.dtype]:
    seen, hooks = {}, []
    for name, mod in (("cwt", teacher.cwt), ("stem", teacher.stem), ("cnn", teacher.cnn),
                      ("attn", teacher.blocks[0].attn), ("ffn", teacher.blocks[0].ffn), ("block", teacher.blocks[0]), ("norm", teacher.norm),
                      ("proj", teacher.proj), ("head", teacher.head)):
        hooks.append(mod.register_forward_hook(lambda m, i, o, name=name: seen.__setitem__(name, o.dtype)))
    seen["out"] = teacher(x).dtype
    for h in hooks:
        h.remove()
    return seen


def test_dtype_policy_teacher_cnn_and_attention_only():
    torch.manual_seed(0)
    teacher = Teacher(TEACHER_PRESETS["quick"]).eval()
    x = torch.randn(2, 101, 24)
    assert set(_dtypes(teacher, x).values()) == {torch.float32}  # amp off: float32 everywhere
    with D.amp_enabled(True):
        got = _dtypes(teacher, x)
    bf16 = {k for k, v in got.items() if v == torch.bfloat16}
    assert bf16 == {"stem", "cnn", "attn", "ffn"}, got  # exactly the AUTOCAST_REGIONS
    assert got["block"] == torch.float32  # the residual stream x + f(x) stays float32
    assert got["cwt"] == got["proj"] == got["head"] == got["out"] == torch.float32
    assert D.AUTOCAST_REGIONS == {"teacher.cnn", "teacher.attention"}
    with D.amp_enabled(True):  # and the bf16 teacher still computes the same function (bf16: ~3 digits)
        y_bf16 = teacher(x)
    np.testing.assert_allclose(y_bf16.detach().numpy(), teacher(x).detach().numpy(), rtol=0.1, atol=0.1)


def test_physics_stays_full_precision_under_autocast():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(3, 101, 24, generator=g) * 3
    dur = torch.full((3,), 1.1)
    phys = PhysicsModel()
    with torch.no_grad():
        phys.g.copy_(torch.randn(3, 3, generator=g, dtype=torch.float64))
    ref = phys(x, dur)
    tau_s = torch.randn(3, 101, 3, generator=g)
    ref_loss = physics_loss(tau_s, ref)
    lin = torch.nn.Linear(24, 24)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert lin(x).dtype == torch.bfloat16  # the control: autocast is really on here
        got = phys(x, dur)
        loss = physics_loss(tau_s, got)
    assert got.dtype == torch.float32 and loss.dtype == torch.float32
    assert torch.equal(got, ref) and torch.equal(loss, ref_loss)  # bit-identical: no bf16 inside


def test_quick_run_under_amp_records_it(tmp_path):
    from pdckd.core.config import make_config
    from pdckd.data.cache import load_default
    from pdckd.core.train import run

    cycles = load_default(size="quick", seed=0).cycles
    m = run(make_config("quick", student_epochs=1, teacher_epochs=1), cycles, tmp_path, progress=False,
            device="cpu", amp=True)
    assert m["runtime"] == {"device": "cpu", "amp": True, "world_size": 1}
    assert np.isfinite(m["test"]["teacher"]["r2"]).all() and np.isfinite(m["test"]["student"]["r2"]).all()
