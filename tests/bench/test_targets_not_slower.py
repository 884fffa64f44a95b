"""The bench's N = 1 "not slower" target (bench.targets): met unless slower is resolved over the paired passes.

Tiny bench documents built here; the sign test's p-values are checked against scipy's binomial test,
an independent implementation (exact binomial tails, so rtol 1e-12 is round-off).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binomtest

from pdckd.bench import targets


def _doc(batched: list[float], separate: list[float]) -> dict:
    b, s = float(np.min(batched)), float(np.min(separate))
    rec = {"batched": {"cpu_s_all_passes": batched}, "separate": {"cpu_s_all_passes": separate},
           "speedup": s / b, "speedup_cpu": s / b}
    return {"multi_wearer": {"model_calls": {}, "end_to_end": {"1": rec}}}


def _n1(doc: dict) -> dict:
    (t,) = [t for t in targets.evaluate_gateway(doc) if t["name"].startswith("N=1")]
    return t


@pytest.mark.parametrize("k", [0, 10, 16, 17, 24])
def test_sign_test_matches_scipys_binomial_tail(k):
    batched = [1.01] * k + [0.99] * (24 - k)  # slower in the first k passes
    got_k, p = targets.sign_test_slower(batched, [1.0] * 24)
    assert got_k == k
    assert p == pytest.approx(binomtest(k, 24, 0.5, alternative="greater").pvalue, rel=1e-12, abs=0)


def test_same_code_with_noise_is_not_slower_even_if_one_ratio_reads_below_one():
    rng = np.random.default_rng(0)
    sep = list(0.025 * (1 + 0.01 * rng.standard_normal(24)))
    bat = list(np.array(sep) * (1 + 0.003 * np.where(np.arange(24) % 2, 1, -1)))  # ±0.3 %, half each way
    t = _n1(_doc(bat, sep))
    assert t["met"] is True
    assert "12 of 24" in t["note"]


def test_a_consistent_half_percent_is_resolved_as_slower():
    sep = [0.025] * 24
    t = _n1(_doc([0.025 * 1.005] * 24, sep))
    assert t["met"] is False
    assert t["measured"] == pytest.approx(1 / 1.005, rel=1e-12)
    assert "24 of 24" in t["note"]


@pytest.mark.parametrize("k, met", [(16, True), (17, False)])  # p = 0.076 and 0.032 against 0.05
def test_the_boundary_is_the_sign_tests(k, met):
    bat = [1.01] * k + [0.99] * (24 - k)
    assert _n1(_doc(bat, [1.0] * 24))["met"] is met


def test_without_paired_passes_the_single_ratio_decides():
    assert _n1(_doc([1.001], [1.0]))["met"] is False
    assert _n1(_doc([0.999], [1.0]))["met"] is True


def test_unpaired_passes_are_refused():
    with pytest.raises(ValueError, match="paired"):
        targets.sign_test_slower([1.0, 1.0], [1.0])
