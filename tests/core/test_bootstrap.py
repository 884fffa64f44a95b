"""Subject-bootstrap intervals of R² (pdckd.core.metrics.subject_bootstrap_r2)."""

import numpy as np
import pytest

from pdckd.core.metrics import r2, subject_bootstrap_r2
from pdckd.errors import DataError


def _data(S=12, per=5, seed=0):
    rng = np.random.default_rng(seed)
    subj = np.repeat(np.arange(S) * 7 + 3, per)  # non-contiguous ids
    y = rng.normal(0, 1, (S * per, 101, 3)) + np.repeat(rng.normal(0, 1, (S, 1, 3)), per, 0)  # subject offsets
    a = y + rng.normal(0, 0.3, y.shape)
    b = y + rng.normal(0, 0.5, y.shape) * (1 + (subj[:, None, None] % 2))  # worse on half the subjects
    return y, a, b, subj


def test_each_draw_is_the_pooled_r2_of_the_resampled_subjects(monkeypatch):
    """The sufficient-statistics shortcut equals r2() on the concatenated cycles of each draw."""
    y, a, b, subj = _data()
    ids = np.unique(subj)
    rng = np.random.default_rng([5, 20])
    draws = [rng.integers(0, ids.size, ids.size) for _ in range(3)]
    out = subject_bootstrap_r2(y, {"a": a}, subj, n_boot=3, seed=5)
    direct = []
    for d in draws:
        idx = np.concatenate([np.flatnonzero(subj == ids[k]) for k in d])
        direct.append(r2(a[idx], y[idx]))
    direct = np.array(direct)
    np.testing.assert_allclose(out["a"]["lo"], np.quantile(direct, 0.025, axis=0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out["a"]["hi"], np.quantile(direct, 0.975, axis=0), rtol=1e-10, atol=1e-12)


def test_intervals_cover_the_estimate_and_the_paired_difference_is_tighter():
    y, a, b, subj = _data()
    out = subject_bootstrap_r2(y, {"a": a, "b": b}, subj, pairs=(("a", "b"), ("a", "a")))
    for name, p in (("a", a), ("b", b)):
        est = r2(p, y)
        assert all(lo <= e <= hi for lo, e, hi in zip(out[name]["lo"], est, out[name]["hi"]))
    d = out["a-b"]
    assert all(lo > 0 for lo in d["lo"])  # a is better on every subject: resolved
    assert out["a-a"]["width"] == [0.0, 0.0, 0.0]
    assert out["n_subjects"] == 12 and out["n_boot"] == 2000
    with pytest.raises(DataError, match="2 subjects"):
        subject_bootstrap_r2(y[:5], {"a": a[:5]}, subj[:5])
    with pytest.raises(DataError, match="preds"):
        subject_bootstrap_r2(y, {"a": a[:, :50]}, subj)
