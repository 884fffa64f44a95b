"""``pdckd-bench noise``: measure the run-to-run spread of the gate ratios; derive the threshold.

    pdckd-bench noise --repeat 5 [--model DIR ...] [--json PATH] [--write-baseline PATH]

Each repeat is a fresh ``pdckd-bench --quick`` process (new sessions, new allocations, possibly
other load), exactly what two CI runs are. For every gate metric it reports the ratios of all
repeats, their median and the worst deviation of one run from that median,
``dev = max(r / median, median / r)``. The gate compares ONE future run against a baseline, so
each metric's threshold must cover a single run's deviation of that metric with margin:

    threshold[metric] = max(THRESHOLD_FLOOR, 1 + SAFETY * (worst_dev[metric] - 1))

(SAFETY = 2: twice the worst deviation seen in the repeats; the floor keeps a quiet sample of
repeats from producing a gate that trips on the first noisy CI machine.) ``--write-baseline`` writes
the median ratios with that threshold and this whole noise record, so the baseline says where its
threshold came from. The same pairs are reported for other statistics (min, p10, p50, p90) too:
that comparison is what chose the gate's statistic (see gate.py).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from . import gate

THRESHOLD_FLOOR = 1.25
SAFETY = 2.0
#: statistics compared for each gated pair (gate.GATE_METRICS names the one that is gated)
STATS = ("min", "p10", "p50", "p90")


def _with_stat(metric: str, stat: str) -> str:
    num, _, den = metric.partition("/")
    return f"{num.rsplit('.', 1)[0]}.{stat}/{den.rsplit('.', 1)[0]}.{stat}"


def summarize(docs: list[dict], metrics=gate.GATE_METRICS) -> dict:
    """Spread of every gate metric (and its min/p90 variants) over the documents of several runs."""
    out: dict[str, dict] = {}
    for num, den in metrics:
        base = gate.metric_name(num, den)
        for stat in STATS:
            m = _with_stat(base, stat)
            vals = [gate.ratio(d, m)[0] for d in docs]
            got = [v for v in vals if v is not None]
            if not got:
                out[m] = {"values": vals, "median": None, "worst_dev": None, "spread": None, "gated": m == base}
                continue
            med = statistics.median(got)
            out[m] = {"values": vals, "median": med, "min": min(got), "max": max(got),
                      "worst_dev": max(max(v / med, med / v) for v in got), "spread": max(got) / min(got),
                      "missing": len(vals) - len(got), "gated": m == base}
    return out


def thresholds_from(summary: dict) -> tuple[dict[str, float], str]:
    """Per gated metric: max(THRESHOLD_FLOOR, 1 + SAFETY x (its worst single-run deviation - 1))."""
    gated = {k: v for k, v in summary.items() if v["gated"] and v["worst_dev"] is not None}
    if not gated:
        raise gate.GateError("no gated metric was measured in any repeat: nothing to derive a threshold from")
    th = {k: round(max(THRESHOLD_FLOOR, 1.0 + SAFETY * (v["worst_dev"] - 1.0)), 2) for k, v in gated.items()}
    n = len(next(iter(gated.values()))["values"])
    devs = ", ".join(f"{k.split('/')[0].rsplit('.', 1)[0]} {v['worst_dev']:.3f}" for k, v in gated.items())
    basis = (f"per metric: max({THRESHOLD_FLOOR}, 1 + {SAFETY:g} x (worst single-run deviation from the median "
             f"of {n} fresh quick runs - 1)); worst deviations: {devs} (pdckd-bench noise)")
    return th, basis


def render(summary: dict, thresholds: dict[str, float], basis: str) -> str:
    rows = ["| metric | runs | median | min | max | spread max/min | worst dev | gate threshold |",
            "|---|---|---:|---:|---:|---:|---:|---:|"]
    for k, v in summary.items():
        if v["median"] is None:
            rows.append(f"| {k} | not measured | | | | | | |")
            continue
        vals = ", ".join("–" if x is None else f"{x:.3f}" for x in v["values"])
        rows.append(f"| {k} | {vals} | {v['median']:.3f} | {v['min']:.3f} | {v['max']:.3f} | {v['spread']:.3f} | "
                    f"{v['worst_dev']:.3f} | {thresholds[k] if k in thresholds else ''} |")
    return "\n".join(rows) + f"\n\nthresholds: {basis}\n"


def main(argv: list[str] | None = None) -> int:
    from .cli import add_bench_args

    p = argparse.ArgumentParser(prog="pdckd-bench noise", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bench_args(p)
    p.add_argument("--repeat", type=int, default=5, help="fresh quick runs (default 5)")
    p.add_argument("--json", type=Path, default=None, help="write the noise record here")
    p.add_argument("--write-baseline", type=Path, default=None, metavar="PATH",
                   help="write a baseline: median ratios of the repeats + the derived threshold")
    a = p.parse_args(argv)
    if a.repeat < 2:
        p.error("--repeat must be >= 2 to measure a spread")
    if a.threads is None:
        a.threads = gate.GATE_THREADS
    fwd = ["--quick", "--quiet", "--threads", str(a.threads), "--no-gateway"]  # gate ratios only
    # each run times the artifacts against their own copies: the spread of the ratio the gate
    # divides by, in the pinned design (gate.py); --write-baseline then pins these very files
    from pdckd.paths import SHIPPED_MODELS

    fwd += ["--pinned", str(a.pinned if a.pinned is not None else (a.model if a.model is not None else SHIPPED_MODELS))]
    for flag, v in (("--model", a.model), ("--checkpoint", a.checkpoint), ("--teacher", a.teacher), ("--runs", a.runs)):
        if v is not None:
            fwd += [flag, str(v)]
    if a.no_teacher_onnx:
        fwd.append("--no-teacher-onnx")
    docs = []
    with tempfile.TemporaryDirectory(prefix="pdckd-bench-noise-") as wd:
        for i in range(a.repeat):
            out = Path(wd) / f"run{i}.json"
            print(f"pdckd-bench noise: run {i + 1}/{a.repeat}", file=sys.stderr, flush=True)
            r = subprocess.run([sys.executable, "-m", "pdckd.bench.cli", *fwd, "--json", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if r.returncode != 0:
                print(f"pdckd-bench noise: run {i + 1} failed (exit {r.returncode}):\n{r.stderr}", file=sys.stderr)
                return 2
            docs.append(json.loads(out.read_text()))
    summary = summarize(docs)
    try:
        ths, basis = thresholds_from(summary)
    except gate.GateError as e:
        print(f"pdckd-bench noise: error: {e}", file=sys.stderr)
        return 2
    print(render(summary, ths, basis))
    loads = [(d["machine"]["load_average_start"], d["machine"]["load_average_end"]) for d in docs]
    record = {"repeats": a.repeat, "thresholds": ths, "basis": basis, "threads": a.threads, "metrics": summary, "load_averages": loads,
              "cpu_model": docs[0]["machine"]["cpu_model"]}
    print(f"load average (start -> end) per run: {loads}")
    if a.json:
        from pdckd.io import atomic_write_json

        atomic_write_json(a.json, record)
        print(f"wrote {a.json}")
    if a.write_baseline:
        medians = {k: v["median"] for k, v in summary.items() if v["gated"]}
        try:
            pins = gate.timed_pins(docs[0])
            if any(gate.timed_pins(d) != pins for d in docs[1:]):  # the repeats must share one denominator
                raise gate.GateError("the repeats timed different pinned files: the models changed during the run")
            b = gate.make_baseline(medians, max(ths.values()), model=docs[0]["model"],
                                   source=gate.source_record(docs[0], runs=a.repeat), basis=basis, noise=record,
                                   thresholds=ths)
            gate.write_baseline(a.write_baseline, b, pins)
        except gate.GateError as e:
            print(f"pdckd-bench noise: error: {e}", file=sys.stderr)
            return 2
        print(f"wrote baseline {a.write_baseline}")
    return 0
