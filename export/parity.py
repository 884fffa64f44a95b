"""Numerical verification of the exported artifacts on validation cycles.

Every fp32 path is compared with the *unfolded* PyTorch student (the model that was trained):

    PyTorch folded | onnxruntime fp32 (GRU op) | ONNX reference evaluator (independent numpy
    implementation, a few cycles) | step model rolled over each cycle | MatMul-form graph (fp32,
    the graph that is quantised)

by the maximum absolute error per joint (N*m/kg). The int8 model is judged against the labels:
its RMSE and R^2 per joint versus those of onnxruntime fp32, and the bytes of its weight matrices
versus fp32's (the file ratio is reported beside it: a Scan graph's fixed ~8 KB of structure and the
fp32 biases make the file ratio fall with the model's size, 2.65x at hidden 64, while the matrices
stay ~3.9x smaller at every size; the check is there to catch weights that were not quantised).
Every failed check is collected; the caller raises one ParityError listing all of them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from pdckd.runtime.session import DEFAULT, open_session
from pdckd.schema import JOINTS


@dataclass(frozen=True)
class Budget:
    """Pass/fail limits (issue 4)."""

    fp32_max_abs: float = 1e-4  # N*m/kg, per joint, every fp32 path vs PyTorch unfolded
    int8_rmse_rel: float = 0.02  # int8 RMSE vs labels may exceed fp32's by at most 2 % (relative), per joint
    int8_r2_drop: float = 0.005  # int8 R^2 vs labels may be at most 0.005 below fp32's, per joint
    int8_min_compression: float = 3.0  # fp32 / int8 bytes of the weight matrices (matrix_bytes)


def session(path: str | Path, threads: int = 1) -> ort.InferenceSession:
    """The session the runtime would build for this file (pdckd.runtime.session), ``threads`` intra-op
    threads: parity and latency are checked under the settings the artifacts will run with."""
    return open_session(path, DEFAULT.with_threads(threads))


def run_sequence(sess: ort.InferenceSession, x: np.ndarray, batch: int = 256) -> np.ndarray:
    """(N, T, C) -> (N, T, J) through a sequence model, in batches."""
    name = sess.get_inputs()[0].name
    return np.concatenate([sess.run(None, {name: x[i:i + batch]})[0] for i in range(0, len(x), batch)], axis=0)


def roll_step(sess: ort.InferenceSession, x: np.ndarray, layers: int, hidden: int) -> np.ndarray:
    """Roll the step model over each cycle from a zero state: (N, T, C) -> (N, T, J)."""
    h = np.zeros((layers, x.shape[0], hidden), np.float32)  # (L, N, H)
    out = []
    for t in range(x.shape[1]):
        y, h = sess.run(None, {"imu": np.ascontiguousarray(x[:, t]), "h_in": h})  # (N, J), (L, N, H)
        out.append(y)
    return np.stack(out, axis=1)


def run_reference(model: onnx.ModelProto, x: np.ndarray) -> np.ndarray:
    from onnx.reference import ReferenceEvaluator

    return ReferenceEvaluator(model).run(None, {"imu": x})[0]


@torch.no_grad()
def run_torch(module: torch.nn.Module, x: np.ndarray, batch: int = 256) -> np.ndarray:
    """(N, T, C) -> (N, T, J) in PyTorch, on one intra-op thread.

    With torch's default two threads on a shared 2-core machine, OpenMP threads spin-wait on each
    other while other processes run, and nn.GRU was many times slower than on one thread (measured:
    docs/results/2026-12-17_docstring_measurements.md#pdckdexportparity).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return np.concatenate([module(torch.from_numpy(x[i:i + batch])).numpy() for i in range(0, len(x), batch)], axis=0)
    finally:
        torch.set_num_threads(threads)


def max_abs_per_joint(a: np.ndarray, b: np.ndarray) -> list[float]:
    return [float(v) for v in np.abs(a.astype(np.float64) - b.astype(np.float64)).reshape(-1, a.shape[-1]).max(axis=0)]


def rmse_per_joint(pred: np.ndarray, y: np.ndarray) -> list[float]:
    e = (pred.astype(np.float64) - y.astype(np.float64)).reshape(-1, y.shape[-1])
    return [float(v) for v in np.sqrt((e ** 2).mean(axis=0))]


def r2_per_joint(pred: np.ndarray, y: np.ndarray) -> list[float]:
    """R^2 = 1 - SS_res / SS_tot over every (cycle, time) sample of a joint."""
    p = pred.astype(np.float64).reshape(-1, y.shape[-1])
    t = y.astype(np.float64).reshape(-1, y.shape[-1])
    ss_res = ((p - t) ** 2).sum(axis=0)
    ss_tot = ((t - t.mean(axis=0)) ** 2).sum(axis=0)
    return [float(v) for v in 1.0 - ss_res / np.maximum(ss_tot, np.finfo(np.float64).tiny)]


@dataclass
class ParityReport:
    n_cycles: int
    n_reference_cycles: int
    budget: Budget
    fp32: dict[str, dict] = field(default_factory=dict)  # path -> {"max_abs": [J], "passed": bool, "cycles": n}
    accuracy: dict[str, dict] = field(default_factory=dict)  # variant -> {"rmse": [J], "r2": [J]}
    int8: dict | None = None
    fused: dict[str, dict] = field(default_factory=dict)  # variant -> fault_graph.check_fused's record
    mismatches: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"joints": list(JOINTS), "n_val_cycles": self.n_cycles, "n_reference_cycles": self.n_reference_cycles,
                "budget": asdict(self.budget), "fp32_vs_pytorch_unfolded": self.fp32, "accuracy_vs_labels": self.accuracy,
                "int8": self.int8, "int8_eval_batch": 1, **({"fault_quantities_fused": self.fused} if self.fused else {}),
                "passed": not self.mismatches, "mismatches": list(self.mismatches)}


def _fmt(v: list[float]) -> str:
    return ", ".join(f"{j} {x:.3g}" for j, x in zip(JOINTS, v))


def check_fp32(report: ParityReport, name: str, pred: np.ndarray, ref: np.ndarray) -> None:
    err = max_abs_per_joint(pred, ref)
    ok = all(np.isfinite(e) and e <= report.budget.fp32_max_abs for e in err)
    report.fp32[name] = {"max_abs": err, "cycles": int(pred.shape[0]), "passed": ok}
    if not ok:
        report.mismatches.append(f"{name}: max |error| vs PyTorch (unfolded) {_fmt(err)} N*m/kg "
                                 f"exceeds {report.budget.fp32_max_abs:g} over {pred.shape[0]} cycles")


def matrix_bytes(model: onnx.ModelProto) -> int:
    """Bytes of the weight matrices: initializers with two or more axes longer than 1, in the graph
    and every subgraph (a Scan body holds the recurrent matrix). Biases (the GRU op's (1, 6H) too),
    scales and zero points have at most one. The fault detector's fused constants (``fault.*``,
    pdckd.export.fault_graph: 0/1 selection matrices, the same fp32 bytes in both variants) are not
    the model's weights and are left out: the check is whether the model's matrices were quantised."""
    from .fault_graph import PREFIX

    def walk(g: onnx.GraphProto) -> int:
        n = sum(onnx.numpy_helper.to_array(t).nbytes for t in g.initializer
                if sum(d > 1 for d in t.dims) >= 2 and not t.name.startswith(PREFIX))
        return n + sum(walk(a.g) for node in g.node for a in node.attribute if a.type == onnx.AttributeProto.GRAPH)
    return walk(model.graph)


def check_int8(report: ParityReport, pred_fp32: np.ndarray, pred_int8: np.ndarray, y: np.ndarray,
               fp32_bytes: int, int8_bytes: int, fp32_matrix_bytes: int, int8_matrix_bytes: int) -> None:
    b = report.budget
    acc32 = {"rmse": rmse_per_joint(pred_fp32, y), "r2": r2_per_joint(pred_fp32, y)}
    acc8 = {"rmse": rmse_per_joint(pred_int8, y), "r2": r2_per_joint(pred_int8, y)}
    report.accuracy["fp32"], report.accuracy["int8"] = acc32, acc8
    rel = [(r8 - r32) / r32 if r32 > 0 else (0.0 if r8 == r32 else float("inf"))
           for r8, r32 in zip(acc8["rmse"], acc32["rmse"])]
    drop = [r32 - r8 for r8, r32 in zip(acc8["r2"], acc32["r2"])]
    compression = fp32_bytes / int8_bytes if int8_bytes else 0.0
    weights = fp32_matrix_bytes / int8_matrix_bytes if int8_matrix_bytes else 0.0
    report.int8 = {"rmse_increase_rel": rel, "r2_drop": drop, "compression": compression,
                   "weight_compression": weights, "max_abs_vs_fp32": max_abs_per_joint(pred_int8, pred_fp32),
                   "fp32_bytes": fp32_bytes, "int8_bytes": int8_bytes,
                   "fp32_matrix_bytes": fp32_matrix_bytes, "int8_matrix_bytes": int8_matrix_bytes}
    for j, r, d in zip(JOINTS, rel, drop):
        if not (r <= b.int8_rmse_rel):
            report.mismatches.append(f"int8 {j}: RMSE vs labels rises {100 * r:.2f} % over fp32 (budget {100 * b.int8_rmse_rel:g} %)")
        if not (d <= b.int8_r2_drop):
            report.mismatches.append(f"int8 {j}: R^2 vs labels drops {d:.4f} below fp32 (budget {b.int8_r2_drop:g})")
    if not weights >= b.int8_min_compression:
        report.mismatches.append(f"int8: weight matrices {int8_matrix_bytes} B are only {weights:.2f}x smaller than "
                                 f"fp32's {fp32_matrix_bytes} B (need >= {b.int8_min_compression:g}x; "
                                 f"files {int8_bytes} / {fp32_bytes} B)")
    report.int8["passed"] = not any(m.startswith("int8") for m in report.mismatches)
