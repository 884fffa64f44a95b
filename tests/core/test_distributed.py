"""Data-parallel training: 2 CPU processes (torchrun, gloo) against one process, on the quick preset.

Tolerances: the 2-process gradient is the mean of two half-batch gradients, mathematically the
global-batch gradient but summed in another order (float32 rounding ~1e-7 relative per step), and
AdamW passes such relative differences on to the weights almost unchanged over the ~18 steps of a
quick run — except where a gradient component sits near zero, where Adam's normalisation m/√v
amplifies them (measured on generator-v3 data: one head weight of 768 off by 1.7e-5). rtol 1e-4 /
atol 3e-5 on weights and test metrics is ~100x the rounding and far below any effect of a real bug (a wrong shard, missing loss scaling or an un-synchronised gradient moves
the weights by ~1e-2: checked by ``test_a_wrong_split_would_be_caught``).
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pdckd.core import distributed as dist
from pdckd.core import train as T
from pdckd.core.config import make_config
from pdckd.data.cache import load_default

RTOL, ATOL = 1e-4, 3e-5  # see the module docstring
TRAIN = Path(sys.executable).with_name("pdckd-train")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("ddp")
    cycles = load_default(size="quick", seed=0).cycles
    path = d / "cycles.npz"
    cycles.save(path)
    return cycles, path


def _torchrun(out: Path, data_path: Path, *extra: str) -> subprocess.CompletedProcess:
    if not TRAIN.is_file():
        pytest.skip(f"console script {TRAIN} not installed (pip install -e .)")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(TRAIN),
           "--preset", "quick", "--data", str(data_path), "--out", str(out), "--threads", "1", "--device", "cpu",
           "--no-progress", "--json", *extra]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def _assert_same_student(a: Path, b: Path) -> None:
    wa, wb = _weights(a / "student.pt"), _weights(b / "student.pt")
    assert wa.keys() == wb.keys()
    for k in wa:
        np.testing.assert_allclose(wa[k].numpy(), wb[k].numpy(), rtol=RTOL, atol=ATOL, err_msg=k)
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    for key in ("r2", "rmse"):
        np.testing.assert_allclose(ma["test"]["student"][key], mb["test"]["student"][key], rtol=RTOL, atol=ATOL)


def test_two_processes_match_one_and_only_rank0_writes(data, tmp_path):
    cycles, path = data
    # 2 processes train teacher and student (M3: KD targets, Fisher and physics all in play)
    ddp = tmp_path / "ddp"
    r = _torchrun(ddp, path, "--student-epochs", "2", "--teacher-epochs", "1")
    m = json.loads((ddp / "metrics.json").read_text())
    assert m["runtime"] == {"device": "cpu", "amp": False, "world_size": 2}
    assert r.stdout.count('"run_key"') == 1, "only rank 0 reports"
    assert sorted(p.name for p in ddp.iterdir()) == ["metrics.json", "student.pt", "student_history.json",
                                                      "teacher.pt", "teacher_history.json"]
    # the same student stage in one process, from the teacher the 2 processes trained
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy2(ddp / "teacher.pt", one / "teacher.pt")
    cfg = make_config("quick", student_epochs=2, teacher_epochs=1)
    single = T.run(cfg, cycles, one, progress=False)
    assert single["teacher"]["reused"] is not None
    _assert_same_student(ddp, one)
    hist = [json.loads((d / "student_history.json").read_text()) for d in (ddp, one)]
    for h2, h1 in zip(*hist):  # the epoch losses are the global-batch means on every rank
        np.testing.assert_allclose(h2["loss"]["total"], h1["loss"]["total"], rtol=RTOL, atol=ATOL)


def test_resume_under_two_processes(data, tmp_path, monkeypatch):
    cycles, path = data
    cfg = make_config("quick", student_epochs=3, teacher_epochs=1, variant="M1")
    straight = tmp_path / "straight"
    T.run(cfg, cycles, straight, progress=False)
    out = tmp_path / "killed"
    out.mkdir()
    shutil.copy2(straight / "teacher.pt", out / "teacher.pt")
    real, calls = T._val_record, {"n": 0}

    def dying(*a, **k):  # one process dies in the 2nd student epoch's evaluation
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt("simulated kill")
        return real(*a, **k)

    monkeypatch.setattr(T, "_val_record", dying)
    with pytest.raises(KeyboardInterrupt):
        T.run(cfg, cycles, out, progress=False)
    assert torch.load(out / "student_state.pt", weights_only=True)["epoch"] == 0
    monkeypatch.setattr(T, "_val_record", real)
    _torchrun(out, path, "--student-epochs", "3", "--teacher-epochs", "1", "--variant", "M1")
    assert [h["epoch"] for h in json.loads((out / "student_history.json").read_text())] == [0, 1, 2]
    assert not (out / "student_state.pt").exists()
    _assert_same_student(out, straight)


def test_shard_and_loss_scale_partition_a_batch(monkeypatch):
    for n, w in ((64, 2), (48, 2), (7, 3), (5, 5)):
        monkeypatch.setattr(dist, "world_size", lambda w=w: w)
        pieces = []
        for r in range(w):
            monkeypatch.setattr(dist, "rank", lambda r=r: r)
            pieces.append(dist.shard(n))
        idx = [i for s in pieces for i in range(n)[s]]
        assert idx == list(range(n)), (n, w)  # contiguous, disjoint, complete
        assert max(s.stop - s.start for s in pieces) - min(s.stop - s.start for s in pieces) <= 1
        # DDP's mean over ranks of scale_r x (local mean) is the global mean: Σ_r scale_r n_r⁻¹ Σ_i = N⁻¹ Σ_i
        scales = [dist.loss_scale(s.stop - s.start, n) for s in pieces]
        np.testing.assert_allclose(sum(scales) / w, 1.0, rtol=0, atol=1e-12)  # param-only terms keep weight 1


def test_a_wrong_split_would_be_caught(data, tmp_path, monkeypatch):
    """The tolerance above resolves a real mistake: training on half of every batch moves the weights."""
    cycles, _ = data
    cfg = make_config("quick", student_epochs=2, teacher_epochs=1, variant="M0")
    T.run(cfg, cycles, tmp_path / "full", progress=False)
    monkeypatch.setattr(dist, "shard", lambda n: slice(0, (n + 1) // 2))
    T.run(cfg, cycles, tmp_path / "half", progress=False)
    wa, wb = _weights(tmp_path / "full" / "student.pt"), _weights(tmp_path / "half" / "student.pt")
    worst = max(float((wa[k] - wb[k]).abs().max()) for k in wa if k.startswith("gru"))
    assert worst > 100 * ATOL, worst


def test_ranks_other_than_0_write_nothing(data, tmp_path, monkeypatch):
    cycles, _ = data
    out = tmp_path / "r1"
    out.mkdir()
    monkeypatch.setattr(dist, "is_main", lambda: False)
    m = T.run(make_config("quick", student_epochs=1, teacher_epochs=1), cycles, out, progress=False)
    assert np.isfinite(m["test"]["student"]["r2"]).all()
    assert list(out.iterdir()) == [], "a rank other than 0 wrote files"


def test_not_launched_by_torchrun_is_one_process(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    dev, info = dist.init_from_env(torch.device("cpu"))
    assert info.world_size == 1 and info.backend is None and not dist.active()
    monkeypatch.setenv("WORLD_SIZE", "2")
    for k in ("RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(k, raising=False)
    with pytest.raises(dist.DeviceError, match="torchrun"):
        dist.init_from_env(torch.device("cpu"))
