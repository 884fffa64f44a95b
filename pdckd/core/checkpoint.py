"""Teacher and student checkpoints: the one owner of both formats. Each is one dict of plain types
and tensors, loadable with ``weights_only=True`` (never a full unpickle).

Student (format ``pdckd-student``, version 1)::

    format, format_version, config (StudentConfig as dict), state_dict,
    channels, channel_units, joints, torque_units, seq_len,
    physics  {"L": (J, 3, 3) Cholesky factors, "g": (J, 3) gravity coefficients, "variant": str}
    metrics  {...}  training/validation metrics (plain floats)
    train    {...}  preset, variant, seed, data description

Teacher (format ``pdckd-teacher``, version 1)::

    format, format_version, config (TeacherConfig as dict), state_dict, channels, joints, seq_len,
    teacher_key (TrainConfig.teacher_key: what it was trained under), data (the data fingerprint),
    history (per-epoch records), train_seconds

Files are written to a temporary sibling and renamed, so a killed save never leaves a
half-written ``student.pt`` that loads as complete.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import zipfile
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import torch

from pdckd.errors import CheckpointError
from pdckd.io import atomic_torch_save
from pdckd.schema import CHANNEL_UNITS, CHANNELS, JOINTS, SEQ_LEN, TORQUE_UNITS

from .student import Student, StudentConfig
from .teacher import Teacher, TeacherConfig

FORMAT = "pdckd-student"
TEACHER_FORMAT = "pdckd-teacher"
FORMAT_VERSION = 1  # both formats are at version 1
_REQUIRED = ("format", "format_version", "config", "state_dict", "channels", "joints", "seq_len")


def save_student(
    path: str | os.PathLike,
    model: Student,
    *,
    physics: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
    train: dict[str, Any] | None = None,
    channels: tuple[str, ...] = CHANNELS,
) -> Path:
    """Write a student checkpoint atomically; ``channels``: its input's sensor set (pdckd.sensors)."""
    ckpt = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": asdict(model.cfg),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "channels": list(channels),
        "channel_units": [CHANNEL_UNITS[CHANNELS.index(c)] for c in channels],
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
    return read_checkpoint_hashed(path, expect_format=expect_format)[0]


def read_checkpoint_hashed(path: str | os.PathLike, *, expect_format: str = FORMAT) -> tuple[dict[str, Any], str]:
    """(checkpoint dict, hex sha256 of the bytes it was loaded from): the file is read once and those
    very bytes are hashed and unpickled (``weights_only=True``), so a recorded hash always names what
    was loaded, even if the file is replaced meanwhile. Validation as :func:`read_checkpoint`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        raw = path.read_bytes()
    except OSError as e:  # unreadable (permissions, a directory, I/O error): bad input, named
        raise CheckpointError(f"{path}: cannot read the checkpoint: {e.strerror or e}") from e
    if not raw:
        raise CheckpointError(f"{path}: checkpoint is empty (0 bytes)")
    if not zipfile.is_zipfile(io.BytesIO(raw)):
        # torch falls back to legacy unpickling for non-zip files; name the real problem instead
        raise CheckpointError(f"{path}: not a torch checkpoint (not a zip archive: truncated or corrupt?)")
    try:
        ckpt = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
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
    return ckpt, hashlib.sha256(raw).hexdigest()


def load_student(path: str | os.PathLike) -> tuple[Student, dict[str, Any]]:
    """Rebuild the Student from a checkpoint; returns (model in eval mode, checkpoint dict)."""
    ckpt = read_checkpoint(path)
    return student_from_checkpoint(ckpt, path), ckpt


def student_from_checkpoint(ckpt: dict[str, Any], path: str | os.PathLike = "<checkpoint>") -> Student:
    """The Student (eval mode) of a checkpoint dict already read by :func:`read_checkpoint`, so a
    caller that needs both the metadata and the model reads the file once. ``path`` names it in errors."""
    return _build(Student, StudentConfig, ckpt, path)


def save_teacher(path: str | os.PathLike, teacher: Teacher, *, teacher_key: str, data: str,
                 history: list[dict] | None = None, train_seconds: float = 0.0,
                 channels: tuple[str, ...] = CHANNELS) -> Path:
    """Write a teacher checkpoint (format above) atomically.

    Args:
        teacher_key: ``TrainConfig.teacher_key()`` of the run that trained it; reuse requires equality.
        data: the data fingerprint (pdckd.data.fingerprint) it was trained on; reuse requires equality.
    """
    return atomic_torch_save({
        "format": TEACHER_FORMAT, "format_version": FORMAT_VERSION, "config": asdict(teacher.cfg),
        "state_dict": {k: v.detach().cpu().clone() for k, v in teacher.state_dict().items()},
        "channels": list(channels), "joints": list(JOINTS), "seq_len": SEQ_LEN,
        "teacher_key": teacher_key, "data": data, "history": history or [], "train_seconds": float(train_seconds),
    }, path)


def load_teacher(path: str | os.PathLike) -> tuple[Teacher, dict[str, Any]]:
    """Rebuild the Teacher from one read of a checkpoint; returns (model in eval mode, checkpoint dict).

    Raises:
        CheckpointError: missing, corrupt, unsafe, not a teacher, unknown config fields, or weights
            that do not fit the config; the message names the file.
    """
    ckpt = read_checkpoint(path, expect_format=TEACHER_FORMAT)
    return teacher_from_checkpoint(ckpt, path), ckpt


def teacher_from_checkpoint(ckpt: dict[str, Any], path: str | os.PathLike = "<checkpoint>") -> Teacher:
    """The Teacher (eval mode) of a checkpoint dict already read by :func:`read_checkpoint`; lets a
    caller check the dict's ``teacher_key``/``data`` before building a 2 M-parameter model."""
    return _build(Teacher, TeacherConfig, ckpt, path)


def _build(cls, cfg_cls, ckpt: dict[str, Any], path) -> Any:
    known = {f.name for f in fields(cfg_cls)}
    cfg_d = ckpt["config"]
    if not isinstance(cfg_d, dict) or set(cfg_d) - known:
        raise CheckpointError(f"{path}: config has unknown fields {sorted(set(cfg_d) - known) if isinstance(cfg_d, dict) else cfg_d!r}")
    model = cls(cfg_cls(**cfg_d))
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except (RuntimeError, TypeError) as e:
        raise CheckpointError(f"{path}: state_dict does not match the config: {str(e).splitlines()[0]}") from e
    chans = list(ckpt["channels"])
    if chans != list(CHANNELS):  # a sensor subset: whole IMUs in pdckd's order, as many as the model reads
        from pdckd.errors import DataError
        from pdckd.sensors import segments_of

        try:
            segments_of(chans)
        except DataError:
            raise CheckpointError(f"{path}: channel order {chans} differs from this pdckd's {list(CHANNELS)} "
                                  "and is not a sensor subset of it") from None
        if len(chans) != model.cfg.n_channels:
            raise CheckpointError(f"{path}: {len(chans)} channels listed but the model reads {model.cfg.n_channels}")
    return model.eval()
