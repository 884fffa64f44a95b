"""The error types of the torch core. One base class; each subclass names a kind of problem."""


class PdckdError(Exception):
    """Base class of every error pdckd raises on purpose."""


class DataError(PdckdError, ValueError):
    """Input data are malformed: wrong shape, dtype, missing column, NaN, bad units, bad time axis."""


class CheckpointError(PdckdError, ValueError):
    """A checkpoint is missing, truncated, corrupt, foreign, of an unknown format version, or unsafe."""


class TrainingError(PdckdError, RuntimeError):
    """Training cannot go on (e.g. a non-finite loss term); the message names the term."""
