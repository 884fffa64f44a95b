"""Seed statistics of ``pdckd-report``: means and sds over seeds, t intervals, paired differences and
the verdict rules of the paper's claims.

Every comparison of two configurations is paired by seed (same seed ⇒ same teacher, same initial
draw of the shared parts): d_s = metric(A, s) − metric(B, s). We report the mean of d, its sd, and
the 95 % confidence half-width t(0.975, n−1)·sd/√n. A claim of a difference is "supported" only
when that interval excludes 0 in the claimed direction, "contradicted" when it excludes 0 the other
way, and otherwise "not supported (within seed noise)". With one seed nothing is testable and the
verdict says so. Inputs are plain numbers keyed by seed, so the rules hold for any study.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np


def stat(values: Iterable[float]) -> dict:
    """mean, sd (ddof=1; None for n < 2), n of the finite values."""
    a = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=np.float64)
    n = int(a.size)
    return {"mean": float(a.mean()) if n else None, "sd": float(a.std(ddof=1)) if n > 1 else None, "n": n}


def cv_pct(values: Iterable[float]) -> float | None:
    s = stat(values)
    if s["n"] < 2 or not s["mean"]:
        return None
    return 100.0 * s["sd"] / abs(s["mean"])


def t_ci95(sd: float | None, n: int) -> float | None:
    """95 % CI half-width of a mean of n values with sample sd: t(0.975, n−1)·sd/√n (None for n < 2)."""
    from scipy import stats as sps

    if n < 2 or sd is None:
        return None
    return float(sps.t.ppf(0.975, n - 1) * sd / math.sqrt(n))


def mean_ci(values: Iterable[float]) -> dict:
    """:func:`stat` plus ``ci95``, the half-width of the 95 % CI of the mean."""
    s = stat(values)
    return {**s, "ci95": t_ci95(s["sd"], s["n"])}


def paired(a: dict[int, float], b: dict[int, float]) -> dict:
    """Mean paired difference a − b over the seeds both have, with its 95 % CI half-width."""
    seeds = sorted(s for s in a if s in b and np.isfinite(a[s]) and np.isfinite(b[s]))
    d = np.asarray([a[s] - b[s] for s in seeds], dtype=np.float64)
    n = int(d.size)
    out = {"n": n, "seeds": seeds, "delta": float(d.mean()) if n else None,
           "sd": float(d.std(ddof=1)) if n > 1 else None, "ci95": None,
           "a_mean": float(np.mean([a[s] for s in seeds])) if n else None,
           "b_mean": float(np.mean([b[s] for s in seeds])) if n else None}
    out["ci95"] = t_ci95(out["sd"], n)
    return out


def resolved(p: dict) -> bool:
    return p["n"] > 1 and p["ci95"] is not None and abs(p["delta"]) > p["ci95"]


#: a difference below this fraction of the compared values is negligible whatever its CI (two
#: deterministic runs can differ by 1e-7 with a CI of 1e-8: "resolved", but no effect)
NEGLIGIBLE_REL = 1e-3


def negligible(p: dict) -> bool:
    scale = max(abs(p["a_mean"] or 0.0), abs(p["b_mean"] or 0.0))
    return abs(p["delta"]) < NEGLIGIBLE_REL * scale


def _untestable(p: dict) -> str | None:
    if p["n"] == 0:
        return "no data (runs missing or failed)"
    if p["n"] == 1:
        return "not testable (1 seed: no seed spread)"
    return None


def verdict_better(p: dict, sign: int) -> str:
    """Claim: sign·(A − B) > 0 — supported when the 95 % CI excludes 0 on that side."""
    if (u := _untestable(p)) is not None:
        return u
    if negligible(p):
        return f"not supported (negligible: |Δ| < {100 * NEGLIGIBLE_REL:g} % of the values)"
    if not resolved(p):
        return "not supported (within seed noise)"
    return "supported" if sign * p["delta"] > 0 else "contradicted"


def verdict_not_worse(p: dict, sign: int, margin: float) -> str:
    """Claim: A is not worse than B by more than ``margin`` (sign: the better direction of A − B).
    Supported when the whole CI lies above −margin; contradicted by a resolved loss beyond it."""
    if (u := _untestable(p)) is not None:
        return u
    d, ci = sign * p["delta"], p["ci95"]
    if d - ci >= -margin:
        return "supported"
    if d + ci < -margin:
        return f"contradicted (resolved loss beyond {margin:g})"
    return f"not supported (CI reaches a loss beyond {margin:g})"


def verdict_no_gain(p: dict, sign: int, margin: float) -> str:
    """Claim: A gives no gain over B beyond ``margin``: supported when the whole CI lies below +margin."""
    if (u := _untestable(p)) is not None:
        return u
    d, ci = sign * p["delta"], p["ci95"]
    if d + ci <= margin:
        return "supported"
    if d - ci > margin:
        return f"contradicted (resolved gain beyond {margin:g})"
    return f"not supported (CI reaches a gain beyond {margin:g})"


def verdict_marginal(p: dict, tol: float) -> str:
    """Claim: |A − B| is marginal: supported when the whole CI lies within ±tol."""
    if (u := _untestable(p)) is not None:
        return u
    lo, hi = p["delta"] - p["ci95"], p["delta"] + p["ci95"]
    if -tol <= lo and hi <= tol:
        return "supported"
    if lo > tol or hi < -tol:
        return f"contradicted (resolved effect beyond ±{tol:g})"
    return f"not supported (CI wider than ±{tol:g})"
