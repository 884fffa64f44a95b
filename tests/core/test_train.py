"""Training loop behaviour on the quick preset: artifacts, safe loading, resume, non-finite losses."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from pdckd.core import losses as L
from pdckd.core.checkpoint import load_student
from pdckd.core.config import make_config
from pdckd.data.cache import load_default
from pdckd.errors import TrainingError
from pdckd.core.train import normalization_stats, run


@pytest.fixture(scope="module")
def cycles():
    return load_default(size="quick", seed=0).cycles


@pytest.fixture(scope="module")
def quick_run(cycles, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = make_config("quick", student_epochs=2, teacher_epochs=1)
    return cfg, out, run(cfg, cycles, out, progress=False)


def test_quick_run_writes_a_loadable_checkpoint(quick_run, cycles):
    cfg, out, metrics = quick_run
    model, ck = load_student(out / "student.pt")  # weights_only=True inside
    assert ck["train"]["config"]["variant"] == "M3"
    assert set(ck["physics"]) >= {"L", "variant"}
    te = cycles.select("test")
    with torch.no_grad():
        pred = model(torch.from_numpy(te.x)).numpy()
    assert pred.shape == te.y.shape and np.isfinite(pred).all()
    # the metrics stored are those of the saved model, not of some other epoch
    from pdckd.core.metrics import evaluate
    again = evaluate(pred, te.y, x=te.x, duration=te.duration)
    np.testing.assert_allclose(again["r2"], metrics["test"]["student"]["r2"], rtol=1e-5, atol=1e-6)
    assert (out / "metrics.json").exists() and (out / "student_history.json").exists()
    assert not (out / "student_state.pt").exists(), "resume state must be removed once the run is complete"
    # the synthetic cycles carry walking conditions: the metrics JSON breaks R² down by them
    from pdckd.core.metrics import by_condition
    on_disk = __import__("json").loads((out / "metrics.json").read_text())
    bc = on_disk["by_condition"]["student"]
    assert sum(g["n_cycles"] for g in bc["speed"]) == len(te)
    want = by_condition(pred, te.y, te)
    for got_g, want_g in zip(bc["speed"], want["speed"]):
        np.testing.assert_allclose(got_g["r2"], want_g["r2"], rtol=1e-5, atol=1e-6)


def test_teacher_is_reused_not_retrained(quick_run, cycles):
    cfg, out, _ = quick_run
    m = run(replace(cfg, variant="M1"), cycles, out, progress=False)
    assert m["teacher"]["reused"] is not None and m["teacher"]["train_seconds"] == 0.0


def test_resume_continues_from_the_last_finished_epoch(cycles, tmp_path, monkeypatch):
    from pdckd.core import train as T

    cfg = make_config("quick", student_epochs=3, teacher_epochs=1, variant="M1")
    straight = run(cfg, cycles, tmp_path / "a", progress=False)
    out = tmp_path / "b"
    T.get_teacher(cfg, cycles, out, progress=False)  # teacher done; now kill the student in epoch 2
    real, calls = T._val_record, {"n": 0}

    def dying(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt("simulated kill")
        return real(*a, **k)

    monkeypatch.setattr(T, "_val_record", dying)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, cycles, out, progress=False)
    assert torch.load(out / "student_state.pt", weights_only=True)["epoch"] == 1
    assert not (out / "student.pt").exists(), "a killed run must not leave a student.pt"
    monkeypatch.setattr(T, "_val_record", real)
    resumed = run(cfg, cycles, out, progress=False)
    assert [h["epoch"] for h in json.loads((out / "student_history.json").read_text())] == [0, 1, 2]
    # same init, same batches, same schedule: the resumed run reproduces the uninterrupted one
    np.testing.assert_allclose(resumed["test"]["student"]["r2"], straight["test"]["student"]["r2"],
                               rtol=1e-4, atol=1e-5)  # float summation order may differ slightly


def test_non_finite_loss_term_stops_training_and_names_it():
    terms = {"data": torch.tensor(1.0), "phy": torch.tensor(float("nan"))}
    with pytest.raises(TrainingError, match="phy"):
        L.check_finite(terms)


def test_normalization_refuses_dead_channels():
    x = np.random.default_rng(0).normal(size=(4, 101, 24)).astype(np.float32)
    x[:, :, 5] = 1.0
    with pytest.raises(ValueError, match="pelvis_gyro_z"):
        normalization_stats(x)


def test_cli_trains_with_the_large_teacher_preset(cycles, tmp_path, capsys):
    """--teacher-preset large (issue 11 candidate) end to end on the quick data: the teacher saved is
    that architecture, and the metrics say so."""
    from pdckd.core.checkpoint import read_checkpoint
    from pdckd.cli.train import main
    from pdckd.core.teacher import TEACHER_PRESETS, TeacherConfig

    data = tmp_path / "c.npz"
    cycles.save(data)
    rc = main(["--preset", "quick", "--data", str(data), "--out", str(tmp_path / "r"), "--teacher-preset", "large",
               "--teacher-epochs", "1", "--student-epochs", "1", "--threads", "2", "--no-progress", "--device", "cpu"])
    assert rc == 0, capsys.readouterr().err
    ck = read_checkpoint(tmp_path / "r" / "teacher.pt", expect_format="pdckd-teacher")
    assert TeacherConfig(**ck["config"]) == TEACHER_PRESETS["large"]
    m = __import__("json").loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["config"]["teacher_preset"] == "large" and m["runtime"]["device"] == "cpu"
