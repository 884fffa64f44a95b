"""The bench JSON document, schema ``pdckd-bench`` version 1, and its validator.

Top level (all keys required; ``null`` where stated)::

    schema            "pdckd-bench"
    schema_version    1         (bumped on any change a reader must know about)
    created_utc       "YYYY-MM-DDTHH:MM:SSZ"
    mode              "quick" | "full"
    settings          BenchSettings as a dict (threads, runs, warmup, rounds, batch, ...)
    machine           cpu_model, simd [flags]|null (absent before 2026-12-21), machine, logical_cores,
                      physical_cores|null, affinity|null, os, python,
                      threads {requested, onnxruntime_intra_op, onnxruntime_inter_op,
                      openvino_inference_num_threads, torch_intra_op|null, onnxruntime_session, env},
                      libraries {name: version|null}, load_average_start|null, load_average_end|null
    timer             clock, resolution_ns, percentiles (numpy method), interleaved, gc_disabled
    model             dir|null, hidden|null, layers|null, opset|null, source_checkpoint|null, ...
    latency           {"<model>.<backend>": entry}, model in student|teacher|reference|pinned
    pairs             (optional) {"<backend>/<backend>": {runs, num, den}}: the gate's pairs timed alone,
                      alternating call by call; num/den are latency statistics like batch1
    costs             params/FLOPs (costs.py), or {"status": "unavailable", "reason": ...}
    artifacts         {"<name>": {file, bytes, ...}}: bytes on disk per artifact
    parity_manifest   the manifest's "parity" object, or null without a model directory
    targets           [{name, target, measured|null, unit, met|null, note}]
    gate              null, or {baseline, threshold, threshold_basis, passed, metrics: [...]}
    per_sample        (optional; absent with --no-gateway) one wearer's per-sample path, old vs new (bench/multi.py)
    multi_wearer      (optional) N = 1, 8, 32, 128 wearers: model calls and end to end, batched vs separate
    accuracy          (optional) teacher vs student test R²/RMSE stored in the student checkpoint,
                      {status "ok"|"skipped"|"mismatch", reason?, joints, student, teacher} (costs.stored_accuracy)

A latency entry::

    model, engine, unit ("cycle" | "sample"), artifact|null, status ("ok" | "skipped" | "failed"),
    reason (null when ok, else a string saying why)
    when ok:  cold_start {repeats, session_ms, first_call_ms, total_ms, total_ms_first, total_ms_max}
              batch1 {n, min_us, p10_us, p50_us, p90_us, p99_us, max_us, mean_us, std_us}   (per call)
              throughput {batch, n, p50_ms_per_batch, items_per_s, item}
              parity {against, max_abs, mean_abs}  (N*m/kg; absent for the truth itself)

Times: per call, microseconds unless the key says ms. A ``sample`` unit is one 200 Hz step.
"""

from __future__ import annotations

import math
import re

from .errors import SchemaError
from .harness import SCHEMA, SCHEMA_VERSION

_BACKEND = re.compile(r"^(student|teacher|reference|pinned)\.[a-z0-9_]+$")
_UTC = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}Z$")


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _need(obj, path: str, keys) -> None:
    if not isinstance(obj, dict):
        raise SchemaError(f"{path}: expected an object, got {type(obj).__name__}")
    missing = [k for k in keys if k not in obj]
    if missing:
        raise SchemaError(f"{path}: missing keys {missing}")


def _check(cond: bool, path: str, what: str, got) -> None:
    if not cond:
        raise SchemaError(f"{path}: expected {what}, got {got!r}")


def _nonneg(obj: dict, path: str, keys) -> None:
    for k in keys:
        _check(_num(obj[k]) and obj[k] >= 0, f"{path}.{k}", "a finite number >= 0", obj[k])


def _latency_entry(e, path: str) -> None:
    _need(e, path, ("model", "engine", "unit", "artifact", "status", "reason"))
    _check(e["model"] in ("student", "teacher", "reference", "pinned"), f"{path}.model", "student|teacher|reference|pinned",
           e["model"])
    _check(e["unit"] in ("cycle", "sample"), f"{path}.unit", "cycle|sample", e["unit"])
    _check(e["status"] in ("ok", "skipped", "failed"), f"{path}.status", "ok|skipped|failed", e["status"])
    if e["status"] != "ok":
        _check(isinstance(e["reason"], str) and e["reason"], f"{path}.reason", "a reason for a non-ok backend", e["reason"])
        return
    _check(e["reason"] is None, f"{path}.reason", "null for an ok backend", e["reason"])
    _need(e, path, ("cold_start", "batch1", "throughput"))
    cs = e["cold_start"]
    _need(cs, f"{path}.cold_start", ("repeats", "session_ms", "first_call_ms", "total_ms", "total_ms_first", "total_ms_max"))
    _check(_int(cs["repeats"]) and cs["repeats"] >= 1, f"{path}.cold_start.repeats", "an int >= 1", cs["repeats"])
    _nonneg(cs, f"{path}.cold_start", ("session_ms", "first_call_ms", "total_ms", "total_ms_first", "total_ms_max"))
    b = e["batch1"]
    keys = ("min_us", "p10_us", "p50_us", "p90_us", "p99_us", "max_us")
    _need(b, f"{path}.batch1", ("n", *keys, "mean_us", "std_us"))
    _check(_int(b["n"]) and b["n"] >= 1, f"{path}.batch1.n", "an int >= 1", b["n"])
    _nonneg(b, f"{path}.batch1", (*keys, "mean_us", "std_us"))
    vals = [b[k] for k in keys]
    _check(all(a <= c for a, c in zip(vals, vals[1:])), f"{path}.batch1", "min <= p10 <= p50 <= p90 <= p99 <= max", vals)
    _check(b["min_us"] <= b["mean_us"] <= b["max_us"], f"{path}.batch1.mean_us", "within [min, max]", b["mean_us"])
    t = e["throughput"]
    _need(t, f"{path}.throughput", ("batch", "n", "p50_ms_per_batch", "items_per_s", "item"))
    _check(_int(t["batch"]) and t["batch"] >= 1, f"{path}.throughput.batch", "an int >= 1", t["batch"])
    _check(_num(t["items_per_s"]) and t["items_per_s"] > 0, f"{path}.throughput.items_per_s", "> 0", t["items_per_s"])
    _check(t["item"] == e["unit"], f"{path}.throughput.item", f"the entry's unit {e['unit']!r}", t["item"])
    if "parity" in e:
        p = e["parity"]
        _need(p, f"{path}.parity", ("against", "max_abs", "mean_abs"))
        _nonneg(p, f"{path}.parity", ("max_abs", "mean_abs"))


def validate(doc) -> None:
    """Raise SchemaError naming the first violation; return None for a valid document."""
    top = ("schema", "schema_version", "created_utc", "mode", "settings", "machine", "timer", "model",
           "latency", "costs", "artifacts", "parity_manifest", "targets", "gate")
    _need(doc, "$", top)
    _check(doc["schema"] == SCHEMA, "$.schema", repr(SCHEMA), doc["schema"])
    _check(doc["schema_version"] == SCHEMA_VERSION, "$.schema_version", SCHEMA_VERSION, doc["schema_version"])
    _check(isinstance(doc["created_utc"], str) and bool(_UTC.match(doc["created_utc"])), "$.created_utc",
           "YYYY-MM-DDTHH:MM:SSZ", doc["created_utc"])
    _check(doc["mode"] in ("quick", "full"), "$.mode", "quick|full", doc["mode"])
    s = doc["settings"]
    _need(s, "$.settings", ("threads", "runs", "warmup", "rounds", "batch", "batch_runs", "cold_repeats", "seed"))
    _check(_int(s["threads"]) and s["threads"] >= 1, "$.settings.threads", "an int >= 1", s["threads"])
    m = doc["machine"]
    _need(m, "$.machine", ("cpu_model", "logical_cores", "physical_cores", "affinity", "os", "python", "threads",
                           "libraries", "load_average_start", "load_average_end"))
    _check(isinstance(m["cpu_model"], str) and m["cpu_model"], "$.machine.cpu_model", "a non-empty string", m["cpu_model"])
    _need(m["threads"], "$.machine.threads", ("requested", "onnxruntime_intra_op", "torch_intra_op", "env"))
    _check(m["threads"]["requested"] == s["threads"], "$.machine.threads.requested", s["threads"], m["threads"]["requested"])
    _check(isinstance(m["libraries"], dict) and all(isinstance(v, (str, type(None))) for v in m["libraries"].values())
           and "onnxruntime" in m["libraries"] and "numpy" in m["libraries"],
           "$.machine.libraries", "{name: version|null} with numpy and onnxruntime", m["libraries"])
    _need(doc["timer"], "$.timer", ("clock", "resolution_ns", "percentiles", "interleaved"))
    _need(doc["model"], "$.model", ("dir", "hidden", "layers"))
    lat = doc["latency"]
    _check(isinstance(lat, dict) and bool(lat), "$.latency", "a non-empty object", lat)
    for name, e in lat.items():
        _check(bool(_BACKEND.match(name)), f"$.latency[{name!r}]", "a name '<student|teacher|reference|pinned>.<backend>'", name)
        _latency_entry(e, f"$.latency[{name!r}]")
        _check(name.split(".")[0] == e["model"], f"$.latency[{name!r}].model", name.split(".")[0], e["model"])
    _check(isinstance(doc["costs"], dict), "$.costs", "an object", doc["costs"])
    if doc["costs"].get("status") == "unavailable":
        _check(isinstance(doc["costs"].get("reason"), str), "$.costs.reason", "a reason", doc["costs"].get("reason"))
    else:
        _need(doc["costs"], "$.costs", ("status", "student", "teacher", "reduction_pct"))
    arts = doc["artifacts"]
    _check(isinstance(arts, dict), "$.artifacts", "an object", arts)
    for k, a in arts.items():
        _need(a, f"$.artifacts[{k!r}]", ("file", "bytes"))
        _check(_int(a["bytes"]) and a["bytes"] >= 0, f"$.artifacts[{k!r}].bytes", "an int >= 0", a["bytes"])
    _check(doc["parity_manifest"] is None or isinstance(doc["parity_manifest"], dict), "$.parity_manifest",
           "an object or null", doc["parity_manifest"])
    _check(isinstance(doc["targets"], list), "$.targets", "a list", doc["targets"])
    for i, t in enumerate(doc["targets"]):
        _need(t, f"$.targets[{i}]", ("name", "target", "measured", "unit", "met", "note"))
        _check(t["met"] in (True, False, None), f"$.targets[{i}].met", "true|false|null", t["met"])
    if "accuracy" in doc:
        a = doc["accuracy"]
        _need(a, "$.accuracy", ("status",))
        _check(a["status"] in ("ok", "skipped", "mismatch"), "$.accuracy.status", "ok|skipped|mismatch", a["status"])
        if a["status"] == "ok":
            _need(a, "$.accuracy", ("joints", "student", "teacher"))
    if "pairs" in doc:  # the gate's pairs, alternating call by call (harness step 5); absent in records made before the paired gate
        _check(isinstance(doc["pairs"], dict), "$.pairs", "an object", doc["pairs"])
        for k, pr in doc["pairs"].items():
            a, sep, b = k.partition("/")
            _check(bool(sep) and a in lat and b in lat, f"$.pairs[{k!r}]", "'<backend>/<backend>' of this run", k)
            _need(pr, f"$.pairs[{k!r}]", ("runs", "num", "den"))
            for half in ("num", "den"):
                st = pr[half]
                _need(st, f"$.pairs[{k!r}].{half}", ("n", "min_us", "p10_us", "p50_us", "p90_us"))
                _check(st["n"] == pr["runs"], f"$.pairs[{k!r}].{half}.n", pr["runs"], st["n"])
                _nonneg(st, f"$.pairs[{k!r}].{half}", ("min_us", "p10_us", "p50_us", "p90_us"))
    if "per_sample" in doc:
        _need(doc["per_sample"], "$.per_sample", ("tick_samples", "phase_grid", "step_every_sample", "one_step_call_us"))
    if "multi_wearer" in doc:
        mw = doc["multi_wearer"]
        _need(mw, "$.multi_wearer", ("settings", "model_calls", "end_to_end", "real_time"))
        for n, r in mw["end_to_end"].items():
            _need(r, f"$.multi_wearer.end_to_end[{n!r}]", ("batched", "separate", "speedup", "bitwise_equal"))
            _check(r["bitwise_equal"] is True, f"$.multi_wearer.end_to_end[{n!r}].bitwise_equal",
                   "true (batched results must equal single-wearer results exactly)", r["bitwise_equal"])
    g = doc["gate"]
    if g is not None:
        _need(g, "$.gate", ("baseline", "threshold", "passed", "metrics"))
        _check(isinstance(g["passed"], bool), "$.gate.passed", "a bool", g["passed"])
        for i, c in enumerate(g["metrics"]):
            _need(c, f"$.gate.metrics[{i}]", ("metric", "baseline_ratio", "threshold", "limit", "measured_ratio",
                                             "passed", "message"))
        _check(g["passed"] == all(c["passed"] for c in g["metrics"]), "$.gate.passed",
               "the AND of its metrics' passed", g["passed"])
