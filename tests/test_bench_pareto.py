"""pdckd-bench pareto: hidden-size sweep from pre-trained checkpoints (fast) and by training (slow)."""

import json

import pytest

from pdckd.bench import pareto


def _student(tmp, hidden: int, r2: list[float] | None):
    import torch

    from pdckd.checkpoint import save_student
    from pdckd.student import Student, StudentConfig

    torch.manual_seed(hidden)
    m = Student(StudentConfig(hidden=hidden))
    metrics = {"test": {"student": {"r2": r2}}} if r2 is not None else {}
    return save_student(tmp / f"h{hidden}.pt", m, metrics=metrics)


def _main(args, capsys):
    rc = pareto.main(args)
    return rc, capsys.readouterr()


@pytest.mark.parametrize("r2_small,want", [([0.80, 0.81, 0.79], 8), ([0.70, 0.72, 0.71], 16)])
def test_sweep_from_checkpoints_and_recommendation(tmp_path, capsys, r2_small, want):
    a = _student(tmp_path, 8, r2_small)
    b = _student(tmp_path, 16, [0.80, 0.81, 0.80])
    rc, out = _main(["--checkpoints", str(b), str(a), "--runs", "20", "--threads", "1", "--json",
                     str(tmp_path / "p.json"), "--png", str(tmp_path / "p.png")], capsys)
    assert rc == 0, out.err
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["schema"] == "pdckd-bench-pareto" and doc["schema_version"] == 1
    assert [r["hidden"] for r in doc["rows"]] == [8, 16]
    for r in doc["rows"]:
        H = r["hidden"]
        # deployed graph: GRU 3H(24+H) + 6H biases, folded head 3H + 3, normalisation 2 x 24 (exact counts)
        assert r["params_deployed"] == 3 * H * (24 + H) + 6 * H + 3 * H + 3 + 48
        assert r["n"] == 20 and r["min_us"] <= r["p50_us"] <= r["p99_us"]
    assert doc["rows"][0]["r2"] == r2_small
    assert doc["recommendation"]["hidden"] == want
    assert f"recommended: hidden {want}" in out.out
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def test_checkpoint_without_metrics_or_duplicate_is_refused(tmp_path, capsys):
    a = _student(tmp_path, 8, None)
    rc, out = _main(["--checkpoints", str(a), "--runs", "5"], capsys)
    assert rc == 2 and "stores no test metrics" in out.err
    b = _student(tmp_path, 16, [0.5, 0.5, 0.5])
    rc, out = _main(["--checkpoints", str(b), str(b), "--runs", "5"], capsys)
    assert rc == 2 and "second checkpoint with hidden 16" in out.err


@pytest.mark.slow
def test_sweep_by_training_quick_preset(tmp_path, capsys):
    rc, out = _main(["--hidden", "8", "16", "--preset", "quick", "--epochs", "1", "--teacher-epochs", "1",
                     "--out", str(tmp_path / "runs"), "--runs", "20", "--json", str(tmp_path / "p.json")], capsys)
    assert rc == 0, out.err
    doc = json.loads((tmp_path / "p.json").read_text())
    assert [r["hidden"] for r in doc["rows"]] == [8, 16] and doc["accuracy"]["source"] == "trained"
    assert all(r["train"]["student_epochs"] == 1 for r in doc["rows"])
    # the teacher was trained once and reused
    assert (tmp_path / "runs" / "h16" / "teacher.pt").is_file()
