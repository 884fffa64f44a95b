"""``pdckd-bench pareto``: student hidden size vs latency and accuracy, to justify the default size.

    pdckd-bench pareto [--hidden 32 64 128 256] [--preset default] [--epochs 20] [--out runs/pareto]
    pdckd-bench pareto --checkpoints runs/h32/student.pt runs/h64/student.pt ...

Accuracy comes from trained students, one of two ways:

* train (default): ``pdckd.train.run`` per hidden size with the preset's data, teacher and loss
  weights and a small student epoch budget (``--epochs``, default 20; the teacher is trained once,
  in the first run directory, and reused by the others through its config key). Every size gets
  the same budget, so the comparison is fair even where no size has fully converged; state the
  budget when quoting the table. Runs are resumable (``--out`` keeps them).
* ``--checkpoints``: students trained elsewhere (e.g. the full ``pdckd-train`` runs); accuracy is
  the test R² that ``pdckd.train.run`` stored in each checkpoint (``metrics.test.student.r2``).

Latency: each student is folded and exported to its fp32 ONNX graph with the export stage's own
functions (``pdckd.export``: the same graph ``pdckd-export`` ships), and all sizes are timed in
onnxruntime at batch 1, interleaved in one run. Recommendation rule: the smallest hidden size
whose mean test R² is within ``--tolerance`` (default 0.01) of the best size's.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import timing
from .backends import OrtRunner, make_inputs
from .machine import load_average, machine_record

log = logging.getLogger(__name__)

SCHEMA = "pdckd-bench-pareto"
SCHEMA_VERSION = 1


class ParetoError(ValueError):
    """A checkpoint of the sweep is unusable (missing, no stored test metrics, duplicate size)."""


def test_r2(ckpt: dict, path: Path) -> list[float]:
    try:
        r2 = ckpt["metrics"]["test"]["student"]["r2"]
    except (KeyError, TypeError):
        raise ParetoError(f"{path}: checkpoint stores no test metrics (metrics.test.student.r2); train it with "
                          "pdckd-train, or let `pdckd-bench pareto` train the sweep") from None
    r2 = [float(v) for v in r2]
    if not r2 or not all(np.isfinite(r2)):
        raise ParetoError(f"{path}: test R² {r2!r} is empty or not finite")
    return r2


def export_fp32(student, path: Path, opset: int = 17) -> Path:
    """The fp32 graph pdckd-export ships (adapter folded, one GRU op, weights inline)."""
    from ..export.fold import FoldedStudent
    from ..export.onnx_export import export_sequence, save_inline
    from ..schema import SEQ_LEN

    return save_inline(export_sequence(FoldedStudent(student), opset=opset, seq_len=SEQ_LEN), path)


def train_sweep(hiddens: list[int], preset: str, epochs: int, out: Path, data_spec: str, variant: str,
                teacher_epochs: int | None) -> list[Path]:
    from dataclasses import replace

    from ..config import make_config
    from ..data.source import load_cycles
    from ..train import run

    paths: list[Path] = []
    teacher: Path | None = None
    data = desc = None
    for h in hiddens:
        cfg = make_config(preset, variant=variant, student_epochs=epochs, teacher_epochs=teacher_epochs)
        cfg = replace(cfg, student=replace(cfg.student, hidden=h))
        if data is None:
            data, desc = load_cycles(data_spec, size=cfg.data_size)
        d = out / f"h{h}"
        d.mkdir(parents=True, exist_ok=True)
        if teacher is not None and not (d / "teacher.pt").exists():
            shutil.copy2(teacher, d / "teacher.pt")  # same key and data: run() reuses it, no retraining
        if (d / "student.pt").is_file() and (d / "metrics.json").is_file() and \
                json.loads((d / "metrics.json").read_text()).get("run_key") == cfg.run_key():
            log.info("hidden %d: reusing finished run %s", h, d)
        else:
            print(f"pdckd-bench pareto: training hidden {h} ({epochs} student epochs, preset {preset})",
                  file=sys.stderr, flush=True)
            run(cfg, data, d, data_desc=desc)
        if teacher is None:  # trained here, or reused from models/ (then run() finds it there again)
            reused = json.loads((d / "metrics.json").read_text())["teacher"].get("reused")
            teacher = Path(reused) if reused else d / "teacher.pt"
        paths.append(d / "student.pt")
    return paths


def sweep(checkpoints: list[Path], threads: int, runs: int, tolerance: float) -> dict:
    import torch

    from ..checkpoint import load_student
    from ..flops import model_cost
    from .costs import onnx_param_count

    torch.set_num_threads(threads)
    rows, runners = [], {}
    x1 = make_inputs(1)
    with tempfile.TemporaryDirectory(prefix="pdckd-pareto-") as wd:
        for p in checkpoints:
            student, ck = load_student(p)
            h, layers = student.cfg.hidden, student.cfg.layers
            key = f"h{h}_l{layers}"
            if key in runners:
                raise ParetoError(f"{p}: a second checkpoint with hidden {h}, layers {layers}")
            onnx_path = export_fp32(student, Path(wd) / f"{key}.onnx")
            cost = model_cost(student)
            runners[key] = OrtRunner(onnx_path, threads)
            rows.append({"hidden": h, "layers": layers, "checkpoint": str(p), "params": cost.params,
                         "params_deployed": onnx_param_count(onnx_path), "flops": cost.flops,
                         "onnx_bytes": onnx_path.stat().st_size, "joints": list(ck["joints"]),
                         "r2": test_r2(ck, p), "key": key,
                         "train": {"preset": (ck.get("train") or {}).get("config", {}).get("preset"),
                                   "student_epochs": (ck.get("train") or {}).get("config", {}).get("student_epochs"),
                                   "variant": (ck.get("train") or {}).get("config", {}).get("variant")}})
        print(f"pdckd-bench pareto: timing {len(runners)} sizes, {runs} interleaved runs each",
              file=sys.stderr, flush=True)
        samples = timing.run_interleaved({k: (lambda r=r: r(x1)) for k, r in runners.items()}, runs,
                                         rounds=20, warmup=30)
    for r in rows:
        st = timing.summarize(samples[r.pop("key")])
        r.update(p50_us=st.p50_us, p99_us=st.p99_us, min_us=st.min_us, n=st.n, r2_mean=float(np.mean(r["r2"])))
    rows.sort(key=lambda r: (r["hidden"], r["layers"]))
    best = max(r["r2_mean"] for r in rows)
    ok = [r for r in rows if r["r2_mean"] >= best - tolerance]
    pick = min(ok, key=lambda r: r["params"])
    return {"rows": rows, "recommendation": {
        "hidden": pick["hidden"], "layers": pick["layers"], "tolerance": tolerance, "best_r2_mean": best,
        "rule": f"smallest student whose mean test R² is within {tolerance} of the best size's ({best:.4f})"}}


def render(doc: dict) -> str:
    rows = ["| hidden | layers | params | deployed params | MFLOPs | ort fp32 p50 µs | p99 µs | min µs | "
            + " | ".join(f"R² {j}" for j in doc["rows"][0]["joints"]) + " | mean R² |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|" + "---:|" * (len(doc["rows"][0]["joints"]) + 1)]
    for r in doc["rows"]:
        rows.append(f"| {r['hidden']} | {r['layers']} | {r['params']:,} | {r['params_deployed']:,} | "
                    f"{r['flops'] / 1e6:.2f} | {r['p50_us']:.1f} | {r['p99_us']:.1f} | {r['min_us']:.1f} | "
                    + " | ".join(f"{v:.3f}" for v in r["r2"]) + f" | {r['r2_mean']:.3f} |")
    rec = doc["recommendation"]
    return "\n".join(rows) + f"\n\nrecommended: hidden {rec['hidden']} ({rec['rule']})\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pdckd-bench pareto", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoints", type=Path, nargs="+", default=None, help="pre-trained student checkpoints")
    p.add_argument("--hidden", type=int, nargs="+", default=[32, 64, 128, 256], help="sizes to train (default 32 64 128 256)")
    p.add_argument("--preset", default="default", choices=("quick", "default", "paper"))
    p.add_argument("--epochs", type=int, default=20, help="student epochs per size when training (default 20)")
    p.add_argument("--teacher-epochs", type=int, default=None, help="teacher epochs (default: the preset's)")
    p.add_argument("--variant", default="M3", choices=("M0", "M1", "M2", "M3"))
    p.add_argument("--data", default="synthetic", help="'synthetic', a GaitCycles .npz or a Camargo folder")
    p.add_argument("--out", type=Path, default=Path("runs/pareto"), help="training runs go here (resumable)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=1000, help="timed batch-1 runs per size (default 1000)")
    p.add_argument("--tolerance", type=float, default=0.01, help="R² tolerance of the recommendation rule")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--png", type=Path, default=None)
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from ..errors import PdckdError

    try:
        if a.checkpoints:
            ckpts, source = a.checkpoints, {"source": "checkpoints"}
        else:
            if min(a.hidden) < 1 or a.epochs < 1:
                p.error("--hidden sizes and --epochs must be >= 1")
            ckpts = train_sweep(sorted(set(a.hidden)), a.preset, a.epochs, a.out, a.data, a.variant, a.teacher_epochs)
            source = {"source": "trained", "preset": a.preset, "student_epochs": a.epochs, "variant": a.variant,
                      "data": a.data, "out": str(a.out)}
        machine = machine_record(a.threads)
        res = sweep(ckpts, a.threads, a.runs, a.tolerance)
    except (PdckdError, ParetoError) as e:
        print(f"pdckd-bench pareto: error: {e}", file=sys.stderr)
        return 2
    machine["load_average_end"] = load_average()
    doc = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
           "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "accuracy": source,
           "settings": {"threads": a.threads, "runs": a.runs, "tolerance": a.tolerance}, "machine": machine, **res}
    print(render(doc))
    if a.json:
        from .cli import atomic_write_text

        atomic_write_text(a.json, json.dumps(doc, indent=2) + "\n")
        print(f"wrote {a.json}")
    if a.png:
        from .plot import pareto_png

        label = (f"{source['source']}: preset {a.preset}, {a.epochs} student epochs" if source["source"] == "trained"
                 else "pre-trained checkpoints")
        pareto_png(doc["rows"], a.png, title=f"student size sweep ({label}); batch 1, {a.threads} threads")
        print(f"wrote {a.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
