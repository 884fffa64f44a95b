"""The subject-wise train/val/test split: one rule for every data source (synthetic, recordings).

Contract: subjects, never cycles, are split, so no person is in two splits; 7:2:1 by largest
remainder in integer arithmetic (ties go to the earlier split: train, then val), at least one
subject per split from 3 subjects on; the assignment is a seeded permutation of the split labels
(``numpy.random.default_rng([seed, 3])``), over subjects in sorted order, so the same seed and
subject set give the same split whatever order the subjects were found in.

Fewer than 3 subjects: a recording of one or two people is still worth importing (to evaluate a
model on it, or to pool it later), so the split is left short — 1 subject: train only; 2: train and
val — and a warning says so; the counts are in every GaitCycles (``split``), so nothing looks
complete that is not. The embedded synthetic set, whose purpose is a full train/val/test
benchmark, refuses such configs instead (``SynthConfig``).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np

from pdckd.errors import DataError

log = logging.getLogger(__name__)

SPLIT_RATIO = (7, 2, 1)  #: train : val : test, in tenths
_STREAM = 3  # the generator's rng stream for the split (kept: it fixes the shipped synthetic split)


def split_counts(n: int) -> tuple[int, int, int]:
    """(train, val, test) subject counts for ``n`` subjects; integer arithmetic, so no float ties.
    Below 3 subjects the later splits are empty (module docstring).

    Raises:
        DataError: ``n`` < 1.
    """
    if n < 1:
        raise DataError(f"no subjects to split (got {n})")
    if n < 3:
        return (n, 0, 0) if n < 2 else (1, 1, 0)
    c = [max(n * r // 10, 1) for r in SPLIT_RATIO]
    while sum(c) > n:
        c[c.index(max(c))] -= 1
    while sum(c) < n:
        deficit = [n * r - 10 * k for r, k in zip(SPLIT_RATIO, c)]  # (exact - given) x 10
        c[deficit.index(max(deficit))] += 1  # first maximum: ties go to the earlier split
    return c[0], c[1], c[2]


def split_labels(n: int, seed: int) -> np.ndarray:
    """(n,) int8 split index per subject (0 train, 1 val, 2 test), subjects in their given order."""
    labels = np.repeat(np.arange(3, dtype=np.int8), split_counts(n))
    return np.random.default_rng([seed, _STREAM]).permutation(labels)


def subject_split(subjects: Iterable[str], seed: int) -> dict[str, int]:
    """Subject name -> split index, the labels of :func:`split_labels` over the sorted names.

    Raises:
        DataError: no subjects.
    """
    names = sorted(set(subjects))
    if 0 < len(names) < 3:
        log.warning("only %d subject(s) %s: a 7:2:1 subject split needs 3; val/test left short", len(names), names)
    return dict(zip(names, (int(v) for v in split_labels(len(names), seed))))
