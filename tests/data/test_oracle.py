"""The truth-state oracle (pdckd.data.oracle): the labels are a function of the state it reads.

Quick-size data (7 training subjects), 12 epochs: the full state explains ≥ 0.97 of every joint's
test variance (0.985-0.988 measured at 15 epochs; the default size is the one held to 0.99, in
docs/results). Withholding the GRF must cost the hip at least 0.05 of R² (0.11 measured): in
stance the hip moment is mostly the GRF's lever arm about the hip.
"""

from dataclasses import replace

import numpy as np
import pytest

from pdckd.data import oracle
from pdckd.data.cache import load_default
from pdckd.errors import DataError


@pytest.fixture(scope="module")
def quick():
    return load_default("quick", progress=False)


@pytest.fixture(scope="module")
def features(quick):
    return oracle.truth_features(quick)


def test_features_follow_the_cycles_and_groups(quick, features):
    assert features.shape == (len(quick.cycles), 101, sum(n for _, n in oracle.GROUPS.values()))
    cols = oracle._columns()
    np.testing.assert_allclose(features[..., cols["grf"]], quick.cycle_grf, rtol=0, atol=1e-5)
    assert np.isfinite(features).all()


def test_misaligned_streams_are_refused(quick):
    shuffled = replace(quick, streams=quick.streams[::-1], truth=quick.truth[::-1])
    with pytest.raises(DataError, match="not aligned"):
        oracle.truth_features(shuffled)


def test_full_state_explains_the_labels_and_the_grf_matters(quick, features):
    y, split = quick.cycles.y.astype(np.float64), quick.cycles.split
    keep = np.ones(features.shape[-1], dtype=bool)
    full = oracle.fit_oracle(features, y, split, keep, epochs=12)
    assert (full >= 0.97).all(), full
    keep[oracle._columns()["grf"]] = False
    no_grf = oracle.fit_oracle(features, y, split, keep, epochs=12)
    assert full[0] - no_grf[0] >= 0.05, (full, no_grf)
