"""Markdown tables of one bench document (what ``pdckd-bench`` prints)."""

from __future__ import annotations


def _f(v, fmt: str = ".1f", none: str = "–") -> str:
    return none if v is None else format(v, fmt)


def _int(v) -> str:
    return "–" if v is None else f"{int(v):,}"


def latency_table(doc: dict) -> str:
    s = doc["settings"]
    rows = [f"### Latency, batch 1 ({doc['mode']} mode, {s['threads']} threads, interleaved; µs per call)", "",
            "| backend | engine | per | n | p50 | p90 | p99 | min | cold start ms | "
            f"batch {s['batch']} items/s | parity max abs (vs) |",
            "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, e in doc["latency"].items():
        if e["status"] != "ok":
            rows.append(f"| {name} | {e['engine']} | {e['unit']} | {e['status']}: {e['reason']} |||||||||")
            continue
        b, c, t = e["batch1"], e["cold_start"], e["throughput"]
        par = e.get("parity")
        ptxt = f"{par['max_abs']:.1e} ({par['against'].split('.', 1)[1]})" if par else "(truth)"
        rows.append(f"| {name} | {e['engine']} | {e['unit']} | {b['n']} | {b['p50_us']:.1f} | {b['p90_us']:.1f} | "
                    f"{b['p99_us']:.1f} | {b['min_us']:.1f} | {c['total_ms']:.1f} | {t['items_per_s']:,.0f} | {ptxt} |")
    return "\n".join(rows)


def costs_table(doc: dict) -> str:
    c = doc["costs"]
    if c.get("status") == "unavailable":
        return f"### Params and FLOPs\n\nunavailable: {c['reason']}"
    rows = ["### Params and FLOPs (one cycle, batch 1, 101 steps)", "",
            "| model | params | deployed params | FLOPs (flop_counter) | FLOPs (analytic) | methods agree |",
            "|---|---:|---:|---:|---:|---|"]
    for name in ("teacher", "student"):
        m = c.get(name)
        if not m or m.get("status") != "ok":
            rows.append(f"| {name} | {(m or {}).get('reason', 'not measured')} |||||")
            continue
        fl = m["flops"]
        rows.append(f"| {name} | {_int(m['params'])} | {_int(m.get('params_deployed'))} | {_int(fl['flop_counter'])} | "
                    f"{_int(fl['analytic'])} | {'yes' if fl['agree'] else 'NO'} (rel. diff {fl['rel_diff']:.1e}) |")
    r = c.get("reduction_pct")
    if r:
        rows += ["", f"Reduction teacher -> student: parameters {r['params']:.2f} %, FLOPs {r['flops']:.2f} %"
                 + (f", deployed parameters {r['params_deployed']:.2f} %" if r.get("params_deployed") is not None else "")]
    return "\n".join(rows)


def artifacts_table(doc: dict) -> str:
    rows = ["### Artifacts on disk", "", "| artifact | file | bytes |", "|---|---|---:|"]
    for k, a in doc["artifacts"].items():
        rows.append(f"| {k} | {a['file']} | {a['bytes']:,} |")
    return "\n".join(rows)


def _max(v):
    return max(v) if isinstance(v, list) and v and all(isinstance(a, (int, float)) for a in v) else v


def parity_table(doc: dict) -> str:
    """The manifest's parity record (pdckd.export.parity.ParityReport), worst joint per check."""
    p = doc["parity_manifest"]
    if p is None:
        return "### Parity (manifest)\n\nno model directory"
    if not p:
        return "### Parity (manifest)\n\nnone recorded"
    rows = ["### Parity (from the manifest, verified at export; worst joint, N·m/kg)", "",
            "| check | value | passed |", "|---|---|---|"]
    for name, c in (p.get("fp32_vs_pytorch_unfolded") or {}).items():
        rows.append(f"| fp32 {name}: max abs vs PyTorch ({c.get('cycles')} cycles) | {_max(c.get('max_abs')):.2e} | "
                    f"{c.get('passed')} |")
    q = p.get("int8")
    if isinstance(q, dict):
        for k, label in (("max_abs_vs_fp32", "int8 max abs vs fp32"), ("rmse_increase_rel", "int8 RMSE increase (rel.)"),
                         ("r2_drop", "int8 R² drop"), ("weight_compression", "int8 weight matrices (fp32/int8 bytes)"),
                         ("compression", "int8 file (fp32/int8 bytes)")):
            if k in q:
                rows.append(f"| {label} | {_max(q[k]):.4g} | {q.get('passed')} |")
    rows.append(f"| all checks | {len(p.get('mismatches') or [])} mismatches | {p.get('passed')} |")
    return "\n".join(rows)


def targets_table(doc: dict) -> str:
    rows = ["### Targets (issue 6)", "", "| target | goal | measured | met | note |", "|---|---|---:|---|---|"]
    for t in doc["targets"]:
        met = {True: "yes", False: "**no**", None: "n/a"}[t["met"]]
        fmt = "+.4f" if t["unit"] == "ΔR²" else ".2f"  # R² margins are ~0.01: two decimals would read 0.01 or 0.00
        meas = "–" if t["measured"] is None else f"{t['measured']:{fmt}} {t['unit']}"
        rows.append(f"| {t['name']} | {t['target']} | {meas} | {met} | {t['note']} |")
    return "\n".join(rows)


def gate_table(doc: dict) -> str:
    g = doc["gate"]
    if g is None:
        return ""
    rows = [f"### Gate vs {g['baseline']}: {'PASSED' if g['passed'] else 'FAILED'}", "",
            "| metric | baseline | limit | measured | result |", "|---|---:|---:|---:|---|"]
    for c in g["metrics"]:
        rows.append(f"| {c['metric']} | {c['baseline_ratio']:.3f} | {c['limit']:.3f} | {_f(c['measured_ratio'], '.3f')} "
                    f"| {'ok' if c['passed'] else '**FAIL**'} |")
    pairs = doc.get("pairs") or {}
    if pairs:
        rows += ["", "Measured on each pair timed alone, alternating call by call ("
                 + ", ".join(f"{k}: {v['runs']} calls each" for k, v in pairs.items()) + ")."]
    return "\n".join(rows)


def machine_line(doc: dict) -> str:
    m = doc["machine"]
    libs = ", ".join(f"{k} {v}" for k, v in m["libraries"].items() if v)
    simd = m.get("simd")  # absent in records made before it was recorded
    cpu = m["cpu_model"] + (f" ({' '.join(simd)})" if simd else "")
    return (f"Machine: {cpu}, {m['logical_cores']} logical cores (affinity {m['affinity']}), "
            f"{m['os']}, Python {m['python']}; threads {m['threads']['requested']}; load average "
            f"{m['load_average_start']} -> {m['load_average_end']}. {libs}.")


def per_sample_table(doc: dict) -> str:
    p = doc.get("per_sample")
    if p is None:
        return ""
    rows = [f"### Per-sample path, one wearer (µs per 200 Hz sample, {p['tick_samples']}-sample packets, "
            f"{p['grid_steps_per_push_mean']:.1f} grid steps per packet; load {p['load_average_start']})", "",
            "| workload | path | p50 | p99 | min | speedup (p50) |", "|---|---|---:|---:|---:|---:|"]
    for name, label in (("phase_grid", "phase grid (as streaming runs it)"), ("step_every_sample", "one step per sample")):
        r = p[name]
        for k, path in (("old_us_per_sample", "old: one step call per step"), ("new_us_per_sample", "new: one call per packet")):
            s = r[k]
            sp = f"{r['speedup_p50']:.2f}x" if k.startswith("new") else ""
            rows.append(f"| {label} | {path} | {s['p50_us']:.2f} | {s['p99_us']:.2f} | {s['min_us']:.2f} | {sp} |")
    one = p["one_step_call_us"]
    rows += ["", "One step, batch 1, per call (µs p50): " + ", ".join(f"{k} {v['p50_us']:.1f}" for k, v in one.items())]
    return "\n".join(rows)


def multi_wearer_table(doc: dict) -> str:
    m = doc.get("multi_wearer")
    if m is None:
        return ""
    s = m["settings"]
    rows = [f"### Many wearers, one session ({s['tick_samples']}-sample ticks at 200 Hz, {s['threads']} thread; "
            f"load {m['load_average_start']} -> {m['load_average_end']})", "",
            "Model calls of one tick (all wearers complete a cycle / take their grid steps):", "",
            "| N | cycles/s batched | cycles/s separate | x | samples/s batched | samples/s separate (new) | "
            "samples/s separate (old path) | x vs old | tick model work x |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for n, r in m["model_calls"].items():
        c, sm = r["cycles_per_s"], r["samples_per_s"]
        rows.append(f"| {n} | {c['batched']:,.0f} | {c['separate']:,.0f} | {r['cycles_speedup']:.2f} | "
                    f"{sm['batched']:,.0f} | {sm['separate']:,.0f} | {sm['separate_old_path']:,.0f} | "
                    f"{r['steps_speedup_vs_old_path']:.2f} | {r['tick_model_speedup']:.2f} |")
    rows += ["", f"End to end ({s['seconds']:g} s of demo data per wearer, per-sample mode, segmentation included; "
                 f"least-time of {s.get('e2e_rounds', 1)} passes, more below 8 wearers: bench.multi.e2e_passes):", "",
             "| N | samples/s batched | samples/s separate | x (wall) | µs CPU/sample batched | separate | x (CPU) | "
             "wearers per core (CPU) | cycles/s batched | tick p50 / p99 ms batched | bitwise equal |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for n, r in m["end_to_end"].items():
        b, sp = r["batched"], r["separate"]
        cpu = (f"{b['us_cpu_per_sample']:.2f} | {sp['us_cpu_per_sample']:.2f} | {r['speedup_cpu']:.2f} | "
               f"{b['wearers_per_core']:,.0f}") if "speedup_cpu" in r else "– | – | – | –"
        rows.append(f"| {n} | {b['samples_per_s']:,.0f} | {sp['samples_per_s']:,.0f} | {r['speedup']:.2f} | {cpu} | "
                    f"{b['cycles_per_s']:,.1f} | "
                    f"{b['tick_ms']['p50_ms']:.2f} / {b['tick_ms']['p99_ms']:.2f} | {'yes' if r['bitwise_equal'] else '**NO**'} |")
    rt = m["real_time"]
    rows += ["", f"200 Hz wearers served in real time: {rt['wearers_one_core']:.0f} on one core, "
                 f"~{rt['wearers_two_cores']:.0f} on two ({rt['basis']})."]
    return "\n".join(rows)


def render(doc: dict) -> str:
    parts = [latency_table(doc), costs_table(doc), artifacts_table(doc), parity_table(doc), per_sample_table(doc),
             multi_wearer_table(doc), targets_table(doc), gate_table(doc), machine_line(doc)]
    return "\n\n".join(p for p in parts if p) + "\n"
