"""Walking conditions in the generated data: each trial reaches the condition it aims at, the cycles
carry it, and gait changes with speed in the published directions (pdckd.data.conditions cites them)."""

import numpy as np
import pytest

from pdckd.data import synthetic as S
from pdckd.schema import ACTIVITIES, GRAVITY


@pytest.fixture(scope="module")
def quick():
    return S.generate(S.SIZES["quick"], progress=False)


def test_each_trial_reaches_its_target_condition(quick):
    cfg = quick.config
    for st, tr in zip(quick.streams, quick.truth):
        name = ACTIVITIES[st.activity]
        target = S.trial_condition(cfg, S.sample_subject(cfg, st.subject), st.activity)
        speed, incline, step = tr.condition
        if name.startswith("ramp"):  # the rise is tuned exactly (secant on a linear map)
            assert abs(incline - target.incline_deg) < 0.05, (name, incline, target)
        elif name.startswith("stair"):
            assert abs(step - target.step_height_m) < 1e-3, (name, step, target)
        else:  # cadence aimed at the speed from the stride the kinematics make, before stride noise
            assert abs(speed / target.speed_mps - 1) < 0.08, (name, speed, target)


def test_cycles_span_the_datasets_conditions(quick):
    c = quick.cycles
    tread = c.speed[c.activity == ACTIVITIES.index("treadmill")]
    # belt speeds drawn over 0.5-1.85 m/s; the quick set's 10 targets span 0.81-1.71 m/s (realised
    # within 8 %: test_each_trial_reaches_its_target_condition), so the cycles must span most of that
    assert tread.min() < 0.9 and tread.max() > 1.55 and tread.max() - tread.min() > 0.7, (tread.min(), tread.max())
    inclines = np.unique(np.round(c.incline_deg[c.activity == ACTIVITIES.index("ramp_ascent")], 1))
    steps = np.unique(np.round(c.step_height_m[c.activity == ACTIVITIES.index("stair_ascent")], 3))
    assert len(inclines) >= 3 and len(steps) >= 3, (inclines, steps)
    level = c.activity == ACTIVITIES.index("level_walk")
    assert (c.incline_deg[level] == 0).all() and (c.step_height_m[level] == 0).all()


def test_gait_changes_with_speed_in_the_published_directions(quick):
    c = quick.cycles
    sel = np.isin(c.activity, [ACTIVITIES.index("level_walk"), ACTIVITIES.index("treadmill")])
    v = c.speed[sel].astype(np.float64)
    cadence = 120.0 / c.duration[sel]  # steps/min
    angles = quick.cycle_angles[sel].astype(np.float64)
    hip_rom = angles[:, :, 0].max(1) - angles[:, :, 0].min(1)
    peak1 = quick.cycle_grf[sel, 5:25, 1].max(1) / GRAVITY
    slope = lambda y: np.polyfit(v, y, 1)[0]
    # cadence rises with speed (walk ratio: Sekiya & Nagasaki 1998); hip range by ~12 deg per m/s
    # (Lelas et al. 2003); the first vertical peak by ~0.25 BW per m/s (Nilsson & Thorstensson 1989)
    assert slope(cadence) > 20, slope(cadence)
    assert 5 < slope(hip_rom) < 20, slope(hip_rom)
    assert 0.05 < slope(peak1) < 0.6, slope(peak1)
