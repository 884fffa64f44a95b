"""Measure every export variant side by side: the evidence behind the choices the export makes.

    python -m pdckd.export.sweep CHECKPOINT [--data synthetic|PATH] [--runs 300] [--threads 2] [--json PATH]

Builds, in a temporary directory, the fp32 model (ONNX GRU op), the MatMul-form GRU in both forms
(fp32), and the int8 variants (dynamic scan: per-tensor / per-channel (the default) / per-channel with
an fp32 head; dynamic unrolled; static QDQ unrolled; all per-channel unless named),
then reports per variant: file bytes, max |error| vs the fp32 GRU-op model, RMSE and R^2 vs the labels
on the validation cycles (mean over joints, and the worst joint's change vs fp32), and batch-1
latency over one 101-step cycle (interleaved, p50/p99). Nothing is written except ``--json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from pdckd.core.checkpoint import load_student
from pdckd.io import atomic_write_json
from pdckd.schema import SEQ_LEN

from . import gru_ops, latency, onnx_export, parity, quantize
from .cycles import resolve_cycles
from .fold import FoldedStudent, folded_weights


def build_variants(student, d: Path, calib_x: np.ndarray, opset: int = 17) -> dict[str, Path]:
    folded = FoldedStudent(student)
    w = folded_weights(folded)
    paths = {"fp32_gru_op": onnx_export.save_inline(onnx_export.export_sequence(folded, opset=opset, seq_len=SEQ_LEN),
                                                    d / "fp32_gru_op.onnx")}
    mm = {f: gru_ops.build_matmul_gru(w, form=f, seq_len=SEQ_LEN, opset=opset) for f in gru_ops.FORMS}
    for f, m in mm.items():
        paths[f"fp32_matmul_{f}"] = onnx_export.save_inline(m, d / f"fp32_matmul_{f}.onnx")
    q = quantize.quantize_dynamic_int8
    paths["int8_dyn_scan_per_tensor"] = q(mm["scan"], d / "i8_pt.onnx", per_channel=False)
    paths["int8_dyn_scan"] = q(mm["scan"], d / "i8.onnx")  # the export default: per-channel, head int8
    paths["int8_dyn_scan_fp32_head"] = q(mm["scan"], d / "i8_fh.onnx", head_int8=False)
    paths["int8_dyn_unrolled"] = q(mm["unrolled"], d / "i8_unrolled.onnx")
    paths["int8_static_unrolled"] = quantize.quantize_static_int8(mm["unrolled"], d / "i8_static.onnx", calib_x)
    for p in paths.values():
        onnx_export.check_onnx(p)
    return paths


def sweep(checkpoint: Path, student, cycles, *, runs: int, threads: int, max_val: int | None, calib: int) -> dict:
    """Every variant of ``student`` (loaded from ``checkpoint``, named in the record) built, verified
    on ``cycles``' val split and timed."""
    val = cycles.select("val")
    n = len(val) if max_val is None else min(max_val, len(val))
    x, y = np.ascontiguousarray(val.x[:n]), np.ascontiguousarray(val.y[:n])
    calib_x = np.ascontiguousarray(cycles.select("train").x[:calib])
    with tempfile.TemporaryDirectory(prefix="pdckd-sweep-") as tmp:
        paths = build_variants(student, Path(tmp), calib_x)
        preds = {k: parity.run_sequence(parity.session(p), x, batch=1 if k.startswith("int8") else 256)
                 for k, p in paths.items()}  # int8 at batch 1, as the export evaluates it (per-call scales)
        lat, _ = latency.measure({k: (p, {"imu": x[:1]}) for k, p in paths.items()}, runs=runs, threads=threads)
        sizes = {k: p.stat().st_size for k, p in paths.items()}
    ref = preds["fp32_gru_op"]
    r_ref, q_ref = parity.rmse_per_joint(ref, y), parity.r2_per_joint(ref, y)
    rows = {}
    for k, p in preds.items():
        r, q = parity.rmse_per_joint(p, y), parity.r2_per_joint(p, y)
        rows[k] = {"bytes": sizes[k], "compression": sizes["fp32_gru_op"] / sizes[k],
                   "max_abs_vs_fp32": max(parity.max_abs_per_joint(p, ref)), "rmse": r, "r2": q,
                   "rmse_increase_rel_worst": max((a - b) / b for a, b in zip(r, r_ref)),
                   "r2_drop_worst": max(b - a for a, b in zip(q, q_ref)),
                   "p50_ms": lat[k]["p50_ms"], "p99_ms": lat[k]["p99_ms"]}
    return {"checkpoint": str(checkpoint), "hidden": student.cfg.hidden, "layers": student.cfg.layers,
            "n_val_cycles": n, "runs": runs, "threads": threads, "variants": rows}


def table(res: dict) -> str:
    lines = [f"{res['checkpoint']}: hidden {res['hidden']}, {res['n_val_cycles']} val cycles, batch-1 latency "
             f"({res['threads']} threads, {res['runs']} interleaved runs)", "",
             "| variant | bytes | x smaller | max abs vs fp32 | RMSE (mean) | R2 (mean) | RMSE +% worst joint | "
             "R2 drop worst | p50 ms | p99 ms |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for k, v in res["variants"].items():
        lines.append(f"| {k} | {v['bytes']} | {v['compression']:.2f} | {v['max_abs_vs_fp32']:.2e} | "
                     f"{np.mean(v['rmse']):.4f} | {np.mean(v['r2']):.4f} | {100 * v['rmse_increase_rel_worst']:.2f} | "
                     f"{v['r2_drop_worst']:.4f} | {v['p50_ms']:.3f} | {v['p99_ms']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pdckd.export.sweep", description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--data", default=None, help="'synthetic' or a path (default: the checkpoint's data)")
    ap.add_argument("--size", default=None)
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-val-cycles", type=int, default=None)
    ap.add_argument("--calib-cycles", type=int, default=64)
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    a = ap.parse_args(argv)
    student, ck = load_student(a.checkpoint)  # one read: the model and the data it names
    cycles, _ = resolve_cycles(ck, a.data, size=a.size)
    res = sweep(a.checkpoint, student, cycles, runs=a.runs, threads=a.threads, max_val=a.max_val_cycles, calib=a.calib_cycles)
    print(table(res))
    if a.json:
        atomic_write_json(a.json, res)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
