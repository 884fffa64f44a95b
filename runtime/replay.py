"""Gateway example: replay a recorded IMU stream (CSV) through StreamingEstimator at real-time pace.

    python -m pdckd.runtime.replay stream.csv [--model DIR] [--speed 1.0] [--chunk 10] [--mass KG]
    python -m pdckd.runtime.replay --write-demo demo.csv [--seconds 20]   # the shipped demo walk (numpy only)
    pdckd-data stream demo.csv [--seconds 30]                             # physics-based; needs pdckd[train]

The CSV has a header ``t`` plus the model's 24 channel names (any column order; extra columns are
named and ignored) and one row per sample: ``t`` in seconds, accelerometers in m/s^2, gyroscopes
in rad/s; ``nan`` marks a lost value. Rows are pushed in packets of ``--chunk`` samples, as a
gateway receives them from the radio; ``--speed 0`` replays as fast as possible. Each completed
gait cycle prints its time span and peak joint moments; each stream fault prints as an event.

This is the shape of an embedding app: one TorqueEstimator (shareable), one StreamingEstimator
per wearer, ``push`` in the packet callback, results from the return value (or ``on_cycle``).
It imports only numpy, onnxruntime and pdckd.runtime.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import sys
import time
from pathlib import Path

import numpy as np

from pdckd.errors import PdckdError
from pdckd.io import atomic_write_text
from pdckd.paths import SHIPPED_MODELS

from .errors import InvalidInputError, PdckdRuntimeError
from .manifest import MANIFEST_NAME
from .streaming import Cycle, StreamEvent, StreamingEstimator


def _default_model() -> Path:
    """``./models`` if it holds a manifest, else the repository's shipped ``models/`` (editable install)."""
    for root in (Path("models"), SHIPPED_MODELS):
        if (root / MANIFEST_NAME).is_file():
            return root
    return Path("models")  # reported as missing by the estimator


def read_header(path: Path, channels: tuple[str, ...]) -> tuple[list[int], list[str]]:
    """Column index of ``t`` and of each model channel (model order); and the extra columns."""
    with open(path, newline="", encoding="utf-8") as f:
        header = next(csv.reader(f), None)
    if not header:
        raise InvalidInputError(f"{path}: empty CSV; expected a header 't,{channels[0]},...'")
    header = [h.strip() for h in header]
    missing = [c for c in ("t", *channels) if c not in header]
    if missing:
        raise InvalidInputError(f"{path}: missing columns {missing}; expected 't' and the model's channels "
                                f"{', '.join(channels)}")
    cols = [header.index(c) for c in ("t", *channels)]
    extra = [h for h in header if h not in ("t", *channels)]
    return cols, extra


def iter_packets(path: Path, cols: list[int], chunk: int):
    """Yield (t (n,), x (n, C)) packets of up to ``chunk`` rows; bad numbers name their line."""
    with open(path, newline="", encoding="utf-8") as f:
        rd = csv.reader(f)
        next(rd)
        buf: list[list[float]] = []
        for line, row in enumerate(rd, start=2):
            if not row:
                continue
            try:
                buf.append([float(row[i]) for i in cols])
            except (ValueError, IndexError) as e:
                raise InvalidInputError(f"{path}:{line}: {e}; expected {len(cols)} numbers (t and channels)") from e
            if len(buf) == chunk:
                a = np.asarray(buf)
                yield a[:, 0], a[:, 1:]
                buf = []
        if buf:
            a = np.asarray(buf)
            yield a[:, 0], a[:, 1:]


def write_csv(path: Path, t: np.ndarray, x: np.ndarray, channels) -> Path:
    """Write a stream as the replay CSV (temporary file, then rename)."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(["t", *channels])
    for i in range(t.shape[0]):
        w.writerow([f"{t[i]:.6f}", *(f"{v:.6g}" for v in x[i])])
    return atomic_write_text(path, buf.getvalue())


def write_demo(path: Path, seconds: float | None = None) -> Path:
    """The shipped physics-based demo walk (:func:`pdckd.runtime.demo.demo_walk`: a synthetic test
    subject standing, then walking) as a replay CSV, its first ``seconds`` (all of it by default).

    Raises:
        DataError: the demo file is missing or malformed, or ``seconds`` is not > 0.
    """
    from pdckd.errors import DataError
    from pdckd.schema import CHANNELS, SAMPLE_RATE_HZ

    from .demo import demo_walk

    t, x, _ = demo_walk()
    if seconds is not None:
        if not (seconds > 0):
            raise DataError(f"--seconds must be > 0, got {seconds}")
        n = min(t.size, int(round(seconds * SAMPLE_RATE_HZ)))
        t, x = t[:n], x[:n]
    return write_csv(path, t, x, CHANNELS)


def _fmt_cycle(c: Cycle, mass: float | None, ood_max: float | None = None) -> str:
    pk = c.peaks()
    units = "N*m/kg"
    if mass is not None:
        pk = {j: v * mass for j, v in pk.items()}
        units = "N*m"
    peaks = "  ".join(f"{j} {v:+.2f}" for j, v in pk.items())
    flag = "  (beyond the training cycles' max: extrapolated)" if ood_max is not None and c.ood > ood_max else ""
    return (f"cycle {c.index:4d}  {c.start:9.3f}-{c.end:9.3f} s ({c.duration:.3f} s)  peak {units}: {peaks}  "
            f"ood {c.ood:.1f}{flag}  status {c.status}")


def _fmt_event(e: StreamEvent) -> str:
    return f"event {e.kind:18s} at {e.t:9.3f} s: {e.detail}"


def replay(path: Path, model: Path, *, speed: float = 1.0, chunk: int = 10, mass: float | None = None,
           out=None) -> dict:
    out = sys.stdout if out is None else out
    est = StreamingEstimator(model, body_mass=mass)
    ood_max = est.estimator.manifest.input_stats.train_score.get("max")
    cols, extra = read_header(path, est.channels)
    if extra:
        print(f"ignoring columns not used by the model: {', '.join(extra)}", file=out)
    wall0 = time.perf_counter()
    t_first = None
    busy = 0.0
    n_cycles = n_events = 0
    for t, x in iter_packets(path, cols, chunk):
        if speed > 0 and t.size and math.isfinite(t[-1]):
            # real-time pace: a packet is "received" when its last sample has been measured
            t_first = t[0] if t_first is None else t_first
            delay = wall0 + (t[-1] - t_first) / speed - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        b0 = time.perf_counter()
        r = est.push(t, x)
        busy += time.perf_counter() - b0
        for e in r.events:
            print(_fmt_event(e), file=out)
        for c in r.cycles:
            print(_fmt_cycle(c, mass, ood_max), file=out)
        n_cycles += len(r.cycles)
        n_events += len(r.events)
    summary = {"samples": est.counts["samples"], "cycles": n_cycles, "events": n_events,
               "wall_s": time.perf_counter() - wall0, "busy_s": busy}
    print(f"done: {summary['samples']} samples, {n_cycles} cycles, {n_events} events, "
          f"{summary['wall_s']:.2f} s wall, {1e3 * busy:.1f} ms in push", file=out)
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pdckd.runtime.replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("csv", type=Path, nargs="?", help="recorded stream: header t + channel names")
    ap.add_argument("--model", type=Path, default=None, help="exported model directory (default: models/)")
    ap.add_argument("--speed", type=float, default=1.0, help="x real time; 0 = as fast as possible")
    ap.add_argument("--chunk", type=int, default=10, help="samples per pushed packet (10 = 50 ms at 200 Hz)")
    ap.add_argument("--mass", type=float, default=None, help="body mass in kg: print peaks in N*m")
    ap.add_argument("--write-demo", type=Path, default=None, metavar="PATH",
                    help="write the shipped demo walk (20 s of a physics-based synthetic walker) as a CSV and exit")
    ap.add_argument("--synthetic", action="store_true", help=argparse.SUPPRESS)  # moved: pdckd-data stream
    ap.add_argument("--seconds", type=float, default=None, help="length of the demo CSV (default: all 20 s)")
    a = ap.parse_args(argv)
    if a.synthetic:  # the runtime never imports the data layer; the physics-based stream is its command's
        print("error: --synthetic moved: the physics-based demo stream is written by "
              "`pdckd-data stream PATH [--seconds S]` (needs pip install 'pdckd[train]'); "
              "--write-demo alone writes the shipped physics-based demo walk", file=sys.stderr)
        return 2
    if a.write_demo is not None:
        try:
            p = write_demo(a.write_demo, a.seconds)
        except (PdckdError, OSError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"wrote {p}")
        return 0
    if a.csv is None:
        ap.error("a CSV stream (or --write-demo PATH) is required")
    if a.chunk < 1 or a.speed < 0 or not math.isfinite(a.speed):
        ap.error("--chunk must be >= 1 and --speed >= 0")
    try:
        replay(a.csv, a.model or _default_model(), speed=a.speed, chunk=a.chunk, mass=a.mass)
    except (PdckdRuntimeError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
