"""Every cycle of the default set against the physiological envelope (pdckd.data.envelope, issue 25).

Generator v3 failed all of these: level-walk hip |moment| p99 4.78 N·m/kg (max 8.0), fore-aft ground
force down to -0.87 BW, 19-31 % of level/treadmill cycles with |hip| > 2 N·m/kg. Since v10 every cell
passes. A cell a future generator misses goes into KNOWN_OUTSIDE with its measured share, as a strict
xfail: a change that brings it inside makes the xfail pass, which pytest reports as a failure, so the
list is kept true.
"""

from __future__ import annotations

import numpy as np
import pytest

from pdckd.data import envelope as E
from pdckd.data.cache import load_default
from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, GRAVITY, JOINTS

#: (activity, feature) -> % of the default set's cycles outside mean ± 3 SD, for the cells the current
#: generator misses (strict xfails). History: v5 (2026-12-20) missed 11 cells; v6 brought the three stair
#: cells inside; v7 (the labels' force zeroed off the plate, dynamics.plate_force) treadmill knee_flex and, with
#: the ramps' force read in the plate's frame (envelope.plate_frame_grf), ramp-descent grf_brake; v8
#: (conditions.GRF_V_SLOPES) level hip_flex and treadmill grf_v2; v9 (ramp ascent's terminal stance)
#: ramp-ascent knee_flex (34.7 -> 0.6 %); v10 (no per-stride joint amplitude or phase warp,
#: synthetic.simulate_trial_internals) the last three: level knee_flex 1.5 -> 0.2 %, treadmill hip_ext
#: 1.1 -> 0 %, treadmill hip_flex 7.4 -> 0.4 % (docs/results/2026-12-22_physiological_v10.md). Empty: every
#: cell of every activity is inside.
KNOWN_OUTSIDE: dict[tuple[str, str], float] = {}


@pytest.fixture(scope="module")
def default():
    return load_default("default", progress=False)


@pytest.fixture(scope="module")
def table(default):
    """The envelope's rows: activity × condition bin × feature (pdckd.data.envelope.envelope_table)."""
    return E.envelope_table(default.cycles, default.cycle_grf)


@pytest.fixture(scope="module")
def shares(table):
    """(activity, feature) -> share of cycles outside mean ± 3 SD, pooled over the condition bins."""
    return E.feature_outside(table)


CELLS = [pytest.param(a, f, marks=pytest.mark.xfail(strict=True, reason=f"{KNOWN_OUTSIDE[(a, f)]} % outside"))
         if (a, f) in KNOWN_OUTSIDE else (a, f) for a in ACTIVITIES for f in E.FEATURE_NAMES]


@pytest.mark.parametrize("activity, feature", CELLS)
def test_99_percent_of_cycles_within_three_sd_of_the_reference(shares, activity, feature):
    assert shares[(activity, feature)] <= 0.01, f"{100 * shares[(activity, feature)]:.1f} % outside"


def test_level_walk_hip_p99_and_fore_aft_force_are_human(default):
    c = default.cycles
    level = c.activity == ACTIVITIES.index("level_walk")
    hip = np.abs(c.y[level, :, JOINTS.index("hip")]).max(1)
    assert np.percentile(hip, 99) <= 2.0, np.percentile(hip, 99)  # v4: 1.79; v3: 4.78
    fore_aft = default.cycle_grf[..., 0] / GRAVITY  # every cycle of every activity, BW
    assert np.abs(fore_aft).max() <= 0.45, np.abs(fore_aft).max()  # v4: 0.44; v3: 0.87


def test_no_stride_brakes_in_late_single_support(default):
    """Level ground at a steady pace: from mid-stance to the other heel strike (35-45 % of the cycle) the
    stance foot pushes the body forward; the published fore-aft force crosses from braking to
    propulsion near mid-stance (Winter 1991; at slow speeds, with a longer stance, a little later). In
    single support that foot carries Newton's whole force, so braking there is the body decelerating
    within a stride. v9 did it in single strides (a per-stride joint amplitude and warp changed the
    stance leg mid-stance): down to -0.15 BW, with hip flexor moments to -3 N·m/kg
    (docs/results/2026-12-22_physiological_v10.md); v10: >= -0.006 BW in every cycle. Bound -0.05 BW:
    a zero crossing a few % of the cycle late at slow speeds stays above it."""
    c = default.cycles
    level = np.isin(c.activity, [ACTIVITIES.index(a) for a in ("level_walk", "treadmill")])
    fore_aft = default.cycle_grf[level, 35:46, 0] / GRAVITY  # (n, 11) BW, right foot
    assert fore_aft.min() >= -0.05, fore_aft.min()


@pytest.mark.parametrize("activity", ["level_walk", "treadmill"])
def test_vertical_force_peaks_follow_the_published_speed_trend(table, activity):
    """The bulk, not only the tails: in every speed bin the median first and second vertical peak lie
    within 1 SD of the published mean (the first rises with speed, the second changes least: Nilsson &
    Thorstensson 1989, Keller et al. 1996). v7 failed it: its second peak rose 0.22 BW per m/s, the fast
    treadmill median 1.24 BW against 1.10 ± 0.08 (1.75 SD), level normal and fast 1.10 and 1.27 SD; v8
    (conditions.GRF_V_SLOPES) is within 0.76 SD in every bin."""
    rows = [r for r in table if r["activity"] == activity and r["feature"] in ("grf_v1", "grf_v2")]
    assert len(rows) == 6  # slow, normal, fast x two peaks
    for r in rows:
        z = (r["p50"] - r["ref_mean"]) / r["ref_sd"]
        assert abs(z) <= 1.0, f"{r['bin']} {r['feature']}: median {r['p50']:.3f} BW is {z:+.2f} SD from the reference"


@pytest.mark.xfail(strict=True, reason="treadmill strides 9 % short for their speed (v8, v9: 1.054 s, v10: 1.055 s, vs 1.16 s)")
def test_treadmill_cadence_is_the_published_one(default):
    """Stride time × sqrt(speed) × sqrt(1.75 m / height), the generator's invariant, against Fukuchi et al.
    (2018)'s young adults on a treadmill (conditions.PUBLISHED_STRIDE_CONSTANT_S, SD between their
    subjects ~0.07 s): within 3 % in the median. Fails on v8 (1.054, -9 %; v7 1.055): strict xfail, the known gap
    the fast-walking hip flexor is tied to (docs/results/2026-12-21_physiological_v7.md, _v8.md)."""
    from pdckd.data.conditions import PUBLISHED_STRIDE_CONSTANT_S, REF_HEIGHT_M

    c, sel = default.cycles, default.cycles.activity == ACTIVITIES.index("treadmill")
    height = np.array([default.truth[i].height for i in default.cycle_stream[sel]])
    w = c.duration[sel] * np.sqrt(c.speed[sel]) * np.sqrt(REF_HEIGHT_M / height)
    assert np.median(w) == pytest.approx(PUBLISHED_STRIDE_CONSTANT_S["treadmill"], rel=0.03), np.median(w)


def test_plate_frame_rotates_ramp_forces_by_their_incline_and_leaves_level_ground_alone():
    """A plate set into a 10° ramp under a purely vertical 1 BW force reads a shear of -sin 10° going
    down (the force pushes back up the slope) and +sin 10° going up, and a normal force of cos 10°; a
    rotation keeps the force's magnitude (rtol 1e-12, float64). Level ground is returned unchanged."""
    class Cycles:  # the two fields plate_frame_grf reads, and a length
        activity = np.array([ACTIVITIES.index(a) for a in ("ramp_descent", "ramp_ascent", "level_walk")])
        incline_deg = np.array([10.0, 10.0, 0.0])

        def __len__(self):
            return 3

    cyc = Cycles()
    g = np.zeros((3, 101, 2))
    g[:, :, 1] = 1.0
    g[2, :, 0] = 0.2
    p = E.plate_frame_grf(cyc, g)
    s10, c10 = np.sin(np.radians(10.0)), np.cos(np.radians(10.0))
    np.testing.assert_allclose(p[0, 0], [-s10, c10], rtol=1e-12)
    np.testing.assert_allclose(p[1, 0], [s10, c10], rtol=1e-12)
    np.testing.assert_array_equal(p[2], g[2])
    np.testing.assert_allclose(np.hypot(*p.transpose(2, 0, 1)), np.hypot(*g.transpose(2, 0, 1)), rtol=1e-12)
    cyc.incline_deg = np.array([np.nan, 10.0, 0.0])
    with pytest.raises(DataError, match="finite incline"):
        E.plate_frame_grf(cyc, g)


def test_ramp_forces_balance_in_the_world_and_shear_on_the_plate(default):
    """Newton at a steady pace: over whole cycles the world-frame fore-aft force averages 0 and each foot
    carries half the body weight (two feet, symmetric gait), so the ramp plate's mean shear is
    ±0.5 × sin(incline) BW. The world frame cannot give the references' asymmetric ramp peaks (braking
    -0.30 vs propulsion +0.10 BW on steep descents), the plate frame must. atol 0.005 BW: stride-to-stride
    variation and the resampling leave ~0.001."""
    c = default.cycles
    g = default.cycle_grf / GRAVITY
    p = E.plate_frame_grf(c, g)
    for name, direction in E.RAMP_DIRECTION.items():
        sel = c.activity == ACTIVITIES.index(name)
        half = g[sel, :, 1].mean(1)  # (n,) the foot's mean vertical force over its cycle
        assert g[sel, :, 0].mean() == pytest.approx(0.0, abs=0.005)
        assert half.mean() == pytest.approx(0.5, abs=0.005)
        want = direction * half * np.sin(np.radians(c.incline_deg[sel]))
        assert p[sel, :, 0].mean() == pytest.approx(want.mean(), abs=0.005)
        assert abs(want.mean()) > 0.05  # a shear worth testing


def test_peak_features_read_the_windows():
    y = np.zeros((2, 101, 3))
    g = np.zeros((2, 101, 2))
    y[0, 50, 0], y[0, 10, 0] = 1.2, -0.7  # hip: extensor 1.2 at 50 %, flexor -0.7 at 10 %
    g[0, 12, 1], g[0, 48, 1] = 1.1, 1.05  # vertical: first and second peak
    g[0, 80, 1] = 3.0  # in swing, outside both windows: must not count
    g[0, 5, 0], g[0, 55, 0] = -0.2, 0.18  # braking, propulsion
    f = dict(zip(E.FEATURE_NAMES, E.peak_features(y, g)[0]))
    assert (f["hip_ext"], f["hip_flex"], f["grf_v1"], f["grf_v2"], f["grf_brake"], f["grf_prop"]) == \
        (1.2, -0.7, 1.1, 1.05, -0.2, 0.18)
    with pytest.raises(DataError, match="need moments"):
        E.peak_features(y[:, :100], g)


def test_bins_split_each_activity_by_its_condition():
    bins = E.condition_bins("level_walk", np.array([0.8, 1.2, 1.6, 1.0]))
    assert [b[0] for b in bins] == ["slow <1.0 m/s", "normal 1.0-1.4 m/s", "fast >=1.4 m/s"]
    assert [b[1].tolist() for b in bins] == [[True, False, False, False], [False, True, False, True],
                                             [False, False, True, False]]
    with pytest.raises(DataError, match="no envelope reference"):
        E.condition_bins("sit_to_stand", np.zeros(1))
