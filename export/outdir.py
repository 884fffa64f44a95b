"""Build artifacts in a staging directory beside ``--out`` and move them into place only when verified.

Safe behaviour for the output directory (documented in the CLI help):

- ``--out`` missing or empty: the staging directory is renamed onto it.
- ``--out`` holding files: refused (OutputDirError) unless ``force``. With ``force`` it is replaced
  only if everything in it is a pdckd export artifact (the names in ``ARTIFACT_NAMES``): then the
  old directory is renamed aside, the new one renamed into place, and the old one deleted; if the
  second rename fails the old directory is put back. A directory holding anything else (a
  checkpoint, user files) is never deleted, ``force`` or not.
- ``--out`` a file, or its parent not writable: refused before any work is done.
- Any failure while building (export, checks, parity): the staging directory is deleted, so no
  artifact is left behind as if valid; a directory with ``manifest.json`` is always a verified one.

The staging directory lives in ``--out``'s parent so the final rename stays on one file system.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .errors import OutputDirError

ARTIFACT_NAMES = frozenset({"student.onnx", "student_int8.onnx", "student_step.onnx", "manifest.json", "latency.png"})


def check_out_dir(out: Path, *, force: bool) -> None:
    """Refuse unusable output directories before any work is done."""
    if out.exists() and not out.is_dir():
        raise OutputDirError(f"--out {out}: exists and is not a directory")
    parent = out.parent
    if not parent.is_dir():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputDirError(f"--out {out}: cannot create parent directory {parent}: {e.strerror or e}") from e
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputDirError(f"--out {out}: parent directory {parent} is not writable")
    if out.is_dir():
        entries = sorted(p.name for p in out.iterdir())
        if entries and not force:
            raise OutputDirError(f"--out {out}: already holds {', '.join(entries[:6])}{' ...' if len(entries) > 6 else ''}; "
                                 f"pass --force to replace a previous export, or choose another --out")
        foreign = [e for e in entries if e not in ARTIFACT_NAMES]
        if foreign:
            raise OutputDirError(f"--out {out}: holds files that are not pdckd export artifacts ({', '.join(foreign[:6])}); "
                                 f"refusing to replace it even with --force")


class Staging:
    """``with Staging(out, force) as tmp: ...write into tmp...; stage.commit()``; removed on any exception."""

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
            raise OutputDirError(f"--out {self.out}: cannot create a staging directory in {self.out.parent}: {e}") from e
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.path is not None and self.path.exists() and not self.committed:
            shutil.rmtree(self.path, ignore_errors=True)

    def commit(self) -> Path:
        """Move the staged directory to ``out`` (replacing a previous export only under ``force``)."""
        assert self.path is not None
        check_out_dir(self.out, force=self.force)  # re-check: the directory may have changed meanwhile
        old = None
        if self.out.is_dir():
            if any(self.out.iterdir()):
                old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
                os.replace(self.out, old / "d")  # rename aside (same file system, no copying)
            else:
                self.out.rmdir()
        try:
            os.replace(self.path, self.out)
        except OSError as e:
            if old is not None:
                os.replace(old / "d", self.out)  # put the previous export back
                shutil.rmtree(old, ignore_errors=True)
            raise OutputDirError(f"--out {self.out}: cannot move the verified artifacts into place: {e}") from e
        self.committed = True
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.out
