"""The error types of the report layer, under the package root :class:`pdckd.errors.PdckdError`."""

from __future__ import annotations

from pdckd.errors import PdckdError


class ReportError(PdckdError):
    """The report cannot be planned or written (e.g. its directory holds runs of other data)."""


class ParetoError(ReportError, ValueError):
    """A checkpoint of the sweep is unusable (missing, no stored test metrics, duplicate size)."""


class ExecutorError(ReportError, RuntimeError):
    """A study's executor cannot run it: ``--executor ray`` without ray installed, a cluster that
    cannot be reached, or one whose nodes lack the CPUs/GPUs one run asks for."""
