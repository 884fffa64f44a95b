"""StepModel / StepStream: the exported one-step model, rolled, equals the whole-cycle model."""

from __future__ import annotations

import numpy as np
import pytest

from pdckd import schema
from pdckd.runtime import InvalidInputError, ModelLoadError, StepModel, TorqueEstimator


@pytest.fixture(scope="module")
def step(tiny_artifacts):
    return StepModel(tiny_artifacts)


def _cycle(seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(0, 2, (schema.SEQ_LEN, schema.N_CHANNELS)).astype(np.float32)


def test_rolled_step_model_equals_the_cycle_model(step, tiny_artifacts):
    x = _cycle()
    # step GRU (seq length 1, state carried) vs the sequence GRU op: same maths, float rounding
    np.testing.assert_allclose(step.run(x), TorqueEstimator(tiny_artifacts).predict(x), rtol=1e-4, atol=1e-5)
    assert (step.layers, step.hidden) == (1, 16)


def test_stream_binding_equals_step_and_resets(step):
    x = _cycle(1)
    ref = step.run(x)
    st = step.stream()
    for _ in range(2):  # second pass after reset: the zero state again
        out = np.stack([st.step(xi).copy() for xi in x])
        np.testing.assert_array_equal(out, ref)  # same kernels, same inputs: bit-identical
        st.reset()


def test_batched_step_and_input_errors(step):
    x = np.stack([_cycle(2)[0], _cycle(3)[0]])  # (2, C): two streams at once
    y, h = step.step(x, step.initial_state(2))
    assert y.shape == (2, schema.N_JOINTS) and h.shape == (1, 2, 16)
    y1, _ = step.step(x[1], step.initial_state(1))
    np.testing.assert_allclose(y[1], y1, rtol=1e-6, atol=1e-6)
    with pytest.raises(InvalidInputError, match=r"expected \(24,\) for one sample"):
        step.step(np.zeros(23, np.float32), step.initial_state(1))
    with pytest.raises(InvalidInputError, match="h: shape"):
        step.step(np.zeros(24, np.float32), np.zeros((1, 2, 16), np.float32))
    with pytest.raises(InvalidInputError, match="non-finite"):
        step.step(np.full(24, np.nan, np.float32), step.initial_state(1))


def test_step_model_needs_a_state_entry(copied_artifacts):
    import json


    d = copied_artifacts
    m = json.loads((d / "manifest.json").read_text())
    del m["models"]["step"]["state"]
    (d / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ModelLoadError, match="needs 'state'"):
        StepModel(d)


def test_one_sample_tapes_equal_step_and_refuse_non_finite_output(step, tiny_artifacts):
    """run_tapes on one-step tapes (the one-step graph through onnxruntime's session object and IO
    binding, a cheaper finiteness check): bitwise StepModel.step's outputs and states, one sample
    at a time over a whole cycle (same kernels, same inputs: rtol = atol = 0); a non-finite output
    still raises ModelOutputError."""
    from pdckd.runtime import ModelOutputError
    from pdckd.runtime.steps import StepsModel, run_tapes

    steps = StepsModel(tiny_artifacts)
    x = _cycle(4)
    tape = steps.tape()
    out = np.stack([run_tapes(steps, [tape])[0][0].copy() for xi in x if tape.add(xi) is not None])
    np.testing.assert_array_equal(out, step.run(x))
    h = step.initial_state()
    for xi in x:
        _, h = step.step(xi, h)
    np.testing.assert_array_equal(tape.h, h[:, 0])
    tape.h = np.full_like(tape.h, np.nan)  # a corrupted state: the output is NaN (the check covers both)
    tape.add(x[0])
    with pytest.raises(ModelOutputError, match="non-finite"):
        run_tapes(steps, [tape])
