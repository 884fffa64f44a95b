"""Interleaved batch-1 latency of the exported variants, so the default deployable is chosen on measurement.

Each round runs every variant once, in an order rotated per round, so drift (other processes,
frequency changes) hits all variants alike. Sessions use the intra-op threads they are given (the
export passes ``ExportConfig.threads``: 1, the runtime's default, pdckd.runtime.session) and one
inter-op thread.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pdckd.io import atomic_savefig

from .parity import session


def measure(models: dict[str, tuple[Path, dict[str, np.ndarray]]], *, runs: int = 300, warmup: int = 30,
            threads: int = 2) -> tuple[dict[str, dict], dict[str, np.ndarray]]:
    """models: name -> (onnx path, feed).

    Returns (stats, samples): name -> {p50_ms, p90_ms, p99_ms, mean_ms, min_ms, runs, warmup, threads,
    batch} and name -> every timed run in ms.
    """
    if runs < 1:
        raise ValueError(f"latency runs must be >= 1, got {runs}")
    sessions = {k: (session(p, threads), feed) for k, (p, feed) in models.items()}
    for sess, feed in sessions.values():
        for _ in range(warmup):
            sess.run(None, feed)
    names = list(sessions)
    times = {k: np.empty(runs) for k in names}
    for i in range(runs):
        for k in names[i % len(names):] + names[:i % len(names)]:
            sess, feed = sessions[k]
            t0 = time.perf_counter()
            sess.run(None, feed)
            times[k][i] = time.perf_counter() - t0
    out, samples = {}, {}
    for k, t in times.items():
        ms = samples[k] = t * 1e3
        out[k] = {"p50_ms": float(np.percentile(ms, 50)), "p90_ms": float(np.percentile(ms, 90)),
                  "p99_ms": float(np.percentile(ms, 99)), "mean_ms": float(ms.mean()), "min_ms": float(ms.min()),
                  "runs": runs, "warmup": warmup, "threads": threads, "batch": 1}
    return out, samples


def plot(samples: dict[str, np.ndarray], path: Path, title: str, labels: dict[str, str] | None = None) -> Path:
    """Latency distribution per variant (PNG, matplotlib Agg); whiskers at p1/p99."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    names = list(samples)
    ax.boxplot([samples[k] for k in names], whis=(1, 99), showfliers=False)
    ax.set_xticks(range(1, len(names) + 1), [(labels or {}).get(k, k) for k in names])
    ax.set_yscale("log")
    ax.set_ylabel("ms per call (batch 1)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)
    return path
