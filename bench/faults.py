"""``pdckd-bench faults``: does the runtime know when not to answer? (issue 26)

    pdckd-bench faults --model DIR [--data synthetic] [--size default] [--out runs/faults] [--runs 300]

On the held-out *test* cycles of the data (the default synthetic set unless ``--data``), every fault
of :mod:`pdckd.bench.faultgen` is applied to every cycle, and two detectors are asked to flag them:

* **before**: the runtime's OOD score alone (largest per-channel |z| against the training stats),
  its threshold set here at the 99th percentile of the clean *validation* cycles (1 % false alarms);
* **after**: the export's fault detector (pdckd.runtime.faults; its threshold was fixed at export
  on the same clean validation cycles at 1 % false alarms).

A cycle ``predict`` refuses (values beyond the sensors' full scale, e.g. deg/s read as rad/s)
counts as detected by both: the runtime does not answer it. Per fault: the detection rate, and the
torque error (RMSE per joint vs the cycle's labels, N*m/kg) of the cycles that slip through
undetected (non-gait faults: no label applies, so n/a). The clean test row is the held-out false
alarm rate. Cost: time per cycle of the detector vs the model, interleaved (pdckd.timing; see cost()).
Writes ``faults.json`` and ``faults.md`` into ``--out`` and prints the table.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from pdckd.io import atomic_write_json, atomic_write_text
from pdckd.timing import run_interleaved, summarize

from .errors import BenchError
from .faultgen import FAULTS, TARGETS, apply
from .machine import machine_record

log = logging.getLogger(__name__)

NON_GAIT = ("standing", "random_motion")


def _rmse(y: np.ndarray, ref: np.ndarray) -> list[float] | None:
    if y.shape[0] == 0:
        return None
    return np.sqrt(((y - ref) ** 2).mean(axis=(0, 1))).astype(float).round(4).tolist()


def evaluate(est, val_x: np.ndarray, test_x: np.ndarray, test_y: np.ndarray, *, seed: int = 0,
             far: float = 0.01) -> dict:
    """Detection rates before/after per fault (see the module docstring). est: a TorqueEstimator with a detector."""
    if est.detector is None:
        raise BenchError(f"{est.manifest.directory}: the export has no fault detector; add one with "
                         f"`python -m pdckd.export.detector {est.manifest.directory}` (or re-export)")
    stats = est.manifest.input_stats
    ood_thr = float(np.quantile(stats.scores(np.asarray(val_x, np.float32)), 1 - far))
    rows = {}
    for name in ("clean", *FAULTS):
        x = np.asarray(test_x, np.float32) if name == "clean" else apply(name, test_x, seed)
        refused = (np.abs(x) > est._limits).any(axis=(1, 2))  # (N,) predict raises InvalidInputError on these
        ok = ~refused
        xa = np.ascontiguousarray(x[ok])
        y = est.predict_checked(xa) if xa.shape[0] else np.empty((0,) + test_y.shape[1:], np.float32)
        st = est.cycle_status(xa, y)
        after = np.zeros(len(x), bool)
        after[ok] = [s.suspect for s in st]
        before = np.zeros(len(x), bool)
        before[ok] = stats.scores(xa) > ood_thr if xa.shape[0] else []
        reasons: dict[str, int] = {}
        for s in st:
            for r in s.reasons:
                reasons[r] = reasons.get(r, 0) + 1
        yl = np.asarray(test_y, np.float32)[ok]
        gait = name not in NON_GAIT
        row = {"cycles": int(len(x)), "refused_full_scale": float(refused.mean()),
               "group": "clean" if name == "clean" else FAULTS[name][1],
               "before": {"detected": float((refused | before).mean()),
                          "slip_rmse": _rmse(y[~before[ok]], yl[~before[ok]]) if gait else None},
               "after": {"detected": float((refused | after).mean()),
                         "slip_rmse": _rmse(y[~after[ok]], yl[~after[ok]]) if gait else None},
               "reasons": reasons}
        tgt = TARGETS.get(row["group"])
        row["target"] = tgt
        row["meets_target"] = None if tgt is None else bool(row["after"]["detected"] >= tgt)
        rows[name] = row
        log.info("%-18s before %.3f after %.3f", name, row["before"]["detected"], row["after"]["detected"])
    return {"ood_threshold_before": ood_thr, "far": far, "rows": rows}


def _plain_session(est):
    """A session of the estimator's graph without the fused fault nodes (the model alone), under the
    estimator's settings; None when its graph has none (then the estimator's own session is the model)."""
    if est._fused_names is None:
        return None
    import onnx

    from pdckd.export.fault_graph import strip_fault_outputs
    from pdckd.runtime.session import open_session

    plain = strip_fault_outputs(onnx.load_from_string(est.model_file.data))
    return open_session(plain.SerializeToString(), est.settings, name=f"{est.path} without the fault nodes")


def cost(est, x: np.ndarray, runs: int = 300, batch: int = 32) -> dict:
    """Per-cycle time of the model and of the detector, interleaved: at batch 1 (a stream's cycle as
    it completes) and at ``batch`` cycles per call (a gateway's push of many wearers).

    ``model``: the model graph alone (the fused fault nodes stripped: what predict cost before them),
    with the runtime's output checks. ``model_and_detector``: what the runtime does per cycle with the
    detector: ``predict_fused`` (one session call: torque and the fault quantities) and
    ``cycle_status`` from them, the two alternating call by call. The detector's cost is the
    difference of the two p50s, beside the difference of the minima and the median of the paired
    (neighbouring-call) differences, which a shared machine's load disturbs less. ``numpy_detector``: ``cycle_status`` with the
    quantities computed in numpy instead (exports without the fused graph; the cost before issue 26's
    fusion), timed on its own."""
    plain = _plain_session(est)
    name, out = est.manifest.input_name, est.manifest.output_name
    res = {}
    for b in (1, batch):
        xb = np.ascontiguousarray(x[:b].astype(np.float32))  # (b, T, C)
        yb = est.predict_checked(xb)
        if plain is not None:
            np.testing.assert_array_equal(plain.run([out], {name: xb})[0], yb)  # the model alone gives the same torque
            model = lambda: est._checked_output(plain.run([out], {name: xb})[0], xb)  # noqa: E731
        else:
            model = lambda: est.predict_checked(xb)  # noqa: E731

        def both():
            y, fq = est.predict_fused(xb)
            return est.cycle_status(xb, y, fq)

        n = max(20, runs // b)
        # strict alternation (blocks of one call): the k-th calls of the two workloads are neighbours
        # in time, so their difference cancels the shared machine's load at that moment
        t = run_interleaved({"model": model, "model_and_detector": both}, n, rounds=n, warmup=10)
        t.update(run_interleaved({"numpy_detector": lambda: est.cycle_status(xb, yb)}, n, rounds=1, warmup=10))
        s = {k: summarize(v).to_dict() for k, v in t.items()}
        det_p50 = s["model_and_detector"]["p50_us"] - s["model"]["p50_us"]
        det_min = s["model_and_detector"]["min_us"] - s["model"]["min_us"]
        paired = float(np.median(t["model_and_detector"] - t["model"])) / 1e3  # µs
        res[f"batch_{b}"] = {**s, "cycles_per_call": b, "fused": plain is not None,
                             "detector_paired_median_us_per_cycle": paired / b,
                             "model_us_per_cycle": s["model"]["p50_us"] / b,
                             "detector_us_per_cycle": det_p50 / b, "detector_min_us_per_cycle": det_min / b,
                             "numpy_detector_us_per_cycle": s["numpy_detector"]["p50_us"] / b,
                             "ratio_p50": det_p50 / s["model"]["p50_us"],
                             "ratio_min": det_min / s["model"]["min_us"]}
    res["target_ratio"] = 0.20
    res["definition"] = ("detector = p50(predict_fused + cycle_status) - p50(model graph alone); ratio = detector / "
                         "model; ratio_min the same with minima")
    return res


def markdown(res: dict) -> str:
    rows = res["rows"]
    out = ["| input | group (target) | refused (full scale) | detected before (OOD only) | detected after | "
           "slip RMSE after hip/knee/ankle (N·m/kg) | reasons (after) |", "|---|---|---:|---:|---:|---|---|"]
    for name, r in rows.items():
        tgt = f"{r['group']} (≥ {100 * r['target']:.0f} %)" if r["target"] else r["group"]
        rm = r["after"]["slip_rmse"]
        rm = "n/a (non-gait)" if name in NON_GAIT else "none slip" if rm is None else " / ".join(f"{v:.2f}" for v in rm)
        top = ", ".join(f"{k} {v}" for k, v in sorted(r["reasons"].items(), key=lambda kv: -kv[1])[:4])
        label = "clean (false alarms)" if name == "clean" else name
        out.append(f"| {label} | {tgt} | {100 * r['refused_full_scale']:.1f} % | {100 * r['before']['detected']:.1f} % | "
                   f"{100 * r['after']['detected']:.1f} % | {rm} | {top} |")
    c = res.get("cost")
    if c:
        out.append("")
        for k, v in c.items():
            if k.startswith("batch_"):
                out.append(f"Cost per cycle at {v['cycles_per_call']} cycle(s) per call (p50): model "
                           f"{v['model_us_per_cycle']:.1f} µs, detector {v['detector_us_per_cycle']:.1f} µs = "
                           f"{100 * v['ratio_p50']:.1f} % of the model's (target ≤ 20 %; minima: "
                           f"{v['detector_min_us_per_cycle']:.1f} µs = {100 * v['ratio_min']:.1f} %; paired median "
                           f"{v['detector_paired_median_us_per_cycle']:.1f} µs; "
                           f"{'fused into the model graph' if v['fused'] else 'numpy'}; the numpy path "
                           f"{v['numpy_detector_us_per_cycle']:.1f} µs).")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pdckd-bench faults", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="exported model directory (with fault_detector.json)")
    ap.add_argument("--data", default="synthetic", help="synthetic (default set), a GaitCycles .npz or a Camargo folder")
    ap.add_argument("--size", default="default")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random faults (standing, random motion)")
    ap.add_argument("--runs", type=int, default=300, help="timed runs per workload for the cost")
    ap.add_argument("--max-cycles", type=int, default=None, help="use at most this many test cycles")
    ap.add_argument("--out", default="runs/faults")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from pdckd.data.source import load_cycles
    from pdckd.runtime import TorqueEstimator

    cycles, desc = load_cycles(a.data, size=a.size) if a.data == "synthetic" else load_cycles(a.data)
    va, te = cycles.select("val"), cycles.select("test")
    if len(te) == 0 or len(va) == 0:
        raise BenchError(f"data {a.data!r}: needs val and test cycles, got {len(va)} / {len(te)}")
    n = len(te) if a.max_cycles is None else min(a.max_cycles, len(te))
    est = TorqueEstimator(a.model, threads=1)
    machine = machine_record(1)
    res = evaluate(est, va.x, te.x[:n], te.y[:n], seed=a.seed)
    res["cost"] = cost(est, te.x[:n], a.runs)
    res.update({"data": {k: v for k, v in desc.items() if k != "report"}, "test_cycles": n, "val_cycles": len(va),
                "model": str(a.model), "detector": est.manifest.raw.get("detector"), "machine": machine,
                "command": "pdckd-bench faults " + " ".join(argv if argv is not None else sys.argv[2:])})
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "faults.json", res)
    md = markdown(res)
    atomic_write_text(out / "faults.md", md)
    print(md)
    print(f"wrote {out / 'faults.json'} and {out / 'faults.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
