"""The fault detector (pdckd.runtime.faults, issue 26): every fault class flagged, clean and
calibrated cycles not, the policy, the calibration's swap check, old exports, tampered files.

Cycles come from pdckd's physics-based generator (simulate_trial, a few subjects, level walking and
stair ascent) cut by the runtime's own segmentation, and are checked with the shipped model's
detector (models/, fitted on the default synthetic set's training split). Those subjects are not
the default set's, so "clean passes" here is a held-out check as well.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from pdckd.bench.faultgen import FAULTS, apply
from pdckd.data.synthetic import SynthConfig, sample_subject, simulate_trial
from pdckd.paths import SHIPPED_MODELS
from pdckd.runtime import InvalidInputError, ModelLoadError, SegmentSwapError, StreamingEstimator, TorqueEstimator
from pdckd.runtime.faults import (
    DETECTOR_FILE,
    POLICIES,
    PHYS_COLUMNS,
    CycleStatus,
    apply_policy,
    cut_cycles,
    quantities,
    sample_status,
)
from pdckd.schema import ACTIVITIES


def _trial(subject: int, activity: str = "level_walk", max_deg: float | None = None):
    cfg = SynthConfig(n_subjects=6, cycles_per_trial=6)
    if max_deg is not None:
        cfg = replace(cfg, misalign_max_deg=max_deg)
    return simulate_trial(cfg, sample_subject(cfg, subject), ACTIVITIES.index(activity))


@pytest.fixture(scope="module")
def shipped():
    return TorqueEstimator(SHIPPED_MODELS)


@pytest.fixture(scope="module")
def clean_cycles():
    """(K, 101, 24) float32: walking and stair-ascent cycles of 3 generated subjects (K ~ 30)."""
    out = []
    for s in range(3):
        for act in ("level_walk", "stair_ascent"):
            st, tr, hs = _trial(s, act)
            w = st.t >= hs[0]
            out.append(cut_cycles(st.t[w], st.imu[w]))
    x = np.concatenate(out)
    assert x.shape[0] >= 20 and x.shape[1:] == (101, 24)
    return x


def test_clean_cycles_are_ok(shipped, clean_cycles):
    tau, st = shipped.predict(clean_cycles, return_status=True)
    bad = [str(s) for s in st if not s.ok]
    # the detector's false-alarm rate is 1 % by construction; on ~30 cycles at most one may fire
    assert len(bad) <= 1, bad
    assert np.isfinite(tau).all()


@pytest.mark.parametrize("fault", [f for f in FAULTS if f != "wrong_units"])
def test_every_fault_class_is_flagged(shipped, clean_cycles, fault):
    x = apply(fault, clean_cycles, seed=1)
    _, st = shipped.predict(x, return_status=True)
    rate = np.mean([s.suspect for s in st])
    # the targets are >= 95 % (swaps, flips) and >= 99 % (non-gait) over the 288 test cycles
    # (bench); on ~30 cycles: >= 90 % for every class but the bias (0.25 rad/s, 82.6 % in the bench)
    assert rate >= (0.6 if fault == "bias" else 0.9), (fault, rate, [str(s) for s in st][:3])
    assert all(s.reasons for s in st if s.suspect)


def test_wrong_units_are_refused_and_flagged(shipped, clean_cycles):
    x = apply("wrong_units", clean_cycles)
    with pytest.raises(InvalidInputError, match="full scale"):
        shipped.predict(x)  # deg/s read as rad/s: beyond the gyroscope's range for walking
    st = shipped.detector.check(x)  # the detector alone also says why
    assert all("units" in s.reasons for s in st)


def test_policy_flag_and_withhold(shipped, clean_cycles):
    x = np.concatenate([clean_cycles[:4], apply("swap_thigh_shank", clean_cycles[:4])])
    flagged, st = shipped.predict(x, return_status=True)
    assert [s.suspect for s in st] == [False] * 4 + [True] * 4
    assert np.isfinite(flagged).all()  # flag: the torque is returned, the status says it is suspect
    held, st2 = shipped.predict(x, return_status=True, policy="withhold")
    assert np.isnan(held[4:]).all() and all(s.withheld for s in st2[4:])
    # ok cycles are untouched, bit for bit (the policy only replaces suspect rows)
    np.testing.assert_array_equal(held[:4], flagged[:4])
    # withhold applies even when the status is not asked for
    assert np.isnan(shipped.predict(x[4], policy="withhold")).all()
    with pytest.raises(InvalidInputError, match="policy"):
        shipped.predict(x, policy="ignore")
    with pytest.raises(InvalidInputError, match="policy"):
        TorqueEstimator(SHIPPED_MODELS, policy="maybe")
    assert POLICIES == ("flag", "withhold")


def test_apply_policy_and_sample_status_units():
    y = np.ones((2, 101, 3), np.float32)
    st = [CycleStatus("ok"), CycleStatus("suspect", ("score",))]
    out, st2 = apply_policy(y, st, "withhold")
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all() and np.isfinite(y).all()  # input untouched
    assert str(st2[1]) == "suspect (score) [withheld]"
    labels, hold = sample_status(np.array([0.5, 1.0, 1.5, 2.5]), [(1.0, st[0]), (2.0, st[1])], CycleStatus())
    assert labels.tolist() == ["unchecked", "ok", "ok", "suspect"] and hold.tolist() == [False, False, False, True]


def test_streaming_cycles_and_samples_carry_the_status(shipped):
    st, tr, hs = _trial(4)
    s = StreamingEstimator(shipped, per_sample=True, policy="withhold")
    r = s.push(st.t, st.imu)
    # the steady strides are ok; the gait-initiation stride before them (ramping up from standing,
    # a kind of cycle the training set does not hold) may be flagged: with the v4 models it is, by
    # its score (16.8 against the threshold 14.2), so its torque and the samples after it are withheld
    steady = [c for c in r.cycles if c.start >= hs[0] - 0.1]
    assert len(steady) >= 4 and all(c.status.ok for c in steady), [c.status for c in r.cycles]
    after = r.samples.t >= steady[0].end
    assert set(r.samples.status[after].tolist()) == {"ok"} and np.isfinite(r.samples.torque[after]).all()
    # the same stream with thigh and shank swapped: every cycle suspect and withheld, and the
    # per-sample torques after the first suspect cycle are withheld too
    from pdckd.bench.faultgen import _swap

    s2 = StreamingEstimator(shipped, per_sample=True, policy="withhold")
    r2 = s2.push(st.t, _swap(st.imu[None], "thigh", "shank")[0])
    assert r2.cycles and all(c.status.suspect and c.status.withheld for c in r2.cycles)
    assert all(np.isnan(c.torque).all() for c in r2.cycles)
    after = r2.samples.t >= r2.cycles[0].end
    assert (r2.samples.status[after] == "suspect").all() and np.isnan(r2.samples.torque[after]).all()
    assert s2.counts["cycles_suspect"] == len(r2.cycles)


def test_calibrated_remounts_raise_no_false_alarms_and_swaps_are_reported(shipped):
    """45-degree re-mounts, calibrated: every steady cycle ok. The same streams with two leg IMUs
    swapped: calibrate() raises SegmentSwapError naming them instead of fitting a rotation.

    Steady: starting at the first steady heel strike, less 50 ms for the runtime's heel-strike
    detection. A cycle that starts earlier holds the ramp from standing into gait, which the model
    never saw (it is trained on steady strides). On generator v10, subject 3's runtime finds such a
    cycle, 2.75-4.00 s against the first steady heel strike at 4.01 s, and flags it by score (15.1
    against ~5.5 for its steady cycles), which is not a false alarm about the re-mount."""
    from pdckd.bench.faultgen import _swap

    for subject in (0, 3):
        st, tr, hs = _trial(subject, max_deg=45.0)
        first = st.t < hs[0] + 6.0
        raw = StreamingEstimator(shipped).push(st.t, st.imu)
        assert all(c.status.suspect for c in raw.cycles)  # uncalibrated 45 deg: not what the model knows
        s = StreamingEstimator(shipped)
        s.calibrate(st.t[first], st.imu[first], standing_s=tr.walk_start - 0.1)
        r = s.push(st.t, st.imu)
        steady = [c for c in r.cycles if c.start >= hs[0] - 0.05]
        assert len(steady) >= 4 and all(c.status.ok for c in steady), [str(c.status) for c in r.cycles]
        for a, b in (("thigh", "shank"), ("shank", "foot")):
            xs = _swap(st.imu[None], a, b)[0]
            with pytest.raises(SegmentSwapError, match=f"{a} and {b} IMUs look swapped") as e:
                StreamingEstimator(shipped).calibrate(st.t[first], xs[first], standing_s=tr.walk_start - 0.1)
            assert e.value.segments == (a, b)


def test_export_without_detector_is_unchecked_not_an_error(copied_artifacts, clean_cycles):
    man = json.loads((copied_artifacts / "manifest.json").read_text())
    assert man["detector"]["file"] == DETECTOR_FILE  # the export pipeline writes one
    del man["detector"]
    (copied_artifacts / "manifest.json").write_text(json.dumps(man))
    est = TorqueEstimator(copied_artifacts)
    assert est.detector is None
    _, st = est.predict(clean_cycles[:2], return_status=True)
    assert [s.label for s in st] == ["unchecked", "unchecked"]
    # withhold without a detector withholds nothing: unchecked is not suspect
    assert np.isfinite(est.predict(clean_cycles[:2], policy="withhold")).all()
    st, _, _ = _trial(1)
    r = StreamingEstimator(est).push(st.t, st.imu)
    assert r.cycles and all(c.status.label == "unchecked" for c in r.cycles)


def test_missing_or_tampered_detector_file_is_a_load_error(copied_artifacts):
    p = copied_artifacts / DETECTOR_FILE
    data = p.read_bytes()
    p.write_bytes(data.replace(b'"threshold": ', b'"threshold":  ', 1))
    with pytest.raises(ModelLoadError, match="sha256 mismatch"):
        TorqueEstimator(copied_artifacts)
    p.unlink()
    with pytest.raises(ModelLoadError, match="fault detector file not found"):
        TorqueEstimator(copied_artifacts)


def test_fit_fixes_the_false_alarm_rate_on_validation(shipped):
    """fit_detector's threshold brings the validation false alarms to exactly floor(far x val) (or to
    what the fixed-threshold checks raise alone, when that is more: here the torque envelope of only
    12 training cycles is narrow); the
    whitening inverts the shrunk covariance (float64 Cholesky: rtol 1e-6 is far above its rounding
    for a condition number ~1e6, far below any error that would move a threshold)."""
    from pdckd.export.detector import SHRINK, _whitening, fit_detector

    cycles = []
    for s in range(5):
        st, tr, hs = _trial(s)
        w = st.t >= hs[0]
        cycles.append(cut_cycles(st.t[w], st.imu[w]))
    x = np.concatenate(cycles)
    y = shipped.predict(x)
    tr_x, va_x = x[::2], x[1::2]
    det, info = fit_detector(tr_x, y[::2], va_x, y[1::2], far=0.1)
    fa = info["fit"]["val_false_alarms"]
    assert fa["any"] == max(int(np.floor(0.1 * len(va_x))), fa["fixed_checks"])
    assert sum(s.suspect for s in det.check(va_x, y[1::2])) == fa["any"]
    f = quantities(tr_x).feats
    mean, W = _whitening(f, SHRINK)
    cov = np.cov(f - mean, rowvar=False)
    cov = (1 - SHRINK) * cov + SHRINK * np.diag(np.maximum(np.diag(cov), 1e-8)) + 1e-9 * np.eye(len(mean))
    np.testing.assert_allclose(W @ W.T @ cov, np.eye(len(mean)), rtol=0, atol=1e-6)


def test_quantities_units_and_shapes(clean_cycles):
    q = quantities(clean_cycles)
    assert q.phys.shape == (len(clean_cycles), len(PHYS_COLUMNS)) and q.feats.shape[0] == len(clean_cycles)
    # a walking sensor averages ~1 g of specific force (gravity + accelerations that average out):
    # within 0.85-1.9 g on generated cycles (the check's limits are 0.5-2 g)
    acc = q.phys[:, :4] / 9.80665
    assert (acc > 0.85).all() and (acc < 1.9).all()
    with pytest.raises(InvalidInputError, match="101, 24"):
        quantities(np.zeros((1, 50, 24), np.float32))


def test_shipped_manifest_lists_and_hashes_the_detector():
    from pdckd.export.manifest import verify_hashes

    man = json.loads((SHIPPED_MODELS / "manifest.json").read_text())
    assert man["format_version"] == 2 and man["detector"]["file"] == DETECTOR_FILE
    assert verify_hashes(SHIPPED_MODELS, man) == []
    tmp = dict(man, detector=dict(man["detector"], sha256="0" * 64))
    assert any("detector" in p for p in verify_hashes(SHIPPED_MODELS, tmp))


def test_bench_faults_table(shipped, clean_cycles, tmp_path):
    from pdckd.bench.faults import evaluate, markdown

    st, tr, hs = _trial(5)
    w = st.t >= hs[0]
    val = cut_cycles(st.t[w], st.imu[w])
    res = evaluate(shipped, val, clean_cycles, shipped.predict(clean_cycles))
    assert set(res["rows"]) == {"clean", *FAULTS}
    assert res["rows"]["wrong_units"]["refused_full_scale"] == 1.0
    assert res["rows"]["swap_thigh_shank"]["after"]["detected"] >= 0.9
    md = markdown(res)
    assert md.count("\n") >= len(FAULTS) + 3 and "| swap_shank_foot |" in md
    json.dumps(res)  # JSON-serialisable as written


def test_a_cycles_check_does_not_depend_on_its_batch(shipped, clean_cycles):
    """MultiStreamEstimator checks a tick's cycles of all wearers in one batch: every cycle's
    quantities, score and status must be bitwise those of checking it alone (rtol = atol = 0),
    including suspect cycles (a saturated-looking one among clean ones) and batches of 2..K."""
    from pdckd.runtime.faults import quantities

    det = shipped.detector
    x = clean_cycles.copy()
    x[3, 40:60, 5] += 30.0  # one cycle that looks faulty
    y = shipped.predict(x)
    alone = [det.check(x[k:k + 1], y[k:k + 1], shipped.joints)[0] for k in range(x.shape[0])]
    assert any(s.suspect for s in alone)
    for size in (2, 5, x.shape[0]):
        for a in range(0, x.shape[0], size):
            got = det.check(x[a:a + size], y[a:a + size], shipped.joints)
            assert got == alone[a:a + size]  # CycleStatus equality: label, reasons, score (float ==), threshold
            q, q1 = quantities(x[a:a + size]), quantities(x[a:a + 1])
            assert np.array_equal(q.feats[:1], q1.feats) and np.array_equal(q.phys[:1], q1.phys)
