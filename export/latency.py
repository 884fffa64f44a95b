"""Interleaved batch-1 latency of the exported variants, so the default deployable is chosen on measurement.

Timed with pdckd.timing (the bench's timer) in one-call blocks, the order of the variants rotated
every round, so drift (other processes, frequency changes) hits all variants alike. Sessions are
built as the runtime builds them (pdckd.runtime.session), with the intra-op threads given (the
export passes ``ExportConfig.threads``: 1, the runtime's default): the default variant is chosen
under the settings it will run with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdckd import timing
from pdckd.io import atomic_savefig

from .parity import session


def measure(models: dict[str, tuple[Path, dict[str, np.ndarray]]], *, runs: int = 300, warmup: int = 30,
            threads: int = 1) -> tuple[dict[str, dict], dict[str, np.ndarray]]:
    """models: name -> (onnx path, feed).

    Returns (stats, samples): name -> {p50_ms, p90_ms, p99_ms, mean_ms, min_ms, runs, warmup, threads,
    batch} and name -> every timed run in ms.
    """
    if runs < 1:
        raise ValueError(f"latency runs must be >= 1, got {runs}")
    sessions = {k: (session(p, threads), feed) for k, (p, feed) in models.items()}
    calls = {k: (lambda s=s, f=f: s.run(None, f)) for k, (s, f) in sessions.items()}
    ns = timing.run_interleaved(calls, runs, rounds=runs, warmup=warmup)  # blocks of one call
    out, samples = {}, {}
    for k, t in ns.items():
        st = timing.summarize(t)
        samples[k] = t / 1e6
        out[k] = {"p50_ms": st.p50_us / 1e3, "p90_ms": st.p90_us / 1e3, "p99_ms": st.p99_us / 1e3,
                  "mean_ms": st.mean_us / 1e3, "min_ms": st.min_us / 1e3,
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
