"""TorqueEstimator: one onnxruntime session around an exported student (docs/contracts.md).

    raw IMU cycle (B, 101, 24) float32/64 --ONNX student--> torque (B, 101, 3) N*m/kg [* mass -> N*m]

The model file is verified against the sha256 in ``manifest.json`` before onnxruntime sees it.
One ``InferenceSession`` is built per estimator and shared by all calls: onnxruntime's ``run``
is thread-safe, and the estimator keeps no per-call state, so concurrent ``predict`` calls from
several threads give exactly the serial results (tested).
"""

from __future__ import annotations

import logging
import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import validation
from .errors import ModelLoadError, ModelOutputError
from .manifest import Manifest, ModelFile, resolve
from .session import DEFAULT, SessionSettings, make_session

log = logging.getLogger(__name__)

#: variants that take a whole cycle; "step" is the per-sample model (StepModel)
CYCLE_VARIANTS = ("fp32", "int8")
STEP_VARIANT = "step"


def check_io(session, mf: ModelFile, inputs: dict[str, int], outputs: dict[str, int]) -> None:
    """The graph's input/output names and ranks must be the manifest's; else it is the wrong file."""
    got_in = {i.name: len(i.shape) for i in session.get_inputs()}
    got_out = {o.name: len(o.shape) for o in session.get_outputs()}
    if got_in != inputs or not set(outputs) <= set(got_out) or any(got_out[k] != r for k, r in outputs.items()):
        raise ModelLoadError(f"{mf.path}: graph inputs {got_in} / outputs {got_out} disagree with the manifest "
                             f"(expected inputs {inputs}, outputs {outputs})")


class TorqueEstimator:
    """Joint torques for whole gait cycles from an exported model directory (or one of its .onnx files).

    ``threads``: onnxruntime intra-op threads (2 helps batches; at batch 1 one thread is as fast,
    see pdckd.runtime.session). ``variant``: ``"fp32"`` or ``"int8"``; None takes the manifest's
    ``default_variant``. ``settings`` overrides the measured session defaults.
    """

    def __init__(self, model_dir_or_onnx: str | os.PathLike, *, threads: int = 2, variant: str | None = None,
                 settings: SessionSettings | None = None):
        man, mf = resolve(model_dir_or_onnx, variant)
        if mf.variant == STEP_VARIANT:
            raise ModelLoadError(f"{mf.path}: variant {mf.variant!r} is the per-sample model, not a whole-cycle one; "
                                 f"expected e.g. {CYCLE_VARIANTS} (use StepModel or StreamingEstimator(per_sample=True))")
        try:
            self.settings = replace(settings or DEFAULT, intra_op_threads=threads)
        except ValueError as e:
            raise ValueError(f"threads: {e}") from None
        self.manifest: Manifest = man
        self.model_file: ModelFile = mf
        self._session = make_session(mf.path, self.settings)
        check_io(self._session, mf, {man.input_name: 3}, {man.output_name: 3})
        self._out_names = [man.output_name]
        log.info("loaded %s (%s, sha256 %s…) with %s", mf.path, mf.variant, mf.sha256[:12], self.settings)

    # ---- what the model expects and returns -------------------------------------------------------
    @property
    def channels(self) -> tuple[str, ...]:
        return self.manifest.channels

    @property
    def channel_units(self) -> tuple[str, ...]:
        return self.manifest.channel_units

    @property
    def joints(self) -> tuple[str, ...]:
        return self.manifest.joints

    @property
    def units(self) -> str:
        """Units of ``predict``'s output without ``body_mass`` (N*m/kg)."""
        return self.manifest.torque_units

    @property
    def seq_len(self) -> int:
        return self.manifest.seq_len

    @property
    def sample_rate_hz(self) -> float:
        return self.manifest.sample_rate_hz

    @property
    def variant(self) -> str:
        return self.model_file.variant

    @property
    def path(self) -> Path:
        return self.model_file.path

    def __repr__(self) -> str:
        return (f"TorqueEstimator({str(self.path)!r}, variant={self.variant!r}, "
                f"threads={self.settings.intra_op_threads})")

    # ---- inference --------------------------------------------------------------------------------
    def predict(self, x, *, body_mass=None) -> np.ndarray:
        """Torque for one cycle ``(seq_len, C)`` -> ``(seq_len, J)`` or a batch ``(B, seq_len, C)`` ->
        ``(B, seq_len, J)``; float32 or float64 in raw units (see ``channels``/``channel_units``).
        Returns float32 N*m/kg, or N*m when ``body_mass`` (kg, scalar or one per cycle) is given.

        Raises InvalidInputError for bad shape/dtype/channel count/NaN/inf or body mass, and
        ModelOutputError if the model produced non-finite torque (never returned).
        """
        xb, single = validation.cycles(x, self.seq_len, len(self.channels))  # (B, T, C) float32
        mass = None if body_mass is None else validation.body_mass(body_mass, xb.shape[0])
        y = self._session.run(self._out_names, {self.manifest.input_name: xb})[0]  # (B, T, J)
        if y.shape != (xb.shape[0], self.seq_len, len(self.joints)):
            raise ModelOutputError(f"{self.path}: model returned shape {y.shape}; expected "
                                   f"{(xb.shape[0], self.seq_len, len(self.joints))}")
        if not np.isfinite(y).all():
            raise ModelOutputError(f"{self.path}: model produced {int((~np.isfinite(y)).sum())} non-finite torque "
                                   "value(s) for finite input (input far outside the training range?)")
        y = y.astype(np.float32, copy=False)
        if mass is not None:
            y = (y * mass[:, None, None]).astype(np.float32)
        return y[0] if single else y
