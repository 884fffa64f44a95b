"""CI latency gate: compare ratios measured within one run against a committed baseline.

Absolute times say more about the CI machine than about the code: a runner twice as slow doubles
every figure. A ratio of two workloads timed interleaved in the same run cancels the machine's speed
(to first order) and its drift during the run. Each gate metric is therefore

    <backend>.<stat> / <backend>.<stat>        e.g. student.ort_fp32.p50 / pinned.ort_fp32.p50

The denominator of each artifact's metric is **the same artifact as it was when the baseline was
written** (``pinned.*``: copies of the baseline's fp32, int8 and step models, committed beside it in
``bench/baseline_models/`` with their sha256 in the baseline, verified before they are timed). The
two workloads are identical in kind, op for op, so every way a busy host slows a call (CPU
frequency, a co-running neighbour, a dispatch-heavy phase) slows both alike, and the ratio stays
near 1.0 until *our* artifact changes: a graph that lost its fused GRU, an unfolded adapter, a
bigger hidden size, an int8 graph with more nodes per step.

Why not a fixed yardstick (``reference.ort_gru``, the fused GRU(24->128) built from seeded weights,
which the gate used until 2026-12-21): its cost is one kernel's arithmetic, the int8 model's is the
dispatch of ~12 small nodes per step x 101 steps, and the host's phases move the two differently.
The committed baseline said int8 / yardstick = 2.20; CI measured 3.93 and 4.11 on the unchanged
model and failed, and the fp32 and step ratios sat within 10 % of their limits
(docs/results/2026-12-21_gate_pinned.md). The yardsticks are still timed and reported.

``student.runtime.p50 / student.ort_fp32.p50`` keeps its own in-run denominator: it measures the
runtime's checks on top of the same session, code that cannot be pinned as a file.

A metric fails when

    measured_ratio > baseline_ratio * threshold

``threshold`` comes from measured run-to-run noise (``pdckd-bench noise``, see noise.py) and is
stored in the baseline with the figures it was derived from. Only slow-downs fail; a ratio below
``baseline / threshold`` is reported as an improvement (re-baseline to lock it in).
A metric whose backend did not run fails too: a broken int8 export must not pass by being absent.

How a pair is timed: alone, after the interleaved batch-1 section, alternating call by call
(harness.run ``pairs``; the run's ``doc["pairs"]``, which ``ratio`` reads first). Inside the
interleaved section each backend runs in blocks of 20 calls in rounds over a dozen backends, so
the two halves of a pair were ~0.2 s apart, and the host's fast and slow modes could differ
between them. A clean-clone CI run of the unpaired version measured step / pinned step at 1.258,
against a limit of 1.260, on identical files.

Why ``p50`` and not ``min``: the fixed yardsticks were compared at their minimum, the least
contaminated estimate of each one's cost (docs/results/2026-12-17_docstring_measurements.md#pdckdbenchgate).
For two identical workloads, alternating, the median pairs the halves best. Over 7 fresh runs
(``pdckd-bench noise``), paired, the worst single-run deviation was 1.011-1.047 at p50 and
1.015-1.081 at min. Unpaired, it was 1.04-1.08 at p50 and 1.04-1.45 at min
(docs/results/2026-12-21_gate_pinned.md).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from pdckd.io import atomic_write_bytes, atomic_write_json

from .errors import GateError

BASELINE_SCHEMA = "pdckd-bench-baseline"
BASELINE_VERSION = 2  # 2: the pinned artifacts (version 1 gated against the fixed yardsticks)

#: Thread count of gate runs. With 2 intra-op threads every onnxruntime call hands work to a worker
#: thread and waits for it; on a shared runner that worker is often not scheduled at once, and this
#: wait, not our model, dominated the noise: with pdckd-bench noise, every gated min ratio's worst
#: single-run deviation was smaller at 1 thread than at 2 (measured:
#: docs/results/2026-12-17_docstring_measurements.md#pdckdbenchgate).
#: A regression in our artifacts shows at 1 thread as well; the product figures stay at 2 threads.
GATE_THREADS = 1

#: the gated ratios (numerator, denominator); stats are batch-1 per-call figures
GATE_METRICS: tuple[tuple[str, str], ...] = (
    ("student.ort_fp32.p50", "pinned.ort_fp32.p50"),
    ("student.ort_int8.p50", "pinned.ort_int8.p50"),
    ("student.ort_step.p50", "pinned.ort_step.p50"),
    ("student.runtime.p50", "student.ort_fp32.p50"),
)
#: the backend pairs of the gated ratios; the bench times each pair alone, alternating call by call
#: (harness.run ``pairs``), and the gate reads those figures (doc["pairs"]) before the interleaved ones
GATE_PAIRS: tuple[tuple[str, str], ...] = tuple((n.rsplit(".", 1)[0], d.rsplit(".", 1)[0]) for n, d in GATE_METRICS)
#: manifest variant -> the backend that times its pinned copy
PINNED_BACKENDS = {"fp32": "pinned.ort_fp32", "int8": "pinned.ort_int8", "step": "pinned.ort_step"}
#: folder of the pinned copies, beside the baseline file
PINNED_DIR = "baseline_models"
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
    """``<a>.<stat> / <b>.<stat>`` from the pair's own alternating measurement where the run has one
    (doc["pairs"]["<a>/<b>"]), else from the interleaved batch-1 figures."""
    num, sep, den = metric.partition("/")
    if not sep:
        raise GateError(f"gate metric {metric!r}: expected 'numerator/denominator'")
    (ba, sa), (bb, sb) = _split(num), _split(den)
    pair = (doc.get("pairs") or {}).get(f"{ba}/{bb}")
    if pair is not None:
        a, b = pair["num"][_STATS[sa]], pair["den"][_STATS[sb]]
        if all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in (a, b)):
            return a / b, None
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


def model_artifacts(model_dir: str | os.PathLike) -> dict[str, dict]:
    """variant -> {"path", "sha256", "state", "data"} of a model directory's fp32, int8 and step files,
    each verified against its manifest: the pins ``pdckd-bench noise`` and ``--write-baseline`` time.

    Raises:
        GateError: the directory lacks one of the three variants.
        pdckd.runtime.errors.ModelLoadError: no manifest, or a file's bytes differ from it.
    """
    from pdckd.runtime.manifest import read_manifest

    mf = read_manifest(model_dir)
    missing = [v for v in PINNED_BACKENDS if v not in mf.variants]
    if missing:
        raise GateError(f"{model_dir}: manifest has no {missing} model; the gate pins fp32, int8 and step")
    out = {}
    for variant in PINNED_BACKENDS:
        f = mf.model(variant)  # sha256 verified on the bytes read
        out[variant] = {"path": f.path, "sha256": f.sha256, "state": f.entry.get("state", {}), "data": f.data}
    return out


def timed_pins(doc: dict) -> dict[str, dict]:
    """variant -> {"path", "sha256", "state"} of the pinned.* backends a bench document timed.

    Raises:
        GateError: a pinned backend did not run (nothing was measured to write a baseline from).
    """
    out = {}
    for variant, name in PINNED_BACKENDS.items():
        e = doc.get("latency", {}).get(name) or {}
        info = e.get("info") or {}
        if e.get("status") != "ok" or not e.get("artifact") or "sha256" not in info:
            raise GateError(f"{name} did not run in this result ({e.get('status', 'absent')}: {e.get('reason')}); "
                            "a baseline needs its pinned models timed (pdckd-bench --write-baseline on a live run)")
        out[variant] = {"path": Path(e["artifact"]), "sha256": info["sha256"], "state": info.get("state", {})}
    return out


def pin_artifacts(pins: dict[str, dict], baseline_path: str | os.PathLike) -> dict:
    """Copy the timed pins (timed_pins) beside a baseline; return the record for its "pinned" key.

    Each file's bytes are checked against the sha256 recorded when it was timed and written
    atomically (pdckd.io), so an interrupted copy never looks pinned.

    Raises:
        GateError: a file is gone or its bytes changed since it was timed.
    """
    dest = Path(baseline_path).parent / PINNED_DIR
    dest.mkdir(parents=True, exist_ok=True)
    files = {}
    for variant, pin in pins.items():
        src = Path(pin["path"])
        try:
            data = src.read_bytes()
        except OSError as e:
            raise GateError(f"{src}: pinned {variant} model unreadable: {e}") from e
        if hashlib.sha256(data).hexdigest() != pin["sha256"]:
            raise GateError(f"{src}: bytes changed since they were timed (sha256 {pin['sha256'][:12]}… expected)")
        target = dest / src.name
        if target.resolve() != src.resolve():
            atomic_write_bytes(target, data)
        files[variant] = {"file": src.name, "sha256": pin["sha256"], "bytes": len(data),
                          **({"state": pin["state"]} if pin.get("state") else {})}
    return {"dir": PINNED_DIR, "files": files}


def pinned_artifacts(baseline: dict, baseline_path: str | os.PathLike) -> dict[str, dict]:
    """variant -> {"path", "sha256", "state", "data"} of a baseline's pinned copies, each hash checked
    on the bytes that are then timed (``data``).

    Raises:
        GateError: a file is missing or its bytes are not the ones the baseline was measured with.
    """
    rec = baseline["pinned"]
    root = Path(baseline_path).parent / rec["dir"]
    out = {}
    for variant, e in rec["files"].items():
        path = root / e["file"]
        if not path.is_file():
            raise GateError(f"{path}: pinned {variant} model of the baseline not found (re-pin with --write-baseline)")
        data = path.read_bytes()  # hashed and then timed: the very bytes the baseline names
        got = hashlib.sha256(data).hexdigest()
        if got != e["sha256"]:
            raise GateError(f"{path}: sha256 {got[:12]}… is not the pinned {variant} model's {e['sha256'][:12]}…: "
                            "the baseline's ratios were measured against other bytes")
        out[variant] = {"path": path, "sha256": got, "state": e.get("state", {}), "data": data}
    return out


def make_baseline(ratios: dict[str, float], threshold: float, *, model: dict, source: dict,
                  basis: str, pinned: dict | None = None, noise: dict | None = None,
                  thresholds: dict[str, float] | None = None) -> dict:
    """``threshold`` applies to every metric without its own entry in ``thresholds``; ``pinned`` is
    pin_artifacts' record of the models the ratios' denominators timed (write_baseline sets it when
    it pins the files, once everything else is valid)."""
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
        "pinned": copy.deepcopy(pinned),  # the baseline owns its record: a caller's later edits stay theirs
        "noise": noise,
        "source": source,
    }


def source_record(doc: dict, runs: int) -> dict:
    """Where a baseline's ratios were measured (for the reader; the check never uses it)."""
    m = doc["machine"]
    return {"runs": runs, "mode": doc["mode"], "settings": doc["settings"], "cpu_model": m["cpu_model"],
            "logical_cores": m["logical_cores"], "load_average_start": m["load_average_start"],
            "load_average_end": m["load_average_end"], "libraries": m["libraries"], "model_dir": doc["model"]["dir"]}


def write_baseline(path: str | os.PathLike, baseline: dict, pins: dict[str, dict] | None = None) -> Path:
    """Write a baseline; with ``pins`` (timed_pins), first copy them beside it (pin_artifacts) and
    record them as its "pinned", so the file never names copies that are not there.

    Raises:
        GateError: a pin is gone or its bytes changed since it was timed (nothing is written).
    """
    if pins is not None:
        baseline["pinned"] = pin_artifacts(pins, path)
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
    pin = b.get("pinned")
    files = pin.get("files") if isinstance(pin, dict) else None
    if not isinstance(files, dict) or not isinstance(pin.get("dir"), str) or set(files) != set(PINNED_BACKENDS) or \
            not all(isinstance(e, dict) and isinstance(e.get("file"), str) and isinstance(e.get("sha256"), str)
                    for e in files.values()):
        raise GateError(f"{path}: 'pinned' must name the dir and the file and sha256 of each of "
                        f"{sorted(PINNED_BACKENDS)}, got {pin!r}")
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
    for variant, e in (baseline.get("pinned") or {}).get("files", {}).items():
        timed = ((doc.get("latency", {}).get(PINNED_BACKENDS.get(variant, ""), {}).get("info")) or {}).get("sha256")
        if timed is not None and timed != e["sha256"]:
            raise GateError(f"{baseline_path}: this result timed another pinned {variant} model ({timed[:12]}…) "
                            f"than the baseline's ({e['sha256'][:12]}…): its ratios have another denominator")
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
