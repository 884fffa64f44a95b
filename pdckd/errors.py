"""The root of pdckd's errors, and the core's. Pure Python: imported by every layer, the runtime included.

Every error pdckd raises on purpose derives from :class:`PdckdError`; each layer adds its family
under it (pdckd.runtime.errors, pdckd.export.errors, pdckd.bench.errors, pdckd.report.errors) and
each subclass also derives from the builtin it refines (ValueError, RuntimeError), so generic
handlers keep working. Messages name the file, column, channel or sample and what was expected;
they are worded for a library caller (the argument's name), with the CLI flag where one exists.
"""


class PdckdError(Exception):
    """Base class of every error pdckd raises on purpose."""


class DataError(PdckdError, ValueError):
    """Input data are malformed: wrong shape, dtype, missing column, NaN, bad units, bad time axis."""


class CheckpointError(PdckdError, ValueError):
    """A checkpoint is missing, truncated, corrupt, foreign, of an unknown format version, or unsafe."""


class TrainingError(PdckdError, RuntimeError):
    """Training cannot go on (e.g. a non-finite loss term); the message names the term."""
