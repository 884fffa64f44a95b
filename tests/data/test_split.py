"""pdckd.data.split, the one subject-split rule: checked against exact rational apportionment."""

from fractions import Fraction

import numpy as np
import pytest

from pdckd.data.split import split_counts, split_labels, subject_split
from pdckd.data.synthetic import SIZES, SynthConfig, split_subjects
from pdckd.errors import DataError


def _exact_largest_remainder(n):
    """Independent formulation: exact fractions, floor, at least one each, then the largest
    remainders (ties to the earlier split); the >= 1 floor can only overshoot for n < 10."""
    share = [Fraction(7 * n, 10), Fraction(2 * n, 10), Fraction(n, 10)]
    c = [max(int(s), 1) for s in share]
    while sum(c) > n:
        c[c.index(max(c))] -= 1
    while sum(c) < n:
        rem = [s - k for s, k in zip(share, c)]
        c[rem.index(max(rem))] += 1
    return tuple(c)


def test_counts_are_the_exact_apportionment():
    for n in range(3, 1000):
        c = split_counts(n)
        assert c == _exact_largest_remainder(n) and sum(c) == n and min(c) >= 1, n
        if n >= 10:  # every count within one subject of its exact share
            assert all(abs(k - Fraction(r * n, 10)) < 1 for k, r in zip(c, (7, 2, 1))), n


def test_ties_go_to_train_not_to_rounding_noise():
    assert split_counts(8) == (6, 1, 1)  # 5.6 / 1.6 / 0.8: train and val tie at .6
    assert split_counts(22) == (16, 4, 2)  # 15.4 / 4.4 / 2.2


def test_fewer_than_three_subjects_leave_the_split_short_and_say_so(caplog):
    assert subject_split(["AB02", "AB01", "AB01"], seed=0) in ({"AB01": 0, "AB02": 1}, {"AB01": 1, "AB02": 0})
    assert "only 2 subject(s) ['AB01', 'AB02']" in caplog.text
    assert subject_split(["AB01"], seed=0) == {"AB01": 0}
    with pytest.raises(DataError, match="no subjects"):
        split_labels(0, 0)
    with pytest.raises(DataError, match="n_subjects must be >= 3"):  # the benchmark set needs a test split
        SynthConfig(n_subjects=2)


def test_named_and_synthetic_subjects_share_the_rule():
    names = [f"S{i:02d}" for i in range(22)]
    by_name = subject_split(reversed(names), seed=5)  # discovery order does not matter
    assert [by_name[s] for s in names] == split_subjects(22, 5).tolist()
    assert np.bincount(list(by_name.values())).tolist() == [16, 4, 2]


def test_key_changes_exactly_where_the_split_rule_changed_the_arrays():
    # default and quick sets keep their identity (the shipped teacher's data key, tests/core/test_fingerprint.py);
    # generator v4 (2026-12-20) gave them new keys, and the teacher was retrained on them; v5, v6, v7 and v8 again
    assert SIZES["default"].key() == "a901548f99bc59b8"
    assert SIZES["quick"].key() == "4009ce6c0806b899"
    from dataclasses import asdict
    import hashlib
    import json

    from pdckd.data.synthetic import GENERATOR_VERSION

    def old_key(cfg):
        blob = json.dumps({"config": asdict(cfg), "generator": GENERATOR_VERSION}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    assert SynthConfig(n_subjects=8).key() != old_key(SynthConfig(n_subjects=8))  # 8: counts moved (5,2,1) -> (6,1,1)
    assert SynthConfig(n_subjects=30).key() == old_key(SynthConfig(n_subjects=30))  # 30: 21/6/3 either way
