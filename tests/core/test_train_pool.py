"""Training with an IMU-only pool, the physics gate and the external population (issue 20)."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from pdckd.core import train as T
from pdckd.core.checkpoint import load_student
from pdckd.core.config import make_config
from pdckd.core.physics import PhysicsModel
from pdckd.core.student import Student, StudentConfig
from pdckd.data.population import load_population
from pdckd.data.source import load_cycles
from pdckd.data.unlabelled import UnlabelledCycles, pool_fingerprint
from pdckd.errors import DataError, TrainingError


@pytest.fixture(scope="module")
def quick():
    return load_cycles("synthetic", size="quick")


def _pool(cycles, n=24):
    """A small pool for speed: training-split cycles' IMU (the labels left behind)."""
    return UnlabelledCycles.from_cycles(cycles.select("train").take(np.arange(n)))


def test_pool_cycles_never_reach_the_data_loss():
    """The loss terms of a batch of labelled + pool cycles: L_data has no gradient with respect to
    any pool input (it would if one pool cycle were in it), while KD and L_phy do (label-free terms
    train on the pool). Fails if batch_terms ever lets a pool cycle into L_data."""
    torch.manual_seed(0)
    student, physics = Student(StudentConfig(hidden=16)), PhysicsModel()
    x = torch.randn(6, 101, 24) + torch.tensor([0.0] * 1 + [9.81] + [0.0] * 22)
    x.requires_grad_(True)
    d = torch.full((6,), 1.1)
    y = torch.randn(2, 101, 3)  # labels of the first 2 cycles only; cycles 2..5 are the pool
    y_t = torch.randn(6, 101, 3)
    terms = T.batch_terms(student, physics, x, d, y, y_t, use_phy=True, gate="swing")
    g_data, = torch.autograd.grad(terms["data"], x, retain_graph=True)
    assert g_data[2:].abs().max() == 0, "a pool cycle reached L_data"
    assert g_data[:2].abs().max() > 0
    for name in ("kd", "phy"):
        g, = torch.autograd.grad(terms[name], x, retain_graph=True)
        assert g[2:].abs().max() > 0, f"{name} does not train on the pool"
    # the data term is exactly the labelled cycles' eq. 11
    with torch.no_grad():
        want = (student(x[:2]) - y).pow(2).sum(-1).mean()
    torch.testing.assert_close(terms["data"].detach(), want, rtol=1e-5, atol=1e-7)


def test_training_loop_feeds_the_data_loss_labelled_cycles_only(quick, tmp_path, monkeypatch):
    """End to end: every L_data call of a pooled run sees batch-sized labelled targets, every row a
    training label, while the student forward sees labelled + pool cycles."""
    cycles, desc = quick
    cfg = make_config("quick", student_epochs=1, teacher_epochs=1, variant="M1", unlabelled="test-pool")
    labels = torch.from_numpy(cycles.select("train").y)
    seen = []
    real = T.L.data_loss

    def spy(pred, target):
        seen.append((pred.shape[0], target.detach().clone()))
        return real(pred, target)

    monkeypatch.setattr(T.L, "data_loss", spy)
    pool = _pool(cycles)
    T.run(cfg, cycles, tmp_path, data_desc=None, progress=False, pool=(pool, {"fingerprint": pool_fingerprint(pool)}),
          external=None)
    assert seen
    flat = labels.reshape(len(labels), -1)
    for n, tgt in seen:
        assert n == len(tgt) <= cfg.batch_size
        rows = tgt.reshape(len(tgt), -1)
        assert all(bool((flat == r).all(1).any()) for r in rows), "a data-loss target is not a training label"


def test_pooled_run_caches_teacher_targets_records_everything_and_reuses_the_cache(quick, tmp_path):
    cycles, desc = quick
    ext = load_population("external", "quick", progress=False)
    cfg = make_config("quick", student_epochs=1, teacher_epochs=1, unlabelled="synthetic:1", physics_gate="swing")
    m = T.run(cfg, cycles, tmp_path, data_desc=desc, progress=False, external=ext)
    assert m["timing"]["pool_targets_cached"] is False and m["timing"]["pool_cycles"] == m["unlabelled"]["cycles"] == 24
    st = torch.load(tmp_path / "pool_targets.pt", weights_only=True)
    assert st["y"].shape == (24, 101, 3) and st["format"] == T.POOL_TARGETS_FORMAT
    # the targets are the teacher's outputs on the pool
    from pdckd.core.checkpoint import read_checkpoint, teacher_from_checkpoint

    teacher = teacher_from_checkpoint(read_checkpoint(tmp_path / "teacher.pt", expect_format="pdckd-teacher"),
                                      tmp_path / "teacher.pt").eval()
    pool = load_population("pool", "quick", 1, progress=False).cycles
    with torch.no_grad():
        torch.testing.assert_close(st["y"], teacher(torch.from_numpy(pool.x)).float(), rtol=1e-4, atol=1e-5)
    # the gate and the pool are part of the recipe: in the run key, the config and the checkpoint
    model, ck = load_student(tmp_path / "student.pt")
    assert ck["train"]["config"]["physics_gate"] == "swing" and ck["physics"]["gate"] == "swing"
    assert ck["train"]["config"]["unlabelled"] == "synthetic:1"
    assert cfg.run_key() != replace(cfg, physics_gate="none").run_key() != replace(cfg, unlabelled=None).run_key()
    assert cfg.teacher_key() == replace(cfg, physics_gate="none", unlabelled=None).teacher_key()
    # external population beside the test split, with subject-bootstrap intervals
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    e = on_disk["external"]
    assert e["population"]["subjects"] == 5 and e["population"]["fingerprint"] == ext.fingerprint
    with torch.no_grad():
        pred = model(torch.from_numpy(ext.cycles.x)).numpy()
    from pdckd.core.metrics import r2

    np.testing.assert_allclose(e["student"]["r2"], r2(pred, ext.cycles.y), rtol=1e-5, atol=1e-6)
    for j in range(3):
        assert e["r2_ci95"]["student"]["lo"][j] <= e["student"]["r2"][j] <= e["r2_ci95"]["student"]["hi"][j]
    for k in ("pce", "pce_target", "pce_swing", "pce_swing_target"):
        assert len(on_disk["test"]["student"][k]) == 3
    # a second run with the same teacher and pool reads the targets instead of recomputing them
    (tmp_path / "student.pt").unlink()
    m2 = T.run(replace(cfg, seed=0, student_epochs=1), cycles, tmp_path, data_desc=desc, progress=False, external=None)
    assert m2["timing"]["pool_targets_cached"] is True and "external" not in m2


def test_held_out_pools_and_labels_only_pools_are_refused(quick, tmp_path):
    cycles, _ = quick
    cfg = make_config("quick", student_epochs=1, teacher_epochs=1, variant="M1", unlabelled="leak")
    leak = UnlabelledCycles.from_cycles(cycles.select("test").take(np.arange(3)))
    with pytest.raises(DataError, match="test set"):
        T.run(cfg, cycles, tmp_path, progress=False, pool=(leak, {"fingerprint": "x"}), external=None)
    with pytest.raises(ValueError, match="label-free"):
        make_config("quick", variant="M0", unlabelled="synthetic:4")
    with pytest.raises(ValueError, match="only variant M3"):
        make_config("quick", variant="M1", physics_gate="swing")
    with pytest.raises(ValueError, match="unknown physics gate"):
        make_config("quick", physics_gate="stance")
    with pytest.raises(TrainingError, match="cfg.unlabelled is None"):
        T.run(make_config("quick", variant="M1"), cycles, tmp_path, progress=False,
              pool=(_pool(cycles), {"fingerprint": "x"}), external=None)
