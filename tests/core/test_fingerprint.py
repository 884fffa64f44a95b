"""Data identity and teacher reuse that hold on every machine (issue 10 item 4, issue 11 item 6).

The shipped teacher must be reused on a fresh clone on any CPU: the reuse decision may depend only
on configs, never on the last float bits the generator produced on this CPU.
"""

from dataclasses import replace

import numpy as np

from pdckd.core.config import make_config
from pdckd.core.train import _load_teacher
from pdckd.data import synthetic as syn
from pdckd.data.dataset import GaitCycles
from pdckd.data.fingerprint import (
    data_fingerprint,
    synthetic_fingerprint,
    values_fingerprint,
)
from pdckd.paths import SHIPPED_MODELS


def _cycles(n=4, seed=0) -> GaitCycles:
    rng = np.random.default_rng(seed)
    return GaitCycles(x=rng.normal(0, 5, (n, 101, 24)).astype(np.float32),
                      y=rng.normal(0, 1, (n, 101, 3)).astype(np.float32),
                      duration=np.full(n, 1.1, np.float32), subject=np.arange(n, dtype=np.int32),
                      activity=np.zeros(n, np.int32), mass=np.full(n, 70, np.float32),
                      split=np.array([0, 0, 1, 2][:n], np.int8))


def test_synthetic_fingerprint_follows_config_and_generator_version(monkeypatch):
    a = synthetic_fingerprint(syn.SIZES["default"].key())
    assert a == synthetic_fingerprint(replace(syn.SIZES["default"]).key())
    assert a != synthetic_fingerprint(replace(syn.SIZES["default"], seed=1).key())
    monkeypatch.setattr(syn, "GENERATOR_VERSION", syn.GENERATOR_VERSION + 1)
    assert a != synthetic_fingerprint(syn.SIZES["default"].key()), "a generator change must change the identity"


def test_values_fingerprint_ignores_bits_below_its_precision_but_not_real_changes():
    c = _cycles()
    fp = values_fingerprint(c)
    # the same values as float64 (a re-export), and -0.0 for +0.0, keep the identity
    c64 = GaitCycles(**{**c.__dict__, "x": c.x.astype(np.float64)})
    assert values_fingerprint(c64) == fp
    z = c.x.copy(); z[0, 0, 0] = 0.0
    zn = c.x.copy(); zn[0, 0, 0] = -0.0
    assert values_fingerprint(replace(c, x=z)) == values_fingerprint(replace(c, x=zn))
    # a change at 1e-3 (ten times the rounding step) in one value, or another split, is another data set
    bumped = c.x.copy(); bumped[1, 50, 3] += 1e-3
    assert values_fingerprint(replace(c, x=bumped)) != fp
    assert values_fingerprint(replace(c, split=np.array([0, 1, 1, 2], np.int8))) != fp


def test_loader_fingerprint_wins_over_values():
    c = _cycles()
    assert data_fingerprint(c, {"fingerprint": "syn-abc"}) == "syn-abc"
    assert data_fingerprint(c, {"source": "npz"}) == values_fingerprint(c)


def test_shipped_teacher_is_reused_for_the_default_preset_on_any_machine():
    """Decided from configs alone: the default preset's teacher key and the default synthetic
    config's fingerprint. No data are generated, so no CPU-dependent bit enters the decision."""
    cfg = make_config("default")
    fp = synthetic_fingerprint(syn.SIZES["default"].key())
    t, why = _load_teacher(SHIPPED_MODELS / "teacher_large.pt", cfg.teacher_key(), fp)
    assert t is not None, why


def test_shipped_student_names_the_shipped_teacher_and_the_bench_ties_them():
    """The student's stored training config (after a torch save/load round trip) hashes to the
    shipped teacher's key, so the bench can tell that its stored teacher metrics are this teacher's."""
    from pdckd.bench.costs import stored_accuracy
    from pdckd.core.checkpoint import load_student, load_teacher
    from pdckd.core.config import teacher_key_of

    _, sck = load_student(SHIPPED_MODELS / "student.pt")
    _, tck = load_teacher(SHIPPED_MODELS / "teacher_large.pt")
    assert teacher_key_of(sck["metrics"]["config"]) == tck["teacher_key"] == make_config("default").teacher_key()
    acc = stored_accuracy(sck, tck)
    assert acc["status"] == "ok", acc.get("reason")


def test_teacher_key_covers_the_architecture(monkeypatch):
    from pdckd.core import teacher as T

    cfg = make_config("quick")
    before = cfg.teacher_key()
    monkeypatch.setitem(T.TEACHER_PRESETS, "quick", replace(T.TEACHER_PRESETS["quick"], d_model=48))
    assert cfg.teacher_key() != before


def test_reuse_decision_names_the_mismatch(tmp_path):
    cfg = make_config("default")
    t, why = _load_teacher(SHIPPED_MODELS / "teacher_large.pt", cfg.teacher_key(), "syn-0000")
    assert t is None and "syn-0000" in why and "trained on data" in why
    t, why = _load_teacher(SHIPPED_MODELS / "teacher_large.pt", "feedbeef", "x")
    assert t is None and "teacher key" in why
    t, why = _load_teacher(tmp_path / "none.pt", "k", "x")
    assert t is None and "no such file" in why


def test_teacher_line_says_reused_or_trained_and_why():
    from pdckd.cli.train import teacher_line

    assert teacher_line({"reused": "models/t.pt", "reason": "keys match"}).startswith("teacher: reused (keys match")
    line = teacher_line({"reused": None, "train_seconds": 12.0, "reason": "trained on data X"})
    assert "trained in 12 s" in line and "trained on data X" in line
