"""Atomic file writes: the one way pdckd writes a file. Importing it imports the standard library only.

Contract: a file written through this module is either the complete new content or absent/the
previous content — never a truncated mix, even when the process is killed mid-write or the disk
fills. Each writer creates a temporary file *in the destination's folder* (a rename is atomic only
within one file system), writes, flushes and fsyncs it (so the rename cannot reach the disk before
the bytes after a power loss), then ``os.replace``-s it over the destination. On any exception the
temporary file is removed and the exception propagates. Parent folders are created. The file gets
the mode a plain ``open(path, "w")`` would give it (an existing destination's mode, else 0666 less
the umask), not ``mkstemp``'s private 0600: an exported ``manifest.json`` must stay readable by the
gateway's service account.

Writers for numpy archives, torch checkpoints and matplotlib figures take the object and call its own
save method on the open temporary file; numpy and torch are imported inside those functions only, so
the torch-free runtime can use this module.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import IO, Any, Callable

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_copy",
           "atomic_savez", "atomic_torch_save", "atomic_savefig", "sha256_file", "PartialFile"]


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> Path:
    """Call ``write(f)`` with a binary file open on a temporary file beside ``path``, then rename it there.

    Args:
        path: the destination; its parent folders are created.
        write: writes the whole content to the binary file object it is given.

    Returns:
        ``path`` as a Path.

    Raises:
        OSError: the folder is not writable or the disk is full (no temporary file is left behind);
            whatever ``write`` raises, likewise.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:  # owns fd from here: closed on every path
            os.fchmod(f.fileno(), _mode_for(path))
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class PartialFile:
    """A file written over a long time (a service's log): ``<path>.partial`` until ``commit``.

    For content too long-lived to build in memory first, the name carries the contract instead: the
    file under ``path`` appears only complete (flushed, fsynced, renamed); a process that dies
    leaves ``<path>.partial``, which no reader takes for the finished file.

    Args:
        path: the destination; its parent folder must exist. ``newline=""`` for csv writers.
    """

    def __init__(self, path: str | os.PathLike, *, newline: str | None = None):
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.file = open(self.partial, "w", encoding="utf-8", newline=newline)  # noqa: SIM115  closed by commit

    def commit(self) -> Path:
        """Flush, fsync, close and rename to ``path``."""
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()
        os.replace(self.partial, self.path)
        return self.path

    def abandon(self) -> None:
        """Close, leaving ``<path>.partial`` (what a crash leaves: the content is not complete)."""
        self.file.close()


def _mode_for(path: Path) -> int:
    """The permission bits ``path`` keeps (it exists) or would get from ``open`` (umask applied)."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~_umask()


def _umask() -> int:
    # os.umask can only be read by setting it; done once per process, at first use
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)
        os.umask(_UMASK)
    return _UMASK


_UMASK: int | None = None


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` as UTF-8 to ``path`` atomically; newlines are written as given (no translation)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any, *, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON (UTF-8, ``indent``, a final newline) to ``path`` atomically.

    Arrays and scalars of numpy and torch are written as lists and numbers (their ``tolist()``),
    so results need no conversion pass; NaN and inf are written as JSON's NaN/Infinity extension.

    Raises:
        TypeError: ``obj`` holds something else json cannot write (nothing is written).
    """
    text = json.dumps(obj, indent=indent, default=_plain) + "\n"  # serialise first: a bad obj writes nothing
    return atomic_write_text(path, text)


def _plain(o: Any) -> Any:
    """numpy/torch arrays and scalars -> Python lists/numbers, duck-typed (no numpy or torch import)."""
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def atomic_copy(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Copy the bytes of ``src`` to ``dst`` atomically (not its timestamps or mode)."""
    src = Path(src)
    return atomic_write(dst, lambda f: _copy_into(src, f))


def _copy_into(src: Path, f: IO[bytes]) -> None:
    with open(src, "rb") as s:
        shutil.copyfileobj(s, f)


def atomic_savez(path: str | os.PathLike, **arrays: Any) -> Path:
    """``numpy.savez`` to ``path`` atomically (uncompressed, so loading memory-maps nothing extra)."""
    import numpy as np  # here, not at the top: the module stays stdlib-only at import time

    return atomic_write(path, lambda f: np.savez(f, **arrays))


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save(obj)`` to ``path`` atomically (a checkpoint is never seen half-written)."""
    import torch

    return atomic_write(path, lambda f: torch.save(obj, f))


def atomic_savefig(fig: Any, path: str | os.PathLike, *, format: str = "png", **savefig_kw: Any) -> Path:
    """``fig.savefig`` (a matplotlib Figure) to ``path`` atomically, as ``format`` (PNG unless told:
    the file's name does not choose it, so ``--png out.plot`` still writes a PNG)."""
    return atomic_write(path, lambda f: fig.savefig(f, format=format, **savefig_kw))


def sha256_file(path: str | os.PathLike, *, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file, read in ``chunk``-byte blocks: the one file hash of pdckd (model
    manifests, the data cache's manifests, Ray's returned files, the bench's checkpoint check)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()
