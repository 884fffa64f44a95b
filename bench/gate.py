"""CI latency gate: compare ratios measured within one run against a committed baseline.

Absolute times say more about the CI machine than about the code: a runner twice as slow doubles
every figure. A ratio of two workloads timed interleaved in the same run cancels the machine's speed
(to first order) and its drift during the run. Each gate metric is therefore

    <backend>.<stat> / <backend>.<stat>        e.g. student.ort_fp32.min / reference.ort_gru.min

where ``reference.ort_gru`` is a fixed GRU(24->128) yardstick built from seeded weights inside the
bench (backends.reference_gru_onnx), run by the same onnxruntime with the same settings; the
per-sample step model is compared with the same GRU stepped one sample per call
(``reference.ort_gru_step``), a call of the same length and overhead structure. The ratio
moves when *our* artifact gets slower relative to that yardstick (a graph that lost its fused GRU,
an unfolded adapter, a bigger hidden size, runtime checks that got expensive), not when the machine
does. A metric fails when

    measured_ratio > baseline_ratio * threshold

``threshold`` comes from measured run-to-run noise (``pdckd-bench noise``, see noise.py) and is
stored in the baseline with the figures it was derived from. Only slow-downs fail; a ratio below
``baseline / threshold`` is reported as an improvement (re-baseline to lock it in).
A metric whose backend did not run fails too: a broken int8 export must not pass by being absent.

Why ``min`` (the fastest of the 200 interleaved calls) and not p50: other processes only ever
*add* time to a call, so the minimum is the least contaminated estimate of a workload's cost
(the reasoning behind ``timeit``'s advice to take the min). ``pdckd-bench noise`` on the shared
2-core machine bore this out: a single run's min ratio strayed from the median less than its p50
did for fp32, step and runtime (int8: about the same), and p90 strayed by far the most
(measured: docs/results/2026-12-17_docstring_measurements.md#pdckdbenchgate).
Thresholds are per metric (noise.py), each derived from that metric's own measured worst
deviation and stored, with the noise record it came from, in the committed baseline
(bench/baseline.json). The int8 threshold is the widest: its MatMul/Scan graph of many
small ops suffered most from co-running jobs.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from pdckd.io import atomic_write_json

from .errors import GateError

BASELINE_SCHEMA = "pdckd-bench-baseline"
BASELINE_VERSION = 1

#: Thread count of gate runs. With 2 intra-op threads every onnxruntime call hands work to a worker
#: thread and waits for it; on a shared runner that worker is often not scheduled at once, and this
#: wait, not our model, dominated the noise: with pdckd-bench noise, every gated min ratio's worst
#: single-run deviation was smaller at 1 thread than at 2 (measured:
#: docs/results/2026-12-17_docstring_measurements.md#pdckdbenchgate).
#: A regression in our artifacts shows at 1 thread as well; the product figures stay at 2 threads.
GATE_THREADS = 1

#: the gated ratios (numerator, denominator); stats are batch-1 per-call figures
GATE_METRICS: tuple[tuple[str, str], ...] = (
    ("student.ort_fp32.min", "reference.ort_gru.min"),
    ("student.ort_int8.min", "reference.ort_gru.min"),
    ("student.ort_step.min", "reference.ort_gru_step.min"),
    ("student.runtime.min", "student.ort_fp32.min"),
)
#: used by --write-baseline when no --threshold is given; derived in noise.py's measurement
#: (pdckd-bench noise), see DEFAULT_THRESHOLD_BASIS and the committed baseline's "noise" record.
DEFAULT_THRESHOLD = 1.25
DEFAULT_THRESHOLD_BASIS = ("gate.DEFAULT_THRESHOLD, the floor of noise.py's rule; a single run measures no noise: "
                           "prefer pdckd-bench noise --write-baseline, which derives a threshold per metric")
_STATS = {"p10": "p10_us", "p50": "p50_us", "p90": "p90_us", "p99": "p99_us", "min": "min_us", "mean": "mean_us"}


def metric_name(num: str, den: str) -> str:
    return f"{num}/{den}"


def _split(ref: str) -> tuple[str, str]:
    backend, _, stat = ref.rpartition(".")
    if not backend or stat not in _STATS:
        raise GateError(f"gate metric term {ref!r}: expected '<model>.<backend>.<stat>' with stat in {sorted(_STATS)}")
    return backend, stat


def value(doc: dict, ref: str) -> tuple[float | None, str | None]:
    """(value in µs, None) of ``<backend>.<stat>`` in a bench document, or (None, why not)."""
    backend, stat = _split(ref)
    entry = doc.get("latency", {}).get(backend)
    if entry is None:
        return None, f"backend {backend} not in this run"
    if entry.get("status") != "ok" or "batch1" not in entry:
        return None, f"backend {backend} {entry.get('status', 'missing')}: {entry.get('reason')}"
    v = entry["batch1"][_STATS[stat]]
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        return None, f"backend {backend} has no usable {stat} ({v!r})"
    return float(v), None


def ratio(doc: dict, metric: str) -> tuple[float | None, str | None]:
    num, sep, den = metric.partition("/")
    if not sep:
        raise GateError(f"gate metric {metric!r}: expected 'numerator/denominator'")
    a, why_a = value(doc, num)
    b, why_b = value(doc, den)
    if a is None or b is None:
        return None, why_a or why_b
    return a / b, None


def measured_ratios(doc: dict, metrics=GATE_METRICS) -> dict[str, float | None]:
    return {metric_name(n, d): ratio(doc, metric_name(n, d))[0] for n, d in metrics}


# ---------------------------------------------------------------------------------------------
# baseline file


def default_baseline_path() -> Path:
    return Path(str(resources.files(__package__).joinpath("baseline.json")))


def make_baseline(ratios: dict[str, float], threshold: float, *, model: dict, source: dict,
                  basis: str, noise: dict | None = None, thresholds: dict[str, float] | None = None) -> dict:
    """``threshold`` applies to every metric without its own entry in ``thresholds``."""
    if not (isinstance(threshold, (int, float)) and threshold > 1.0 and math.isfinite(threshold)):
        raise GateError(f"threshold must be a finite number > 1 (a ratio), got {threshold!r}")
    for k, t in (thresholds or {}).items():
        if not (isinstance(t, (int, float)) and t > 1.0 and math.isfinite(t)):
            raise GateError(f"threshold of {k} must be a finite number > 1, got {t!r}")
    bad = {k: v for k, v in ratios.items() if v is None or not math.isfinite(v) or v <= 0}
    if bad:
        raise GateError(f"cannot write a baseline with unmeasured metrics: {sorted(bad)}")
    return {
        "schema": BASELINE_SCHEMA,
        "schema_version": BASELINE_VERSION,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "model": {"hidden": model.get("hidden"), "layers": model.get("layers")},
        "threshold": float(threshold),
        "threshold_basis": basis,
        "metrics": {k: {"ratio": float(v), **({"threshold": float(thresholds[k])} if thresholds and k in thresholds
                                                else {})} for k, v in ratios.items()},
        "noise": noise,
        "source": source,
    }


def source_record(doc: dict, runs: int) -> dict:
    """Where a baseline's ratios were measured (for the reader; the check never uses it)."""
    m = doc["machine"]
    return {"runs": runs, "mode": doc["mode"], "settings": doc["settings"], "cpu_model": m["cpu_model"],
            "logical_cores": m["logical_cores"], "load_average_start": m["load_average_start"],
            "load_average_end": m["load_average_end"], "libraries": m["libraries"], "model_dir": doc["model"]["dir"]}


def write_baseline(path: str | os.PathLike, baseline: dict) -> Path:
    return atomic_write_json(path, baseline)


def load_baseline(path: str | os.PathLike) -> dict:
    path = Path(path)
    if not path.is_file():
        raise GateError(f"{path}: baseline not found (write one with pdckd-bench --write-baseline {path})")
    try:
        b = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise GateError(f"{path}: baseline is not valid JSON: {e}") from e
    if not isinstance(b, dict) or b.get("schema") != BASELINE_SCHEMA:
        raise GateError(f"{path}: not a {BASELINE_SCHEMA} file (schema {b.get('schema') if isinstance(b, dict) else None!r})")
    if b.get("schema_version") != BASELINE_VERSION:
        raise GateError(f"{path}: baseline schema_version {b.get('schema_version')!r}; this pdckd reads {BASELINE_VERSION}")
    th = b.get("threshold")
    if not isinstance(th, (int, float)) or not th > 1.0:
        raise GateError(f"{path}: threshold must be a number > 1, got {th!r}")
    ms = b.get("metrics")
    if not isinstance(ms, dict) or not ms:
        raise GateError(f"{path}: baseline has no metrics")
    for k, v in ms.items():
        num, sep, den = k.partition("/")
        if not sep:
            raise GateError(f"{path}: metric {k!r} is not a ratio 'numerator/denominator'")
        _split(num), _split(den)  # raises GateError naming a malformed term
        if not isinstance(v, dict) or not isinstance(v.get("ratio"), (int, float)) or not v["ratio"] > 0:
            raise GateError(f"{path}: metric {k!r} needs a positive 'ratio', got {v!r}")
        t = v.get("threshold", th)
        if not isinstance(t, (int, float)) or not t > 1.0:
            raise GateError(f"{path}: metric {k!r} threshold must be > 1, got {t!r}")
    return b


# ---------------------------------------------------------------------------------------------
# the check


@dataclass(frozen=True)
class MetricCheck:
    metric: str
    baseline_ratio: float
    threshold: float
    measured_ratio: float | None
    passed: bool
    message: str

    @property
    def limit(self) -> float:
        return self.baseline_ratio * self.threshold

    def to_dict(self) -> dict:
        return {"metric": self.metric, "baseline_ratio": self.baseline_ratio, "threshold": self.threshold,
                "limit": self.limit, "measured_ratio": self.measured_ratio, "passed": self.passed,
                "message": self.message}


def check(doc: dict, baseline: dict, baseline_path: str = "baseline") -> list[MetricCheck]:
    """One MetricCheck per baseline metric; raises GateError when the baseline is for another model."""
    bm, dm = baseline.get("model", {}), doc.get("model", {})
    for k in ("hidden", "layers"):
        if bm.get(k) is not None and dm.get(k) is not None and bm[k] != dm[k]:
            raise GateError(f"{baseline_path}: baseline was made for a student with {k}={bm[k]}, this model has "
                            f"{k}={dm[k]}; ratios of different models are not comparable: re-baseline with "
                            "--write-baseline")
    bt = (baseline.get("source") or {}).get("settings", {}).get("threads")
    dt = doc.get("settings", {}).get("threads")
    if bt is not None and dt is not None and bt != dt:
        raise GateError(f"{baseline_path}: baseline was measured with {bt} thread(s), this run used {dt}; "
                        f"ratios change with the thread count: measure with {bt} (pdckd-bench --threads {bt})")
    out = []
    for metric, entry in baseline["metrics"].items():
        base = float(entry["ratio"])
        th = float(entry.get("threshold", baseline["threshold"]))
        got, why = ratio(doc, metric)
        if got is None:
            out.append(MetricCheck(metric, base, th, None, False,
                                   f"FAIL {metric}: cannot be measured in this run ({why}); baseline ratio {base:.3f}"))
        elif got > base * th:
            out.append(MetricCheck(metric, base, th, got, False,
                                   f"REGRESSION {metric}: measured ratio {got:.3f} > limit {base * th:.3f} "
                                   f"(baseline ratio {base:.3f} x threshold {th:.2f}; {got / base:.2f}x the baseline)"))
        elif got < base / th:
            out.append(MetricCheck(metric, base, th, got, True,
                                   f"ok {metric}: measured ratio {got:.3f}, baseline {base:.3f}: improved beyond the "
                                   f"threshold {th:.2f} (re-baseline to lock it in)"))
        else:
            out.append(MetricCheck(metric, base, th, got, True,
                                   f"ok {metric}: measured ratio {got:.3f} <= limit {base * th:.3f} "
                                   f"(baseline {base:.3f} x {th:.2f})"))
    return out


def gate_record(checks: list[MetricCheck], baseline_path: str, baseline: dict) -> dict:
    return {"baseline": str(baseline_path), "threshold": float(baseline["threshold"]),
            "threshold_basis": baseline.get("threshold_basis"),
            "passed": all(c.passed for c in checks), "metrics": [c.to_dict() for c in checks]}
