"""Heel-strike detection and cycle emission on pdckd's synthetic 200 Hz gait streams.

Ground truth: each stream's ``heel_strikes`` (right heel strikes of its steady strides). A
detection matches a true heel strike within 100 ms (one-to-one); precision counts detections
inside the ground-truth span of each stream (gait initiation strides before it have no labels).
"""

from __future__ import annotations

import numpy as np
import pytest

from pdckd.runtime import StreamingEstimator, TorqueEstimator
from pdckd.schema import ACTIVITIES, SEQ_LEN
from runtime_fixtures import artifacts

TOL = 0.100  # s, matching window


@pytest.fixture(scope="module")
def streams():
    from pdckd.data.cache import load_default

    return load_default(size="quick", seed=0, progress=False).streams


@pytest.fixture(scope="module")
def est():
    return TorqueEstimator(artifacts(16), threads=1)


@pytest.fixture(scope="module")
def streamed(streams, est):
    """Every stream pushed in radio-sized packets (1-20 samples); per stream: cycles and heel strikes."""
    rng = np.random.default_rng(0)
    out = []
    for s in streams:
        se = StreamingEstimator(est)
        cycles, hs, events = [], [], []
        i = 0
        while i < s.t.size:
            n = int(rng.integers(1, 21))
            r = se.push(s.t[i:i + n], s.imu[i:i + n])
            cycles += r.cycles
            hs += r.heel_strikes
            events += r.events
            i += n
        out.append((cycles, np.array(hs), events))
    return out


def _match(det: np.ndarray, gt: np.ndarray) -> tuple[int, int, list[float]]:
    """Greedy one-to-one matching in time order: (true positives, detections considered, errors)."""
    d = det[(det >= gt[0] - TOL) & (det <= gt[-1] + TOL)]
    used = np.zeros(d.size, bool)
    errs = []
    for h in gt:
        free = np.flatnonzero(~used & (np.abs(d - h) <= TOL))
        if free.size:
            j = free[np.argmin(np.abs(d[free] - h))]
            used[j] = True
            errs.append(float(d[j] - h))
    return len(errs), d.size, errs


def test_heel_strike_precision_recall_and_timing(streams, streamed):
    tp = n_det = n_gt = 0
    errs: list[float] = []
    by_act: dict[str, list[float]] = {}
    for s, (_, hs, _) in zip(streams, streamed):
        a, b, e = _match(hs, s.heel_strikes)
        tp, n_det, n_gt = tp + a, n_det + b, n_gt + s.heel_strikes.size
        errs += e
        by_act.setdefault(ACTIVITIES[s.activity], []).extend(e)
    precision, recall = tp / n_det, tp / n_gt
    med = float(np.median(np.abs(errs)))
    summary = {k: round(float(np.median(v)) * 1e3, 1) for k, v in by_act.items()}
    assert n_gt >= 40 * len(by_act), n_gt  # quick size: 10 subjects x 5 labelled heel strikes per activity
    assert precision >= 0.98 and recall >= 0.98, (precision, recall)
    assert med <= 0.020, (med, summary)
    assert set(by_act) == {ACTIVITIES[s.activity] for s in streams}


def test_streamed_cycles_equal_predict_on_the_same_cycles(streams, streamed, est):
    n = 0
    for s, (cycles, hs, events) in zip(streams, streamed):
        assert not [e for e in events if e.kind != "implausible_cycle"], events  # clean streams: no faults
        for c in cycles:
            assert 0.6 <= c.duration <= 2.0
            assert c.start in hs and c.end in hs
            grid = np.linspace(c.start, c.end, SEQ_LEN)
            ref = np.stack([np.interp(grid, s.t, s.imu[:, k]) for k in range(s.imu.shape[1])], axis=1)
            # the emitted input is the stream resampled between the two detected heel strikes
            np.testing.assert_allclose(c.imu, ref, rtol=1e-6, atol=1e-5)
            # batch-of-K predict inside push vs a single predict: float rounding only
            np.testing.assert_allclose(c.torque, est.predict(c.imu), rtol=1e-5, atol=1e-6)
            n += 1
        # each steady stride (between consecutive true heel strikes) is emitted once
        gt = s.heel_strikes
        got = sum(1 for c in cycles if np.abs(gt - c.start).min() <= TOL and np.abs(gt - c.end).min() <= TOL)
        assert got >= gt.size - 1 - 1, (got, gt.size)  # at most one stride lost per stream
    assert n >= 5 * len(streams), n  # 4 labelled strides per quick stream, plus gait initiation
