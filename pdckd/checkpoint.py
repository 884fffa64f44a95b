"""Student checkpoints: one dict of plain types and tensors, loadable with ``weights_only=True``.

Layout (format ``pdckd-student``, version 1)::

    format, format_version, config (StudentConfig as dict), state_dict,
    channels, channel_units, joints, torque_units, seq_len,
    physics  {"L": (J, 3, 3) Cholesky factors, "g": (J, 3) gravity coefficients, "variant": str}
    metrics  {...}  training/validation metrics (plain floats)
    train    {...}  preset, variant, seed, data description

Files are written to a temporary sibling and renamed, so a killed save never leaves a
half-written ``student.pt`` that loads as complete.
"""

from __future__ import annotations

import os
import pickle
import tempfile
import zipfile
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import torch

from .errors import CheckpointError
from .schema import CHANNEL_UNITS, CHANNELS, JOINTS, SEQ_LEN, TORQUE_UNITS
from .student import Student, StudentConfig

FORMAT = "pdckd-student"
FORMAT_VERSION = 1
_REQUIRED = ("format", "format_version", "config", "state_dict", "channels", "joints", "seq_len")


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_student(
    path: str | os.PathLike,
    model: Student,
    *,
    physics: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
    train: dict[str, Any] | None = None,
) -> Path:
    ckpt = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": asdict(model.cfg),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "channels": list(CHANNELS),
        "channel_units": list(CHANNEL_UNITS),
        "joints": list(JOINTS),
        "torque_units": TORQUE_UNITS,
        "seq_len": SEQ_LEN,
        "physics": physics or {},
        "metrics": metrics or {},
        "train": train or {},
    }
    return atomic_torch_save(ckpt, path)


def read_checkpoint(path: str | os.PathLike, *, expect_format: str = FORMAT) -> dict[str, Any]:
    """Load and validate a checkpoint dict safely; every failure is a CheckpointError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: checkpoint is empty (0 bytes)")
    if not zipfile.is_zipfile(path):
        # torch falls back to legacy unpickling for non-zip files; name the real problem instead
        raise CheckpointError(f"{path}: not a torch checkpoint (not a zip archive: truncated or corrupt?)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        # weights_only refuses arbitrary pickled objects: never fall back to a full unpickle.
        raise CheckpointError(f"{path}: refused to load: file holds objects other than tensors and "
                              f"plain containers (unsafe pickle payload?): {str(e).splitlines()[0]}") from e
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError) as e:
        raise CheckpointError(f"{path}: not a readable torch checkpoint (truncated or corrupt?): "
                              f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from e
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"{path}: expected a dict checkpoint, got {type(ckpt).__name__}")
    missing = [k for k in _REQUIRED if k not in ckpt]
    if missing:
        raise CheckpointError(f"{path}: not a pdckd checkpoint: missing keys {missing}")
    if ckpt["format"] != expect_format:
        raise CheckpointError(f"{path}: format {ckpt['format']!r}, expected {expect_format!r}")
    if ckpt["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"{path}: unsupported format_version {ckpt['format_version']!r}; "
                              f"this pdckd reads version {FORMAT_VERSION}")
    return ckpt


def load_student(path: str | os.PathLike) -> tuple[Student, dict[str, Any]]:
    """Rebuild the Student from a checkpoint; returns (model in eval mode, checkpoint dict)."""
    ckpt = read_checkpoint(path)
    known = {f.name for f in fields(StudentConfig)}
    cfg_d = ckpt["config"]
    if not isinstance(cfg_d, dict) or set(cfg_d) - known:
        raise CheckpointError(f"{path}: config has unknown fields {sorted(set(cfg_d) - known) if isinstance(cfg_d, dict) else cfg_d!r}")
    model = Student(StudentConfig(**cfg_d))
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except (RuntimeError, TypeError) as e:
        raise CheckpointError(f"{path}: state_dict does not match the config: {str(e).splitlines()[0]}") from e
    if list(ckpt["channels"]) != list(CHANNELS):
        raise CheckpointError(f"{path}: channel order {ckpt['channels']} differs from this pdckd's {list(CHANNELS)}")
    return model.eval(), ckpt
