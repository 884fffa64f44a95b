"""Input checks shared by the estimators: every failure is an InvalidInputError naming the problem
and the expected value. Nothing is dropped, clipped or filled."""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError

_FLOAT = (np.float32, np.float64)


def as_float_array(x, what: str, *, allow_int: bool = False) -> np.ndarray:
    """``x`` as an ndarray of a real float dtype (float32/float64; integers only with ``allow_int``)."""
    try:
        a = np.asarray(x)
    except (ValueError, TypeError) as e:  # ragged nested lists etc.
        raise InvalidInputError(f"{what}: cannot be read as a numeric array ({e}); expected float32 or float64") from e
    ok = a.dtype.type in _FLOAT or (allow_int and np.issubdtype(a.dtype, np.integer) and a.dtype != np.bool_)
    if not ok:
        raise InvalidInputError(f"{what}: dtype {a.dtype} not accepted; expected float32 or float64"
                                + (" (or integer)" if allow_int else ""))
    return a


def check_finite(a: np.ndarray, what: str) -> None:
    if not np.isfinite(a).all():
        bad = ~np.isfinite(a)
        n = int(bad.sum())
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        kind = "NaN" if np.isnan(a[first]) else "inf"
        raise InvalidInputError(f"{what}: {n} non-finite value(s) ({kind} first at index {first}); "
                                "expected finite values in raw units")


def cycles(x, seq_len: int, n_channels: int) -> tuple[np.ndarray, bool]:
    """Validate one cycle (T, C) or a batch (B, T, C); return float32 C-contiguous (B, T, C) and
    whether the input was a single cycle."""
    a = as_float_array(x, "x")
    expected = f"({seq_len}, {n_channels}) for one cycle or (B, {seq_len}, {n_channels}) for a batch"
    if a.ndim not in (2, 3):
        raise InvalidInputError(f"x: {a.ndim}-D array of shape {a.shape}; expected {expected}")
    single = a.ndim == 2
    b = a[None] if single else a
    if b.shape[-1] != n_channels:
        raise InvalidInputError(f"x: {b.shape[-1]} channels (shape {a.shape}); expected {n_channels} channels, "
                                f"shape {expected}")
    if b.shape[1] != seq_len:
        raise InvalidInputError(f"x: {b.shape[1]} time points per cycle (shape {a.shape}); expected {seq_len} "
                                f"(a cycle resampled to {seq_len} points), shape {expected}")
    if b.shape[0] == 0:
        raise InvalidInputError(f"x: empty batch (shape {a.shape}); expected at least one cycle")
    check_finite(b, "x")
    return to_float32(b, "x"), single


_F32_MAX = float(np.finfo(np.float32).max)  # 3.4028235e38


def to_float32(a: np.ndarray, what: str) -> np.ndarray:
    """Finite float32/float64 -> float32 C-contiguous. A float64 value beyond float32's largest
    finite value (|x| > 3.4028235e38) is an InvalidInputError naming its index: checked before the
    cast, since the cast would round values just above the limit down onto it and turn the rest
    into inf."""
    if a.dtype != np.float32:
        over = np.abs(a) > _F32_MAX
        if over.any():
            first = tuple(int(i) for i in np.argwhere(over)[0])
            raise InvalidInputError(f"{what}: value {float(a[first]):.6g} at index {first} exceeds the float32 range "
                                    f"(|x| <= {_F32_MAX:.8g}) the model computes in; expected raw sensor units")
    return np.ascontiguousarray(a, dtype=np.float32)


def body_mass(mass, batch: int) -> np.ndarray:
    """Body mass in kg, a scalar or one per cycle; returns (B,) float64. Plausible range 1-500 kg
    (anything else is a unit or field mix-up, not a person)."""
    a = as_float_array(mass, "body_mass", allow_int=True).astype(np.float64)
    if a.ndim == 0:
        a = np.full(batch, float(a))
    elif a.shape != (batch,):
        raise InvalidInputError(f"body_mass: shape {a.shape}; expected a scalar or ({batch},) (one per cycle)")
    check_finite(a, "body_mass")
    if ((a < 1.0) | (a > 500.0)).any():
        raise InvalidInputError(f"body_mass: {a[(a < 1.0) | (a > 500.0)][0]!r} kg outside 1..500 kg; "
                                "expected the subject's mass in kilograms")
    return a
