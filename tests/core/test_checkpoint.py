"""pdckd.core.checkpoint, the one owner of both checkpoint formats: round trips, hashes, refusals."""

import hashlib
from dataclasses import asdict

import pytest
import torch

from pdckd.core import checkpoint as C
from pdckd.core import train as T
from pdckd.core.teacher import TEACHER_PRESETS, Teacher
from pdckd.errors import CheckpointError


@pytest.fixture(scope="module")
def teacher():
    torch.manual_seed(0)
    return Teacher(TEACHER_PRESETS["quick"]).eval()


def test_teacher_round_trip_and_hash_of_the_loaded_bytes(teacher, tmp_path):
    p = C.save_teacher(tmp_path / "t.pt", teacher, teacher_key="k1", data="syn-x", history=[{"epoch": 0}],
                       train_seconds=1.5)
    back, ck = C.load_teacher(p)
    x = torch.randn(2, 101, 24)
    with torch.no_grad():
        assert torch.equal(back(x), teacher(x))  # same weights, same ops: bit-identical
    assert (ck["teacher_key"], ck["data"], ck["train_seconds"], ck["format"]) == ("k1", "syn-x", 1.5, "pdckd-teacher")
    ck2, sha = C.read_checkpoint_hashed(p, expect_format=C.TEACHER_FORMAT)
    assert sha == hashlib.sha256(p.read_bytes()).hexdigest() and ck2["config"] == asdict(teacher.cfg)
    with pytest.raises(CheckpointError, match="format 'pdckd-teacher', expected 'pdckd-student'"):
        C.read_checkpoint(p)


def test_another_versions_teacher_is_skipped_with_its_reason_not_fatal(teacher, tmp_path):
    """Key and data are compared before the model is built: a teacher whose config this version
    cannot build (an unknown field) is passed over, so the run trains its own instead of aborting."""
    ck = C.read_checkpoint(C.save_teacher(tmp_path / "ok.pt", teacher, teacher_key="old", data="syn-x"),
                           expect_format=C.TEACHER_FORMAT)
    ck["config"] = {**ck["config"], "a_future_field": 1}
    torch.save(ck, tmp_path / "future.pt")
    t, why = T._load_teacher(tmp_path / "future.pt", "new", "syn-x")
    assert t is None and "trained under teacher key old, this run needs new" in why
    with pytest.raises(CheckpointError, match="unknown fields \\['a_future_field'\\]"):
        T._load_teacher(tmp_path / "future.pt", "old", "syn-x")  # a match that cannot be built is an error


def test_unreadable_checkpoint_is_a_checkpoint_error(tmp_path, monkeypatch):
    p = tmp_path / "s.pt"
    p.write_bytes(b"PK")

    def denied(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(type(p), "read_bytes", denied)
    with pytest.raises(CheckpointError, match="s.pt: cannot read the checkpoint: Permission denied"):
        C.read_checkpoint(p)
