"""StepModel: the exported one-time-step student, for an output every sample (contracts: student_step.onnx).

    imu (B, C) raw units, h_in (layers, B, H) --> torque (B, J) N*m/kg, h_out (layers, B, H)

The recurrent state lives with the caller (``step`` returns it), so one StepModel serves any
number of streams and threads. Running ``step`` over the 101 points of a cycle from the zero
state gives the whole-cycle model's output (up to float rounding; tested).
"""

from __future__ import annotations

import os

import numpy as np

from . import validation
from .errors import InvalidInputError, ModelLoadError, ModelOutputError
from .estimator import STEP_VARIANT, check_io
from .manifest import resolve, state_spec
from .session import DEFAULT, SessionSettings, make_session


class RecurrentModel:
    """What the step and steps models share: a verified recurrent model file, its state layout
    (from the manifest entry's ``state``), one session, the manifest's channels and joints."""

    def __init__(self, model_dir: str | os.PathLike, variant: str, threads: int, settings: SessionSettings | None):
        from dataclasses import replace

        man, mf = resolve(model_dir, variant)
        self.manifest, self.model_file = man, mf
        self.state_name, shape = state_spec(mf)
        layers, hidden = shape[0], shape[2]
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in (layers, hidden)):
            raise ModelLoadError(f"{mf.path}: state shape {shape!r} needs integer layers and hidden sizes")
        self.layers, self.hidden = layers, hidden
        self.settings = replace(settings or DEFAULT, intra_op_threads=threads)
        self._session = make_session(mf, self.settings)

    @property
    def channels(self) -> tuple[str, ...]:
        return self.manifest.channels

    @property
    def joints(self) -> tuple[str, ...]:
        return self.manifest.joints


class StepModel(RecurrentModel):
    """One GRU step at a time. ``threads`` defaults to 1: a step is a few small matmuls, and a
    second thread only adds synchronisation."""

    def __init__(self, model_dir: str | os.PathLike, *, threads: int = 1, settings: SessionSettings | None = None):
        super().__init__(model_dir, STEP_VARIANT, threads, settings)
        mf = self.model_file
        ins = self._session.get_inputs()
        data_in = [i.name for i in ins if i.name != self.state_name]
        if len(data_in) != 1:
            raise ModelLoadError(f"{mf.path}: step model inputs {[i.name for i in ins]}; expected the IMU input and "
                                 f"the state {self.state_name!r}")
        self.input_name = data_in[0]
        outs = [o.name for o in self._session.get_outputs()]
        check_io(self._session, mf, {self.input_name: 2, self.state_name: 3}, {outs[0]: 2, outs[1]: 3} if len(outs) == 2 else {})
        if len(outs) != 2:
            raise ModelLoadError(f"{mf.path}: step model outputs {outs}; expected (torque, h_out)")
        self._outs = outs

    def initial_state(self, batch: int = 1) -> np.ndarray:
        return np.zeros((self.layers, batch, self.hidden), np.float32)  # (L, B, H): the export's zero state

    def step(self, x, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One time step for a batch of B streams: x (B, C) or (C,), h (L, B, H) -> (torque (B, J) or (J,), h')."""
        a = validation.as_float_array(x, "x")
        single = a.ndim == 1
        b = a[None] if single else a
        c = len(self.channels)
        if b.ndim != 2 or b.shape[1] != c or b.shape[0] == 0:
            raise InvalidInputError(f"x: shape {a.shape}; expected ({c},) for one sample or (B, {c})")
        validation.check_finite(b, "x")
        b = validation.to_float32(b, "x")
        h = np.asarray(h)
        if h.shape != (self.layers, b.shape[0], self.hidden) or h.dtype != np.float32:
            raise InvalidInputError(f"h: shape {h.shape} dtype {h.dtype}; expected float32 "
                                    f"({self.layers}, {b.shape[0]}, {self.hidden}) from initial_state()/step()")
        y, h2 = self.step_checked_input(b, h)
        return (y[0] if single else y), h2

    def step_checked_input(self, x32: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``step`` without the input checks, for callers that validated already (the streaming
        runtime calls it ~100 times a second): x32 (B, C) float32 C-contiguous and finite, h from
        initial_state()/step(). The output is still checked."""
        y, h2 = self._session.run(self._outs, {self.input_name: x32, self.state_name: h})
        if not (np.isfinite(y).all() and np.isfinite(h2).all()):
            raise ModelOutputError(f"{self.model_file.path}: step model produced non-finite output for finite input")
        return y, h2

    def stream(self) -> "StepStream":
        """A single-stream stepper that keeps its own state in pre-bound buffers (faster per step)."""
        return StepStream(self)

    def run(self, x) -> np.ndarray:
        """Step through a whole sequence (T, C) from the zero state; returns (T, J). Convenience for checks."""
        a = validation.as_float_array(x, "x")
        if a.ndim != 2:
            raise InvalidInputError(f"x: shape {a.shape}; expected (T, {len(self.channels)})")
        h = self.initial_state()
        out = np.empty((a.shape[0], len(self.joints)), np.float32)
        for i in range(a.shape[0]):
            out[i], h = self.step(a[i], h)
        return out


class StepStream:
    """One stream's recurrent state, stepped through onnxruntime IO binding: inputs and outputs live
    in preallocated buffers (two state buffers used in turn), so a step allocates nothing and skips
    the per-call conversions of ``session.run`` (faster per step when first measured, about equal
    on 2026-12-15: docs/results/2026-12-17_docstring_measurements.md#pdckdruntimestep). Not
    thread-safe: one per stream (the StepModel behind it is shared)."""

    def __init__(self, model: StepModel):
        import onnxruntime as ort

        self.model = model
        c, j = len(model.channels), len(model.joints)
        self._x = np.zeros((1, c), np.float32)  # (1, C)
        self._y = np.zeros((1, j), np.float32)  # (1, J)
        self._h = [model.initial_state(1), model.initial_state(1)]  # (L, 1, H) x 2, in turn
        ov = ort.OrtValue.ortvalue_from_numpy  # wraps the numpy buffer, no copy (CPU)
        xv, yv, hv = ov(self._x), ov(self._y), [ov(h) for h in self._h]
        self._bind = []
        for a in (0, 1):  # binding a reads state a, writes state 1 - a
            b = model._session.io_binding()
            b.bind_ortvalue_input(model.input_name, xv)
            b.bind_ortvalue_input(model.state_name, hv[a])
            b.bind_ortvalue_output(model._outs[0], yv)
            b.bind_ortvalue_output(model._outs[1], hv[1 - a])
            self._bind.append(b)
        self._cur = 0

    def reset(self) -> None:
        """Back to the zero initial state."""
        self._h[self._cur].fill(0.0)

    def step(self, x: np.ndarray) -> np.ndarray:
        """x (C,) finite raw units (already validated) -> torque (J,) (a view: copy to keep it)."""
        self._x[0] = x
        self.model._session.run_with_iobinding(self._bind[self._cur])
        self._cur = 1 - self._cur
        if not (np.isfinite(self._y).all() and np.isfinite(self._h[self._cur]).all()):
            raise ModelOutputError(f"{self.model.model_file.path}: step model produced non-finite output "
                                   "for finite input")
        return self._y[0]
