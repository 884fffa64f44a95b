"""pdckd.timing: statistics on known samples and the interleaving plan (no speed asserted)."""

import numpy as np
import pytest

from pdckd import timing


def test_summarize_known_samples():
    # 1..100 µs given in ns. numpy "linear" percentiles (type 7): p = 1 + (n - 1) q  ->
    # p10 = 10.9, p50 = 50.5, p90 = 90.1, p99 = 99.01; exact decimal arithmetic, so only float
    # rounding of the conversions is left: rtol 1e-12, atol 1e-12 µs.
    s = timing.summarize(np.arange(1, 101) * 1000)
    assert s.n == 100
    for got, want in ((s.min_us, 1.0), (s.p10_us, 10.9), (s.p50_us, 50.5), (s.p90_us, 90.1), (s.p99_us, 99.01),
                      (s.max_us, 100.0), (s.mean_us, 50.5), (s.std_us, np.std(np.arange(1, 101), ddof=1))):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_summarize_is_order_free_and_handles_one_sample():
    rng = np.random.default_rng(0)
    a = rng.integers(1, 10**6, 999)
    assert timing.summarize(a) == timing.summarize(rng.permutation(a))
    one = timing.summarize([2500])
    assert (one.n, one.min_us, one.p50_us, one.p99_us, one.std_us) == (1, 2.5, 2.5, 2.5, 0.0)


@pytest.mark.parametrize("bad", [[], [1.0, np.nan], [1.0, -5.0], [np.inf]])
def test_summarize_rejects_bad_samples(bad):
    with pytest.raises(ValueError, match="summarize"):
        timing.summarize(bad)


def test_interleaved_counts_rotation_and_warmup():
    log = []
    wl = {n: (lambda n=n: log.append(n)) for n in "abc"}
    out = timing.run_interleaved(wl, {"a": 10, "b": 4, "c": 1}, rounds=4, warmup=2)
    assert {k: len(v) for k, v in out.items()} == {"a": 10, "b": 4, "c": 1}
    assert all(v.dtype == np.int64 and (v >= 0).all() for v in out.values())
    assert log[:6] == list("abcabc")  # warm-up, interleaved
    timed = log[6:]
    assert len(timed) == 15
    # blocks of ceil(runs/rounds): a=3, b=1, c=1; round r starts at workload r % 3 (rotation)
    assert timed[:5] == list("aaabc")  # round 0: a b c
    assert timed[5:9] == list("baaa")  # round 1: b c a  (c already done)
    assert timed[9:13] == list("aaab")  # round 2: c a b  (c done)
    assert timed[13:] == list("ab")  # round 3: a b c  (what is left: a 1, b 1)


def test_interleaved_spreads_a_slow_workload_over_all_rounds():
    log = []
    wl = {"fast": lambda: log.append("f"), "slow": lambda: log.append("s")}
    timing.run_interleaved(wl, {"fast": 100, "slow": 5}, rounds=5, warmup=0)
    s_pos = [i for i, v in enumerate(log) if v == "s"]
    # one slow call per round, not bunched at either end of the run
    assert len(s_pos) == 5 and s_pos[0] < 25 and s_pos[-1] > 75


@pytest.mark.parametrize("runs,rounds", [({"a": 0}, 2), ({"a": 3}, 0)])
def test_interleaved_rejects_bad_plans(runs, rounds):
    with pytest.raises(ValueError):
        timing.run_interleaved({"a": lambda: None}, runs, rounds=rounds)


def test_interleaved_restores_gc_state():
    import gc

    assert gc.isenabled()
    timing.run_interleaved({"a": lambda: None}, 3, rounds=1, warmup=0)
    assert gc.isenabled()
