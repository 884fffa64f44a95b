"""The issue's latency targets, evaluated on one bench document (reported, never asserted in tests).

Each target is measured, not assumed: where a backend did not run, the target's ``met`` is None and
the note says why. Ratios compare p50s measured interleaved in the same run.
"""

from __future__ import annotations


def _p50(doc: dict, backend: str) -> float | None:
    e = doc["latency"].get(backend)
    return e["batch1"]["p50_us"] if e and e.get("status") == "ok" and "batch1" in e else None


def _why(doc: dict, *backends: str) -> str:
    for b in backends:
        e = doc["latency"].get(b)
        if not e or e.get("status") != "ok":
            return f"{b}: {e.get('status') if e else 'absent'} ({e.get('reason') if e else 'not in run'})"
    return ""


def _target(name: str, goal: str, measured: float | None, unit: str, met: bool | None, note: str) -> dict:
    return {"name": name, "target": goal, "measured": measured, "unit": unit, "met": met, "note": note}


def evaluate(doc: dict) -> list[dict]:
    out = []
    fp32 = _p50(doc, "student.ort_fp32")
    out.append(_target("student ort fp32 p50", "<= 500 us per cycle", fp32, "us",
                       None if fp32 is None else fp32 <= 500.0,
                       _why(doc, "student.ort_fp32") if fp32 is None else f"{fp32 / 500.0:.2f}x the target"))
    ov = _p50(doc, "student.openvino_f32")
    r = None if fp32 is None or ov is None else ov / fp32
    out.append(_target("ort fp32 faster than OpenVINO f32", "openvino p50 / ort p50 > 1", r, "x",
                       None if r is None else r > 1.0, _why(doc, "student.ort_fp32", "student.openvino_f32")))
    eager = _p50(doc, "student.torch_eager")
    r = None if fp32 is None or eager is None else eager / fp32
    out.append(_target("ort fp32 vs PyTorch eager", "eager p50 / ort p50 >= 4", r, "x",
                       None if r is None else r >= 4.0, _why(doc, "student.ort_fp32", "student.torch_eager")))
    # the teacher in its fastest engine that ran: the student must beat the best the teacher can do
    t_best = [(p, b) for b in ("teacher.ort_fp32", "teacher.torch_eager") if (p := _p50(doc, b)) is not None]
    if fp32 is not None and t_best:
        p, b = min(t_best)
        out.append(_target("student ort fp32 vs teacher", "teacher p50 / student p50 >= 2", p / fp32, "x",
                           p / fp32 >= 2.0, f"teacher's fastest backend: {b}"))
    else:
        out.append(_target("student ort fp32 vs teacher", "teacher p50 / student p50 >= 2", None, "x", None,
                           _why(doc, "student.ort_fp32", "teacher.torch_eager")))
    if eager is not None and (te := _p50(doc, "teacher.torch_eager")) is not None:
        out.append(_target("student vs teacher, both PyTorch eager", "teacher p50 / student p50 >= 2", te / eager,
                           "x", te / eager >= 2.0, "same engine on both sides: the architecture alone"))
    step = _p50(doc, "student.ort_step")
    out.append(_target("step model p50", "<= 30 us per sample", step, "us", None if step is None else step <= 30.0,
                       _why(doc, "student.ort_step") if step is None else f"{step / 30.0:.2f}x the target"))
    ps = doc.get("per_sample")
    if ps is not None:
        new = ps["phase_grid"]["new_us_per_sample"]["p50_us"]
        out.append(_target("per-sample path p50 (one wearer)", "<= 10 us per 200 Hz sample", new, "us", new <= 10.0,
                           f"old path {ps['phase_grid']['old_us_per_sample']['p50_us']:.1f} us in the same run; "
                           f"{ps['tick_samples']}-sample packets"))
    mw = doc.get("multi_wearer")
    if mw is not None and "32" in mw["model_calls"]:
        r = mw["model_calls"]["32"]["tick_model_speedup"]
        out.append(_target("N=32 wearers: batched vs separate calls", ">= 3x throughput", r, "x", r >= 3.0,
                           "a tick's model work (steps + 1/22 of a cycle per wearer), batched vs the old separate calls; "
                           f"end to end (segmentation included) {mw['end_to_end']['32']['speedup']:.2f}x"))
    cold_b = next((b for b in ("student.runtime", "student.ort_fp32")
                   if doc["latency"].get(b, {}).get("status") == "ok"), None)
    cold = doc["latency"][cold_b]["cold_start"]["total_ms"] if cold_b else None
    out.append(_target("cold start", "<= 100 ms (session creation + first call)", cold, "ms",
                       None if cold is None else cold <= 100.0,
                       f"{cold_b}, median of {doc['latency'][cold_b]['cold_start']['repeats']}" if cold_b
                       else _why(doc, "student.ort_fp32")))
    return out
