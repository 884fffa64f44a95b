"""Cell formatting of ``pdckd-report``'s markdown: numbers, mean ± sd, quoted paper values, paired
differences, claim values, and the table itself.

Every cell goes through here, so the report and the studies in docs/results write a missing value
("—"), a one-seed figure ("(n=1)") and a resolved difference ("*") the same way.
"""

from __future__ import annotations

import numpy as np

from .stats import resolved


def f(v, d: int = 3, sign: bool = False) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "—"
    return f"{v:+.{d}f}" if sign else f"{v:.{d}f}"


def fs(s: dict, d: int = 3) -> str:
    """'mean ± sd' (n seeds), '—' without data."""
    if not s or s.get("n", 0) == 0:
        return "—"
    if s["sd"] is None:
        return f"{s['mean']:.{d}f} (n=1)"
    return f"{s['mean']:.{d}f} ± {s['sd']:.{d}f}"


def fp(v, d: int = 3) -> str:
    """A quoted paper value: (mean, sd) or bare."""
    if v is None:
        return "—"
    if isinstance(v, tuple):
        return f"{v[0]:.{d}f} ± {v[1]:.{d}f}"
    return f"{v:.{d}f}"


def fd(p: dict, d: int = 3) -> str:
    """A paired difference: '+0.012 ± 0.004' (± = 95 % CI half-width), marked * when resolved."""
    if p["n"] == 0:
        return "—"
    if p["ci95"] is None:
        return f"{p['delta']:+.{d}f} (n=1)"
    return f"{p['delta']:+.{d}f} ± {p['ci95']:.{d}f}{'*' if resolved(p) else ''}"


def md_table(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def short(v) -> str:
    """A claim's value in a cell: floats to 4 significant digits, dicts inline."""
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {short(x)}" for k, x in v.items()) + "}"
    return str(v)
