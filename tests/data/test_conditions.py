"""pdckd.data.conditions: trial conditions and condition-adapted key points against the relations they
cite (walk-ratio cadence, speed trends of joint angles and GRF, ramp grade, stair inclination)."""

import math

import numpy as np
import pytest

from pdckd.data import conditions as C
from pdckd.data import gait_patterns as gp
from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES

PCT = np.linspace(0.0, 100.0, 1001)  # dense phase grid (percent) for reading fitted templates


def _level(v: float, activity: str = "level_walk") -> gp.ActivityPattern:
    return gp.build_pattern(activity, C.keypoints_for(activity, C.TrialCondition(v, 0.0, 0.0)))


def _pt(k: dict, key: str, pct: float) -> float:
    return dict(k[key])[pct]


# ----------------------------------------------------------------------------- reference identity
@pytest.mark.parametrize("activity", ACTIVITIES)
def test_reference_condition_returns_the_template_exactly(activity):
    k = C.keypoints_for(activity, C.reference_condition(activity))
    assert k == gp._KEYPOINTS[activity]  # exact equality, no tolerance: the reference is the template
    assert k is not gp._KEYPOINTS[activity]  # a copy: callers may not mutate the template


def test_reference_conditions_fit_their_activity():
    assert C.reference_condition("level_walk") == C.TrialCondition(C.LEVEL_REF_SPEED_MPS, 0.0, 0.0)
    for a in ("ramp_ascent", "ramp_descent"):
        ref = C.reference_condition(a)
        assert ref.incline_deg == C.RAMP_REF_INCLINE_DEG and ref.step_height_m == 0.0
        assert ref.speed_mps < C.LEVEL_REF_SPEED_MPS  # ramps are walked slower (Lay et al. 2006)
    assert C.reference_condition("ramp_ascent").speed_mps < C.reference_condition("ramp_descent").speed_mps
    for a in ("stair_ascent", "stair_descent"):
        ref = C.reference_condition(a)
        # horizontal progression: two treads per stride; float64 product, rtol 1e-12 is round-off only
        assert ref.speed_mps == pytest.approx(2 * C.STAIR_TREAD_M / gp._KEYPOINTS[a]["stride_time"], rel=1e-12)
        assert ref.step_height_m == C.STAIR_REF_HEIGHT_M
    # assumed geometry: 0.17 m on a 0.29 m tread is Riener et al.'s (2002) ~30 deg staircase (+-1 deg)
    assert C.stair_inclination_deg(C.STAIR_REF_HEIGHT_M) == pytest.approx(30.0, abs=1.0)


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("args", [(math.nan, 0, 0), (math.inf, 0, 0), (-1.0, 0, 0), (1.0, 25.0, 0), (1.0, -1.0, 0),
                                  (1.0, 0, 0.3), (1.0, 0, math.nan), ("1.0", 0, 0), (3.0, 0, 0)])
def test_trial_condition_rejects_bad_values(args):
    with pytest.raises(DataError, match="TrialCondition"):
        C.TrialCondition(*args)


@pytest.mark.parametrize("activity, cond, msg", [
    ("ramp_ascent", (1.0, 0.0, 0.0), "incline_deg > 0"),
    ("level_walk", (1.0, 5.2, 0.0), "level ground"),
    ("treadmill", (1.0, 0.0, 0.1), "no stair step"),
    ("stair_ascent", (0.5, 0.0, 0.0), "step_height_m > 0"),
    ("stair_descent", (0.5, 5.0, 0.15), "step_height_m > 0"),
    ("level_walk", (2.3, 0.0, 0.0), "modelled range"),
])
def test_keypoints_for_rejects_conditions_that_do_not_fit(activity, cond, msg):
    with pytest.raises(DataError, match=msg):
        C.keypoints_for(activity, C.TrialCondition(*cond))


def test_bad_activity_height_and_types():
    rng = np.random.default_rng(0)
    with pytest.raises(DataError, match="unknown activity"):
        C.keypoints_for("jogging", C.TrialCondition(1.0, 0, 0))
    with pytest.raises(DataError, match="unknown activity"):
        C.sample_condition(rng, "jogging", 1.7)
    with pytest.raises(DataError, match="TrialCondition"):
        C.keypoints_for("level_walk", (1.0, 0, 0))
    for h in (math.nan, 0.5, 3.0):
        with pytest.raises(DataError, match="height_m"):
            C.sample_condition(rng, "level_walk", h)
    with pytest.raises(DataError, match="stride time"):
        C.expected_stride_length(1.0, 0.0)
    assert C.expected_stride_length(1.2, 1.1) == pytest.approx(1.32, rel=1e-12)  # speed x stride time


# ----------------------------------------------------------------------------- sampling
def _draws(seed, activity, height, n=200):
    rng = np.random.default_rng(seed)
    return [C.sample_condition(rng, activity, height) for _ in range(n)]


@pytest.mark.parametrize("activity", ACTIVITIES)
def test_sample_condition_is_deterministic_and_on_the_grid(activity):
    a, b, c = _draws(7, activity, 1.72), _draws(7, activity, 1.72), _draws(8, activity, 1.72)
    assert a == b
    assert a != c
    for cond in a:
        if activity == "treadmill":
            assert C.TREADMILL_SPEEDS_MPS[0] <= cond.speed_mps <= C.TREADMILL_SPEEDS_MPS[1]
        if activity.startswith("ramp"):
            assert cond.incline_deg in C.INCLINES_DEG and cond.step_height_m == 0
        elif activity.startswith("stair"):
            assert cond.step_height_m in C.STAIR_HEIGHTS_M and cond.incline_deg == 0
        else:
            assert cond.incline_deg == 0 and cond.step_height_m == 0
        C.keypoints_for(activity, cond)  # every sampled condition is accepted
    if activity.startswith("ramp"):
        assert {c.incline_deg for c in a} == set(C.INCLINES_DEG)
    if activity.startswith("stair"):
        assert {c.step_height_m for c in a} == set(C.STAIR_HEIGHTS_M)


def test_level_speed_scales_with_sqrt_height_and_has_three_paces():
    tall, short = _draws(3, "level_walk", 1.95, 2000), _draws(3, "level_walk", 1.55, 2000)
    ratio = np.array([t.speed_mps / s.speed_mps for t, s in zip(tall, short) if 0.5 < s.speed_mps and t.speed_mps < 2.0])
    # same random draws, so equal Froude number gives exactly sqrt(height ratio); rtol 1e-12 = round-off
    np.testing.assert_allclose(ratio, math.sqrt(1.95 / 1.55), rtol=1e-12)
    v = np.array([c.speed_mps for c in _draws(4, "level_walk", C.REF_HEIGHT_M, 6000)])
    # pace means with lognormal scatter CV 0.08: the mixture mean is 1.2 m/s * E[exp(0.08 N)] (1.0032);
    # SE of the mean ~0.3/sqrt(6000) = 0.004 m/s, tolerance 0.015 m/s (~4 SE)
    assert v.mean() == pytest.approx(np.mean(list(C.LEVEL_SPEEDS_MPS.values())) * 1.0032, abs=0.015)
    hist = np.histogram(v, bins=[0, 1.025, 1.375, 3])[0] / v.size  # split between the pace means
    assert (hist > 0.25).all()


def test_ramps_are_walked_slower_uphill_than_downhill():
    up = np.mean([c.speed_mps for c in _draws(5, "ramp_ascent", 1.75, 3000)])
    down = np.mean([c.speed_mps for c in _draws(5, "ramp_descent", 1.75, 3000)])
    level_normal = C.LEVEL_SPEEDS_MPS["normal"]
    mean_inc = np.mean(C.INCLINES_DEG)
    # expected means from the per-degree loss at the mean incline; SE ~0.1/sqrt(3000), tolerance 0.01 m/s
    assert up == pytest.approx(level_normal * 1.0032 * (1 - 0.012 * mean_inc), abs=0.01)
    assert down == pytest.approx(level_normal * 1.0032 * (1 - 0.006 * mean_inc), abs=0.01)
    assert up < down < level_normal


# ----------------------------------------------------------------------------- speed relations
def test_cadence_follows_the_walk_ratio_law():
    t = {v: C.keypoints_for("level_walk", C.TrialCondition(v, 0, 0))["stride_time"] for v in (0.5, 1.0, 1.5)}
    for v, tv in t.items():
        # walk ratio (step length / step rate) constant (Sekiya & Nagasaki 1998): T ∝ 1/sqrt(v), rtol = round-off
        step_len, step_rate = v * tv / 2, 120.0 / tv
        assert step_len / step_rate == pytest.approx((1.0 * t[1.0] / 2) / (120.0 / t[1.0]), rel=1e-12)
    # published figure: ~98 steps/min at 62 m/min (1.03 m/s) (Murakami & Otaka 2017, abstract). Anchored
    # at the speed the generator's kinematics reach with the template (LEVEL_REF_SPEED_MPS), the law
    # puts ~111 there: the known gap of our short strides (+13 %); 15 % pins it from growing
    t103 = C.keypoints_for("level_walk", C.TrialCondition(62 / 60, 0, 0))["stride_time"]
    assert 120.0 / t103 == pytest.approx(98.0, rel=0.15)


def test_stance_shortens_with_speed():
    st = [C.keypoints_for("level_walk", C.TrialCondition(v, 0, 0))["stance"] for v in (0.5, 1.0, 1.5, 1.85)]
    assert np.all(np.diff(st) < 0)
    assert st[0] - st[-1] == pytest.approx(0.045 * 1.35, rel=1e-9)  # linear, unclipped in range


def test_hip_range_grows_with_speed_by_the_cited_slope():
    rom = {v: float(np.ptp(_level(v).hip(PCT))) for v in (0.6, 1.0, 1.2, 1.5, 1.85)}
    assert np.all(np.diff(list(rom.values())) > 0)
    slope = (rom[1.5] - rom[0.6]) / 0.9
    # key points get exactly HIP_ROM_SLOPE; the 8-harmonic fit smooths the extremes: +-1.5 deg/(m/s)
    assert slope == pytest.approx(12.0, abs=1.5)  # deg/(m/s), the value documented at HIP_ROM_SLOPE


def test_knee_loading_response_grows_and_swing_peak_stays():
    lr = {v: float(_level(v).knee(PCT[PCT < 30]).max()) for v in (0.6, 1.0, 1.5)}
    sw = {v: float(_level(v).knee(PCT[PCT > 60]).max()) for v in (0.6, 1.0, 1.5)}
    assert lr[0.6] < lr[1.0] < lr[1.5]
    # 9 deg/(m/s) documented at KNEE_LR_SLOPE; +-1.5 for the fit's smoothing, as for the hip
    assert (lr[1.5] - lr[0.6]) / 0.9 == pytest.approx(9.0, abs=1.5)
    assert 0 < sw[1.5] - sw[0.6] < 3.0  # roughly constant, slightly up (Lelas et al. 2003)


def test_vertical_grf_peaks_rise_and_valley_deepens_with_speed():
    """The template force's speed relations. Its 2nd peak is a target that falls with speed (v8,
    conditions.GRF_V_SLOPES): Newton's force for the faster motion adds a rise of its own, and what
    the data must show, a 2nd peak that changes least, is checked on the generated force
    (tests/data/test_envelope.py::test_vertical_force_peaks_follow_the_published_speed_trend)."""
    s = np.linspace(0, 100, 1001)
    f1, val, f2, brake, prop = {}, {}, {}, {}, {}
    for v in (0.6, 1.0, 1.5):
        pat = _level(v)
        g, ap = pat.grf_vertical(s), pat.grf_ap(s)
        f1[v], f2[v], val[v] = g[s < 40].max(), g[s > 60].max(), g[(s > 35) & (s < 65)].min()
        brake[v], prop[v] = -ap.min(), ap.max()
    assert f1[1.5] > f1[1.0] > f1[0.6]  # Nilsson & Thorstensson 1989; Keller et al. 1996
    assert f2[1.5] < f2[1.0] < f2[0.6]  # a target below the published trend (see the docstring)
    assert val[1.5] < val[1.0] < val[0.6]
    assert brake[1.5] > brake[1.0] > brake[0.6] and prop[1.5] > prop[1.0] > prop[0.6]


# ----------------------------------------------------------------------------- terrain relations
@pytest.mark.parametrize("activity, sign", [("ramp_ascent", 1.0), ("ramp_descent", -1.0)])
def test_ramp_keypoints_are_linear_in_grade(activity, sign):
    k10 = gp._KEYPOINTS[activity]
    ref52 = C.TrialCondition(C.LEVEL_REF_SPEED_MPS * (1 - C.RAMP_SPEED_LOSS_PER_DEG[activity] * 5.2), 5.2, 0.0)
    k52 = C.keypoints_for(activity, ref52)  # at the grade's own reference speed: terrain effect only
    assert k52 == C._ramp_keypoints(activity, 5.2)
    level_knee = gp.pattern("level_walk").knee
    for pct, x10 in k10["knee"]:
        x0 = float(level_knee(pct))
        # exact linear interpolation in grade (McIntosh et al. 2006), rtol = round-off
        assert _pt(k52, "knee", pct) == pytest.approx(x0 + 0.52 * (x10 - x0), rel=1e-12, abs=1e-12)
        assert min(x0, x10) - 1e-9 <= _pt(k52, "knee", pct) <= max(x0, x10) + 1e-9
    # flat stance foot: the incline enters directly (level 0 deg, template +-10 deg region)
    flat = [p for p, x in k10["foot"] if 10 <= p <= 30]
    for inc in (5.2, 18.0):
        k = C._ramp_keypoints(activity, inc)
        for p in flat:
            # level foot is exactly 0 there, so the value is w * template, rtol = round-off
            assert _pt(k, "foot", p) == pytest.approx(inc / 10.0 * _pt(k10, "foot", p), rel=1e-12)
            assert sign * _pt(k, "foot", p) > 0


@pytest.mark.parametrize("activity", ["stair_ascent", "stair_descent"])
def test_stair_flexion_grows_with_step_height(activity):
    knee_peak, knee_contact, hip_contact = [], [], []
    for h in C.STAIR_HEIGHTS_M:
        k = C.keypoints_for(activity, C.TrialCondition(0.5, 0, h))
        knee_peak.append(max(x for _, x in k["knee"]))
        knee_contact.append(_pt(k, "knee", 0))
        hip_contact.append(_pt(k, "hip", 0))
    assert np.all(np.diff(knee_peak) > 0) and np.all(np.diff(hip_contact) > 0)
    d_incl = C.stair_inclination_deg(0.178) - C.stair_inclination_deg(0.102)
    if activity == "stair_ascent":
        # knee flexion at contact ~1 deg per deg of stair inclination (Riener et al. 2002): 0.7-1.3
        assert 0.7 < (knee_contact[-1] - knee_contact[0]) / d_incl < 1.3
    assert 0.5 < (knee_peak[-1] - knee_peak[0]) / d_incl < 1.6


# ----------------------------------------------------------------------------- validity at the extremes
def _extreme_conditions():
    for a in ("level_walk", "treadmill"):
        for v in (0.5, 1.85):
            yield a, C.TrialCondition(v, 0, 0)
    for a in ("ramp_ascent", "ramp_descent"):
        for inc in (C.INCLINES_DEG[0], C.INCLINES_DEG[-1]):
            for v in (0.5, 1.85):
                yield a, C.TrialCondition(v, inc, 0)
    for a in ("stair_ascent", "stair_descent"):
        for h in (C.STAIR_HEIGHTS_M[0], C.STAIR_HEIGHTS_M[-1]):
            yield a, C.TrialCondition(0.5, 0, h)


@pytest.mark.parametrize("activity, cond", list(_extreme_conditions()))
def test_extreme_conditions_build_physiological_templates(activity, cond):
    k = C.keypoints_for(activity, cond)
    assert set(k) == set(gp._KEYPOINTS[activity])
    pat = gp.build_pattern(activity, k)  # raises DataError on malformed key points or a CoP off the sole
    s = np.linspace(0, 100, 501)
    hip, knee, ankle = pat.hip(PCT), pat.knee(PCT), pat.ankle(PCT)
    g, ap = pat.grf_vertical(s), pat.grf_ap(s)
    for x in (hip, knee, ankle, g, ap):
        assert np.isfinite(x).all()
    assert -5 <= knee.min() and knee.max() <= 110
    assert -30 <= hip.min() and hip.max() <= 80
    assert -40 <= ankle.min() and ankle.max() <= 45
    assert g.min() > -0.05 and 0.9 < g.max() < 1.8 and np.abs(ap).max() < 0.7
    assert 0.55 <= pat.stance <= 0.70 and 0.7 <= pat.stride_time <= 1.8
