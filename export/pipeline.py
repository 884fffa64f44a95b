"""The export stage end to end: checkpoint -> folded, checked, quantised, verified ONNX + manifest.

    load (weights_only) -> fold adapter+head -> export fp32 (GRU op) + step model -> MatMul-form GRU
    -> int8 -> ONNX checker -> parity on validation cycles -> latency -> manifest (last) -> rename into place

Everything is written into a staging directory beside ``out`` and renamed into place only after
every check passed (see outdir.py); any failure raises and leaves nothing behind.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from ..checkpoint import load_student
from ..data.dataset import GaitCycles
from ..errors import CheckpointError, DataError
from ..schema import CHANNEL_UNITS, CHANNELS, JOINTS, SAMPLE_RATE_HZ, SEQ_LEN, TORQUE_UNITS
from . import gru_ops, latency, onnx_export, parity, quantize
from .errors import ExportError, ParityError
from .fold import FoldedStudent, folded_weights
from .manifest import FORMAT, FORMAT_VERSION, file_entry, sha256_file, utc_now, versions, write_manifest
from .outdir import Staging

log = logging.getLogger(__name__)

FP32_FILE, INT8_FILE, STEP_FILE, PLOT_FILE = "student.onnx", "student_int8.onnx", "student_step.onnx", "latency.png"
DEFAULT_CHOICES = ("auto", "fp32", "int8")


@dataclass(frozen=True)
class ExportConfig:
    opset: int = 17
    quantize: str = "dynamic"  # one of quantize.QUANT_MODES
    gru_form: str | None = None  # MatMul-GRU form; None = the one the mode needs (quantize.FORM_FOR_MODE)
    per_channel: bool = True  # per-output-channel weight scales (measured: RMSE +1.5 % vs +2.3 % per-tensor, see quantize.py)
    head_int8: bool = True  # contract: head weights int8 too; False keeps the tiny head fp32 (more accurate)
    budget: parity.Budget = field(default_factory=parity.Budget)
    reference_cycles: int = 4  # ONNX reference evaluator is pure numpy: a few cycles suffice as an independent check
    max_val_cycles: int | None = None  # None: every validation cycle
    calib_cycles: int = 64  # training cycles for static calibration
    latency_runs: int = 300
    latency_warmup: int = 30
    threads: int = 2
    default_variant: str = "auto"  # auto: lowest p50 among variants that passed; ties (tie_rel) -> smaller file
    tie_rel: float = 0.05
    force: bool = False
    plot: bool = True

    def __post_init__(self) -> None:
        if not onnx_export.MIN_OPSET <= self.opset <= onnx_export.MAX_OPSET:
            raise ExportError(f"--opset {self.opset}: supported opsets are {onnx_export.MIN_OPSET}..{onnx_export.MAX_OPSET}")
        if self.quantize not in quantize.QUANT_MODES:
            raise ExportError(f"--quantize {self.quantize!r}: expected one of {quantize.QUANT_MODES}")
        if self.gru_form is not None and self.gru_form not in gru_ops.FORMS:
            raise ExportError(f"--gru-form {self.gru_form!r}: expected one of {gru_ops.FORMS}")
        if self.default_variant not in DEFAULT_CHOICES:
            raise ExportError(f"--default {self.default_variant!r}: expected one of {DEFAULT_CHOICES}")
        if self.default_variant == "int8" and self.quantize == "none":
            raise ExportError("--default int8 needs a quantised model; --quantize none makes none")
        if self.latency_runs < 1 or self.reference_cycles < 1 or self.threads < 1 or self.calib_cycles < 1 \
                or (self.max_val_cycles is not None and self.max_val_cycles < 1):
            raise ExportError("latency runs, reference/validation/calibration cycles and threads must be >= 1")

    @property
    def form(self) -> str | None:
        if self.quantize == "none":
            return self.gru_form
        return self.gru_form or quantize.FORM_FOR_MODE[self.quantize]


@dataclass
class ExportResult:
    out: Path
    manifest: dict[str, Any]
    seconds: float


def _val_arrays(val: GaitCycles, limit: int | None) -> tuple[np.ndarray, np.ndarray]:
    if len(val) == 0:
        raise DataError("no validation cycles: the data's 'val' split is empty")
    n = len(val) if limit is None else min(limit, len(val))
    return np.ascontiguousarray(val.x[:n], np.float32), np.ascontiguousarray(val.y[:n], np.float32)


def _check_checkpoint_meta(path: Path, ckpt: dict) -> None:
    if list(ckpt.get("joints", [])) != list(JOINTS):
        raise CheckpointError(f"{path}: joints {ckpt.get('joints')} differ from this pdckd's {list(JOINTS)}")
    if int(ckpt.get("seq_len", -1)) != SEQ_LEN:
        raise CheckpointError(f"{path}: seq_len {ckpt.get('seq_len')} differs from this pdckd's {SEQ_LEN}")


def _check_weights(path: Path, student) -> None:
    bad = [k for k, v in student.state_dict().items() if not bool(v.isfinite().all())]
    if bad:
        raise CheckpointError(f"{path}: non-finite (NaN/inf) values in {bad}")
    if not bool((student.in_std > 0).all()):
        raise CheckpointError(f"{path}: normalisation in_std must be > 0 for every channel")


def _choose_default(cfg: ExportConfig, lat: dict, sizes: dict) -> tuple[str, str]:
    cands = [k for k in ("fp32", "int8") if k in lat]
    if cfg.default_variant != "auto":
        return cfg.default_variant, f"--default {cfg.default_variant} (chosen by the user)"
    best = min(cands, key=lambda k: lat[k]["p50_ms"])
    near = [k for k in cands if lat[k]["p50_ms"] <= lat[best]["p50_ms"] * (1 + cfg.tie_rel)]
    pick = min(near, key=lambda k: sizes[k])
    figs = ", ".join(f"{k} p50 {lat[k]['p50_ms']:.3f} ms / {sizes[k]} B" for k in cands)
    return pick, (f"lowest batch-1 p50 latency among variants that passed verification; variants within "
                  f"{100 * cfg.tie_rel:g} % of it go to the smaller file ({figs})")


def run_export(checkpoint: str | Path, out: str | Path, data: GaitCycles, *, cfg: ExportConfig = ExportConfig(),
               data_desc: dict | None = None) -> ExportResult:
    """Export ``checkpoint`` into ``out``. ``data`` holds labelled cycles with train/val splits.

    Raises CheckpointError / DataError / OutputDirError / ExportError for bad input and ParityError
    (listing every failed check) when verification fails; in every failure case ``out`` is untouched.
    """
    t_start = time.perf_counter()
    checkpoint, out = Path(checkpoint), Path(out)
    ckpt_sha = sha256_file(checkpoint) if checkpoint.is_file() else None  # hashed before loading: what was verified
    student, ckpt = load_student(checkpoint)
    _check_checkpoint_meta(checkpoint, ckpt)
    _check_weights(checkpoint, student)
    x_val, y_val = _val_arrays(data.select("val"), cfg.max_val_cycles)
    folded = FoldedStudent(student)
    weights = folded_weights(folded)
    L, H = folded.layers, folded.hidden

    with Staging(out, force=cfg.force) as stage:
        d = stage.path
        # --- fp32 sequence model (one GRU op) and step model, via the TorchScript exporter
        seq_sig = {"inputs": [{"name": "imu", "shape": ["batch", SEQ_LEN, len(CHANNELS)], "dtype": "float32"}],
                   "outputs": [{"name": "torque", "shape": ["batch", SEQ_LEN, len(JOINTS)], "dtype": "float32"}]}
        step_sig = {"inputs": [{"name": "imu", "shape": ["batch", len(CHANNELS)], "dtype": "float32"},
                               {"name": "h_in", "shape": [L, "batch", H], "dtype": "float32"}],
                    "outputs": [{"name": "torque", "shape": ["batch", len(JOINTS)], "dtype": "float32"},
                                {"name": "h_out", "shape": [L, "batch", H], "dtype": "float32"}]}
        fp32_model = onnx_export.export_sequence(folded, opset=cfg.opset, seq_len=SEQ_LEN)
        onnx_export.save_inline(fp32_model, d / FP32_FILE)
        ir = {"fp32": onnx_export.check_onnx(d / FP32_FILE, expect=seq_sig).ir_version}
        step_model = onnx_export.export_step(folded, opset=cfg.opset)
        onnx_export.save_inline(step_model, d / STEP_FILE)
        ir["step"] = onnx_export.check_onnx(d / STEP_FILE, expect=step_sig).ir_version

        # --- MatMul-form GRU (fp32, verified below) and its int8 quantisation
        mm_path = None
        if cfg.form is not None:
            mm_model = gru_ops.build_matmul_gru(weights, form=cfg.form, seq_len=SEQ_LEN, opset=cfg.opset)
            mm_path = d / f".matmul_{cfg.form}_fp32.onnx"  # scratch, removed before commit
            onnx_export.save_inline(mm_model, mm_path)
            onnx_export.check_onnx(mm_path, expect=seq_sig)
        if cfg.quantize == "dynamic":
            quantize.quantize_dynamic_int8(mm_model, d / INT8_FILE, per_channel=cfg.per_channel, head_int8=cfg.head_int8)
        elif cfg.quantize == "static":
            train = data.select("train")
            if len(train) == 0:
                raise DataError("static quantisation calibrates on training cycles, but the 'train' split is empty")
            quantize.quantize_static_int8(mm_model, d / INT8_FILE, np.asarray(train.x[:cfg.calib_cycles], np.float32),
                                          per_channel=cfg.per_channel, head_int8=cfg.head_int8)
        if cfg.quantize != "none":
            int8_model = onnx_export.check_onnx(d / INT8_FILE, expect=seq_sig)
            ir["int8"] = int8_model.ir_version
            if not quantize.int8_weight_names(int8_model):
                raise ExportError(f"{INT8_FILE}: the quantiser left no int8 weights in the graph")

        # --- parity on validation cycles
        rep = parity.ParityReport(n_cycles=len(x_val), n_reference_cycles=min(cfg.reference_cycles, len(x_val)),
                                  budget=cfg.budget)
        y_ref = parity.run_torch(student, x_val)  # the trained, unfolded model: (N, T, J)
        parity.check_fp32(rep, "pytorch_folded", parity.run_torch(folded, x_val), y_ref)
        sess32 = parity.session(d / FP32_FILE)
        y32 = parity.run_sequence(sess32, x_val)
        parity.check_fp32(rep, "onnxruntime_fp32", y32, y_ref)
        k = rep.n_reference_cycles
        parity.check_fp32(rep, "onnx_reference_evaluator", parity.run_reference(fp32_model, x_val[:k]), y_ref[:k])
        parity.check_fp32(rep, "step_model_rolled", parity.roll_step(parity.session(d / STEP_FILE), x_val, L, H), y_ref)
        if mm_path is not None:
            parity.check_fp32(rep, f"matmul_{cfg.form}_fp32", parity.run_sequence(parity.session(mm_path), x_val), y_ref)
            mm_path.unlink()
        rep.accuracy["fp32"] = {"rmse": parity.rmse_per_joint(y32, y_val), "r2": parity.r2_per_joint(y32, y_val)}
        if cfg.quantize != "none":
            y8 = parity.run_sequence(parity.session(d / INT8_FILE), x_val)
            parity.check_int8(rep, y32, y8, y_val, (d / FP32_FILE).stat().st_size, (d / INT8_FILE).stat().st_size)
        if rep.mismatches:
            raise ParityError(rep.mismatches)

        # --- latency (batch 1, one cycle), interleaved; the default deployable is chosen on it
        x1 = {"imu": x_val[:1]}
        bench = {"fp32": (d / FP32_FILE, x1)}
        if cfg.quantize != "none":
            bench["int8"] = (d / INT8_FILE, x1)
        bench["step"] = (d / STEP_FILE, {"imu": x_val[0, :1], "h_in": np.zeros((L, 1, H), np.float32)})
        lat, samples = latency.measure(bench, runs=cfg.latency_runs, warmup=cfg.latency_warmup, threads=cfg.threads)
        sizes = {"fp32": (d / FP32_FILE).stat().st_size}
        if cfg.quantize != "none":
            sizes["int8"] = (d / INT8_FILE).stat().st_size
        default, rule = _choose_default(cfg, lat, sizes)

        # --- manifest, written last
        models = {"fp32": file_entry(d / FP32_FILE, form="onnx GRU op", ir_version=ir["fp32"])}
        if cfg.quantize != "none":
            models["int8"] = file_entry(d / INT8_FILE, form=f"matmul_{cfg.form}", ir_version=ir["int8"], quantization={
                "mode": cfg.quantize, "weights": "int8", "per_channel": cfg.per_channel, "head_int8": cfg.head_int8,
                "activations": "uint8 per call (dynamic)" if cfg.quantize == "dynamic" else "uint8 static (MinMax calibration)",
                "int8_initializers": sorted(quantize.int8_weight_names(int8_model))})
        models["step"] = file_entry(d / STEP_FILE, ir_version=ir["step"], inputs=step_sig["inputs"], outputs=step_sig["outputs"],
                                    state={"name": "h_in", "shape": [L, "batch", H], "initial": "zeros"})
        variants = {}
        for key in list(models):
            v = {"bytes": models[key]["bytes"], "latency": lat[key]}
            if key in rep.accuracy:
                v.update(rep.accuracy[key])
            variants[key] = v
        if cfg.plot:
            latency.plot(samples, d / PLOT_FILE, f"{checkpoint.name}: batch 1, {cfg.threads} threads, {cfg.latency_runs} "
                         f"interleaved runs; whiskers p1/p99", {"fp32": "fp32\n(101-step cycle)",
                                                                "int8": "int8\n(101-step cycle)", "step": "step\n(1 sample)"})
        manifest: dict[str, Any] = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "created_utc": utc_now(),
            "source_checkpoint": {"path": str(checkpoint), "sha256": ckpt_sha,
                                  "format_version": ckpt["format_version"]},
            "inputs": seq_sig["inputs"], "outputs": seq_sig["outputs"],
            "channels": list(CHANNELS), "channel_units": list(CHANNEL_UNITS), "joints": list(JOINTS),
            "torque_units": TORQUE_UNITS, "seq_len": SEQ_LEN, "time_axis": "fixed",
            "sample_rate_hz": float(SAMPLE_RATE_HZ), "opset": cfg.opset, "hidden": H, "layers": L,
            "normalisation": "inside the graph: inputs are raw units (m/s^2, rad/s)",
            "adapter": f"folded into the head (W = W_head W_S, b = W_head b_S + b_head; anchor dim "
                       f"{student.cfg.anchor_dim} absent from the graph)",
            "models": models, "default_variant": default, "default_rule": rule, "variants": variants,
            "parity": rep.to_dict(), "data": data_desc or {},
            "export_config": {k: v for k, v in asdict(cfg).items() if k not in ("force", "plot")},
            "versions": versions(),
        }
        if cfg.plot:
            manifest["reports"] = {"latency_plot": file_entry(d / PLOT_FILE)}
        manifest["export_seconds"] = round(time.perf_counter() - t_start, 2)
        write_manifest(d, manifest)
        stage.commit()
    log.info("exported %s -> %s in %.1f s", checkpoint, out, time.perf_counter() - t_start)
    return ExportResult(out=out, manifest=manifest, seconds=time.perf_counter() - t_start)
