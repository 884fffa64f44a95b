"""The error types of the export stage.

``CheckpointError`` (bad, unsafe or foreign checkpoint) is the torch core's and is re-exported
here, so callers of ``pdckd.export`` catch everything from one module.
"""

from __future__ import annotations

from collections.abc import Iterable

from pdckd.errors import CheckpointError, DataError, PdckdError

__all__ = ["CheckpointError", "DataError", "ExportError", "OutputDirError", "ParityError"]


class ExportError(PdckdError):
    """The export cannot produce valid artifacts (ONNX checker failure, missing data, bad option)."""


class OutputDirError(ExportError):
    """The output directory cannot be used: unwritable, a file, or holding files we must not replace."""


class ParityError(ExportError, ValueError):
    """One or more verification checks failed. ``mismatches`` lists every failed check, not just the first."""

    def __init__(self, mismatches: Iterable[str]):
        self.mismatches = list(mismatches)
        if not self.mismatches:
            raise ValueError("ParityError needs at least one mismatch")
        lines = "\n".join(f"  - {m}" for m in self.mismatches)
        super().__init__(f"{len(self.mismatches)} verification check(s) failed:\n{lines}")
