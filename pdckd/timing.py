"""The one latency timer: interleaved wall-clock timing and its statistics (numpy + stdlib only).

Used by every figure pdckd reports: the bench (pdckd.bench.harness, multi), the export's choice of
the default variant (pdckd.export.latency) and the size fronts (pdckd.report.pareto), so their
numbers are measured and summarised the same way.

Why interleave: on a shared or thermally throttling CPU the speed of the machine drifts during a
benchmark. Timing backend A for 10 s and then backend B for 10 s charges that drift to one of them.
Here every workload is timed in short blocks, round-robin, with the order of the workloads rotated
every round, so a slow patch of the run is spread over all workloads alike and no workload always
follows the same neighbour (cache state left behind by a heavy workload hits each one in turn).

Every call is timed on its own with ``time.perf_counter_ns`` (monotonic, ~tens of ns resolution);
the Python garbage collector is paused while timing so a collection does not land in one sample.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import asdict, dataclass
from typing import Callable, Mapping

import numpy as np

#: percentile definition used for every figure: numpy's "linear" (Hyndman & Fan type 7), the default
#: of numpy and of most spreadsheets, so p50 of an even-sized sample is the mean of the middle two.
PERCENTILE_METHOD = "linear"


@dataclass(frozen=True)
class LatencyStats:
    """Summary of one workload's per-call times, in microseconds."""

    n: int
    min_us: float
    p10_us: float
    p50_us: float
    p90_us: float
    p99_us: float
    max_us: float
    mean_us: float
    std_us: float

    def to_dict(self) -> dict:
        return asdict(self)


def summarize(samples_ns) -> LatencyStats:
    """Statistics of per-call times given in nanoseconds (any 1-D sequence of finite numbers >= 0)."""
    a = np.asarray(samples_ns, dtype=np.float64).reshape(-1)
    if a.size == 0:
        raise ValueError("summarize: no samples")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError("summarize: samples must be finite and >= 0 nanoseconds")
    us = a / 1e3
    p10, p50, p90, p99 = np.percentile(us, [10, 50, 90, 99], method=PERCENTILE_METHOD)
    return LatencyStats(n=int(us.size), min_us=float(us.min()), p10_us=float(p10), p50_us=float(p50), p90_us=float(p90),
                        p99_us=float(p99), max_us=float(us.max()), mean_us=float(us.mean()),
                        std_us=float(us.std(ddof=1)) if us.size > 1 else 0.0)


#: the clock of every latency figure (monotonic, ns); one-off timings outside run_interleaved use it too
now_ns = time.perf_counter_ns


def time_once_ns(fn: Callable[[], object]) -> int:
    t0 = now_ns()
    fn()
    return now_ns() - t0


def run_interleaved(workloads: Mapping[str, Callable[[], object]], runs: Mapping[str, int] | int, *,
                    rounds: int = 20, warmup: int = 20,
                    progress: Callable[[int, int], None] | None = None) -> dict[str, np.ndarray]:
    """Time every workload ``runs[name]`` times, interleaved in ``rounds`` round-robin blocks.

    Each round gives each workload a block of ``ceil(runs/rounds)`` consecutive calls (the last
    round takes what is left), so a workload with fewer runs (a slow teacher) is still sampled over
    the whole duration of the benchmark, not bunched at one end. Before timing, each workload is
    called ``warmup`` times, also interleaved. Returns name -> int64 array of per-call nanoseconds,
    of length exactly ``runs[name]``.
    """
    names = list(workloads)
    if not names:
        return {}
    want = {n: int(runs[n] if isinstance(runs, Mapping) else runs) for n in names}
    for n, r in want.items():
        if r < 1:
            raise ValueError(f"run_interleaved: workload {n!r} needs >= 1 timed run, got {r}")
    if rounds < 1:
        raise ValueError(f"run_interleaved: rounds must be >= 1, got {rounds}")
    block = {n: math.ceil(want[n] / rounds) for n in names}
    out: dict[str, list[int]] = {n: [] for n in names}
    clock = now_ns
    was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        for _ in range(max(0, warmup)):
            for n in names:
                workloads[n]()
        for r in range(rounds):
            k = r % len(names)
            order = names[k:] + names[:k]  # rotate: each workload leads, and follows each other, in turn
            for n in order:
                fn, buf = workloads[n], out[n]
                todo = min(block[n], want[n] - len(buf))
                for _ in range(todo):
                    t0 = clock()
                    fn()
                    buf.append(clock() - t0)
            if progress is not None:
                progress(r + 1, rounds)
    finally:
        if was_enabled:
            gc.enable()
    return {n: np.asarray(v, dtype=np.int64) for n, v in out.items()}


def timer_resolution_ns() -> float:
    return time.get_clock_info("perf_counter").resolution * 1e9
