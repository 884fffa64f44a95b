"""Soak benchmark of the streaming runtime: one simulated hour at 200 Hz with injected faults.

    python -m pdckd.bench.soak [--model DIR] [--hours 1.0] [--chunk 10] [--per-sample] [--json PATH]
    python -m pdckd.bench.soak --segmentation [--size quick|default]   # clean streams, per activity

The stream is pdckd's synthetic gait (``pdckd.data.cache.load_default``), trials laid end to end
(walk, stop, stand, walk again ...) and looped to the requested length, with faults injected at
seeded random times: timestamp gaps, sensor dropouts (NaN bursts on one IMU), saturation bursts,
non-monotonic timestamps and single lost samples (bridged, below the gap limit). It is pushed in
packets of 1..2x``--chunk`` samples, as a radio delivers them.

Measured: time spent in ``push`` (the real-time factor is simulated seconds / push seconds),
push latency percentiles, resident memory (psutil RSS) sampled every simulated minute after a
one-minute warm-up, cycles and events, and heel-strike recall/precision against the ground truth
away from faults. Pass/fail: >= 100x real time and RSS growth < 10 MB. Not a unit test: it runs
for tens of seconds and prints (and optionally writes) JSON.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import math
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pdckd.io import atomic_write_text
from pdckd.paths import SHIPPED_MODELS
from pdckd.runtime import StreamConfig, StreamingEstimator, TorqueEstimator
from pdckd.runtime.manifest import MANIFEST_NAME
from pdckd.runtime.segmentation import match_heel_strikes

log = logging.getLogger(__name__)

MIN_REALTIME_FACTOR = 100.0
MAX_RSS_GROWTH_MB = 10.0


@dataclass(frozen=True)
class FaultRates:
    """Mean number per simulated minute (Poisson)."""

    gap: float = 1.0  # 0.05-2 s without samples
    dropout: float = 1.0  # one IMU's 6 channels NaN for 5-100 samples
    saturation: float = 0.5  # one gyro axis at the range limit for 3-20 samples
    non_monotonic: float = 0.2  # one timestamp repeated
    lost_sample: float = 5.0  # one sample missing (10 ms step, bridged)


def _trials(size: str, seed: int):
    from pdckd.data.cache import load_default

    return load_default(size=size, seed=seed).streams


class SoakStream:
    """Packets of an endless stream: trials end to end, looped, with faults injected on the fly.
    Generates chunk by chunk, so the benchmark's own memory stays flat."""

    def __init__(self, trials, seconds: float, rates: FaultRates, chunk: int, cfg: StreamConfig, seed: int,
                 gyro_limit: float | None = None):
        self.trials, self.seconds, self.chunk, self.cfg = trials, seconds, chunk, cfg
        # rad/s a saturated gyro reads: the stream's limit (StreamConfig's, else the manifest's full scale)
        self.gyro_limit = cfg.gyro_limit if gyro_limit is None else gyro_limit
        if self.gyro_limit is None:
            from pdckd.runtime import FullScale

            self.gyro_limit = FullScale().gyro
        self.rng = np.random.default_rng([seed, 1])  # faults: the same schedule whatever the packet sizes
        self.chunk_rng = np.random.default_rng([seed, 2])
        self.rate = 200.0
        n = int(round(seconds * self.rate))
        minutes = seconds / 60.0
        rng = self.rng

        def times(per_min):
            return np.sort(rng.integers(0, n, rng.poisson(per_min * minutes)))

        self.faults = {k: times(getattr(rates, k)) for k in asdict(rates)}
        self.n = n
        self.fault_windows: list[tuple[float, float]] = []  # (t0, t1) s of every fault, for scoring
        self.truth: list[np.ndarray] = []  # ground-truth heel strikes of each played trial, stream time

    def packets(self):
        """Yield (t (m,), x (m, 24)); global sample index i maps to t = i / rate (before faults)."""
        rate, rng, cfg = self.rate, self.rng, self.cfg
        # all trials end to end, once (a few MB, allocated before the memory baseline is taken)
        lens = np.array([s.t.size for s in self.trials])
        cum = np.r_[0, np.cumsum(lens)]
        total = int(cum[-1])
        allx = np.concatenate([s.imu for s in self.trials]).astype(np.float64)  # (total, 24)
        f = {k: set(v.tolist()) for k, v in self.faults.items()}
        gap_until = -1
        last_t = None  # timestamp of the last sample delivered
        drop = None  # (end index, channel slice)
        sat = None  # (end index, channel)
        i = 0
        # ground truth heel strikes of every trial instance that will be played
        for rep in range(math.ceil(self.n / total) + 1):
            for k, s in enumerate(self.trials):
                base = (rep * total + cum[k]) / rate  # stream time of the trial's first sample
                self.truth.append(s.heel_strikes - s.t[0] + base)
        while i < self.n:
            m = int(self.chunk_rng.integers(1, 2 * self.chunk + 1))
            idx = np.arange(i, min(i + m, self.n))
            i += m
            x = allx[idx % total]  # (m, 24) copy
            t = idx / rate
            keep = np.ones(idx.size, bool)
            for j, g in enumerate(idx.tolist()):
                if g in f["gap"]:
                    gap_until = g + int(rng.integers(10, 400))
                    self.fault_windows.append((g / rate, gap_until / rate))
                if g <= gap_until:
                    keep[j] = False
                    continue
                if g in f["lost_sample"]:
                    keep[j] = False
                if g in f["dropout"]:
                    seg = int(rng.integers(0, 4))
                    drop = (g + int(rng.integers(5, 100)), slice(6 * seg, 6 * seg + 6))
                    self.fault_windows.append((g / rate, drop[0] / rate))
                if drop is not None:
                    x[j, drop[1]] = np.nan
                    if g >= drop[0]:
                        drop = None
                if g in f["saturation"]:
                    sat = (g + int(rng.integers(3, 20)), 6 * int(rng.integers(0, 4)) + 3 + int(rng.integers(0, 3)))
                    self.fault_windows.append((g / rate, sat[0] / rate))
                if sat is not None:
                    x[j, sat[1]] = self.gyro_limit
                    if g >= sat[0]:
                        sat = None
                if g in f["non_monotonic"] and last_t is not None:
                    t[j] = last_t  # the previous sample's timestamp repeated
                    self.fault_windows.append((g / rate, g / rate))
                if keep[j]:
                    last_t = float(t[j])
            yield t[keep], x[keep]


def _rss_mb(proc) -> float:
    return proc.memory_info().rss / 2**20


def _score(detected: list[float], truth: list[np.ndarray], faults: list[tuple[float, float]], t_end: float,
           tol: float = 0.1) -> dict:
    """Heel-strike recall/precision/timing where the detector can be expected to work: inside each
    trial's ground-truth span (its steady strides) and with no fault in the preceding 2.5 s (a
    reset needs a new swing) or the next 0.3 s. Matches within ``tol`` (100 ms)."""
    det = np.array(sorted(detected))
    fw = np.array(faults) if faults else np.zeros((0, 2))

    def clean(h):
        return not ((fw[:, 0] < h + 0.3) & (fw[:, 1] > h - 2.5)).any()

    n_exp = hits = n_det = tp = 0
    errs = []
    for gt in truth:
        if not gt.size or gt[-1] > t_end:
            continue
        lo, hi = gt[0] - tol, gt[-1] + tol
        d = det[(det >= lo) & (det <= hi)]
        for h in gt:
            if clean(h):
                n_exp += 1
                if d.size and np.abs(d - h).min() <= tol:
                    hits += 1
                    errs.append(d[np.argmin(np.abs(d - h))] - h)
        for x in d:
            if clean(x):
                n_det += 1
                tp += bool(np.abs(gt - x).min() <= tol)
    return {"expected": n_exp, "recall": hits / max(1, n_exp), "precision": tp / max(1, n_det),
            "median_abs_error_ms": float(np.median(np.abs(errs)) * 1e3) if errs else None,
            "median_error_ms": float(np.median(errs) * 1e3) if errs else None}


def default_model(workdir: Path) -> Path:
    """The shipped model (repo-root models/) or, without one, an untrained default-size student
    exported by pdckd.export: latency depends on the architecture, not on the weights."""
    if (SHIPPED_MODELS / MANIFEST_NAME).is_file():
        return SHIPPED_MODELS
    import torch

    from pdckd.core.checkpoint import save_student
    from pdckd.core.student import Student, StudentConfig
    from pdckd.data.cache import load_default
    from pdckd.export.parity import Budget
    from pdckd.export.pipeline import ExportConfig, run_export

    log.warning("no shipped model at %s: exporting an untrained hidden-128 student for the soak", SHIPPED_MODELS)
    torch.manual_seed(0)
    data = load_default(size="quick", seed=0)
    s = Student(StudentConfig())
    x = torch.from_numpy(data.cycles.x).reshape(-1, 24)
    s.set_normalization(x.mean(0), x.std(0))
    ckpt = save_student(workdir / "student.pt", s.eval())
    # untrained weights: accuracy budgets vs labels are meaningless, so only the fp32 path is kept
    cfg = ExportConfig(quantize="none", latency_runs=20, plot=False, budget=Budget(int8_min_compression=1.0))
    return run_export(ckpt, workdir / "onnx", data.cycles, cfg=cfg).out


def run_soak(model: Path, *, hours: float = 1.0, chunk: int = 10, per_sample: bool = False, size: str = "quick",
             seed: int = 0, rates: FaultRates = FaultRates(), progress: bool = True) -> dict:
    import psutil
    from tqdm.auto import tqdm

    proc = psutil.Process(os.getpid())
    est = TorqueEstimator(model, threads=1)
    cfg = StreamConfig()
    trials = _trials(size, seed)
    seconds = hours * 3600.0
    se = StreamingEstimator(est, config=cfg, per_sample=per_sample)
    src = SoakStream(trials, seconds, rates, chunk, cfg, seed, gyro_limit=se.gyro_limit)
    n_cycles = 0
    heel = []
    event_counts: dict[str, int] = {}
    # push durations in a preallocated array: a Python list of floats would itself grow the RSS
    push_s = np.full(src.n, np.nan)  # written now, so its pages are resident before the baseline
    n_push = 0
    rss = []
    next_mark, warm = 60.0, None
    n_per_sample = 0
    gc.collect()
    bar = tqdm(total=int(seconds), unit="sim s", disable=not progress, leave=False)
    shown = 0
    wall0 = time.perf_counter()
    for t, x in src.packets():
        t0 = time.perf_counter()
        r = se.push(t, x)
        push_s[n_push] = time.perf_counter() - t0
        n_push += 1
        n_cycles += len(r.cycles)
        heel.extend(r.heel_strikes)
        for e in r.events:
            event_counts[e.kind] = event_counts.get(e.kind, 0) + 1
        if per_sample:
            n_per_sample += r.samples.t.size
        now = float(t[-1]) if t.size else next_mark - 1
        if now >= next_mark:
            if warm is None:
                gc.collect()
                warm = _rss_mb(proc)
            rss.append(_rss_mb(proc))
            next_mark += 60.0
            bar.update(int(now) - shown)
            shown = int(now)
    bar.close()
    wall = time.perf_counter() - wall0
    gc.collect()
    rss.append(_rss_mb(proc))
    push_s = push_s[:n_push]
    busy = float(np.sum(push_s))
    lat = push_s * 1e3
    score = _score(heel, src.truth, src.fault_windows, seconds)
    res = {
        "model": str(model), "variant": est.variant, "hidden": est.manifest.raw.get("hidden"),
        "simulated_s": seconds, "samples_pushed": int(se.counts["samples"]), "pushes": n_push,
        "chunk": f"1..{2 * chunk} samples (uniform)", "per_sample_mode": per_sample,
        "push_seconds": busy, "wall_seconds": wall, "realtime_factor": seconds / busy,
        "push_ms": {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                    "max": float(lat.max())},
        "rss_mb": {"after_warmup": warm, "end": rss[-1], "max": max(rss), "growth": rss[-1] - warm,
                   "max_growth": max(rss) - warm},
        "cycles": n_cycles, "heel_strikes": len(heel), "events": event_counts,
        "faults_injected": {k: int(v.size) for k, v in src.faults.items()},
        "counts": {k: int(v) for k, v in se.counts.items() if not k.startswith("event_")},
        "heel_strike_score": score, "per_sample_outputs": n_per_sample,
        "limits": {"min_realtime_factor": MIN_REALTIME_FACTOR, "max_rss_growth_mb": MAX_RSS_GROWTH_MB},
        "cpu_count": os.cpu_count(),
    }
    res["passed"] = bool(res["realtime_factor"] >= MIN_REALTIME_FACTOR and res["rss_mb"]["max_growth"] < MAX_RSS_GROWTH_MB)
    return res


def evaluate_segmentation(model: Path, *, size: str = "quick", seed: int = 0, chunk: int = 10,
                          tol: float = 0.1) -> dict:
    """Heel-strike precision / recall / timing on the clean synthetic streams (no faults), overall
    and per activity; detections matched one-to-one within ``tol`` inside each stream's labelled
    span (its steady strides)."""
    from pdckd.data.cache import load_default
    from pdckd.schema import ACTIVITIES

    est = TorqueEstimator(model, threads=1)
    streams = load_default(size=size, seed=seed, progress=False).streams
    tot = {"tp": 0, "det": 0, "gt": 0}
    errs: list[float] = []
    by: dict[str, list[float]] = {}
    for s in streams:
        se = StreamingEstimator(est)
        hs: list[float] = []
        for i in range(0, s.t.size, chunk):
            hs += se.push(s.t[i:i + chunk], s.imu[i:i + chunk]).heel_strikes
        gt = s.heel_strikes
        tp, n_det, e = match_heel_strikes(hs, gt, tol)
        tot["tp"] += tp
        tot["det"] += n_det
        tot["gt"] += gt.size
        errs += e
        by.setdefault(ACTIVITIES[s.activity], []).extend(e)

    def summary(v):
        v = np.array(v)
        return {"n": int(v.size), "median_error_ms": float(np.median(v) * 1e3),
                "median_abs_error_ms": float(np.median(np.abs(v)) * 1e3),
                "p95_abs_error_ms": float(np.percentile(np.abs(v), 95) * 1e3)}

    return {"size": size, "streams": len(streams), "tolerance_s": tol,
            "precision": tot["tp"] / max(1, tot["det"]), "recall": tot["tp"] / max(1, tot["gt"]),
            **summary(errs), "by_activity": {k: summary(v) for k, v in by.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pdckd.bench.soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=None, help=f"exported model directory (default: {SHIPPED_MODELS}, "
                                                             "else an untrained default-size export)")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--chunk", type=int, default=10, help="mean packet size in samples (packets are 1..2x this)")
    ap.add_argument("--per-sample", action="store_true", help="also run the step model for every sample")
    ap.add_argument("--size", default="quick", help="synthetic dataset size the trials come from")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="also write the result here")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--segmentation", action="store_true",
                    help="instead: heel-strike precision/recall/timing on the clean synthetic streams of --size")
    a = ap.parse_args(argv)
    if not (a.hours > 0 and a.chunk >= 1):
        ap.error("--hours must be > 0 and --chunk >= 1")
    logging.basicConfig(level=logging.WARNING)
    with tempfile.TemporaryDirectory(prefix="pdckd-soak-") as tmp:
        model = a.model or default_model(Path(tmp))
        if a.segmentation:
            res = evaluate_segmentation(model, size=a.size, seed=a.seed, chunk=a.chunk)
            print(json.dumps(res, indent=2))
            return 0
        res = run_soak(model, hours=a.hours, chunk=a.chunk, per_sample=a.per_sample, size=a.size, seed=a.seed,
                       progress=not a.no_progress)
    text = json.dumps(res, indent=2)
    print(text)
    if a.json:
        atomic_write_text(a.json, text + "\n")
    print(f"soak: {res['simulated_s'] / 3600:.2f} h simulated in {res['push_seconds']:.1f} s of push "
          f"({res['realtime_factor']:.0f}x real time), RSS growth {res['rss_mb']['max_growth']:+.2f} MB, "
          f"{res['cycles']} cycles, events {res['events']}: {'PASS' if res['passed'] else 'FAIL'}", file=sys.stderr)
    return 0 if res["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
