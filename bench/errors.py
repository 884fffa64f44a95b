"""The error types of the bench: one base, :class:`BenchError`, under the package root
:class:`pdckd.errors.PdckdError`, so ``except PdckdError`` catches every deliberate failure of pdckd."""

from __future__ import annotations

from pdckd.errors import PdckdError


class BenchError(PdckdError):
    """Base class of every error pdckd.bench raises on purpose."""


class BenchInputError(BenchError, ValueError):
    """A path given to the bench cannot be used (names the path and why)."""


class SchemaError(BenchError, ValueError):
    """A bench document does not follow the schema; the message names the JSON path."""


class GateError(BenchError, ValueError):
    """The baseline cannot be used: missing, corrupt, another schema, or made for another model."""
