"""One small adapter per backend: build a runner (session creation), call it on a numpy batch.

Every runner takes float32 numpy input in raw units and returns float32 numpy torque, so the timed
call includes what a user of that engine pays to get numbers out (tensor wrapping, output copy).

    cycle runners:  x (B, 101, 24) -> (B, 101, 3)
    step runners:   x (B, 24)      -> (B, 3)     (hidden state carried between calls)

Backends (name = ``<model>.<engine>``):

- ``student.ort_fp32`` / ``student.ort_int8`` / ``student.ort_step``: onnxruntime sessions on the
  exported artifacts with the runtime's session settings (pdckd.runtime.session.DEFAULT: one
  inter-op thread, sequential, all graph optimisations, no spinning) and ``threads`` intra-op threads.
- ``student.runtime``: ``pdckd.runtime.TorqueEstimator`` on the same fp32 model, i.e. the raw session
  plus input validation and output checks: what an app embedding pdckd actually pays.
- ``student.openvino_f32``: OpenVINO on ``student.onnx`` with ``INFERENCE_PRECISION_HINT = f32``
  (on CPUs with bf16 units OpenVINO otherwise runs in bf16, error ~1e-3), LATENCY hint, one stream,
  ``INFERENCE_NUM_THREADS = threads``; the model is reshaped to the static batch size it is called
  with (what one would deploy for latency; dynamic shapes were slower, measured:
  docs/results/2026-12-17_docstring_measurements.md#pdckdbenchbackends).
- ``student.torch_eager``: the checkpoint's ``Student`` (with its unfolded adapter) in
  ``torch.inference_mode`` with ``torch.set_num_threads(threads)``.
- ``teacher.torch_eager`` and ``teacher.ort_fp32`` (the teacher exported here with the legacy
  exporter, where it exports): the "2x faster than the teacher" claim.
- ``reference.ort_gru`` / ``reference.ort_gru_step`` / ``reference.ort_gru_scan`` /
  ``reference.numpy_gru``: fixed yardstick workloads (whole cycle in onnxruntime's fused GRU, one
  step of it, the same GRU as a Scan of small ops, whole cycle in numpy) with seeded weights, built
  here and independent of any artifact; reported beside the student's figures.
- ``pinned.ort_fp32`` / ``pinned.ort_int8`` / ``pinned.ort_step``: the baseline's own copies of the
  three artifacts, the regression gate's denominators (see gate.py); skipped without a baseline.
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from pdckd.schema import N_CHANNELS, N_JOINTS, SEQ_LEN

log = logging.getLogger(__name__)

#: size of the reference GRU yardstick (fixed forever: changing it invalidates every baseline)
REF_HIDDEN = 128
REF_SEED = 20261201


class Runner(Protocol):
    def __call__(self, x: np.ndarray) -> np.ndarray: ...


@dataclass
class Backend:
    """A backend to measure. ``make`` builds a fresh runner (its time is the cold-start session part)."""

    name: str  # "student.ort_fp32"
    model: str  # "student" | "teacher" | "reference"
    engine: str  # "onnxruntime" | "openvino" | "torch" | "numpy" | "pdckd.runtime"
    unit: str  # "cycle" | "sample"
    make: Callable[[], Runner] | None
    artifact: Path | None = None
    skip_reason: str | None = None
    info: dict = field(default_factory=dict)

    @property
    def available(self) -> bool:
        return self.make is not None and self.skip_reason is None


def skipped(name: str, model: str, engine: str, unit: str, reason: str) -> Backend:
    return Backend(name=name, model=model, engine=engine, unit=unit, make=None, skip_reason=reason)


# ---------------------------------------------------------------------------------------------
# inputs


def make_inputs(batch: int, seed: int = 0) -> np.ndarray:
    """A fixed batch of plausible raw IMU cycles (B, 101, 24) float32.

    Accelerometers ~ N(0, 3 m/s^2) plus gravity on the y axis, gyroscopes ~ N(0, 1.5 rad/s): in the
    range of real gait, so no activation saturates and no denormal appears (either would change the
    speed of some kernels and make the timing unrepresentative).
    """
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((batch, SEQ_LEN, N_CHANNELS)).astype(np.float32)
    for c in range(N_CHANNELS):
        is_acc = (c // 3) % 2 == 0  # channels go {seg}_{acc|gyro}_{x|y|z}
        x[..., c] *= 3.0 if is_acc else 1.5
        if is_acc and c % 3 == 1:
            x[..., c] += 9.80665
    return np.ascontiguousarray(x)


# ---------------------------------------------------------------------------------------------
# onnxruntime


def ort_session_settings(threads: int) -> dict:
    """The runtime's session settings (pdckd.runtime.session) at ``threads`` intra-op threads, as
    recorded in the bench document: raw-session and ``TorqueEstimator`` figures differ only by the
    runtime's checks."""
    from pdckd.runtime.session import DEFAULT

    return asdict(DEFAULT.with_threads(threads))


class OrtRunner:
    def __init__(self, model: str | Path | bytes, threads: int):
        from pdckd.runtime.session import DEFAULT, open_session

        self.sess = open_session(model, DEFAULT.with_threads(threads))
        self.input = self.sess.get_inputs()[0].name
        self.output = self.sess.get_outputs()[0].name

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.sess.run([self.output], {self.input: x})[0]


class OrtStepRunner:
    """Step model: one 200 Hz sample per call, state carried; restarts from zero every 101 samples,
    as a streaming user would at each heel strike."""

    def __init__(self, path: str | Path | bytes, threads: int, state: dict):
        from pdckd.runtime.session import DEFAULT, open_session

        self.sess = open_session(path, DEFAULT.with_threads(threads))
        path = "<in-memory model>" if isinstance(path, bytes) else path
        names = [i.name for i in self.sess.get_inputs()]
        self.state_name = state.get("name", "h_in")
        if self.state_name not in names or len(names) != 2:
            raise ValueError(f"{path}: step model inputs {names}, expected the sample input and {self.state_name!r}")
        self.input = next(n for n in names if n != self.state_name)
        outs = [o.name for o in self.sess.get_outputs()]
        if len(outs) != 2:
            raise ValueError(f"{path}: step model outputs {outs}, expected torque and the new state")
        self.outputs = outs
        shape = state.get("shape")
        if not isinstance(shape, list) or len(shape) != 3:
            raise ValueError(f"{path}: manifest step state shape {shape!r}, expected [layers, 'batch', hidden]")
        self.layers, self.hidden = int(shape[0]), int(shape[2])
        self.h: np.ndarray | None = None
        self.t = 0

    def reset(self, batch: int) -> None:
        self.h = np.zeros((self.layers, batch, self.hidden), np.float32)
        self.t = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:  # x (B, 24)
        if self.h is None or self.h.shape[1] != x.shape[0] or self.t == SEQ_LEN:
            self.reset(x.shape[0])
        y, self.h = self.sess.run(self.outputs, {self.input: x, self.state_name: self.h})
        self.t += 1
        return y

    def run_cycle(self, x: np.ndarray) -> np.ndarray:  # (B, T, 24) -> (B, T, 3)
        self.reset(x.shape[0])
        return np.stack([self(np.ascontiguousarray(x[:, t])) for t in range(x.shape[1])], axis=1)


# ---------------------------------------------------------------------------------------------
# OpenVINO


def openvino_status() -> str | None:
    """None when OpenVINO is importable, else the reason it is skipped."""
    try:
        import openvino  # noqa: F401
    except ImportError as e:
        return f"openvino not installed ({e.name or e}); pip install openvino to measure it"
    return None


class OpenVINORunner:
    def __init__(self, path: str | Path, threads: int):
        import openvino as ov

        self.core = ov.Core()
        self.path = str(path)
        self.config = {"INFERENCE_PRECISION_HINT": "f32", "PERFORMANCE_HINT": "LATENCY",
                       "NUM_STREAMS": "1", "INFERENCE_NUM_THREADS": str(threads)}
        self._req: dict[tuple, object] = {}
        self.precision: str | None = None

    def _request(self, shape: tuple):
        req = self._req.get(shape)
        if req is None:
            model = self.core.read_model(self.path)
            model.reshape({model.inputs[0].get_any_name(): list(shape)})
            compiled = self.core.compile_model(model, "CPU", self.config)
            self.precision = str(compiled.get_property("INFERENCE_PRECISION_HINT"))
            if "32" not in self.precision:  # a bf16 run is not the fp32 model: never time it as one
                raise RuntimeError(f"OpenVINO compiled {self.path} with precision {self.precision}, expected f32")
            req = self._req[shape] = compiled.create_infer_request()
        return req

    def __call__(self, x: np.ndarray) -> np.ndarray:
        req = self._request(x.shape)
        return req.infer({0: x}, share_inputs=True)[0]


# ---------------------------------------------------------------------------------------------
# torch


class TorchRunner:
    def __init__(self, module, threads: int):
        import torch

        torch.set_num_threads(threads)
        self.torch = torch
        self.module = module.eval()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        with self.torch.inference_mode():
            return self.module(self.torch.from_numpy(x)).numpy()


def load_student_module(checkpoint: Path):
    from pdckd.core.checkpoint import load_student

    model, _ = load_student(checkpoint)
    return model


def load_teacher_module(checkpoint: Path):
    from pdckd.core.checkpoint import load_teacher

    return load_teacher(checkpoint)[0]


def export_teacher_onnx(module, out: Path) -> Path:
    """The teacher through the legacy exporter (dynamic batch, weights inline); raises where it cannot."""
    import torch

    x = torch.from_numpy(make_inputs(1))
    n = getattr(getattr(module, "cfg", None), "n_channels", x.shape[-1])
    x = x[..., :n].contiguous()  # a teacher on a sensor subset: only the shape matters for tracing
    out.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(module, (x,), str(out), input_names=["imu"], output_names=["torque"],
                          dynamic_axes={"imu": {0: "batch"}, "torque": {0: "batch"}}, opset_version=17,
                          dynamo=False)
    return out


# ---------------------------------------------------------------------------------------------
# reference yardsticks


def reference_gru_weights(hidden: int = REF_HIDDEN, seed: int = REF_SEED) -> dict[str, np.ndarray]:
    """Seeded GRU(24 -> hidden) + Linear(hidden -> 3) weights, torch's init range U(+-1/sqrt(H))."""
    rng = np.random.default_rng(seed)
    k = 1.0 / np.sqrt(hidden)
    u = lambda *s: rng.uniform(-k, k, size=s).astype(np.float32)  # noqa: E731
    return {"W": u(3 * hidden, N_CHANNELS), "R": u(3 * hidden, hidden), "Wb": u(3 * hidden),
            "Rb": u(3 * hidden), "head_w": u(N_JOINTS, hidden), "head_b": u(N_JOINTS)}


def _reference_inits(hidden: int):
    from onnx import numpy_helper

    w = reference_gru_weights(hidden)
    return [
        numpy_helper.from_array(w["W"][None], "W"),  # (1, 3H, 24)
        numpy_helper.from_array(w["R"][None], "R"),  # (1, 3H, H)
        numpy_helper.from_array(np.concatenate([w["Wb"], w["Rb"]])[None], "B"),  # (1, 6H)
        numpy_helper.from_array(np.ascontiguousarray(w["head_w"].T), "head_w"),  # (H, 3)
        numpy_helper.from_array(w["head_b"], "head_b"),
        numpy_helper.from_array(np.array([0], np.int64), "axis0"),
        numpy_helper.from_array(np.array([1], np.int64), "axis1"),
        numpy_helper.from_array(np.array([0, 1], np.int64), "axis01"),
    ]


def _reference_model(name: str, nodes, inputs, outputs, initializers) -> bytes:
    import onnx
    from onnx import helper

    graph = helper.make_graph(nodes, name, inputs, outputs, initializer=initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8  # readable by every onnxruntime >= 1.17 the package allows
    onnx.checker.check_model(model)
    return model.SerializeToString()


def reference_gru_onnx(hidden: int = REF_HIDDEN) -> bytes:
    """ONNX graph of the reference GRU, built with onnx.helper: (B, 101, 24) -> (B, 101, 3).

    Same node pattern as a legacy-exported batch-first torch GRU: Transpose -> GRU
    (linear_before_reset = 1, torch's formulation) -> Squeeze -> Transpose -> MatMul -> Add.
    Gates in ONNX order z, r, h; ``NumpyGRURunner`` computes the same function (tested).
    """
    from onnx import TensorProto, helper

    nodes = [
        helper.make_node("Transpose", ["imu"], ["x_tbc"], perm=[1, 0, 2]),
        helper.make_node("GRU", ["x_tbc", "W", "R", "B"], ["y4", ""], hidden_size=hidden, linear_before_reset=1),
        helper.make_node("Squeeze", ["y4", "axis1"], ["y_tbh"]),
        helper.make_node("Transpose", ["y_tbh"], ["y_bth"], perm=[1, 0, 2]),
        helper.make_node("MatMul", ["y_bth", "head_w"], ["mm"]),
        helper.make_node("Add", ["mm", "head_b"], ["torque"]),
    ]
    return _reference_model(
        "pdckd_bench_reference_gru", nodes,
        [helper.make_tensor_value_info("imu", TensorProto.FLOAT, ["batch", SEQ_LEN, N_CHANNELS])],
        [helper.make_tensor_value_info("torque", TensorProto.FLOAT, ["batch", SEQ_LEN, N_JOINTS])],
        _reference_inits(hidden))


def reference_gru_step_onnx(hidden: int = REF_HIDDEN) -> bytes:
    """The same reference GRU, one step per call with explicit state (the step model's interface):
    imu (B, 24), h_in (1, B, H) -> torque (B, 3), h_out (1, B, H). The yardstick for the per-sample
    backend: a one-step call is mostly per-call overhead, which a whole-cycle call does not
    measure, and contention hits short and long calls differently, so a whole-cycle yardstick left
    the step ratio noisy (measured: docs/results/2026-12-17_docstring_measurements.md#pdckdbenchbackends)."""
    from onnx import TensorProto, helper

    nodes = [
        helper.make_node("Unsqueeze", ["imu", "axis0"], ["x_1bc"]),
        helper.make_node("GRU", ["x_1bc", "W", "R", "B", "", "h_in"], ["y4", "h_out"], hidden_size=hidden,
                         linear_before_reset=1),
        helper.make_node("Squeeze", ["y4", "axis01"], ["y_bh"]),
        helper.make_node("MatMul", ["y_bh", "head_w"], ["mm"]),
        helper.make_node("Add", ["mm", "head_b"], ["torque"]),
    ]
    return _reference_model(
        "pdckd_bench_reference_gru_step", nodes,
        [helper.make_tensor_value_info("imu", TensorProto.FLOAT, ["batch", N_CHANNELS]),
         helper.make_tensor_value_info("h_in", TensorProto.FLOAT, [1, "batch", hidden])],
        [helper.make_tensor_value_info("torque", TensorProto.FLOAT, ["batch", N_JOINTS]),
         helper.make_tensor_value_info("h_out", TensorProto.FLOAT, [1, "batch", hidden])], _reference_inits(hidden))


def reference_gru_scan_onnx(hidden: int = REF_HIDDEN) -> bytes:
    """The same reference GRU as an ONNX ``Scan`` over an explicit cell: (B, 101, 24) -> (B, 101, 3).

    The yardstick for ``student.ort_int8``. onnxruntime cannot quantise its fused ``GRU`` op, so
    the int8 export is a Scan whose body is a dozen small ops per step (a MatMul, Adds, Splits,
    Sigmoid, Tanh, Muls): at batch 1 its time is mostly per-node dispatch, 101 steps x ~12 nodes,
    not arithmetic. The fused-GRU yardstick spends its time in one kernel's loops instead, and the
    two respond differently to a busy host, so int8 / fused GRU wandered with the machine
    (measured: docs/results/2026-12-21_gate_pinned.md). This graph has the int8 model's
    structure and none of its quantisation, and is built here from the seeded weights, independent
    of the exporter, so a change in the export's graph still moves the ratio.

    ONNX gate order z, r, h and ``linear_before_reset = 1``, exactly the function of
    ``reference_gru_onnx`` (tested)::

        gi = x W^T + Wb                     one MatMul over all steps, before the Scan
        gh = h R^T + Rb                     one MatMul per step, in the body
        z, r = sigmoid(gi[:2H] + gh[:2H]);  n = tanh(gi[2H:] + r * gh[2H:]);  h' = n + z (h - n)
    """
    from onnx import TensorProto, helper, numpy_helper

    f, hh = TensorProto.FLOAT, hidden
    w = reference_gru_weights(hidden)
    split2 = lambda name: numpy_helper.from_array(np.array([2 * hh, hh], np.int64), name)  # noqa: E731
    body = helper.make_graph(
        [
            helper.make_node("MatMul", ["h", "RT"], ["gh0"]),  # (B, 3H)
            helper.make_node("Add", ["gh0", "Rb"], ["gh"]),
            helper.make_node("Split", ["gh", "split_gh"], ["gh_zr", "gh_n"], axis=-1),  # (B, 2H), (B, H)
            helper.make_node("Add", ["gi_zr_t", "gh_zr"], ["zr0"]),
            helper.make_node("Sigmoid", ["zr0"], ["zr"]),
            helper.make_node("Split", ["zr", "split_zr"], ["z", "r"], axis=-1),  # (B, H) each
            helper.make_node("Mul", ["r", "gh_n"], ["rgh"]),
            helper.make_node("Add", ["gi_n_t", "rgh"], ["n0"]),
            helper.make_node("Tanh", ["n0"], ["n"]),
            helper.make_node("Sub", ["h", "n"], ["hmn"]),
            helper.make_node("Mul", ["z", "hmn"], ["zhmn"]),
            helper.make_node("Add", ["n", "zhmn"], ["h_t"]),  # (1 - z) n + z h
            helper.make_node("Identity", ["h_t"], ["h_state"]),  # a Scan body output cannot be listed twice
            helper.make_node("Identity", ["h_t"], ["h_scan"]),
        ],
        "reference_gru_step",
        [helper.make_tensor_value_info("h", f, ["batch", hh]),
         helper.make_tensor_value_info("gi_zr_t", f, ["batch", 2 * hh]),
         helper.make_tensor_value_info("gi_n_t", f, ["batch", hh])],
        [helper.make_tensor_value_info("h_state", f, ["batch", hh]),
         helper.make_tensor_value_info("h_scan", f, ["batch", hh])],
        initializer=[numpy_helper.from_array(np.ascontiguousarray(w["R"].T), "RT"),  # (H, 3H)
                     numpy_helper.from_array(w["Rb"], "Rb"), split2("split_gh"),
                     numpy_helper.from_array(np.array([hh, hh], np.int64), "split_zr")],
    )
    nodes = [
        helper.make_node("MatMul", ["imu", "WT"], ["gi0"]),  # (B, T, 3H)
        helper.make_node("Add", ["gi0", "Wb"], ["gi"]),
        helper.make_node("Split", ["gi", "split_gi"], ["gi_zr", "gi_n"], axis=-1),  # split once, not per step
        helper.make_node("Shape", ["imu"], ["shape"]),
        helper.make_node("Gather", ["shape", "axis0"], ["batch"]),  # (1,)
        helper.make_node("Concat", ["batch", "H"], ["h0_shape"], axis=0),
        helper.make_node("ConstantOfShape", ["h0_shape"], ["h0"],
                         value=numpy_helper.from_array(np.zeros(1, np.float32))),  # (B, H) zeros
        helper.make_node("Scan", ["h0", "gi_zr", "gi_n"], ["h_last", "hs"], body=body, num_scan_inputs=2,
                         scan_input_axes=[1, 1], scan_output_axes=[1]),  # hs (B, T, H)
        helper.make_node("MatMul", ["hs", "head_w"], ["mm"]),
        helper.make_node("Add", ["mm", "head_b"], ["torque"]),
    ]
    inits = [numpy_helper.from_array(np.ascontiguousarray(w["W"].T), "WT"),  # (24, 3H)
             numpy_helper.from_array(w["Wb"], "Wb"), split2("split_gi"),
             numpy_helper.from_array(np.array([hh], np.int64), "H"),
             numpy_helper.from_array(np.ascontiguousarray(w["head_w"].T), "head_w"),  # (H, 3)
             numpy_helper.from_array(w["head_b"], "head_b"),
             numpy_helper.from_array(np.array([0], np.int64), "axis0")]
    return _reference_model(
        "pdckd_bench_reference_gru_scan", nodes,
        [helper.make_tensor_value_info("imu", f, ["batch", SEQ_LEN, N_CHANNELS])],
        [helper.make_tensor_value_info("torque", f, ["batch", SEQ_LEN, N_JOINTS])], inits)


class NumpyGRURunner:
    """The reference GRU as a Python loop of numpy calls (ONNX GRU, linear_before_reset = 1).

    It measures interpreter + numpy C-loop speed, a machine property the onnxruntime yardstick does
    not see; it is a second, independent denominator for the gate. Products use ``np.einsum``
    (numpy's own single-threaded loops), not ``@``: ``@`` goes to the BLAS, whose thread pool made
    this 101-step loop several times slower and far noisier on the 2 shared cores (measured:
    docs/results/2026-12-17_docstring_measurements.md#pdckdbenchbackends).
    """

    def __init__(self, hidden: int = REF_HIDDEN):
        w = reference_gru_weights(hidden)
        self.H = hidden
        self.W, self.R = w["W"], w["R"]
        self.Wb, self.Rb = w["Wb"], w["Rb"]
        self.hw, self.hb = w["head_w"], w["head_b"]

    def __call__(self, x: np.ndarray) -> np.ndarray:  # (B, T, 24) -> (B, T, 3)
        H = self.H
        B, T, _ = x.shape
        gi = np.einsum("btc,gc->btg", x, self.W) + self.Wb  # (B, T, 3H): input part of all gates at once
        h = np.zeros((B, H), np.float32)
        hs = np.empty((B, T, H), np.float32)
        for t in range(T):
            gh = np.einsum("bh,gh->bg", h, self.R) + self.Rb  # (B, 3H)
            g = gi[:, t]
            z = 1.0 / (1.0 + np.exp(-(g[:, :H] + gh[:, :H])))  # ONNX gate order: z, r, h
            r = 1.0 / (1.0 + np.exp(-(g[:, H:2 * H] + gh[:, H:2 * H])))
            n = np.tanh(g[:, 2 * H:] + r * gh[:, 2 * H:])
            h = (1.0 - z) * n + z * h
            hs[:, t] = h
        return np.einsum("bth,jh->btj", hs, self.hw) + self.hb


# ---------------------------------------------------------------------------------------------
# discovery


def discover(model_dir: Path | None, checkpoint: Path | None, teacher: Path | None, threads: int,
             workdir: Path | None = None, *, with_teacher_onnx: bool = True,
             with_runtime: bool = True, pinned: dict[str, dict] | None = None) -> tuple[list[Backend], dict]:
    """Every backend of the brief, available or skipped with a stated reason; plus the manifest.

    ``pinned`` (variant -> {"path", "state"}, gate.pinned_artifacts) adds the gate's denominators,
    ``pinned.ort_fp32`` / ``pinned.ort_int8`` / ``pinned.ort_step``, with the same runners as the
    student's."""
    backends: list[Backend] = []
    manifest: dict = {}
    mf = None
    if model_dir is not None:
        from pdckd.runtime.manifest import read_manifest

        mf = read_manifest(model_dir)
        manifest = mf.raw

    def artifact(variant: str, name: str, engine: str, unit: str):
        if mf is None:
            return None, skipped(name, "student", engine, unit, "no --model directory given")
        if variant not in mf.variants:
            return None, skipped(name, "student", engine, unit, f"manifest has no {variant!r} model")
        return mf.model(variant), None  # sha256 verified here: a tampered file never gets timed

    for variant, name in (("fp32", "student.ort_fp32"), ("int8", "student.ort_int8")):
        f, skip = artifact(variant, name, "onnxruntime", "cycle")
        backends.append(skip or Backend(name, "student", "onnxruntime", "cycle",
                                        make=lambda p=f.path: OrtRunner(p, threads), artifact=f.path))
    f, skip = artifact("step", "student.ort_step", "onnxruntime", "sample")
    backends.append(skip or Backend("student.ort_step", "student", "onnxruntime", "sample",
                                    make=lambda p=f.path, s=f.entry.get("state", {}): OrtStepRunner(p, threads, s),
                                    artifact=f.path))

    if with_runtime:
        if mf is None:
            backends.append(skipped("student.runtime", "student", "pdckd.runtime", "cycle", "no --model directory given"))
        else:
            try:
                from pdckd.runtime import TorqueEstimator
            except ImportError as e:
                backends.append(skipped("student.runtime", "student", "pdckd.runtime", "cycle",
                                        f"pdckd.runtime.TorqueEstimator not importable: {e}"))
            else:
                def make_runtime(d=model_dir):
                    est = TorqueEstimator(d, threads=threads, variant="fp32")
                    return lambda x: est.predict(x)

                backends.append(Backend("student.runtime", "student", "pdckd.runtime", "cycle", make=make_runtime,
                                        artifact=mf.model("fp32").path if "fp32" in mf.variants else None))

    ov_reason = openvino_status()
    f, skip = artifact("fp32", "student.openvino_f32", "openvino", "cycle")
    if skip is None and ov_reason is not None:
        skip = skipped("student.openvino_f32", "student", "openvino", "cycle", ov_reason)
    backends.append(skip or Backend("student.openvino_f32", "student", "openvino", "cycle",
                                    make=lambda p=f.path: OpenVINORunner(p, threads), artifact=f.path))

    if checkpoint is None:
        backends.append(skipped("student.torch_eager", "student", "torch", "cycle",
                                "no student checkpoint (--checkpoint, or the manifest's source_checkpoint)"))
    else:
        load_student_module(checkpoint)  # fail here, with a CheckpointError, not mid-benchmark
        # cold start = checkpoint load + module build + first call, like a PyTorch user's
        backends.append(Backend("student.torch_eager", "student", "torch", "cycle",
                                make=lambda: TorchRunner(load_student_module(checkpoint), threads),
                                artifact=checkpoint))

    if teacher is None:
        for name, engine in (("teacher.torch_eager", "torch"), ("teacher.ort_fp32", "onnxruntime")):
            backends.append(skipped(name, "teacher", engine, "cycle", "no teacher checkpoint (--teacher)"))
    else:
        tmod = load_teacher_module(teacher)
        backends.append(Backend("teacher.torch_eager", "teacher", "torch", "cycle",
                                make=lambda: TorchRunner(load_teacher_module(teacher), threads), artifact=teacher))
        if not with_teacher_onnx:
            backends.append(skipped("teacher.ort_fp32", "teacher", "onnxruntime", "cycle", "teacher ONNX not requested"))
        else:
            wd = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="pdckd-bench-"))
            try:
                p = export_teacher_onnx(tmod, wd / "teacher.onnx")
            except Exception as e:  # the teacher may hold ops the exporter cannot write: say which
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                backends.append(skipped("teacher.ort_fp32", "teacher", "onnxruntime", "cycle",
                                        f"teacher does not export to ONNX with the legacy exporter ({type(e).__name__}: {first}); "
                                        "its CWT front-end is FFT + numpy filter banks"))
            else:
                backends.append(Backend("teacher.ort_fp32", "teacher", "onnxruntime", "cycle",
                                        make=lambda p=p: OrtRunner(p, threads), artifact=p))

    ref = reference_gru_onnx()
    backends.append(Backend("reference.ort_gru", "reference", "onnxruntime", "cycle",
                            make=lambda: OrtRunner(ref, threads), info={"hidden": REF_HIDDEN}))
    ref_step = reference_gru_step_onnx()
    backends.append(Backend("reference.ort_gru_step", "reference", "onnxruntime", "sample",
                            make=lambda: OrtStepRunner(ref_step, threads, {"name": "h_in", "shape": [1, "batch", REF_HIDDEN]}),
                            info={"hidden": REF_HIDDEN}))
    ref_scan = reference_gru_scan_onnx()
    backends.append(Backend("reference.ort_gru_scan", "reference", "onnxruntime", "cycle",
                            make=lambda: OrtRunner(ref_scan, threads), info={"hidden": REF_HIDDEN, "form": "scan"}))
    backends.append(Backend("reference.numpy_gru", "reference", "numpy", "cycle",
                            make=NumpyGRURunner, info={"hidden": REF_HIDDEN}))
    from .gate import PINNED_BACKENDS  # the gate owns the pinned backends' names

    for variant, name in PINNED_BACKENDS.items():
        unit = "sample" if variant == "step" else "cycle"
        if pinned is None or variant not in pinned:
            backends.append(skipped(name, "pinned", "onnxruntime", unit,
                                    "no pinned baseline models (pdckd-bench --check or --pinned DIR)"))
            continue
        pin = pinned[variant]
        src, st = pin.get("data", pin["path"]), pin.get("state", {})  # the verified bytes where given
        make = ((lambda m=src, st=st: OrtStepRunner(m, threads, st)) if unit == "sample"
                else (lambda m=src: OrtRunner(m, threads)))
        backends.append(Backend(name, "pinned", "onnxruntime", unit, make=make, artifact=pin["path"],
                                info={"sha256": pin["sha256"], **({"state": st} if st else {})}))
    return backends, manifest
