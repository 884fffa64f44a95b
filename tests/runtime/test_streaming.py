"""StreamingEstimator: chunking invariance, cycles equal predict, faults reset and are reported,
bounded memory, per-sample step mode. (Heel-strike accuracy on the synthetic gait streams:
tests/runtime/test_segmentation.py.)"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from pdckd import schema
from pdckd.runtime import InvalidInputError, StreamConfig, StreamingEstimator, TorqueEstimator
from pdckd.runtime.steps import StepsModel, run_tapes
from pdckd.runtime.phase_stepper import PhaseStepper


@pytest.fixture(scope="module")
def est(tiny_artifacts) -> TorqueEstimator:
    return TorqueEstimator(tiny_artifacts, threads=1)


@pytest.fixture(scope="module")
def stream(toy_stream):
    return toy_stream(30.0)


def _run(est, t, x, chunks, **kw):
    se = StreamingEstimator(est, **kw)
    cycles, events, hs = [], [], []
    i = 0
    for n in chunks:
        if i >= t.size:
            break
        r = se.push(t[i:i + n], x[i:i + n])
        cycles += r.cycles
        events += r.events
        hs += r.heel_strikes
        i += n
    assert i >= t.size
    return se, cycles, events, hs


def test_chunk_size_does_not_change_the_result(est, stream):
    t, x, _ = stream
    _, c_all, e_all, hs_all = _run(est, t, x, [t.size])
    _, c_one, e_one, hs_one = _run(est, t, x, [1] * t.size)
    rng = np.random.default_rng(0)
    _, c_rnd, e_rnd, hs_rnd = _run(est, t, x, rng.integers(1, 400, t.size).tolist())
    assert len(c_all) >= 24
    for cs, hss in ((c_one, hs_one), (c_rnd, hs_rnd)):
        assert hss == hs_all  # the detector sees the same samples in the same order: identical floats
        assert [(c.start, c.end) for c in cs] == [(c.start, c.end) for c in c_all]
        for a, b in zip(cs, c_all):
            np.testing.assert_array_equal(a.imu, b.imu)
            # cycles predicted in batches of different sizes: GEMM blocking may differ in the last bits
            np.testing.assert_allclose(a.torque, b.torque, rtol=1e-5, atol=1e-6)
    assert e_all == e_one == e_rnd == []


def test_cycles_are_the_resampled_stream_and_equal_predict(est, stream):
    t, x, truth = stream
    se, cycles, _, _ = _run(est, t, x, [7] * (t.size // 7 + 1), body_mass=70.0)
    for c in cycles:
        assert 0.6 <= c.duration <= 2.0
        assert np.abs(truth - c.start).min() < 0.02 and np.abs(truth - c.end).min() < 0.02
        grid = np.linspace(c.start, c.end, schema.SEQ_LEN)
        ref = np.stack([np.interp(grid, t, x[:, k]) for k in range(x.shape[1])], axis=1)
        # independent resampling of the raw stream: same np.interp, float32 storage
        np.testing.assert_allclose(c.imu, ref, rtol=1e-6, atol=1e-6)
        # single-cycle predict vs the batched call inside push: float rounding only
        np.testing.assert_allclose(c.torque, est.predict(c.imu), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(c.torque_nm, c.torque * 70.0, rtol=1e-6, atol=0)
        assert c.torque.dtype == np.float32 and c.joints == schema.JOINTS
    assert [c.index for c in cycles] == list(range(len(cycles)))
    assert se.counts["cycles"] == len(cycles) and se.counts["accepted"] == t.size


def _faulted(stream, kind):
    t, x, _ = stream
    t, x = t.copy(), x.copy()
    i = t.size // 2  # 15 s
    if kind == "gap":
        keep = np.ones(t.size, bool)
        keep[i:i + 60] = False  # 300 ms without samples
        return t[keep], x[keep], (t[i - 1], t[i + 60])
    if kind == "non_finite":
        x[i:i + 40, 3] = np.nan
        x[i + 10, 20] = np.inf
    elif kind == "saturated":
        x[i:i + 5, schema.channel_index("foot_acc_z")] = 16 * schema.GRAVITY
    elif kind == "invalid_timestamp":
        t[i:i + 3] = np.nan
    elif kind == "non_monotonic":
        t[i:] -= 100.0  # clock restarted: a new time base, not a fault forever
    return t, x, (t[i - 1], t[i + 40])


@pytest.mark.parametrize("kind", ["gap", "non_finite", "saturated", "invalid_timestamp", "non_monotonic"])
@pytest.mark.parametrize("chunk", [1, 25, 10_000])
def test_faults_reset_segmentation_and_are_reported(est, stream, kind, chunk):
    t, x, (f0, f1) = _faulted(stream, kind)
    seen = []
    se, cycles, events, _ = _run(est, t, x, [chunk] * (t.size // chunk + 1), on_event=seen.append)
    assert seen == events
    kinds = [e.kind for e in events]
    assert kinds.count(kind) == 1, kinds  # one report per fault, however it was chunked
    if kind in ("non_finite", "saturated", "invalid_timestamp"):
        assert kinds == [kind, "recovered"]
        assert events[1].n_samples == {"non_finite": 40, "saturated": 5, "invalid_timestamp": 3}[kind]
    else:
        assert kinds == [kind]
    # no cycle spans the fault; cycles resume within three strides after it
    if kind == "non_monotonic":
        before = [c for c in cycles if c.start < 0 or c.start > 5]  # two time bases: split on the jump index
        after_jump = [c for c in cycles if c.index > 0 and c.start < cycles[c.index - 1].start]
        assert len(after_jump) == 1 and before
    else:
        assert not [c for c in cycles if c.start < f1 and c.end > f0]
        resumed = [c for c in cycles if c.start >= f1]
        assert resumed and resumed[0].start - f1 < 3 * 1.1 + 0.1
    assert np.isfinite(np.stack([c.torque for c in cycles])).all()
    assert se.counts["resets"] >= 1


def test_implausible_cycle_is_reported_not_emitted(est, toy_stream):
    t, x, _ = toy_stream(12.0)
    stand = (t > 5.0) & (t < 8.5)  # subject stands still: no swing peak for 3.5 s
    x = x.copy()
    x[stand, schema.channel_index("shank_gyro_z")] = np.random.default_rng(1).normal(0, 0.05, stand.sum())
    _, cycles, events, _ = _run(est, t, x, [50] * 300)
    assert [e.kind for e in events] == ["implausible_cycle"]
    assert "outside the plausible 0.6-2.0 s" in events[0].detail
    assert all(0.6 <= c.duration <= 2.0 for c in cycles)


def test_push_rejects_malformed_arrays(est):
    se = StreamingEstimator(est)
    for ts, xs, match in [
        (np.zeros(3), np.zeros((3, 23)), r"shape \(3, 23\); expected \(n, 24\)"),
        (np.zeros(3), np.zeros((2, 24)), r"timestamps \(3\) and samples \(2\) differ"),
        (np.zeros((3, 1)), np.zeros((3, 24)), r"timestamps: shape \(3, 1\)"),
        (np.zeros(3), np.zeros((3, 24), np.int32), "dtype int32"),
        (np.array(["a", "b"]), np.zeros((2, 24)), "timestamps: dtype <U1"),
        (np.zeros(3, bool), np.zeros((3, 24)), "timestamps: dtype bool"),
    ]:
        with pytest.raises(InvalidInputError, match=match):
            se.push(ts, xs)
    r = se.push(0.0, np.zeros(24))  # one sample as a scalar and (C,)
    assert r.cycles == [] and r.events == []
    r = se.push(np.zeros(0), np.zeros((0, 24)))
    assert r.cycles == [] and se.counts["samples"] == 1


def test_memory_is_bounded(est, toy_stream):
    """Minutes of stream, with faults, at constant memory: the ring buffer is the only store."""
    t, x, _ = toy_stream(60.0, seed=3)
    x[3000:3020] = np.nan
    se = StreamingEstimator(est)
    cap = se._ring.capacity
    assert cap == int(np.ceil((2.0 + 1.0) * 200 * 2)) + 256
    tracemalloc.start()
    try:
        sizes = []
        for rep in range(6):  # 6 simulated minutes
            for i in range(0, t.size, 20):
                se.push(t[i:i + 20] + 60.0 * rep, x[i:i + 20])
            sizes.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
    assert len(se._ring) <= cap
    # after the first minute nothing accumulates (allowance: allocator noise, counters)
    assert sizes[-1] - sizes[1] < 64 * 1024, sizes
    assert se.counts["cycles"] > 250


# ---- per-sample mode ------------------------------------------------------------------------------
def test_phase_stepper_equals_whole_cycle_model_when_the_duration_is_known(est, stream, tiny_artifacts):
    t, x, truth = stream
    steps = StepsModel(tiny_artifacts)
    t0, t1 = truth[3], truth[4]
    ps = PhaseStepper(steps, schema.SEQ_LEN, max_cycle_s=2.0, initial_cycle_s=t1 - t0)
    ps.trace = []
    sel = (t >= t0 - 0.01) & (t <= t1 + 0.01)
    ps.start(t0, t[sel][:1], x[sel][:1])
    refs = []
    for i, (ti, xi) in enumerate(zip(t[sel][1:], x[sel][1:])):
        if (r := ps.advance(float(ti), xi)) is not None:
            refs.append(r)
        if i % 10 == 9:  # run the tape every 10 samples, as a push of 10 would
            ps.finish(run_tapes(steps, [ps.tape])[0], refs)
            refs = []
    ps.finish(run_tapes(steps, [ps.tape])[0], refs)
    ks = [k for k, _ in ps.trace]
    assert ks[:schema.SEQ_LEN] == list(range(schema.SEQ_LEN))
    y_step = np.stack([y for _, y in ps.trace[:schema.SEQ_LEN]])
    grid = np.linspace(t0, t1, schema.SEQ_LEN)
    cyc = np.stack([np.interp(grid, t, x[:, k]) for k in range(x.shape[1])], axis=1)
    # step GRU vs sequence GRU op on the same grid inputs (grid times differ by float rounding of
    # t0 + k*D/100 vs linspace): observed ~1e-6
    np.testing.assert_allclose(y_step, est.predict(cyc), rtol=1e-4, atol=1e-5)


def test_per_sample_mode_gives_an_output_for_every_sample_after_the_first_heel_strike(est, stream):
    t, x, _ = stream
    se = StreamingEstimator(est, per_sample=True)
    outs, hs, cycles = [], [], []
    for i in range(0, t.size, 10):
        r = se.push(t[i:i + 10], x[i:i + 10])
        outs.append(r.samples)
        hs += r.heel_strikes
        cycles += r.cycles
    ts = np.concatenate([o.t for o in outs])
    y = np.concatenate([o.torque for o in outs])
    assert y.shape == (ts.size, schema.N_JOINTS) and y.dtype == np.float32 and np.isfinite(y).all()
    # every sample from the first heel strike's confirmation on has an estimate
    first = int(np.searchsorted(t, hs[0]))
    assert ts.size >= t.size - first - 20 and (np.diff(ts) > 0).all()
    assert ts[0] >= hs[0]
    ph = np.concatenate([o.phase for o in outs])
    assert (ph >= 0).all() and (ph < 1.2).all()
    # each sample's torque is the cycle model's value at the sample's phase step: not exact, because
    # the phase clock runs on the previous stride's duration (a few ms off here, shifting late grid
    # points by up to that much where the signal moves fast). Measured per cycle: median <= 0.7 %,
    # max <= 10 % of the torque range; allowed 2 % / 15 %. (Exact parity: the test above.)
    assert len(cycles) >= 20
    k_all = np.rint(ph * (schema.SEQ_LEN - 1)).astype(int)
    for c in cycles[2:]:
        # after the start was confirmed, before the next; phase steps within the cycle's 101 points
        sel = (ts > c.start + 0.15) & (ts < c.end) & (k_all < schema.SEQ_LEN)
        err = np.abs(y[sel] - c.torque[k_all[sel]])
        span = np.ptp(c.torque, axis=0).max()
        assert np.median(err) <= 0.02 * span and err.max() <= 0.15 * span, (c.index, np.median(err) / span, err.max() / span)


def test_plausibility_limits_are_configurable(est, toy_stream):
    t, x, _ = toy_stream(8.0)  # 1.1 s strides
    cfg = StreamConfig(min_cycle_s=0.5, max_cycle_s=1.0)
    _, cycles, events, hs = _run(est, t, x, [40] * 200, config=cfg)
    assert not cycles and len(hs) >= 6
    assert {e.kind for e in events} == {"implausible_cycle"} and "0.5-1.0 s" in events[0].detail
    with pytest.raises(ValueError, match="invalid StreamConfig"):
        StreamConfig(min_cycle_s=2.0, max_cycle_s=1.0)


def test_resample_equals_np_interp_per_channel_bitwise():
    """streaming.resample (all channels at once) against np.interp channel by channel, compared as
    bits (rtol = atol = 0: the cycles fed to the model must not change): random and uniform time
    bases, float32 and float64 samples over six decades, grids spanning the whole window (both
    ends exact hits) and grids through the samples' own timestamps."""
    from pdckd.runtime.streaming import resample

    rng = np.random.default_rng(0)
    for trial in range(400):
        m = int(rng.integers(2, 400))
        tw = 10.0 + np.arange(m) / 200.0 if trial % 3 == 0 else np.cumsum(rng.uniform(0.001, 0.01, m)) + rng.uniform(0, 1e3)
        xw = rng.normal(0, 10 ** rng.uniform(-3, 3), (m, 24)).astype(np.float32 if trial % 2 else np.float64)
        span = tw[-1] - tw[0]
        a, b = (tw[0], tw[-1]) if trial % 5 == 0 else (tw[0] + rng.uniform(0, 0.3) * span, tw[-1] - rng.uniform(0, 0.3) * span)
        grid = np.linspace(a, b, 101)
        if trial % 7 == 0 and m > 160:
            grid = np.sort(np.concatenate([grid[:50], tw[m // 3: m // 3 + 51]]))
        ref = np.stack([np.interp(grid, tw, xw[:, c]) for c in range(24)], axis=1).astype(np.float32)
        got = resample(grid, tw, xw)
        assert got.dtype == np.float32 and np.array_equal(got.view(np.uint32), ref.view(np.uint32)), trial


def test_stepper_replay_equals_advance_loop_bitwise(tiny_artifacts):
    """PhaseStepper.start replays the buffered samples as array operations: the same grid steps
    (count, inputs recorded on the tape compared exactly, rtol = atol = 0), references, grid
    index and previous sample as ``advance`` sample by sample, over random and uniform time bases,
    heel strikes on and between samples, and expected durations 0.8-1.5 s."""
    from pdckd.runtime.phase_stepper import PhaseStepper
    from pdckd.runtime.steps import StepsModel

    model = StepsModel(tiny_artifacts)
    rng = np.random.default_rng(1)
    for trial in range(300):
        n = int(rng.integers(2, 60))
        t = 100 + (np.cumsum(rng.uniform(0.003, 0.007, n)) if trial % 2 else np.arange(n) / 200)
        x = rng.normal(0, 5, (n, 24)).astype(np.float32)
        t0 = float(t[0]) if trial % 5 == 0 else float(t[0] + rng.uniform(0, 0.9) * (t[1] - t[0]))
        a, b = PhaseStepper(model, 101, 2.0, 1.1), PhaseStepper(model, 101, 2.0, 1.1)
        a.duration = b.duration = rng.uniform(0.8, 1.5)
        a.start(t0, t, x)
        b.trace = []  # a trace takes the sample-by-sample loop
        b.start(t0, t, x)
        assert (a._k, a._y, a.tape.n, a.tape._rows, a._prev[0]) == (b._k, b._y, b.tape.n, b.tape._rows, b._prev[0])
        assert np.array_equal(a.tape._x[:a.tape.n], b.tape._x[:b.tape.n]) and np.array_equal(a._prev[1], b._prev[1])


def test_cycle_grid_equals_np_linspace_bitwise():
    """streaming.cycle_grid (a heel strike's resampling grid) against np.linspace, as bits (rtol =
    atol = 0: the grid decides every resampled input), over stream times up to a day and cycle
    durations 0.6-2 s, for the model's 101 points and other lengths."""
    from pdckd.runtime.streaming import cycle_grid

    rng = np.random.default_rng(3)
    for trial in range(3000):
        a = float(rng.uniform(0, 86400)) if trial % 2 else float(rng.integers(0, 1000)) / 200
        b = a + float(rng.uniform(0.6, 2.0))
        n = 101 if trial % 3 else int(rng.integers(2, 300))
        assert np.array_equal(cycle_grid(a, b, n).view(np.uint64), np.linspace(a, b, n).view(np.uint64)), trial


def test_ring_window_is_the_covering_samples_in_time_order():
    """RingBuffer.window against the same search on a plain array of everything still buffered:
    contiguous and wrapped buffers, windows crossing the wrap, t0/t1 on and between samples, and
    None when the buffer does not (or no longer) cover the interval. Copies: changing the result
    leaves the buffer unchanged."""
    from pdckd.runtime.ringbuffer import RingBuffer

    rng = np.random.default_rng(4)
    for trial in range(300):
        cap = int(rng.integers(8, 64))
        rb = RingBuffer(cap, 3)
        n_in = int(rng.integers(2, 3 * cap))
        t = 5.0 + np.cumsum(rng.uniform(0.004, 0.006, n_in))
        x = rng.normal(size=(n_in, 3)).astype(np.float32)
        for lo in range(0, n_in, 7):
            rb.append(t[lo: lo + 7], x[lo: lo + 7])
        kt, kx = t[-min(n_in, cap):], x[-min(n_in, cap):]  # what the buffer still holds
        i, j = sorted(rng.integers(0, kt.size, 2).tolist())
        t0 = kt[i] if trial % 3 == 0 else kt[i] + (0.0 if i == kt.size - 1 else rng.uniform(0, 1) * (kt[i + 1] - kt[i]))
        t1 = kt[j] if trial % 4 == 0 else max(t0, kt[j] - rng.uniform(0, 0.003))
        a = np.searchsorted(kt, t0, side="right") - 1
        b = np.searchsorted(kt, t1, side="left")
        w = rb.window(t0, t1)
        assert w is not None and np.array_equal(w[0], kt[a:b + 1]) and np.array_equal(w[1], kx[a:b + 1]), trial
        w[0][:] = -1.0
        w[1][:] = -1.0
        assert np.array_equal(rb.window(t0, t1)[0], kt[a:b + 1])
        assert rb.window(kt[0] - 1e-6, t1) is None and rb.window(t0, kt[-1] + 1e-6) is None
    assert RingBuffer(4, 3).window(0.0, 1.0) is None


def test_fast_result_constructors_build_the_constructors_objects():
    """PushResult._of / SampleEstimates._of (the runtime's per-wearer construction) skip the frozen
    __init__ only: equal to the constructor's object field for field, frozen, same repr."""
    from dataclasses import FrozenInstanceError, fields

    from pdckd.runtime.streaming import PushResult, SampleEstimates

    t, y, ph, st = np.arange(3.0), np.ones((3, 3), np.float32), np.linspace(0, 1, 3), np.array(["ok"] * 3)
    a, b = SampleEstimates._of(t, y, ph, st), SampleEstimates(t, y, ph, st)
    # every field set, and only the fields: a field added to the class without _of fails here
    assert set(vars(a)) == {f.name for f in fields(SampleEstimates)}
    assert all(getattr(a, f.name) is getattr(b, f.name) for f in fields(b))
    r, q = PushResult._of([], [1], [2.0], a), PushResult([], [1], [2.0], a)
    assert set(vars(r)) == {f.name for f in fields(PushResult)}
    assert r == q and repr(r) == repr(q) and type(r) is PushResult
    with pytest.raises(FrozenInstanceError):
        r.cycles = [0]
    with pytest.raises(FrozenInstanceError):
        a.t = t
