"""Model artifacts and streams for the runtime tests (owned by the runtime tests, not a conftest).

``make_artifacts`` trains a tiny Student (hidden 16) for a second on learnable cycles, saves it
with ``pdckd.checkpoint.save_student`` and exports it with the real export pipeline
(``pdckd.export.pipeline.run_export``), so the runtime is tested on exactly what pdckd-export writes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def training_cycles(n: int = 96, seed: int = 0):
    """GaitCycles in plausible raw units (acc +-8 m/s^2 plus gravity on y, gyro +-2 rad/s) with a target
    that has memory (a causal low-pass of a nonlinear map of the inputs), so a GRU can learn it and the
    export's int8 accuracy budget means something."""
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


def tiny_student(cycles, hidden: int = 16, seed: int = 0, steps: int = 60):
    import torch

    from pdckd.student import Student, StudentConfig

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


def make_artifacts(out_dir: str | Path, hidden: int = 16, seed: int = 0) -> Path:
    """Checkpoint + artifact directory written by pdckd.export; returns the artifact directory."""
    import torch

    from pdckd.checkpoint import save_student
    from pdckd.export.parity import Budget
    from pdckd.export.pipeline import ExportConfig, run_export

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cycles = training_cycles(seed=seed)
    # tiny model: its file is mostly graph structure, so the >= 3x int8 size budget cannot hold
    # (it does at hidden 128); fp32 default so the torch-parity tests compare like with like
    cfg = ExportConfig(latency_runs=20, plot=False, default_variant="fp32", reference_cycles=1,
                       budget=Budget(int8_min_compression=1.0))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # shared 2-core machine: a tiny GRU gains nothing from a second thread
    try:
        ckpt = save_student(out / "student.pt", tiny_student(cycles, hidden, seed))
        return run_export(ckpt, out / "artifacts", cycles, cfg=cfg).out
    finally:
        torch.set_num_threads(threads)


_CACHE: dict = {}


def artifacts(hidden: int = 16, seed: int = 0) -> Path:
    """Artifacts made once per test session (process) and shared by every runtime test file;
    removed at exit. Tests must not modify them: copy with ``copy_artifacts`` first."""
    key = (hidden, seed)
    if key not in _CACHE:
        import atexit
        import shutil
        import tempfile

        root = Path(tempfile.mkdtemp(prefix="pdckd-rt-"))
        atexit.register(shutil.rmtree, root, True)
        _CACHE[key] = make_artifacts(root / f"h{hidden}s{seed}", hidden, seed)
    return _CACHE[key]


def copy_artifacts(dst: Path, hidden: int = 16, seed: int = 0) -> Path:
    import shutil

    return Path(shutil.copytree(artifacts(hidden, seed), Path(dst) / "artifacts"))


def toy_stream(seconds: float = 20.0, cycle_s: float = 1.1, seed: int = 0, rate: float = 200.0):
    """A shaped, noisy 200 Hz stream for the fault-handling tests (not physics: the accuracy tests
    use pdckd's synthetic gait streams). Shank sagittal gyro: a mid-swing peak at 80 % of the
    cycle, a heel-strike trough at 0 %, a stance bump at 35 %; returns (t, x (M, 24), heel strikes)."""
    from pdckd.schema import CHANNELS, GRAVITY

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / rate)
    ph = (t % cycle_s) / cycle_s
    bump = lambda c, w: np.exp(-(((ph - c + 0.5) % 1.0 - 0.5) / w) ** 2)  # noqa: E731  periodic gaussian
    g = 4.0 * bump(0.80, 0.08) - 1.5 * bump(0.02, 0.03) + 0.8 * bump(0.35, 0.10)
    x = rng.normal(0.0, 0.05, (t.size, len(CHANNELS)))
    x[:, [i for i, c in enumerate(CHANNELS) if c.endswith("_acc_y")]] += GRAVITY
    x[:, CHANNELS.index("shank_gyro_z")] += g
    x[:, CHANNELS.index("thigh_gyro_z")] += 0.6 * g
    # reference heel strikes: where the noiseless signal falls through -0.1 x its swing peak after
    # mid-swing (what the detector time-stamps by default), linearly interpolated
    lv = -0.1 * 4.0
    i = np.flatnonzero((g[:-1] > lv) & (g[1:] <= lv))
    i = i[(ph[i] > 0.9) | (ph[i] < 0.1)]
    hs = t[i] + (t[i + 1] - t[i]) * (g[i] - lv) / (g[i] - g[i + 1])
    return t, x.astype(np.float32), hs
