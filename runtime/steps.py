"""The per-sample path: phase-grid steps of one or many streams, run as rows of ONE onnxruntime call.

    StepsModel.run(x (T, R, C), lens (R,), h (L, R, H)) -> torque (T, R, J), h_out (L, R, H)

Profile of the old path (one ``student_step.onnx`` call per grid step; measured:
docs/results/2026-12-15_gateway.md, "Per-sample path"): most of each step was onnxruntime's
per-call overhead, a small part the arithmetic (a 384 x 152 matrix-vector product). So a stream no longer
steps the model while it segments a push: its :class:`StepTape` records the grid inputs, and
``run_tapes`` runs every tape's steps at the end of the push, for one stream (the single-wearer
StreamingEstimator) or for all wearers of a tick (MultiStreamEstimator) at once.

A tape holds rows: the first continues the stream's recurrent state, each heel strike starts a
new row from the zero state. Rows of unequal length share a call through ``seq_lens``. Each row
is computed independently of the others in the batch, so a stream's outputs are bitwise the same
whatever it shares the call with (tested), and bitwise those of stepping ``student_step.onnx``
one sample at a time (verified at export, tested).
"""

from __future__ import annotations

import os

import logging

import numpy as np

from .errors import ModelLoadError, ModelOutputError
from .estimator import check_io
from .session import SessionSettings
from .step import RecurrentModel

log = logging.getLogger(__name__)

STEPS_VARIANT = "steps"


class StepsModel(RecurrentModel):
    """The exported multi-step model (``student_steps.onnx``). Thread-safe; state lives in tapes.

    ``threads`` defaults to 1: a tick's call is small, and a second thread pays off only for
    hundreds of rows on an otherwise idle CPU (measure with pdckd-bench).
    Raises ModelLoadError when the directory has no verified steps model (manifest < v2)."""

    def __init__(self, model_dir: str | os.PathLike, *, threads: int = 1, settings: SessionSettings | None = None):
        super().__init__(model_dir, STEPS_VARIANT, threads, settings)
        mf = self.model_file
        self.lens_name = mf.entry.get("lengths", "seq_lens")
        data_in = [i.name for i in self._session.get_inputs() if i.name not in (self.state_name, self.lens_name)]
        outs = [o.name for o in self._session.get_outputs()]
        if len(data_in) != 1 or len(outs) != 2:
            raise ModelLoadError(f"{mf.path}: steps model inputs {[i.name for i in self._session.get_inputs()]} / "
                                 f"outputs {outs}; expected (imu, {self.lens_name}, {self.state_name}) -> (torque, h_out)")
        self.input_name = data_in[0]
        check_io(self._session, mf, {self.input_name: 3, self.lens_name: 1, self.state_name: 3}, {outs[0]: 3, outs[1]: 3})
        self._outs = outs
        self._one: "StepModel | None | bool" = None  # the one-step model, opened on the first one-step call
        self._h0 = np.zeros((self.layers, 1, self.hidden), np.float32)  # (L, 1, H) zero state, read only
        self._lens = [np.array([k], np.int32) for k in range(64)]  # seq_lens of one row, read only

    def one_step(self) -> "StepModel | None":
        """The exported one-step model (``student_step.onnx``, same GRU op and weights: bitwise the
        same output as a one-step row here, checked at export) for pushes that carry a single grid
        step: its call costs ~15 µs against ~22 µs for this graph's (loop, lengths), measured:
        docs/results/2026-12-15_gateway.md. None when the directory has no verified step model."""
        if self._one is None:
            from .step import StepModel

            try:
                self._one = StepModel(self.manifest.directory, settings=self.settings)
            except ModelLoadError as e:
                log.info("no one-step model beside %s (%s); one-step pushes use the steps model", self.model_file.path, e)
                self._one = False
        return self._one or None

    def run(self, x: np.ndarray, lens: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x (T, R, C) float32 C-contiguous, finite, raw units (checked by the caller: the streams
        check every sample); lens (R,) int32 in 1..T; h (L, R, H) float32. Outputs past a row's
        length are padding. Raises ModelOutputError for non-finite output."""
        y, h2 = self._session.run(self._outs, {self.input_name: x, self.lens_name: lens, self.state_name: h})
        # h_out is each row's last GRU output, and torque = head(output) at every step: a non-finite
        # state shows in the torque (NaN * w is NaN for any w, inf * 0 too), so one check covers both
        if not np.isfinite(y).all():
            raise ModelOutputError(f"{self.model_file.path}: steps model produced non-finite output for finite input")
        return y, h2

    def tape(self) -> "StepTape":
        return StepTape(self.layers, self.hidden, len(self.channels))


class StepTape:
    """One stream's recurrent state and the grid steps it asked for since the last run. Not
    thread-safe: one per stream. Memory: a float32 buffer that grows to the largest push seen."""

    def __init__(self, layers: int, hidden: int, n_channels: int, capacity: int = 64):
        self._one = None  # StepStream of the one-step model for one-step pushes (made on the first)
        self._h_bound = False  # the state lives in that StepStream's current buffer (no copy needed)
        self.h = np.zeros((layers, hidden), np.float32)  # (L, H): state before the first row
        self._x = np.empty((capacity, n_channels), np.float32)  # (cap, C) grid inputs of this push
        self.n = 0  # steps recorded
        self._rows: list[list] = []  # [start, zero_state]; row i spans [start_i, start_{i+1})

    @property
    def h(self) -> np.ndarray:
        """(L, H) float32: the recurrent state before the next row (a view: copy to keep it)."""
        return self._h

    @h.setter
    def h(self, v: np.ndarray) -> None:
        self._h = v
        self._h_bound = False

    def reset(self) -> None:
        """The next step starts from the zero state (a heel strike, or a fault)."""
        if self._rows and self._rows[-1][0] == self.n:
            self._rows[-1][1] = True  # nothing recorded since the last row began: restart that row
        else:
            self._rows.append([self.n, True])

    def add(self, x: np.ndarray) -> int:
        """Record one grid input x (C,) (finite, raw units); returns its index in this run's outputs."""
        if not self._rows:
            self._rows.append([0, False])
        if self.n == self._x.shape[0]:
            self._x = np.concatenate([self._x, np.empty_like(self._x)])
        self._x[self.n] = x  # cast to float32, as the step model's input
        self.n += 1
        return self.n - 1

    def add_many(self, xs: np.ndarray) -> int:
        """``add`` for each row of xs (K, C), K >= 1; returns the last one's index."""
        if not self._rows:
            self._rows.append([0, False])
        k = xs.shape[0]
        while self.n + k > self._x.shape[0]:
            self._x = np.concatenate([self._x, np.empty_like(self._x)])
        self._x[self.n: self.n + k] = xs  # cast to float32, as add does
        self.n += k
        return self.n - 1

    def rows(self) -> list[tuple[int, int, bool]]:
        """(start, end, from_zero) of every row, empty rows included."""
        starts = [r[0] for r in self._rows] + [self.n]
        return [(s, e, z) for (s, z), e in zip(((r[0], r[1]) for r in self._rows), starts[1:])]

    def clear(self) -> None:
        self.n = 0
        self._rows = []


def run_tapes(model: StepsModel, tapes: list[StepTape], extra: list | None = None):
    """Run every tape's recorded steps in one call; returns per tape its outputs (n_i, J) in step
    order and leaves each tape cleared, holding the state after its last step.

    ``extra``: more rows already packed, [(x (K, R, C) float32, lens (R,) int32, h (L, R, H))]
    (MultiStreamEstimator's array path, runtime.lanes); they share the call and the return value
    becomes (tape outputs, [(y (K', R, J), h_out (L, R, H)) per block]) (K' >= K: the call's length)."""
    if extra:
        return _run_with_blocks(model, tapes, extra)
    if len(tapes) == 1 and len(tapes[0]._rows) == 1 and tapes[0].n:  # one stream, one row: most pushes
        tp = tapes[0]
        n = tp.n
        one = model.one_step() if n == 1 else None
        if one is not None:  # a one-sample packet: the one-step graph through IO binding, same bits
            y = _one_step(one, tp, tp._rows[0][1])  # (1, J), valid until the tape's next run
        else:
            h = model._h0 if tp._rows[0][1] else np.ascontiguousarray(tp.h[:, None])  # (L, 1, H)
            y, h_out = model.run(tp._x[:n].reshape(n, 1, -1), model._lens[n] if n < 64 else np.array([n], np.int32), h)
            y = y[:, 0]  # (n, J)
            tp.h = h_out[:, 0]
        tp.n = 0
        tp._rows = []
        return [y]
    rows = [(k, s, e, z) for k, tp in enumerate(tapes) for (s, e, z) in tp.rows() if e > s]
    J = len(model.joints)
    if len(rows) == 1:  # one stream, one row (most single-wearer pushes): no packing, no copies
        k, s, e, z = rows[0]
        tp = tapes[k]
        h = np.zeros((model.layers, 1, model.hidden), np.float32) if z else np.ascontiguousarray(tp.h[:, None])
        one = model.one_step() if e - s == 1 else None
        out = [np.empty((0, J), np.float32)] * len(tapes)
        if one is not None:  # a one-sample packet: the cheaper one-step graph, same bits
            y, h_out = one.step_checked_input(tp._x[s:e], h)  # (1, J), (L, 1, H)
            out[k] = y
        else:
            y, h_out = model.run(tp._x[s:e].reshape(e - s, 1, -1), np.array([e - s], np.int32), h)
            out[k] = y[:, 0]  # (n, J)
        tp.h = h_out[:, 0]
    else:
        out = [np.empty((tp.n, J), np.float32) for tp in tapes]
        if rows:
            lens = np.array([e - s for _, s, e, _ in rows], np.int32)
            x = np.zeros((int(lens.max()), len(rows), tapes[0]._x.shape[1]), np.float32)  # (T, R, C); zero padding
            h = np.zeros((model.layers, len(rows), model.hidden), np.float32)  # (L, R, H)
            for r, (k, s, e, z) in enumerate(rows):
                x[: e - s, r] = tapes[k]._x[s:e]
                if not z:
                    h[:, r] = tapes[k].h
            y, h_out = model.run(x, lens, h)  # (T, R, J), (L, R, H)
            for r, (k, s, e, _) in enumerate(rows):
                out[k][s:e] = y[: e - s, r]
                tapes[k].h = h_out[:, r]  # rows of a tape are in time order: the last one wins
    for tp in tapes:
        if tp._rows and tp._rows[-1][1] and tp._rows[-1][0] == tp.n:  # ended on a reset with no step after it
            tp.h = np.zeros_like(tp.h)
        tp.clear()
    return out


def _run_with_blocks(model: StepsModel, tapes: list[StepTape], extra: list) -> tuple[list, list]:
    rows = [(k, s, e, z) for k, tp in enumerate(tapes) for (s, e, z) in tp.rows() if e > s]
    J = len(model.joints)
    out = [np.empty((tp.n, J), np.float32) for tp in tapes]
    if not rows and len(extra) == 1:  # only the array path's rows: no packing
        x, lens, h = extra[0]
        y, h_out = model.run(x, lens, h)
        blocks = [(y, h_out)]
    else:
        T = max([e - s for _, s, e, _ in rows] + [b[0].shape[0] for b in extra])
        R = len(rows) + sum(b[0].shape[1] for b in extra)
        C = extra[0][0].shape[2]
        x = np.zeros((T, R, C), np.float32)  # (T, R, C); zero padding
        h = np.zeros((model.layers, R, model.hidden), np.float32)  # (L, R, H)
        lens = np.empty(R, np.int32)
        for r, (k, s, e, z) in enumerate(rows):
            x[: e - s, r] = tapes[k]._x[s:e]
            lens[r] = e - s
            if not z:
                h[:, r] = tapes[k].h
        r0 = len(rows)
        spans = []
        for bx, bl, bh in extra:
            r1 = r0 + bx.shape[1]
            x[: bx.shape[0], r0:r1] = bx
            lens[r0:r1] = bl
            h[:, r0:r1] = bh
            spans.append((r0, r1))
            r0 = r1
        y, h_out = model.run(x, lens, h)  # (T, R, J), (L, R, H)
        for r, (k, s, e, _) in enumerate(rows):
            out[k][s:e] = y[: e - s, r]
            tapes[k].h = h_out[:, r]
        blocks = [(y[:, a:b], h_out[:, a:b]) for a, b in spans]
    for tp in tapes:
        if tp._rows and tp._rows[-1][1] and tp._rows[-1][0] == tp.n:
            tp.h = np.zeros_like(tp.h)
        tp.clear()
    return out, blocks


def _one_step(one, tp: StepTape, zero: bool) -> np.ndarray:
    """One step of ``tp`` through a StepStream (pre-bound buffers, two state buffers in turn: the
    old per-step path's mechanics, ~2 numpy calls around the onnxruntime call). The state stays in
    the stream's buffer between one-step pushes; another path that sets ``tp.h`` unbinds it."""
    ss = tp._one
    if ss is None:
        ss = tp._one = one.stream()
        raw = getattr(one._session, "_sess", None)  # the pybind session behind onnxruntime's InferenceSession
        binds = [getattr(b, "_iobinding", None) for b in ss._bind]
        ok = raw is not None and hasattr(raw, "run_with_iobinding") and None not in binds and \
            not (hasattr(raw, "is_webgpu_graph_capture_enabled") and raw.is_webgpu_graph_capture_enabled())
        ss._raw, ss._raw_bind = (raw, binds) if ok else (None, None)
    cur = ss._h[ss._cur]  # (L, 1, H): the buffer the next run reads
    if zero:
        cur.fill(0.0)
    elif not tp._h_bound:
        cur[:, 0] = tp.h
    ss._x[0] = tp._x[0]
    if ss._raw is None:
        one._session.run_with_iobinding(ss._bind[ss._cur])
    else:  # onnxruntime's own session object: the Python wrapper's per-call checks cost ~1 µs of ~15
        ss._raw.run_with_iobinding(ss._raw_bind[ss._cur], None)
    ss._cur = 1 - ss._cur
    # a non-finite state shows in the torque (see StepsModel.run); J floats summed in float64 cannot
    # overflow, and s - s is 0 exactly when the sum (so every term) is finite: two C calls, not numpy's four
    s = sum(ss._y.ravel().tolist())
    if s - s != 0.0:
        raise ModelOutputError(f"{one.model_file.path}: step model produced non-finite output for finite input")
    tp.h = ss._h[ss._cur][:, 0]  # (L, H) view of the output state
    tp._h_bound = True
    return ss._y
