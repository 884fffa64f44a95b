"""Fixtures shared by every test folder.

* ``_one_torch_thread`` (autouse): torch pinned to one intra-op thread for each test, restored after.
* ``wheel``: the package built as a wheel (``pip wheel``) from a copy of the source tree, once per
  session, for the install tests (``tests/test_wheel.py``, ``tests/runtime/test_gateway_install.py``).
* ``make_tiny_model`` / ``tiny_checkpoint`` / ``tiny_artifacts``: the one tiny trained Student
  (hidden 16, ~1 s of training on learnable cycles), saved with ``pdckd.core.checkpoint.save_student``
  and exported with the real export pipeline (``pdckd.export.pipeline.run_export``), so the export,
  runtime and bench tests all run on exactly what ``pdckd-export`` writes.

This file imports the standard library and pytest only: torch, numpy, onnx and pdckd's torch core
are imported inside the fixtures that need them, so a test that never asks for them never loads them.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import NamedTuple

import pytest

TINY_HIDDEN = 16


@contextlib.contextmanager
def _torch_threads(torch, n: int = 1):
    """torch limited to ``n`` intra-op threads inside the block, the previous count restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny GRUs and GEMMs on a shared 2-core machine: a second (contended) torch thread only
    spin-waits (measured up to 50x slower). Applied only where torch is already loaded (a test module
    that uses torch imports it at collection), so tests without torch never import it."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    with _torch_threads(torch, 1):
        yield


# ---- the tiny trained student and its exported artifacts ---------------------------------------------

def _training_cycles(n: int = 96, seed: int = 0):
    """GaitCycles in plausible raw units (acc +-8 m/s^2 plus gravity on y, gyro +-2 rad/s) with a target
    that has memory (a causal low-pass of a nonlinear map of the inputs), so a GRU can learn it and the
    export's int8 accuracy budget means something. A quarter of the cycles are the validation split."""
    import numpy as np

    from pdckd.data.dataset import GaitCycles
    from pdckd.schema import CHANNELS, N_CHANNELS, SEQ_LEN

    rng = np.random.default_rng(seed)
    ph = np.linspace(0.0, 1.0, SEQ_LEN)[None, :, None]
    z = np.sin(2 * np.pi * (rng.uniform(1, 3, (n, 1, N_CHANNELS)) * ph + rng.uniform(0, 1, (n, 1, N_CHANNELS))))
    acc = np.array(["_acc_" in c for c in CHANNELS])
    grav = np.array([c.endswith("_acc_y") for c in CHANNELS])
    x = z * np.where(acc, 8.0, 2.0) + np.where(grav, 9.81, 0.0)
    drive = np.tanh(z @ rng.normal(0, 1 / np.sqrt(N_CHANNELS), (N_CHANNELS, 3)))
    y = np.zeros_like(drive)
    for k in range(1, SEQ_LEN):
        y[:, k] = 0.85 * y[:, k - 1] + 0.15 * drive[:, k]
    split = np.where(np.arange(n) % 4 == 0, 1, 0).astype(np.int8)  # a quarter for validation
    return GaitCycles(x=x.astype(np.float32), y=(2 * y).astype(np.float32), duration=np.full(n, 1.1, np.float32),
                      subject=(np.arange(n) % 8).astype(np.int32), activity=np.zeros(n, np.int32),
                      mass=np.full(n, 70.0, np.float32), split=split)


def _train_tiny_student(cycles, hidden: int, seed: int, steps: int = 60):
    """A Student trained for ``steps`` Adam steps (batch 32) on the train split: R^2 ~ 0.97 at hidden 16."""
    import torch

    from pdckd.core.student import Student, StudentConfig

    torch.manual_seed(seed)
    model = Student(StudentConfig(hidden=hidden))
    tr = cycles.select("train")
    xt, yt = torch.from_numpy(tr.x), torch.from_numpy(tr.y)
    flat = xt.reshape(-1, xt.shape[-1])
    model.set_normalization(flat.mean(0), flat.std(0))
    opt = torch.optim.Adam(model.parameters(), lr=2e-2)
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = torch.randint(0, len(xt), (32,), generator=g)
        loss = ((model(xt[idx]) - yt[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval()


class TinyModel(NamedTuple):
    """What ``make_tiny_model`` wrote: the checkpoint, the cycles it was trained on (``.npz``, named in
    the checkpoint's train metadata, so ``pdckd-export`` finds them), and the export (or None)."""
    ckpt: Path
    data: Path
    artifacts: Path | None


def _export_tiny(ckpt: Path, cycles, out: Path, **export_cfg) -> Path:
    """``run_export`` of a tiny checkpoint with the tests' export settings (overridable); the artifact dir."""
    from pdckd.export.parity import Budget
    from pdckd.export.pipeline import ExportConfig, run_export

    # tiny model: its file is mostly graph structure, so the >= 3x int8 size budget cannot hold
    # (it does at hidden 128); fp32 default so the torch-parity tests compare like with like
    cfg = {"latency_runs": 20, "plot": False, "default_variant": "fp32", "reference_cycles": 1,
           "budget": Budget(int8_min_compression=1.0), **export_cfg}
    return run_export(ckpt, out, cycles, cfg=ExportConfig(**cfg)).out


def _make_tiny_model(out_dir: str | Path, *, hidden: int = TINY_HIDDEN, seed: int = 0, export: bool = True,
                     **export_cfg) -> TinyModel:
    import torch

    from pdckd.core.checkpoint import save_student

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cycles = _training_cycles(seed=seed)
    data = out / "cycles.npz"
    cycles.save(data)
    with _torch_threads(torch, 1):  # shared 2-core machine: a tiny GRU gains nothing from a second thread
        ckpt = save_student(out / "student.pt", _train_tiny_student(cycles, hidden, seed),
                            train={"data": {"source": "npz", "path": str(data)}})
        arts = _export_tiny(ckpt, cycles, out / "artifacts", **export_cfg) if export else None
    return TinyModel(ckpt, data, arts)


@pytest.fixture(scope="session")
def make_tiny_model():
    """Builder ``make_tiny_model(out_dir, hidden=16, seed=0, export=True, **ExportConfig overrides)
    -> TinyModel(ckpt, data, artifacts)``: trains the tiny student into ``out_dir`` (deterministic for
    a given hidden/seed) and exports it there. For tests that need their own, writable copy."""
    return _make_tiny_model


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> TinyModel:
    """The session's tiny trained student (hidden 16, seed 0), not exported: ``(ckpt, data, None)``.
    Shared by every test that asks: read only (copy it before changing anything)."""
    return _make_tiny_model(tmp_path_factory.mktemp("tiny-ckpt"), export=False)


@pytest.fixture(scope="session")
def tiny_artifacts(tiny_checkpoint, tmp_path_factory) -> Path:
    """``tiny_checkpoint`` exported once per session by the real pipeline (fp32 default variant, int8
    and step models included): the artifact directory (``manifest.json``, ``student*.onnx``).
    Shared by the runtime and data tests: read only (tests/runtime/conftest.py's ``copied_artifacts``
    gives a private copy)."""
    import torch

    from pdckd.data.dataset import GaitCycles

    out = tmp_path_factory.mktemp("tiny-artifacts") / "artifacts"
    with _torch_threads(torch, 1):
        return _export_tiny(tiny_checkpoint.ckpt, GaitCycles.load(tiny_checkpoint.data), out)


#: what a source distribution of the package holds: the folders pyproject.toml maps and its metadata
SOURCE_TREE = ("pdckd", "export", "runtime", "bench", "pyproject.toml", "README.md")


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    """The wheel ``pip wheel --no-deps`` builds from a copy of the sources (no egg-info, no caches,
    so a file only the checkout has cannot leak in). Building uses pip's isolated build environment,
    which needs setuptools from the configured index: skipped, saying so, where none is reachable."""
    import os
    import shutil
    import subprocess

    from pdckd.paths import REPO_ROOT

    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCE_TREE:
        p = REPO_ROOT / name
        (shutil.copytree(p, src / name, ignore=ignore) if p.is_dir() else shutil.copy2(p, src / name))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--disable-pip-version-check", "--no-deps",
                        "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True, timeout=300, env=env)
    if r.returncode and "No matching distribution" in r.stderr:
        pytest.skip(f"pip cannot obtain setuptools for the build here: {r.stderr.strip()[-300:]}")
    assert r.returncode == 0, r.stderr
    (whl,) = (tmp / "dist").glob("pdckd-*.whl")
    return whl
