"""Property-based tests (hypothesis) of predict and push with hostile inputs.

Contract: every malformed input raises InvalidInputError (the documented error); every valid input
returns finite output of the documented shape; push never raises for bad *values* (NaN, inf,
saturation, time faults) and never emits a non-finite or implausible cycle. Example counts are
bounded so the file runs in seconds.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from pdckd import schema
from pdckd.runtime import InvalidInputError, StreamingEstimator, TorqueEstimator
from pdckd.runtime.streaming import EVENT_KINDS

T, C, J = schema.SEQ_LEN, schema.N_CHANNELS, schema.N_JOINTS
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                          HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def est(tiny_artifacts) -> TorqueEstimator:
    return TorqueEstimator(tiny_artifacts, threads=1)


@pytest.fixture(scope="module")
def base(toy_stream):
    return toy_stream(10.0, seed=5)


# the sensors' ranges, written out from the datasheet figures (not read from the runtime): +-16 g, +-2000 deg/s
ACC_FS, GYRO_FS = 16 * 9.80665, 2000 * np.pi / 180
FS = np.array([ACC_FS if "_acc_" in c else GYRO_FS for c in schema.CHANNELS])
F32_MAX = 3.4028234663852886e38  # float32's largest finite value, (2 - 2**-23) * 2**127


@FAST
@given(data=st.data(), batch=st.one_of(st.none(), st.integers(1, 4)), width=st.sampled_from([32, 64]))
def test_predict_valid_input_gives_finite_output(est, data, batch, width):
    shape = (T, C) if batch is None else (batch, T, C)
    dtype = np.float32 if width == 32 else np.float64
    # any value a sensor can read, up to and including full scale (a saturated reading is real)
    u = data.draw(hnp.arrays(np.float64, shape, elements=st.floats(-1.0, 1.0)))
    x = (u * FS).astype(dtype)
    x = np.clip(x, -FS.astype(dtype), FS.astype(dtype))  # float32 rounding of u*FS must not step past full scale
    y = est.predict(x)
    assert y.shape == shape[:-1] + (J,) and y.dtype == np.float32 and np.isfinite(y).all()


@FAST
@given(batch=st.integers(1, 3), pos=st.tuples(st.integers(0, 2), st.integers(0, T - 1), st.integers(0, C - 1)),
       factor=st.floats(1.001, 1e30), sign=st.sampled_from([-1.0, 1.0]), dtype=st.sampled_from([np.float32, np.float64]))
def test_predict_beyond_full_scale_names_channel_and_sample(est, batch, pos, factor, sign, dtype):
    b, t, c = pos[0] % batch, pos[1], pos[2]
    x = np.zeros((batch, T, C), dtype)
    x[b, t, c] = sign * FS[c] * factor
    with pytest.raises(InvalidInputError, match=rf"full scale; first: cycle {b}, sample {t}, channel "
                                                rf"'{schema.CHANNELS[c]}'"):
        est.predict(x)


@FAST
@given(x=hnp.arrays(np.float64, (2, T, C), elements=st.floats(-1e300, 1e300, width=64)))
def test_predict_float64_beyond_float32_is_an_input_error(est, x):
    # float32's max is 3.4028235e38, not 3.4e38: values in between are representable (the old
    # test's threshold made hypothesis's x = 3.4e38 + tiny a failure on every run once found)
    if (np.abs(x) > F32_MAX).any():
        with pytest.raises(InvalidInputError, match="exceeds the float32 range"):
            est.predict(x)
    elif (np.abs(x) > FS).any():
        with pytest.raises(InvalidInputError, match="beyond the sensor's full scale"):
            est.predict(x)
    else:
        assert np.isfinite(est.predict(x)).all()


@pytest.mark.parametrize("v", [3.4e38, 3.4028234e38, F32_MAX])
def test_predict_float64_at_float32_max_is_within_range_but_beyond_full_scale(est, v):
    """The example hypothesis found against the old test: representable in float32, so the error is
    the full-scale one, not the float32-range one."""
    x = np.zeros((T, C))
    x[5, 3] = v
    with pytest.raises(InvalidInputError, match="beyond the sensor's full scale; first: cycle 0, sample 5, channel "
                                                "'pelvis_gyro_x'"):
        est.predict(x)
    x[5, 3] = np.nextafter(F32_MAX, np.inf)
    with pytest.raises(InvalidInputError, match=r"at index \(0, 5, 3\) exceeds the float32 range"):
        est.predict(x)


@FAST
@given(shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=130))
def test_predict_wrong_shape_raises(est, shape):
    if shape in ((T, C),) or (len(shape) == 3 and shape[1:] == (T, C) and shape[0] > 0):
        return  # valid: covered above
    with pytest.raises(InvalidInputError, match="expected"):
        est.predict(np.zeros(shape, np.float32))


@FAST
@given(dtype=st.one_of(hnp.integer_dtypes(), hnp.unsigned_integer_dtypes(), hnp.complex_number_dtypes(),
                       st.just(np.dtype(np.float16)), st.just(np.dtype(bool)), hnp.datetime64_dtypes(),
                       st.just(np.dtype(object))))
def test_predict_wrong_dtype_raises(est, dtype):
    with pytest.raises(InvalidInputError, match="dtype .* not accepted; expected float32 or float64"):
        est.predict(np.zeros((T, C), dtype))


@FAST
@given(batch=st.integers(1, 3), pos=st.tuples(st.integers(0, 2), st.integers(0, T - 1), st.integers(0, C - 1)),
       bad=st.sampled_from([np.nan, np.inf, -np.inf]), dtype=st.sampled_from([np.float32, np.float64]))
def test_predict_non_finite_raises(est, batch, pos, bad, dtype):
    x = np.zeros((batch, T, C), dtype)
    x[min(pos[0], batch - 1), pos[1], pos[2]] = bad
    with pytest.raises(InvalidInputError, match="non-finite"):
        est.predict(x)


# ---- push -----------------------------------------------------------------------------------------
_fault = st.tuples(
    st.sampled_from(["nan", "inf", "huge", "saturate", "t_nan", "t_back", "t_dup", "gap", "drop1", "t_jitter"]),
    st.integers(0, 1999),  # where (index into the 10 s stream)
    st.integers(1, 80),  # how many samples
)


def _apply(t, x, faults, rng):
    t, x = t.copy(), x.astype(np.float64)
    keep = np.ones(t.size, bool)
    for kind, i, n in faults:
        j = slice(i, min(i + n, t.size))
        if kind == "nan":
            x[j, rng.integers(0, C)] = np.nan
        elif kind == "inf":
            x[j, rng.integers(0, C)] = -np.inf
        elif kind == "huge":
            x[j, rng.integers(0, C)] = 1e300
        elif kind == "saturate":
            x[j, rng.integers(0, C)] = 16 * schema.GRAVITY
        elif kind == "t_nan":
            t[j] = np.nan
        elif kind == "t_back":
            t[i:] -= 0.05 * n
        elif kind == "t_dup":
            t[j] = t[i]
        elif kind == "gap":
            keep[j] = False
        elif kind == "drop1":
            keep[i] = False  # one lost sample: bridged, not a fault
        elif kind == "t_jitter":
            t[j] += rng.uniform(-0.002, 0.002, t[j].shape)
    return t[keep], x[keep]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(faults=st.lists(_fault, max_size=6), chunks=st.lists(st.integers(1, 700), min_size=1, max_size=8),
       seed=st.integers(0, 2**16), per_sample=st.booleans())
def test_push_hostile_values_never_raise_nor_emit_garbage(est, base, faults, chunks, seed, per_sample):
    t0, x0, _ = base
    t, x = _apply(t0, x0, faults, np.random.default_rng(seed))
    se = StreamingEstimator(est, per_sample=per_sample)
    i, k = 0, 0
    while i < t.size:
        n = chunks[k % len(chunks)]
        r = se.push(t[i:i + n], x[i:i + n])
        i, k = i + n, k + 1
        for c in r.cycles:
            assert c.torque.shape == (T, J) and np.isfinite(c.torque).all()
            assert np.isfinite(c.imu).all() and 0.6 <= c.duration <= 2.0
        for e in r.events:
            assert e.kind in EVENT_KINDS and isinstance(e.detail, str)
        if per_sample:
            s = r.samples
            assert s.torque.shape == (s.t.size, J) and np.isfinite(s.torque).all()
            assert np.isfinite(s.t).all()
        else:
            assert r.samples is None
    assert se.counts["samples"] == t.size
    assert se.counts["accepted"] + se.counts["dropped"] == t.size
    assert len(se._ring) <= se._ring.capacity


@FAST
@given(n=st.integers(0, 5), m=st.integers(0, 5), c=st.integers(0, 30),
       tdim=st.integers(0, 2), xdim=st.integers(0, 3))
def test_push_malformed_arrays_raise(est, n, m, c, tdim, xdim):
    ts = np.zeros((n,) * tdim)
    xs = np.zeros((m,) * (xdim - 1) + (c,)) if xdim else np.zeros(())
    valid = (tdim == 1 and xdim == 2 and n == m and c == C) or (tdim == 0 and xdim == 1 and c == C)
    se = StreamingEstimator(est)
    if valid:
        se.push(ts, xs)
    else:
        with pytest.raises(InvalidInputError, match="expected"):
            se.push(ts, xs)


@FAST
@given(dt=st.one_of(hnp.integer_dtypes(), hnp.complex_number_dtypes(), st.just(np.dtype(bool)),
                    st.just(np.dtype(np.float16)), st.just(np.dtype("U3"))))
def test_push_wrong_sample_dtype_raises(est, dt):
    with pytest.raises(InvalidInputError, match="samples: dtype"):
        StreamingEstimator(est).push(np.zeros(2), np.zeros((2, C), dt))
