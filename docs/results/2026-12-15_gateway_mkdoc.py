"""Write docs/results/2026-12-15_gateway.md from the bench JSON and the tune JSONs (run from the repo root)."""
import json, sys
from pathlib import Path
from pdckd.bench.table import per_sample_table, multi_wearer_table, latency_table, machine_line

R = Path("docs/results")
doc = json.loads((R / "2026-12-15_gateway_bench.json").read_text())
tune = {k: json.loads((R / f"2026-12-15_tune_{k}.json").read_text()) for k in ("fp32_b1", "fp32_b32", "steps_b1", "steps_b32")}
loads = json.loads((R / "2026-12-15_tune_loads.json").read_text())
ps, mw = doc["per_sample"], doc["multi_wearer"]
mc32, e32 = mw["model_calls"]["32"], mw["end_to_end"]["32"]
m = doc["machine"]

def tune_table(rows, title):
    out = [f"**{title}**", "", "| setting | median ms | min ms | CPU ms/call |", "|---|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['setting']} | {r['ms_median']:.4f} | {r['ms_min']:.4f} | {r['cpu_ms_per_call']:.4f} |")
    return "\n".join(out)

pg, es = ps["phase_grid"], ps["step_every_sample"]
L = [f"# Gateway runtime (issue 14): many wearers, per-sample path, thread default — {doc['created_utc'][:10]}", "",
     f"Machine: {m['cpu_model']}, {m['logical_cores']} logical cores, shared with other engineers' jobs "
     f"(load average {m['load_average_start']} at the start of the bench, {m['load_average_end']} at its end; "
     f"gateway sections {mw['load_average_start']} -> {mw['load_average_end']}). onnxruntime {m['libraries'].get('onnxruntime')}, "
     f"numpy {m['libraries'].get('numpy')}, Python {m['python']}. Absolute figures move with the load; the ratios are "
     "measured inside one run (interleaved) and are what to read.", "",
     "Reproduce:", "", "```bash",
     "pdckd-bench --model models/ --json docs/results/2026-12-15_gateway_bench.json --png docs/results/2026-12-15_gateway_latency.png",
     "python -m pdckd.runtime.tune models/ --batch 1 --json docs/results/2026-12-15_tune_fp32_b1.json   # and --batch 32, --variant steps",
     "python docs/results/2026-12-15_gateway_mkdoc.py   # this note, from those JSON files",
     "```", "",
     "Raw: `2026-12-15_gateway_bench.json` (sections `per_sample`, `multi_wearer`), plot `2026-12-15_gateway_latency_gateway.png`.", "",
     "## Per-sample path, one wearer", "",
     f"Old path = what StreamingEstimator ran before this change: one `student_step.onnx` call (IOBinding, ping-pong state) "
     f"per phase-grid step. New path = the grid steps of a push recorded on a tape and run as one call of "
     f"`student_steps.onnx` (bitwise the same outputs). Workload: the pushes a 30 s demo stream produces in "
     f"{ps['tick_samples']}-sample packets ({ps['grid_steps_per_push_mean']:.1f} grid steps per packet on average, "
     f"{ps['pushes_recorded']} packets, replayed in turn). µs per 200 Hz sample of model work:", "",
     "| workload | old p50 | old p99 | old min | new p50 | new p99 | new min | speedup (p50) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
for name, r in (("phase grid (as streaming runs it)", pg), ("one step per sample (the bench's student.ort_step workload)", es)):
    o, n = r["old_us_per_sample"], r["new_us_per_sample"]
    L.append(f"| {name} | {o['p50_us']:.2f} | {o['p99_us']:.2f} | {o['min_us']:.2f} | {n['p50_us']:.2f} | {n['p99_us']:.2f} | "
             f"{n['min_us']:.2f} | {r['speedup_p50']:.2f}x |")
one = ps["one_step_call_us"]
L += ["", f"Target ≤ 10 µs p50: met ({pg['new_us_per_sample']['p50_us']:.2f} µs). Per call, batch 1, one step (µs p50 / min): "
      + ", ".join(f"{k} {v['p50_us']:.1f} / {v['min_us']:.1f}" for k, v in one.items())
      + ". Profile of the old call: ~10 µs of the ~15 µs is onnxruntime's per-run overhead (12-node graph; a 6-node "
        "graph only saved ~1 µs; IOBinding vs `session.run` ~0.5 µs; a `RunOptions` object passed per run made it 4x "
        "slower), the GRU arithmetic ~1-3 µs: so the fix is fewer calls, not a leaner call. "
        "The price: a push that carries a single grid step pays one steps-model call (~25 µs, vs ~15 µs for the old "
        "step call), i.e. packets of one sample are slower than before; from two samples per packet on the new path "
        "is faster.", "",
      "## Many wearers on one session", "",
      multi_wearer_table(doc).split("\n", 2)[2], "",
      f"Reading: the issue's target (≥ 3x the throughput of separate calls at N = 32) is met for the model work of a "
      f"tick: {mc32['tick_model_speedup']:.2f}x (steps of all wearers in one call vs one call per step per wearer, plus "
      f"1/22 of a cycle per wearer per tick, a ~1.1 s stride being 22 ticks of 50 ms: cycles batched {mc32['cycles_speedup']:.2f}x, "
      f"steps {mc32['steps_speedup_vs_old_path']:.2f}x vs the old path and {mc32['steps_speedup_vs_separate']:.2f}x vs one "
      f"new steps call per wearer; across the six bench runs of this session, load 1.7-4.3 and the code settling, "
      f"this figure ranged 3.03-6.88x; the committed JSON is the last run). End to end it is not: {e32['speedup']:.2f}x at N = 32, because the per-sample Python "
      "of each wearer's stream (checks, heel-strike state machine, phase-grid interpolation, ~5-10 µs per sample) is "
      "the same whether the model calls are batched or not, and is now the larger part (vectorising that per-sample "
      "Python across wearers is the next step for end-to-end throughput). Batching the cycles is worth "
      "1.4-1.7x (the GRU's arithmetic is most of a cycle's 0.3 ms); a batch above 16 cycles gets slower per cycle "
      "(274 µs at batch 1, 173 at 16, 178 at 32, 205 at 128, min of 5 rounds), so MultiStreamEstimator splits a "
      "tick's cycles into calls of 16. At N = 1 the end-to-end figures of the two are the same work, and their "
      "ratio (0.8-1.1x over the runs) is the noise of this shared machine plus MultiStreamEstimator's few µs of "
      "per-tick bookkeeping: for one wearer use StreamingEstimator.", "",
      f"Real time: {mw['real_time']['wearers_one_core']:.0f} wearers at 200 Hz on one core in this run, about "
      f"{mw['real_time']['wearers_two_cores']:.0f} on the two cores ({mw['real_time']['basis']}). Every end-to-end "
      "result (cycle torques and per-sample torques, every wearer, every tick) was bitwise equal to the "
      "single-wearer estimator's in the same run.", "",
      "## Thread default (`python -m pdckd.runtime.tune`)", "",
      f"Each setting a single-factor change from the new default (1 intra-op thread; `intra_op_threads=2` is the old "
      f"default); load average before/after each of the four runs {loads}. Interleaved rounds, median of 9:", "",
      tune_table(tune["fp32_b1"], "student.onnx, batch 1"), "", tune_table(tune["fp32_b32"], "student.onnx, batch 32"), "",
      tune_table(tune["steps_b1"], "student_steps.onnx, 1 row x 5 steps"), "",
      tune_table(tune["steps_b32"], "student_steps.onnx, 32 rows x 5 steps"), "",
      "Decision: 1 intra-op thread is the default (`SessionSettings().intra_op_threads`, used by TorqueEstimator, "
      "the streaming estimators, the export's latency figure and the bench): at batch 1 it is as fast as 2 by the "
      "minimum and costs the same CPU, issue 14 measured 437 vs 495 µs (1 vs 2) isolated, and on a shared CPU the "
      "second thread is many times slower at batch 32. Retune on the target device: "
      "`python -m pdckd.runtime.tune models/ [--batch N] [--variant steps]`, then pass `threads=`.", "",
      "## Whole bench of this run", "", latency_table(doc), "", machine_line(doc), ""]
(R / "2026-12-15_gateway.md").write_text("\n".join(L))
print("wrote", R / "2026-12-15_gateway.md")
