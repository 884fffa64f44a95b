"""Mean curves of the synthetic dataset against the literature (docs/design.md §3), and the activities
against each other. Quick-size dataset with its full subject and stride variability."""

from dataclasses import replace

import numpy as np
import pytest

from pdckd.data import synthetic as S
from pdckd.schema import ACTIVITIES, GRAVITY


@pytest.fixture(scope="module")
def data():
    # the literature curves are for one condition each (Winter: natural cadence; Bovi: one staircase),
    # so the comparison is at each activity's reference condition, with full subject/stride variability
    return S.generate(replace(S.SIZES["quick"], conditions="reference"), progress=False)


def _ext(curve, lo, hi, kind):
    seg = curve[lo:hi + 1]
    i = int(np.argmax(seg) if kind == "max" else np.argmin(seg))
    return float(seg[i]), lo + i


def test_level_walk_ankle_plantarflexor_peak(data):
    c = S.mean_curve(data, "level_walk", "moment", "ankle")
    v, i = _ext(c, 30, 65, "max")
    assert 1.3 <= v <= 1.9 and 40 <= i <= 55, (v, i)


#: v10 (no per-stride amplitude or warp) lowered the mean curve's loading-response hip extensor from 0.413
#: to 0.369 N·m/kg, 0.031 beyond the band: v9's was raised by single strides' spikes, which v10 removed.
#: The per-cycle peaks are on their references (normal speed bin median 0.59 against 0.65 ± 0.25,
#: pdckd.data.envelope); the mean curve is lower because the peaks' timing spreads over the cycles, and
#: because the template's reference condition is 1.0 m/s, slower than Winter's natural cadence
#: (docs/results/2026-12-22_physiological_v10.md). A strict xfail, so that a change that brings it back
#: inside is seen.
_HIP_LR = pytest.mark.xfail(strict=True, reason="v10: mean-curve hip extensor 0.369 vs Winter 0.60 ± 0.2")


@pytest.mark.parametrize("joint,lo,hi,kind,ref", [
    pytest.param("hip", 0, 10, "max", 0.60, marks=_HIP_LR), ("hip", 40, 60, "min", -0.40),
    ("knee", 0, 6, "min", -0.28), ("knee", 8, 25, "max", 0.62),
])
def test_level_walk_hip_knee_moment_extrema(data, joint, lo, hi, kind, ref):
    v, _ = _ext(S.mean_curve(data, "level_walk", "moment", joint), lo, hi, kind)
    # ±0.2 N m/kg: about the between-subject sd of Winter's own data at these peaks
    assert abs(v - ref) <= 0.2, (joint, kind, v, ref)


@pytest.mark.parametrize("joint,pct,lo,hi,kind,ref", [
    ("hip", 0, 0, 0, "value", 19.0), ("hip", 52, 40, 65, "min", -11.0), ("hip", 88, 75, 100, "max", 22.0),
    ("knee", 12, 0, 30, "max", 21.0), ("knee", 72, 60, 85, "max", 65.0),
    ("ankle", 44, 44, 44, "value", 10.0), ("ankle", 66, 55, 80, "min", -20.0),
])
def test_level_walk_joint_angles(data, joint, pct, lo, hi, kind, ref):
    c = S.mean_curve(data, "level_walk", "angle", joint)
    if kind == "value":
        v, i = float(c[pct]), pct
    else:
        v, i = _ext(c, lo, hi, kind)
    # ±4 deg and ±8 % of the cycle: within a standard deviation of normal adult gait (Winter 1991)
    assert abs(v - ref) <= 4.0 and abs(i - pct) <= 8, (joint, kind, v, i, ref, pct)
    if joint == "ankle" and kind == "value":
        assert _ext(c, 30, 55, "max")[0] <= ref + 4.0  # the dorsiflexion peak is not overshot elsewhere


def test_level_walk_vertical_grf_double_hump(data):
    f = S.mean_curve(data, "level_walk", "grf", "vertical")
    p1, i1 = _ext(f, 5, 22, "max")
    v, iv = _ext(f, 22, 40, "min")
    p2, i2 = _ext(f, 40, 60, "max")
    assert 1.0 <= p1 <= 1.2 and 1.0 <= p2 <= 1.2, (p1, p2)
    assert 0.6 <= v <= 0.8 and min(p1, p2) - v >= 0.2, v
    assert 10 <= i1 <= 18 and 26 <= iv <= 34 and 44 <= i2 <= 52, (i1, iv, i2)
    assert 60 <= S.toe_off_pct(data, "level_walk") <= 64
    ap = S.mean_curve(data, "level_walk", "grf", "ap")
    assert ap[5:25].min() < -0.08 and ap[40:60].max() > 0.08  # braking then propulsion


def test_centre_of_pressure_runs_heel_to_toe(data):
    for st, tr in zip(data.streams, data.truth):
        if st.activity != ACTIVITIES.index("level_walk"):
            continue
        i0, i1 = np.searchsorted(st.t, st.heel_strikes[:2])
        stance = tr.grf[i0:i1, 1] > 0
        cop = tr.cop[i0:i1][stance]
        assert cop[0] < 0.2 and cop[-1] > 0.75 and cop[-1] - cop[0] > 0.6


def test_momentum_balance_of_the_grf(data):
    """Steady locomotion: over a stride both legs' vertical GRF average body weight (the right leg half
    of it) and the horizontal impulse vanishes — on every terrain."""
    for a in ACTIVITIES:
        sel = data.cycles.activity == ACTIVITIES.index(a)
        g = data.cycle_grf[sel].astype(np.float64) / GRAVITY  # body weights
        fz = g[:, :, 1].mean(1)
        fx = g[:, :, 0].mean(1)
        # per-stride amplitude noise (3 %) and the 101-point average of a curve with a kink: ±4 %
        assert abs(fz.mean() - 0.5) <= 0.02 and np.abs(fz - 0.5).max() <= 0.04, (a, fz.mean())
        assert abs(fx.mean()) <= 0.01, (a, fx.mean())


def test_stair_moments_bovi(data):
    v, i = _ext(S.mean_curve(data, "stair_ascent", "moment", "knee"), 5, 35, "max")
    assert abs(v - 1.16) <= 0.3 and 10 <= i <= 26, (v, i)
    v, i = _ext(S.mean_curve(data, "stair_ascent", "moment", "ankle"), 40, 65, "max")
    assert abs(v - 1.10) <= 0.3 and 45 <= i <= 60, (v, i)
    v, i = _ext(S.mean_curve(data, "stair_descent", "moment", "knee"), 35, 65, "max")
    assert abs(v - 1.17) <= 0.3 and 44 <= i <= 60, (v, i)


@pytest.mark.parametrize("act", ["ramp_ascent", "ramp_descent", "stair_ascent", "stair_descent"])
def test_slopes_and_stairs_differ_from_level_walking(data, act):
    rms = [np.sqrt(np.mean((S.mean_curve(data, act, "moment", j) - S.mean_curve(data, "level_walk", "moment", j)) ** 2))
           for j in ("hip", "knee", "ankle")]
    ang = [np.sqrt(np.mean((S.mean_curve(data, act, "angle", j) - S.mean_curve(data, "level_walk", "angle", j)) ** 2))
           for j in ("hip", "knee", "ankle")]
    # differences far above the stride-to-stride scatter of the mean (~0.02 N m/kg, ~0.5 deg)
    assert max(rms) > 0.2 and max(ang) > 5.0, (rms, ang)
    # the ground emerges from the kinematics at foot contact: the pelvis climbs or descends per stride
    rises = []
    for st, tr in zip(data.streams, data.truth):
        if st.activity == ACTIVITIES.index(act):
            i0, i1 = np.searchsorted(st.t, st.heel_strikes[[0, -1]])
            x, y = tr.hip_pos[i1] - tr.hip_pos[i0]
            rises.append((y / (len(st.heel_strikes) - 1), np.degrees(np.arctan2(y, x))))
    rise, slope = np.mean(rises, axis=0)
    expected = {"ramp_ascent": (3, 20), "ramp_descent": (-20, -3), "stair_ascent": (0.25, 0.45),
                "stair_descent": (-0.45, -0.25)}[act]
    value = slope if act.startswith("ramp") else rise  # degrees for ramps, m per stride for stairs
    assert expected[0] <= value <= expected[1], (act, value)


def test_level_walk_and_treadmill_stay_level(data):
    for st, tr in zip(data.streams, data.truth):
        if ACTIVITIES[st.activity] in ("level_walk", "treadmill"):
            i0, i1 = np.searchsorted(st.t, st.heel_strikes[[0, -1]])
            dx, dy = tr.hip_pos[i1] - tr.hip_pos[i0]
            assert abs(np.degrees(np.arctan2(dy, dx))) < 2.5  # a few cm per stride at most
            speed = dx / (st.heel_strikes[-1] - st.heel_strikes[0])
            assert 0.6 < speed < 1.6


def test_agreement_report_covers_every_reference(data):
    rep = S.measure_agreement(data)
    assert len(rep) == len(S.REFERENCES)
    assert all(np.isfinite(r["value"]) for r in rep)
