"""The error types of the runtime. One base class; each subclass names a kind of problem.

Every error the runtime raises on purpose is a :class:`PdckdRuntimeError`, so an embedding app can
catch the whole family with one ``except``. Messages name what was wrong *and* what was expected.
``InvalidInputError`` also derives from ``ValueError`` and ``ModelLoadError`` from ``RuntimeError``,
so generic handlers keep working.
"""

from __future__ import annotations

from pdckd.errors import PdckdError


class PdckdRuntimeError(PdckdError):
    """Base class of every error pdckd.runtime raises on purpose (under the package root, so one
    ``except pdckd.errors.PdckdError`` catches the runtime's errors and the rest of pdckd's)."""


class ModelLoadError(PdckdRuntimeError, RuntimeError):
    """A model directory or file cannot be used: missing, corrupt, sha256 mismatch, unknown manifest
    format or version, or a graph whose inputs/outputs disagree with its manifest."""


class InvalidInputError(PdckdRuntimeError, ValueError):
    """Input given to the runtime is malformed: wrong shape, dtype, channel count, NaN/inf, bad
    body mass, timestamps and samples that disagree. The message names the problem and the
    expected value."""


class ModelOutputError(PdckdRuntimeError, RuntimeError):
    """The model produced non-finite torque for finite input. Never returned: always raised."""


class MissingExtraError(PdckdRuntimeError, ImportError):
    """An optional feature needs a dependency the base install (numpy + onnxruntime) lacks; the
    message names the extra to install, e.g. ``pip install 'pdckd[train]'``."""


class PacketError(PdckdRuntimeError, ValueError):
    """A datagram the gateway cannot use (pdckd.runtime.packet): ``reason`` is the counter it is
    refused under ("truncated", "malformed", "wrong_channels"), ``wearer`` the id when the header
    was readable. The message names the field that was wrong and what was expected."""

    def __init__(self, message: str, *, reason: str = "malformed", wearer: int | None = None):
        super().__init__(message)
        self.reason, self.wearer = reason, wearer


class GatewayConfigError(PdckdRuntimeError, ValueError):
    """The gateway service was started with an unusable option (listen address, wearer list,
    calibration file); the message names the option and the expected form."""
