"""Build artifacts in a staging directory beside ``--out`` and move them into place only when verified.

Safe behaviour for the output directory (documented in the CLI help):

- ``--out`` missing or empty: the staging directory is renamed onto it (one atomic rename).
- ``--out`` holding a previous export (any of ``ARTIFACT_NAMES``): refused (OutputDirError) unless
  ``force``; with ``force`` the previous export is replaced.
- ``--out`` holding other files too (a checkpoint, notes: e.g. ``models/`` with ``student.pt``):
  those are never touched, ``force`` or not. The artifacts are moved in file by file: the old
  ``manifest.json`` is removed first, the model files renamed over the old ones, stale artifacts
  of a previous export removed, and the new manifest renamed in last — an interrupted move leaves a
  directory without a manifest, never one whose manifest describes other files.
- ``--out`` holding only a previous export, with ``force``: the old directory is renamed aside, the
  new one renamed into place (restored if that fails), the old one deleted.
- ``--out`` a file, or its parent not writable: refused before any work is done.
- Any failure while building (export, checks, parity): the staging directory is deleted, so no
  artifact is left behind as if valid; a directory with ``manifest.json`` is always a verified one.

The staging directory lives in ``--out``'s parent so every rename stays on one file system.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .errors import OutputDirError
from pdckd.runtime.faults import DETECTOR_FILE

from .manifest import MANIFEST_NAME

ARTIFACT_NAMES = frozenset({"student.onnx", "student_int8.onnx", "student_step.onnx", "student_steps.onnx", MANIFEST_NAME,
                            "latency.png", DETECTOR_FILE})


def _entries(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir()) if out.is_dir() else []


def check_out_dir(out: Path, *, force: bool) -> None:
    """Refuse unusable output directories before any work is done."""
    if out.exists() and not out.is_dir():
        raise OutputDirError(f"output directory {out}: exists and is not a directory")
    parent = out.parent
    if not parent.is_dir():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputDirError(f"output directory {out}: cannot create parent directory {parent}: {e.strerror or e}") from e
    if not os.access(parent, os.W_OK | os.X_OK) or (out.is_dir() and not os.access(out, os.W_OK | os.X_OK)):
        raise OutputDirError(f"output directory {out}: directory (or its parent {parent}) is not writable")
    old = [e for e in _entries(out) if e in ARTIFACT_NAMES]
    if old and not force:
        raise OutputDirError(f"output directory {out}: already holds a previous export ({', '.join(old)}); "
                             f"replace it with force=True (pdckd-export --force) or choose another directory")


class Staging:
    """``with Staging(out, force) as stage: ...write into stage.path...; stage.commit()``; removed on any exception."""

    def __init__(self, out: Path, *, force: bool):
        self.out, self.force = Path(out), force
        self.path: Path | None = None
        self.committed = False

    def __enter__(self) -> "Staging":
        check_out_dir(self.out, force=self.force)
        try:
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.staging-", dir=self.out.parent))
            umask = os.umask(0)
            os.umask(umask)
            self.path.chmod(0o777 & ~umask)  # mkdtemp makes 0700; the final directory gets the usual mode
        except OSError as e:
            raise OutputDirError(f"output directory {self.out}: cannot create a staging directory in {self.out.parent}: {e}") from e
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.path is not None and self.path.exists() and not self.committed:
            shutil.rmtree(self.path, ignore_errors=True)

    def commit(self) -> Path:
        """Move the staged artifacts to ``out`` (replacing a previous export only under ``force``)."""
        assert self.path is not None
        check_out_dir(self.out, force=self.force)  # re-check: the directory may have changed meanwhile
        entries = _entries(self.out)
        try:
            if any(e not in ARTIFACT_NAMES for e in entries):
                self._merge()
            else:
                self._swap(bool(entries))
        except OSError as e:
            raise OutputDirError(f"output directory {self.out}: cannot move the verified artifacts into place: {e}") from e
        self.committed = True
        return self.out

    def _swap(self, has_old: bool) -> None:
        old = None
        if has_old:
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            os.replace(self.out, old / "d")  # rename aside (same file system, no copying)
        elif self.out.is_dir():
            self.out.rmdir()
        try:
            os.replace(self.path, self.out)
        except OSError:
            if old is not None:
                os.replace(old / "d", self.out)  # put the previous export back
                shutil.rmtree(old, ignore_errors=True)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def _merge(self) -> None:
        new = sorted(p.name for p in self.path.iterdir())
        (self.out / MANIFEST_NAME).unlink(missing_ok=True)  # first: the directory stops claiming to be verified
        for name in new:
            if name != MANIFEST_NAME:
                os.replace(self.path / name, self.out / name)
        for name in ARTIFACT_NAMES - set(new):  # stale files of a previous export (e.g. an int8 no longer made)
            (self.out / name).unlink(missing_ok=True)
        if MANIFEST_NAME in new:
            os.replace(self.path / MANIFEST_NAME, self.out / MANIFEST_NAME)  # last
        shutil.rmtree(self.path, ignore_errors=True)
