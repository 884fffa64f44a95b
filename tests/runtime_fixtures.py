"""Model artifacts and streams for the runtime tests (owned by the runtime tests, not a conftest).

``make_artifacts`` builds a tiny, randomly initialised Student (hidden 16-32), saves it with
``pdckd.checkpoint.save_student`` and exports it. TEMPORARY: until pdckd.export lands this module
writes the contract itself (docs/contracts.md); it is switched to the real export afterwards.
"""

from __future__ import annotations

import datetime
import hashlib
import json
from pathlib import Path

import numpy as np


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def tiny_student(hidden: int = 16, seed: int = 0):
    import torch

    from pdckd.schema import N_CHANNELS
    from pdckd.student import Student, StudentConfig

    torch.manual_seed(seed)
    model = Student(StudentConfig(hidden=hidden))
    rng = np.random.default_rng(seed)
    # plausible raw-unit statistics: acc around g on some axis, gyro ~1 rad/s
    mean = rng.normal(0, 2, N_CHANNELS).astype(np.float32)
    std = rng.uniform(0.5, 4, N_CHANNELS).astype(np.float32)
    model.set_normalization(torch.from_numpy(mean), torch.from_numpy(std))
    return model.eval()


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


def make_artifacts(out_dir: str | Path, hidden: int = 16, seed: int = 0) -> Path:
    """Checkpoint + exported artifact directory; returns the artifact directory."""
    import torch
    from torch import nn

    from pdckd.checkpoint import save_student
    from pdckd.schema import CHANNEL_UNITS, CHANNELS, JOINTS, SAMPLE_RATE_HZ, SEQ_LEN, TORQUE_UNITS

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = tiny_student(hidden, seed)
    ckpt = save_student(out / "student.pt", model)
    art = out / "artifacts"
    art.mkdir(exist_ok=True)

    class Full(nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, imu):
            return self.m(imu)

    class Step(nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, imu, h_in):
            h, h_out = self.m.gru(self.m.normalize(imu).unsqueeze(1), h_in)
            return self.m.head(self.m.adapter(h[:, 0])), h_out

    x = torch.zeros(1, SEQ_LEN, 24)
    torch.onnx.export(Full(model), (x,), art / "student.onnx", input_names=["imu"], output_names=["torque"],
                      dynamic_axes={"imu": {0: "batch"}, "torque": {0: "batch"}}, opset_version=17, dynamo=False)
    h0 = torch.zeros(model.cfg.layers, 1, hidden)
    torch.onnx.export(Step(model), (x[:, 0], h0), art / "student_step.onnx", input_names=["imu", "h_in"],
                      output_names=["torque", "h_out"],
                      dynamic_axes={"imu": {0: "batch"}, "h_in": {1: "batch"}, "torque": {0: "batch"},
                                    "h_out": {1: "batch"}}, opset_version=17, dynamo=False)
    from onnxruntime.quantization import quantize_dynamic

    quantize_dynamic(str(art / "student.onnx"), str(art / "student_int8.onnx"))
    models = {}
    for v, f in (("fp32", "student.onnx"), ("int8", "student_int8.onnx"), ("step", "student_step.onnx")):
        p = art / f
        models[v] = {"file": f, "sha256": _sha(p), "bytes": p.stat().st_size}
    models["step"]["state"] = {"name": "h_in", "shape": [model.cfg.layers, "batch", hidden]}
    manifest = {
        "format": "pdckd-onnx", "format_version": 1,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(),
        "source_checkpoint": {"path": str(ckpt), "sha256": _sha(ckpt)},
        "inputs": [{"name": "imu", "shape": ["batch", SEQ_LEN, 24], "dtype": "float32"}],
        "outputs": [{"name": "torque", "shape": ["batch", SEQ_LEN, 3], "dtype": "float32"}],
        "channels": list(CHANNELS), "channel_units": list(CHANNEL_UNITS), "joints": list(JOINTS),
        "torque_units": TORQUE_UNITS, "seq_len": SEQ_LEN, "sample_rate_hz": SAMPLE_RATE_HZ, "opset": 17,
        "hidden": hidden, "layers": model.cfg.layers, "models": models, "default_variant": "fp32",
        "parity": {}, "versions": {},
    }
    (art / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return art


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
    hs = np.arange(0.02 * cycle_s, seconds, cycle_s)
    return t, x.astype(np.float32), hs
