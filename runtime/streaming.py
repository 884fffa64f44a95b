"""StreamingEstimator: push IMU samples as they arrive; get gait cycles with torque curves back.

    push(t (n,), x (n, 24)) -> PushResult(cycles, events, heel_strikes, samples)

Per push, samples are checked as a block (finite timestamps, monotonic time, gaps, NaN/inf,
saturation). Samples that pass go into a fixed-size ring buffer and, one by one, into the heel-
strike detector (pdckd.runtime.segmentation). Each pair of consecutive heel strikes with a
plausible duration is a cycle: the buffered samples are resampled to ``seq_len`` points with
``np.interp`` (the resampling the training cycles got) and all cycles completed in one push are
predicted in one batch.

Faults never crash and never leak into a cycle. A timestamp gap (> ``max_gap_s``), a timestamp
that does not increase, a non-finite timestamp, NaN/inf in a sample, or a saturated sensor
reading *resets segmentation*: the stride in progress is dropped, the buffer cleared, and a new
cycle starts only after two fresh heel strikes. Each fault is reported once as a
:class:`StreamEvent` (in the return value and to ``on_event``); a fault that lasts over many
samples or pushes is reported when it starts, and a ``recovered`` event closes it with its count.
Faulty samples are dropped, never filled.

Plausibility limits: a cycle shorter than ``min_cycle_s`` (0.6 s) or longer than ``max_cycle_s``
(2.0 s) is not emitted (event ``implausible_cycle``). Healthy adult strides take 0.9-1.4 s
(cadence 85-135 strides/min); 0.6 s is a fast run, and beyond 2.0 s the subject has stopped or
the detector missed a stride. Pass another :class:`StreamConfig` to change them.

Memory is bounded: the ring buffer holds ``(max_cycle_s + 1 s) x 2 x sample_rate`` samples (a
cycle's start must still be buffered when its end is confirmed); nothing else grows with time.
One StreamingEstimator follows one stream and is not thread-safe; its TorqueEstimator may be
shared by many.
"""

from __future__ import annotations

import logging
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import validation
from .calibration import Calibration
from .errors import InvalidInputError
from .estimator import TorqueEstimator
from .faults import UNCHECKED, CycleStatus, SegmentSwapError, apply_policy, calibration_swap, check_policy, sample_status
from .phase_stepper import PhaseStepper
from .ringbuffer import RingBuffer
from .segmentation import DetectorConfig, HeelStrikeDetector
from .steps import StepsModel, run_tapes

log = logging.getLogger(__name__)

#: kinds of StreamEvent
EVENT_KINDS = ("gap", "non_monotonic", "invalid_timestamp", "non_finite", "saturated", "recovered",
               "implausible_cycle", "buffer_overrun")
_FAULT_KINDS = ("invalid_timestamp", "non_finite", "saturated")  # kinds that drop samples


@dataclass(frozen=True)
class StreamConfig:
    min_cycle_s: float = 0.6  # plausibility limits of a stride (see module docstring)
    max_cycle_s: float = 2.0
    max_gap_s: float = 0.025  # > 5 periods at 200 Hz: a lost packet or two is bridged, more resets
    # m/s^2 and rad/s: |value| at or above = saturated. None (the default) takes the model's
    # manifest (``full_scale``: the sensor range the model was exported for, +-16 g / +-2000 deg/s
    # unless the export said otherwise), so the stream and ``TorqueEstimator.predict`` agree on
    # what a real reading is; a number overrides it for this stream only.
    acc_limit: float | None = None
    gyro_limit: float | None = None
    initial_cycle_s: float = 1.1  # per-sample mode: phase clock before a stride was measured
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    block: int = 256  # samples per processing block (bounds the buffer headroom a push needs)
    detector_channel: str = "shank_gyro_z"  # the shank's sagittal axis (schema.SAGITTAL_AXIS = z)

    def __post_init__(self) -> None:
        if not (0 < self.min_cycle_s < self.max_cycle_s and self.max_gap_s > 0
                and all(v is None or (isinstance(v, (int, float)) and v > 0) for v in (self.acc_limit, self.gyro_limit))
                and self.initial_cycle_s > 0 and self.block >= 1):
            raise ValueError(f"invalid StreamConfig {self}")


@dataclass(frozen=True)
class Cycle:
    """One completed gait cycle, right heel strike to right heel strike."""

    index: int  # running number of cycles emitted by this estimator
    start: float  # s, heel strike (stream time base)
    end: float  # s, next heel strike
    torque: np.ndarray  # (seq_len, J) float32, N*m/kg
    imu: np.ndarray  # (seq_len, C) float32, the resampled input the torque was computed from
    joints: tuple[str, ...]
    torque_nm: np.ndarray | None = None  # (seq_len, J) N*m when the estimator has a body mass
    ood: float = float("nan")  # out-of-distribution score vs the training stats (TorqueEstimator.ood_score)
    status: CycleStatus = UNCHECKED  # ok / suspect (+ reasons) / unchecked: pdckd.runtime.faults

    @property
    def duration(self) -> float:
        return self.end - self.start

    def peaks(self) -> dict[str, float]:
        """Largest positive (extensor / plantarflexor) moment of each joint, N*m/kg."""
        return {j: float(self.torque[:, i].max()) for i, j in enumerate(self.joints)}


@dataclass(frozen=True)
class StreamEvent:
    kind: str  # one of EVENT_KINDS
    t: float  # s, stream time where it happened (last valid time for invalid timestamps)
    detail: str
    n_samples: int = 0  # samples dropped (for "recovered": the length of the fault)


_new = object.__new__


@dataclass(frozen=True)
class SampleEstimates:
    """Per-sample mode: torque for each pushed sample that has an estimate (see PhaseStepper)."""

    t: np.ndarray  # (m,) s
    torque: np.ndarray  # (m, J) float32 N*m/kg
    phase: np.ndarray  # (m,) fraction of the expected cycle elapsed
    status: np.ndarray | None = None  # (m,) str: label of the last cycle completed before each sample (faults.sample_status)

    @classmethod
    def _of(cls, t, torque, phase, status) -> "SampleEstimates":
        """The runtime's own construction, per wearer per tick: the object the constructor gives
        (equal field for field, frozen, same repr), without the frozen __init__'s object.__setattr__
        per field (timeit: 1.8 vs 0.45 µs; lanes.finish builds two per wearer per tick, and in its
        line profile at 128 wearers they were 62 % of its time). For fields the caller has already
        checked: no __post_init__ runs (these classes have none)."""
        o = _new(cls)
        d = o.__dict__
        d["t"], d["torque"], d["phase"], d["status"] = t, torque, phase, status
        return o


@dataclass(frozen=True)
class PushResult:
    cycles: list[Cycle]
    events: list[StreamEvent]
    heel_strikes: list[float]  # detected in this push (s), including those that start a cycle
    samples: SampleEstimates | None = None  # only in per-sample mode

    @classmethod
    def _of(cls, cycles, events, heel_strikes, samples) -> "PushResult":
        """As SampleEstimates._of."""
        o = _new(cls)
        d = o.__dict__
        d["cycles"], d["events"], d["heel_strikes"], d["samples"] = cycles, events, heel_strikes, samples
        return o


class StreamingEstimator:
    """Segment a live 200 Hz IMU stream into gait cycles and estimate their joint torques.

    ``model``: a model directory / .onnx path, or a TorqueEstimator to share. Built from a path,
    the estimator uses ``threads=1`` (batch-1 calls; measured as fast as 2 threads:
    docs/results/2026-12-15_gateway.md, "Thread default").
    ``body_mass`` (kg) adds ``Cycle.torque_nm``. ``per_sample=True`` also runs the exported steps
    model (one call per push, pdckd.runtime.steps) and returns a torque for every sample after the
    first heel strike (``PushResult.samples``); pass a StepsModel instead of True to share its session.
    Every Cycle carries its out-of-distribution score (``Cycle.ood``) and its fault status
    (``Cycle.status``: ok / suspect with reasons / unchecked, pdckd.runtime.faults); ``policy``
    ("flag" default, or "withhold": a suspect cycle's torque, and the per-sample torques that follow
    it until a cycle is ok again, are NaN). None takes the TorqueEstimator's.
    ``on_cycle`` / ``on_event`` callbacks get the same objects as the return value.
    """

    def __init__(self, model: str | os.PathLike | TorqueEstimator, *, config: StreamConfig = StreamConfig(),
                 body_mass: float | None = None, per_sample: "bool | StepsModel" = False,
                 on_cycle: Callable[[Cycle], None] | None = None,
                 on_event: Callable[[StreamEvent], None] | None = None,
                 threads: int = 1, variant: str | None = None, policy: str | None = None):
        self.estimator = model if isinstance(model, TorqueEstimator) else TorqueEstimator(model, threads=threads,
                                                                                         variant=variant)
        self.config = config
        self.body_mass = None if body_mass is None else float(validation.body_mass(body_mass, 1)[0])
        ch = self.estimator.channels
        if config.detector_channel not in ch:
            raise InvalidInputError(f"detector channel {config.detector_channel!r} not among the model's channels {ch}")
        self._g = ch.index(config.detector_channel)
        self._acc = np.array([i for i, c in enumerate(ch) if "_acc_" in c], dtype=np.intp)
        self._gyro = np.array([i for i, c in enumerate(ch) if "_gyro_" in c], dtype=np.intp)
        # per-channel saturation limit; channels that are neither acc nor gyro: only finiteness
        self._limits = np.full(len(ch), np.inf)
        fs = self.estimator.full_scale  # the manifest's sensor ranges (or the TorqueEstimator's override)
        self.acc_limit = float(fs.acc if config.acc_limit is None else config.acc_limit)  # m/s^2
        self.gyro_limit = float(fs.gyro if config.gyro_limit is None else config.gyro_limit)  # rad/s
        self._limits[self._acc] = self.acc_limit
        self._limits[self._gyro] = self.gyro_limit
        self._ring = RingBuffer(ring_capacity(config, self.estimator.sample_rate_hz), len(ch))
        self._det = HeelStrikeDetector(config.detector)
        self.on_cycle, self.on_event = on_cycle, on_event
        self._stepper = None
        if per_sample:
            model = per_sample if isinstance(per_sample, StepsModel) else StepsModel(self.estimator.manifest.directory)
            self._stepper = PhaseStepper(model, self.estimator.seq_len, config.max_cycle_s, config.initial_cycle_s)
        self._last_t: float | None = None  # last finite timestamp seen (continuity check)
        self._prev_hs: float | None = None  # last heel strike in the current clean segment
        self._fault: list | None = None  # [kind, t_start, n] of a fault in progress
        self._n_cycles = 0
        self.counts: Counter = Counter()  # samples, accepted, dropped, resets, heel strikes, cycles, events
        self.calibration: Calibration | None = None  # sensor-to-segment rotations applied to every sample
        self.policy = self.estimator.policy if policy is None else check_policy(policy)
        self._last_status = UNCHECKED  # status of the last cycle emitted (per-sample estimates carry it)

    # ---- public -----------------------------------------------------------------------------------
    @property
    def joints(self) -> tuple[str, ...]:
        return self.estimator.joints

    @property
    def channels(self) -> tuple[str, ...]:
        return self.estimator.channels

    def calibrate(self, timestamps=None, samples=None, *, standing_s: float = 1.0,
                  calibration: Calibration | None = None) -> Calibration:
        """Fit (or set) the wearer's sensor-to-segment calibration; every later push is rotated by it.

        Give the first seconds of a session: quiet standing for ``standing_s`` seconds, then level
        walking (a few strides; ``runtime.calibration`` explains what each part fixes). Or pass a
        ``calibration`` saved earlier (``Calibration.load(path)``; save with ``.save(path)``).
        Saturation and NaN checks still see the raw readings; the heel-strike detector and the model
        see the calibrated ones.

        Raises:
            InvalidInputError: malformed arrays. CalibrationError: the windows cannot support a
                calibration (a sensor moving while standing, no gait, ...). SegmentSwapError (a
                CalibrationError): the walking window looks like two leg IMUs swapped, which no
                rotation undoes (checked when the export has a fault detector).
        """
        if calibration is None:
            t, x = self._validate(timestamps, samples)
            if not (np.isfinite(t).all() and (np.diff(t) > 0).all()):
                raise InvalidInputError("calibrate: timestamps must be finite and strictly increasing")
            rel = t - t[0]
            std, walk, ch = x[rel < standing_s], x[rel >= standing_s], self.channels
            rate = self.estimator.sample_rate_hz
            det = self.estimator.detector
            swap = calibration_swap(det, lambda s, w: Calibration.fit(s, w, ch, rate), std, t[rel >= standing_s], walk) \
                if det is not None else None
            if swap is not None:
                a, b = swap["segments"]
                raise SegmentSwapError(
                    f"calibrate: the {a} and {b} IMUs look swapped: calibrated as given, "
                    f"{100 * swap['suspect']:.0f} % of the {swap['cycles']} walking cycles fail the fault checks, with "
                    f"the two exchanged {100 * swap['suspect_swapped']:.0f} %; a rotation cannot undo a swap: re-strap "
                    "the sensors (or fix the channel order) and calibrate again", (a, b))
            calibration = Calibration.fit(std, walk, ch, rate)
        elif not isinstance(calibration, Calibration):
            raise InvalidInputError(f"calibration: expected a Calibration, got {type(calibration).__name__}")
        self.calibration = calibration
        return calibration

    def reset(self) -> None:
        """Forget the stream (e.g. a new recording starts): same state as a fresh estimator."""
        self._segment_reset()
        self._last_t = None
        self._fault = None
        self._last_status = UNCHECKED

    def push(self, timestamps, samples) -> PushResult:
        """Feed ``n`` samples: timestamps (n,) in seconds (float or int), samples (n, C) float32/float64
        raw units in the model's channel order (one sample may be given as a scalar and (C,)).

        Raises InvalidInputError for arrays of the wrong shape/dtype or disagreeing lengths (a bug
        in the caller); bad *values* (NaN, saturation, time faults) are reported as events instead.
        """
        st = self._ingest(timestamps, samples)
        y, fq = self.estimator.predict_fused(st.cycle_inputs()) if st.pending else (None, None)
        y_steps = run_tapes(self._stepper.model, [self._stepper.tape])[0] if self._stepper is not None else None
        return self._complete(st, y, y_steps, fused=fq)

    def _new_staged(self) -> "_Staged":
        return _Staged([], [], [], [] if self._stepper is not None else None)

    def _ingest(self, timestamps, samples, *, validated: bool = False, checked: bool = False,
                staged: "_Staged | None" = None) -> "_Staged":
        """Everything of a push up to the model calls: checks, segmentation, cycles to predict
        (``pending``), per-sample steps recorded on the tape. ``_complete`` finishes it; in between
        MultiStreamEstimator batches the model calls of many streams. ``validated``: the arrays
        come from ``_validate`` already; ``checked``: they passed ``_all_good`` already, with no
        fault in progress (runtime.lanes.all_good, for a wearer the array path hands back)."""
        t, x = (timestamps, samples) if validated else self._validate(timestamps, samples)
        st = self._new_staged() if staged is None else staged
        events, hs_out, pending, per = st.events, st.heel_strikes, st.pending, st.per
        n = t.shape[0]
        self.counts["samples"] += n
        if n == 0:
            return st
        if checked:  # _all_good's verdict given; its one side effect, the clock, is ours to do
            self._last_t = float(t[-1])
        if self._fault is None and (checked or self._all_good(t, x)):
            # fast path (almost every push): nothing to report, no reset, one run of samples
            self.counts["accepted"] += n
            for s in range(0, n, self.config.block):
                self._process_block(t[s: s + self.config.block], x[s: s + self.config.block], events, hs_out,
                                    pending, per)
        else:
            good, brk = self._classify(t, x, events)
            self.counts["accepted"] += int(good.sum())
            self.counts["dropped"] += n - int(good.sum())
            # pieces [break_k, break_k+1): segmentation resets at each break, then takes the piece's good samples
            cuts = np.r_[0, np.flatnonzero(brk), n]
            for lo, hi in zip(cuts[:-1], cuts[1:]):
                if lo == hi:
                    continue
                if brk[lo]:
                    self._segment_reset()
                use = lo + np.flatnonzero(good[lo:hi])
                for s in range(0, use.size, self.config.block):
                    blk = use[s: s + self.config.block]
                    self._process_block(t[blk], x[blk], events, hs_out, pending, per)
        return st

    def _complete(self, st: "_Staged", y: np.ndarray | None, y_steps: np.ndarray | None,
                  checks: tuple | None = None, fused: np.ndarray | None = None) -> PushResult:
        """Cycles from the model's output ``y`` (K, T, J) for ``st.pending`` and per-sample torques
        from the tape's outputs ``y_steps``; callbacks; the PushResult. ``checks``: the cycles'
        (ood scores (K,), statuses [K]) computed already (MultiStreamEstimator checks a tick's
        cycles in one batch: each row's result is its own, faults.FaultDetector.score1); else they
        are computed here, from ``fused``: the fault quantities the same model call returned
        (TorqueEstimator.predict_fused), or None."""
        prev_status = self._last_status
        cycles = self._make_cycles(st.pending, y, checks, fused)
        for c in cycles:
            if self.on_cycle:
                self.on_cycle(c)
        for e in st.events:
            self.counts["event_" + e.kind] += 1
            if self.on_event:
                self.on_event(e)
        samples = None
        if self._stepper is not None:
            if st.per_arrays is not None:  # MultiStreamEstimator's array path: (t (m,), refs (m,), phase (m,))
                ts, refs, ph = st.per_arrays
                tq = self._stepper.finish(y_steps, refs)  # (m, J)
            else:
                per = st.per
                tq = self._stepper.finish(y_steps, [p[1] for p in per])  # (m, J)
                ts, ph = np.array([p[0] for p in per]), np.array([p[2] for p in per])
            if ts.size:
                labels, hold = sample_status(ts, [(c.end, c.status) for c in cycles], prev_status)
                if self.policy == "withhold" and hold.any():
                    tq = tq.copy()
                    tq[hold] = np.nan
                samples = SampleEstimates._of(ts, tq, ph, labels)
            else:
                samples = self._empty_samples()
        return PushResult._of(cycles, st.events, st.heel_strikes, samples)

    # ---- internals --------------------------------------------------------------------------------
    def _empty_samples(self) -> SampleEstimates:
        return SampleEstimates(np.empty(0), np.empty((0, len(self.joints)), np.float32), np.empty(0), np.empty(0, "<U9"))

    def _validate(self, timestamps, samples) -> tuple[np.ndarray, np.ndarray]:
        c = len(self.channels)
        t = validation.as_float_array(timestamps, "timestamps", allow_int=True)
        x = validation.as_float_array(samples, "samples")
        if t.ndim == 0 and x.shape == (c,):
            t, x = t.reshape(1), x.reshape(1, c)
        if t.ndim != 1:
            raise InvalidInputError(f"timestamps: shape {t.shape}; expected (n,) seconds")
        if x.ndim != 2 or x.shape[1] != c:
            raise InvalidInputError(f"samples: shape {x.shape}; expected (n, {c}) in channel order "
                                    f"{self.channels[0]}..{self.channels[-1]}")
        if x.shape[0] != t.shape[0]:
            raise InvalidInputError(f"timestamps ({t.shape[0]}) and samples ({x.shape[0]}) differ in length; "
                                    "expected one timestamp per sample")
        return t.astype(np.float64, copy=False), x

    def _fault_event(self, kind: str | None, t: float, events: list) -> None:
        """Open/extend/close the fault in progress; one event when it starts, one when it ends."""
        f = self._fault
        if f is not None and f[0] == kind:
            f[2] += 1
            return
        if f is not None:
            events.append(StreamEvent("recovered", t, f"{f[2]} {f[0]} sample(s) dropped from t={f[1]:.3f} s", f[2]))
            self._fault = None
        if kind is not None:
            what = {"invalid_timestamp": "non-finite timestamp", "non_finite": "NaN/inf in a sample",
                    "saturated": f"sensor at its range limit (acc >= {self.acc_limit:.1f} m/s^2 or "
                                 f"gyro >= {self.gyro_limit:.2f} rad/s)"}[kind]
            events.append(StreamEvent(kind, t, f"{what}; segmentation reset, samples dropped", 1))
            self._fault = [kind, t, 1]

    def _all_good(self, t: np.ndarray, x: np.ndarray) -> bool:
        """True when every sample is usable and time runs on without a gap (then updates the clock).
        One comparison covers NaN, inf and saturation: NaN < limit is False."""
        gap = self.config.max_gap_s
        t0 = float(t[0])
        if self._last_t is not None and not (0.0 < t0 - self._last_t <= gap):
            return False
        if t.shape[0] > 1:
            d = t[1:] - t[:-1]
            if not (d.min() > 0.0 and d.max() <= gap):  # False for NaN too
                return False
        elif t0 != t0 or t0 in (float("inf"), float("-inf")):
            return False
        if not (np.abs(x) < self._limits).all():
            return False
        self._last_t = float(t[-1])
        return True

    def _classify(self, t: np.ndarray, x: np.ndarray, events: list) -> tuple[np.ndarray, np.ndarray]:
        """good (n,): the sample is used; brk (n,): segmentation resets before this sample."""
        cfg = self.config
        n = t.shape[0]
        tfin = np.isfinite(t)
        dfin = np.isfinite(x).all(axis=1)
        with np.errstate(invalid="ignore"):
            sat = (np.abs(x[:, self._acc]) >= self.acc_limit).any(axis=1) | \
                  (np.abs(x[:, self._gyro]) >= self.gyro_limit).any(axis=1)
        # each finite timestamp against the previous finite one (also across pushes)
        fi = np.flatnonzero(tfin)
        last_before = float("nan") if self._last_t is None else self._last_t
        prev = np.empty(fi.size)
        if fi.size:
            prev[0] = np.nan if self._last_t is None else self._last_t
            prev[1:] = t[fi[:-1]]
            self._last_t = float(t[fi[-1]])
        with np.errstate(invalid="ignore"):
            dt = t[fi] - prev
            nonmono = np.zeros(n, bool)
            gap = np.zeros(n, bool)
            nonmono[fi] = dt <= 0
            gap[fi] = dt > cfg.max_gap_s
        prev_full = np.full(n, np.nan)
        prev_full[fi] = prev
        good = tfin & dfin & ~sat
        bad = ~good
        brk = bad | nonmono | gap
        # the first good sample after a bad one closes the fault in progress ("recovered")
        closes = good & np.r_[self._fault is not None, bad[:-1]]
        last_fin = np.maximum.accumulate(np.where(tfin, np.arange(n), -1))
        for i in np.flatnonzero(brk | closes):
            # where it happened: its own timestamp, else the last finite one before it
            ti = float(t[i]) if tfin[i] else float(t[last_fin[i]]) if last_fin[i] >= 0 else last_before
            if nonmono[i]:
                events.append(StreamEvent("non_monotonic", ti, f"timestamp {t[i]:.6f} s after {prev_full[i]:.6f} s "
                                          "(expected strictly increasing); segmentation reset, new time base"))
            elif gap[i]:
                events.append(StreamEvent("gap", ti, f"{t[i] - prev_full[i]:.3f} s without samples after "
                                          f"{prev_full[i]:.3f} s (limit {cfg.max_gap_s} s); segmentation reset"))
            kind = None if good[i] else "invalid_timestamp" if not tfin[i] else "non_finite" if not dfin[i] else "saturated"
            self._fault_event(kind, ti, events)
        return good, brk

    def _segment_reset(self) -> None:
        if len(self._ring) or self._prev_hs is not None:  # count only resets that dropped something
            self.counts["resets"] += 1
        self._det.reset()
        self._ring.clear()
        self._prev_hs = None
        if self._stepper is not None:
            self._stepper.reset()

    def _process_block(self, t: np.ndarray, x: np.ndarray, events, hs_out, pending, per) -> None:
        if self.calibration is not None:  # after the raw-value checks, before detector, buffer and model
            x = self.calibration.apply(x)
        self._ring.append(t, x)
        self._process_samples(t, x, 0, events, hs_out, pending, per)

    def _process_samples(self, t: np.ndarray, x: np.ndarray, start: int, events, hs_out, pending, per) -> None:
        """Detector and phase stepper over samples ``start:`` of a block already calibrated and in the
        ring buffer (MultiStreamEstimator's array path hands a wearer over here mid-block)."""
        g = x[start:, self._g].tolist()
        tl = t[start:].tolist()
        det = self._det.update
        step = self._stepper
        for i, ti in enumerate(tl, start):
            hs = det(ti, g[i - start])
            if hs is not None:
                self._heel_strike(hs, ti, events, hs_out, pending)
            if step is not None:
                if hs is not None:
                    w = self._ring.window(hs, ti)
                    if w is not None:
                        step.start(hs, *w)
                    y = step._y if step.active else None
                else:
                    y = step.advance(ti, x[i])
                if y is not None:
                    per.append((ti, y, step.phase))

    def _heel_strike(self, hs: float, t_now: float, events, hs_out, pending) -> None:
        cfg = self.config
        hs_out.append(hs)
        self.counts["heel_strikes"] += 1
        if self._det.replaced:  # the previous one was a false start: no cycle from it
            self._prev_hs = None
            self.counts["heel_strikes_replaced"] += 1
        prev, self._prev_hs = self._prev_hs, hs
        if prev is None:
            return
        dur = hs - prev
        if not (cfg.min_cycle_s <= dur <= cfg.max_cycle_s):
            events.append(StreamEvent("implausible_cycle", hs, f"cycle {prev:.3f}-{hs:.3f} s lasts {dur:.3f} s, outside "
                                      f"the plausible {cfg.min_cycle_s}-{cfg.max_cycle_s} s; not emitted"))
            return
        w = self._ring.window(prev, hs)
        if w is None:
            events.append(StreamEvent("buffer_overrun", hs, f"cycle {prev:.3f}-{hs:.3f} s no longer buffered "
                                      f"(samples arrive faster than {self.estimator.sample_rate_hz} Hz?); not emitted"))
            return
        tw, xw = w
        grid = cycle_grid(prev, hs, self.estimator.seq_len)
        pending.append((prev, hs, resample(grid, tw, xw)))
        if self._stepper is not None:
            self._stepper.duration = dur

    def _make_cycles(self, pending, y: np.ndarray | None, checks: tuple | None = None,
                     fused: np.ndarray | None = None) -> list[Cycle]:
        """Cycles from the model output y (K, T, J) for the K pending (start, end, imu) in order;
        ``checks`` (ood (K,), statuses) as ``TorqueEstimator.check_cycles`` gives them, else computed
        here (with ``fused``, the fault quantities of the same call, or None)."""
        if not pending:
            return []
        ood, status = self.estimator.check_cycles(np.stack([p[2] for p in pending]), y, fused) if checks is None else checks
        y, status = apply_policy(y, status, self.policy)
        out = []
        for k, (a, b, xr) in enumerate(pending):
            nm = None if self.body_mass is None else (y[k] * np.float32(self.body_mass)).astype(np.float32)
            out.append(Cycle(self._n_cycles, a, b, y[k], xr, self.joints, nm, float(ood[k]), status[k]))
            self._n_cycles += 1
        self.counts["cycles"] += len(out)
        self.counts["cycles_suspect"] += sum(s.suspect for s in status)
        self._last_status = status[-1]
        return out


def ring_capacity(config: StreamConfig, rate_hz: float) -> int:
    """Samples a stream's ring buffer holds: two of the longest cycles plus a second at ``rate_hz``,
    and a block (a heel strike's window and the stepper's replay reach back at most that far)."""
    return int(math.ceil((config.max_cycle_s + 1.0) * rate_hz * 2)) + config.block


def resample(grid: np.ndarray, tw: np.ndarray, xw: np.ndarray) -> np.ndarray:
    """``np.interp(grid, tw, xw[:, c])`` for every channel c at once, bitwise: grid (T,) float64
    strictly increasing inside [tw[0], tw[-1]], tw (m,) strictly increasing float64 s, xw (m, C)
    finite -> (T, C) float32. The same float64 operations as numpy's C loop (the bracket j with tw[j] <= g <
    tw[j+1]; tw[j]'s own value on an exact hit and at the last sample; otherwise
    slope * (g - tw[j]) + xw[j] with slope = (xw[j+1] - xw[j]) / (tw[j+1] - tw[j])), on (T, C)
    arrays: ~15 numpy calls instead of one np.interp per channel (24 of them were ~60 % of a heel
    strike's resampling). Tested against np.interp bit for bit.

    Cost (a heel strike pays it once per cycle; issue 22): ``take`` gathers rows ~3x faster than
    fancy indexing here, and only the T bracketing rows are widened to float64 (np.interp's type),
    not the window's m."""
    j = tw.searchsorted(grid, side="right") - 1  # (T,) in 0..m-1 since tw[0] <= grid <= tw[-1]
    jn = j + 1  # m where grid == tw[-1]: clipped to m-1 below, an exact hit replaced anyway
    fj = xw.take(j, axis=0).astype(np.float64)  # (T, C) as np.interp converts its fp
    fn = xw.take(jn, axis=0, mode="clip").astype(np.float64)
    tj = tw.take(j)
    dt = tw.take(jn, mode="clip") - tj  # (T,) > 0 except at an exact hit on the last sample
    if dt[-1] == 0.0:
        dt[-1] = 1.0  # that row is an exact hit, replaced below: no 0 / 0 to silence
    y = (fn - fj) / dt[:, None] * (grid - tj)[:, None] + fj
    hit = np.flatnonzero(tj == grid)  # exact hits (j == m - 1 is one: tw[-1] <= grid <= tw[-1])
    if hit.size:
        y[hit] = fj[hit]
    return y.astype(np.float32)  # (T, C)


_ARANGE: dict[int, np.ndarray] = {}


def cycle_grid(start: float, end: float, n: int) -> np.ndarray:
    """``np.linspace(start, end, n)`` bitwise (numpy's own steps: arange * ((end - start) / (n - 1))
    + start, the last point set to ``end``) for n >= 2 and end > start, without its ~8 µs of
    argument handling (a heel strike's grid). Tested against np.linspace."""
    a = _ARANGE.get(n)
    if a is None:
        a = _ARANGE[n] = np.arange(n, dtype=np.float64)
    y = a * ((end - start) / (n - 1))
    y += start
    y[-1] = end
    return y


@dataclass
class _Staged:
    """A push between ``_ingest`` and ``_complete``."""

    events: list
    heel_strikes: list
    pending: list  # (start, end, imu (T, C) float32) of the cycles completed in this push
    per: list | None  # (t, tape reference, phase) per sample with an estimate (per-sample mode)
    per_arrays: tuple | None = None  # the same as arrays (t (m,), refs (m,) intp, phase (m,)): the array path

    def cycle_inputs(self) -> np.ndarray:
        return np.stack([p[2] for p in self.pending])  # (K, T, C) float32
