"""The Camargo et al. 2021 CSV loader, on small trials written here from known analytic signals.

Every trial is generated from closed-form functions of time: IMU channels are gravity plus slow
sinusoids, moments are periodic in the gait cycle (plus a non-periodic term that pins the time
mapping), and the gcRight ramp restarts at heel strikes placed *off* the sample grid. So the value
each resampled point must take is known exactly.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from pdckd.data.camargo import (
    CAMARGO_MAP,
    CamargoOptions,
    heel_strikes_from_ramp,
    load_camargo,
    subject_split,
)
from pdckd.data.colmap import load_map
from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, CHANNELS, GRAVITY, JOINTS, SEQ_LEN

# Resampling tolerance. The loader fits a cubic spline through 200 Hz samples (h = 5 ms); for a
# sinusoid of amplitude A and angular frequency w its error is about (5/384) h^4 w^4 A, i.e. below
# 4e-7 for the signals here (f <= 1.75 Hz, A <= 3), and float32 storage adds at most ~1e-6 on
# values up to 12. rtol = atol = 1e-5 leaves a 10x margin, while a heel strike misplaced by one
# sample would cost A*w*h ~ 0.1, four orders of magnitude above it.
RTOL = ATOL = 1e-5
MASS = 70.0
SESSION = "10_09_18"

# Written here independently of the module, so a wrong mapping there cannot be mirrored by the writer.
# pdckd slot <- Camargo sensor: the trunk IMU takes the pelvis slot (docs/design.md §3).
SENSOR = {"pelvis": "trunk", "thigh": "thigh", "shank": "shank", "foot": "foot"}
IMU_COLUMN = {c: f"{SENSOR[c.split('_')[0]]}_{'Accel' if '_acc_' in c else 'Gyro'}_{c[-1].upper()}" for c in CHANNELS}
# OpenSim id column and its sign relative to pdckd's (internal, extensor/plantarflexor +) moment:
# hip_flexion_r increases with flexion (flexor-positive moment), knee_angle_r increases with extension
# in the release's model (extensor-positive), ankle_angle_r increases with dorsiflexion.
OPENSIM = {"hip": ("hip_flexion_r_moment", -1), "knee": ("knee_angle_r_moment", +1),
           "ankle": ("ankle_angle_r_moment", -1)}
ID_COLUMNS = {j: col for j, (col, _) in OPENSIM.items()}


@dataclass(frozen=True)
class Spec:
    """One synthetic trial: n cycles of period T, the first heel strike off the sample grid."""

    T: float = 1.1
    t_first: float = 0.2013
    n_cycles: int = 5
    fs_imu: float = 200.0
    fs_gc: float = 200.0  # the release has gcRight at 1000 Hz: see the first test
    tail: float = 0.15

    @property
    def t_end(self) -> float:
        return self.t_first + self.n_cycles * self.T + self.tail

    def heel_strikes(self) -> np.ndarray:
        return self.t_first + self.T * np.arange(self.n_cycles + 1)

    def cycle_times(self, k: int) -> np.ndarray:  # (101,) the points cycle k is resampled at
        return self.t_first + self.T * (k + np.linspace(0.0, 1.0, SEQ_LEN))


def imu_true(t: np.ndarray) -> np.ndarray:
    """(M, 24) in m/s^2 and rad/s, pdckd channel order: gravity on y, slow sinusoids, gyro z dominant."""
    out = np.empty((t.size, len(CHANNELS)))
    for c, name in enumerate(CHANNELS):
        f, ph = 0.6 + 0.05 * c, 0.5 * c
        ax = "xyz".index(name[-1])
        if "_acc_" in name:
            out[:, c] = (GRAVITY if ax == 1 else 0.0) + (2.0, 1.5, 1.0)[ax] * np.sin(2 * np.pi * f * t + ph)
        else:
            out[:, c] = (0.8, 0.5, 3.0)[ax] * np.sin(2 * np.pi * f * t + ph)
    return out


def moments_true(t: np.ndarray, spec: Spec) -> np.ndarray:
    """(M, 3) hip, knee, ankle in N*m/kg, pdckd convention (extensor/plantarflexor +), walking-like shape."""
    u = 2 * np.pi * (t - spec.t_first) / spec.T
    hip = 0.5 * np.cos(u)  # extensor at heel strike, flexor at mid-cycle
    knee = 0.3 + 0.2 * np.sin(u + 0.4)
    ankle = 0.8 + 0.6 * np.sin(u) + 0.1 * np.sin(2 * np.pi * 0.37 * t)
    return np.stack([hip, knee, ankle], axis=1)


def _csv_text(cols: dict) -> str:
    """CSV text of columns: floats as %.17g (round-trips float64 exactly), text columns (lists) as is."""
    head = ",".join(cols)
    if any(isinstance(v, list) for v in cols.values()):
        text = [[x if isinstance(x, str) else "%.17g" % x for x in (v if isinstance(v, list) else v.tolist())]
                for v in cols.values()]
        return "\n".join([head] + [",".join(row) for row in zip(*text)]) + "\n"
    table = np.stack([np.asarray(v, dtype=np.float64) for v in cols.values()], axis=1)
    fmt = ",".join(["%.17g"] * table.shape[1])
    return "\n".join([head] + [fmt % tuple(row) for row in table.tolist()]) + "\n"


def _write_csv(path: Path, cols: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_csv_text(cols))


def write_subject_info(root: Path, masses: dict[str, float]) -> None:
    _write_csv(root / "SubjectInfo.csv", {"Subject": list(masses), "Age": [25.0] * len(masses),
                                          "Weight": [float(m) for m in masses.values()]})


_TEXT_CACHE: dict = {}  # unmodified tables are identical across tests: format each once


def _tables(spec: Spec, mass: float, acc_scale: float, gyro_scale: float, labels) -> dict[str, dict]:
    t_imu = np.arange(0.0, spec.t_end, 1.0 / spec.fs_imu)
    imu = imu_true(t_imu)
    tables = {"imu": {"Header": t_imu}}
    for c, name in enumerate(CHANNELS):
        tables["imu"][IMU_COLUMN[name]] = imu[:, c] * (acc_scale if "_acc_" in name else gyro_scale)
    mom = moments_true(t_imu, spec) * mass
    tables["id"] = {"Header": t_imu.copy()}
    for j, joint in enumerate(JOINTS):  # back to OpenSim's signs: raw = ours * sign (sign = +-1)
        col, sign = OPENSIM[joint]
        tables["id"][col] = mom[:, j] * sign
    tables["id"]["pelvis_tilt_moment"] = np.zeros_like(t_imu)  # a column the loader must ignore
    t_gc = np.arange(0.0, spec.t_end, 1.0 / spec.fs_gc)
    ramp = np.where(t_gc >= spec.t_first, 100.0 * np.mod(t_gc - spec.t_first, spec.T) / spec.T, 0.0)
    tables["gcRight"] = {"Header": t_gc, "HeelStrike": ramp}
    if labels is not None:
        tables["conditions"] = {"Header": t_imu.copy(), "Label": [labels(t) for t in t_imu]}
    return tables


def write_trial(root: Path, subject: str = "AB06", mode: str = "levelground", stem: str = "trial_01", *,
                spec: Spec = Spec(), mass: float = MASS, session: str | None = SESSION,
                acc_scale: float = 1 / GRAVITY, gyro_scale: float = 1.0, labels=None, mutate=None) -> Path:
    """Write imu/id/gcRight (and conditions if ``labels``: t -> label) for one trial; return its mode dir.

    ``acc_scale``/``gyro_scale`` convert the true m/s^2 and rad/s into the unit written (default: g,
    rad/s). ``mutate`` = {table: f(cols)} edits columns (dict name -> array) before they are written.
    """
    mdir = root / subject / session / mode if session else root / subject / mode
    mutate = mutate or {}
    key = (spec, mass, acc_scale, gyro_scale, labels)
    if key not in _TEXT_CACHE:
        _TEXT_CACHE[key] = {name: _csv_text(cols) for name, cols in _tables(*key).items()}
    texts = dict(_TEXT_CACHE[key])
    if mutate:
        tables = _tables(*key)
        for name, f in mutate.items():
            f(tables[name])
            texts[name] = _csv_text(tables[name])
    for name, text in texts.items():
        path = mdir / name / f"{stem}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return mdir


def load(root: Path, **kw):
    """load_camargo with the shipped map's units set to "auto": these analytic trials exercise the
    detection (the shipped map states g and rad/s; test_release_layouts checks that path)."""
    kw.setdefault("progress", False)
    kw.setdefault("colmap", replace(load_map(CAMARGO_MAP), acc_units="auto", gyro_units="auto"))
    return load_camargo(root, **kw)


def walk(_t: float) -> str:
    return "walk"


def expected(spec: Spec, ks) -> tuple[np.ndarray, np.ndarray]:
    x = np.stack([imu_true(spec.cycle_times(k)) for k in ks])
    y = np.stack([moments_true(spec.cycle_times(k), spec) for k in ks])
    return x, y


# ----------------------------------------------------------------------------------------------
# behaviour


def test_cycles_are_cut_at_heel_strikes_and_resampled_exactly(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    spec = Spec(fs_gc=1000.0)  # as in the release: gcRight at 1000 Hz, imu and id at 200 Hz
    write_trial(tmp_path, labels=walk, spec=spec)
    cycles, report = load(tmp_path)

    assert len(cycles) == spec.n_cycles
    assert cycles.x.shape == (spec.n_cycles, SEQ_LEN, 24) and cycles.x.dtype == np.float32
    # duration = heel strike to heel strike, recovered to sub-sample precision (float32 storage)
    np.testing.assert_allclose(cycles.duration, spec.T, rtol=1e-6, atol=0)
    want_x, want_y = expected(spec, range(spec.n_cycles))
    np.testing.assert_allclose(cycles.x, want_x, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(cycles.y, want_y, rtol=RTOL, atol=ATOL)
    assert set(cycles.activity.tolist()) == {ACTIVITIES.index("level_walk")}
    assert set(cycles.subject.tolist()) == {6} and report.subject_ids == {"AB06": 6}
    np.testing.assert_array_equal(cycles.mass, np.float32(MASS))
    assert report.kept() == {("AB06", "level_walk"): spec.n_cycles} and report.n_dropped == 0
    (trial,) = report.trials
    assert trial.trial == f"AB06/{SESSION}/levelground/trial_01" and trial.heel_strikes == spec.n_cycles + 1
    assert (trial.acc_units, trial.gyro_units, trial.labelled_by) == ("g", "rad/s", "labels")
    assert trial.gyro_dominant_axis == {s: "z" for s in ("pelvis", "thigh", "shank", "foot")}
    assert report.sign_checks == {"AB06": "passed"}


def test_heel_strikes_from_ramp_styles():
    t = np.arange(0, 2.6, 0.01)
    hs_true = np.array([0.503, 1.603])
    # sub-sample style: a linear ramp from each (off-grid) heel strike, flat zero before the first
    ramp = np.zeros_like(t)
    for a, b in zip(hs_true, [hs_true[1], np.inf]):
        m = (t >= a) & (t < b)
        ramp[m] = 100 * (t[m] - a) / 1.1
    # sub-sample exact: the zero crossing of a linear ramp is extrapolated (float64 round-off only)
    np.testing.assert_allclose(heel_strikes_from_ramp(t, ramp), hs_true, rtol=0, atol=1e-12)
    # release style: an exact 0 at the heel-strike sample, NaN before walking starts
    ramp2 = np.full_like(t, np.nan)
    for a, b in ((50, 150), (150, 250), (250, 260)):
        ramp2[a:b] = 100 * (t[a:b] - t[a]) / (t[150] - t[50])
    np.testing.assert_allclose(heel_strikes_from_ramp(t, ramp2), t[[50, 150, 250]], rtol=0, atol=1e-12)
    # a ramp resuming mid-cycle after a NaN gap is not a heel strike
    ramp3 = ramp.copy()
    ramp3[120:130] = np.nan
    np.testing.assert_allclose(heel_strikes_from_ramp(t, ramp3), hs_true, rtol=0, atol=1e-12)
    # a stop: the ramp resets to 0 and stays there, then restarts; both events are reported (the
    # "cycle" between them is the stop, which the loader then drops as phase_invalid / duration)
    ramp4 = np.zeros_like(t)
    ramp4[10:100] = np.linspace(0, 99, 90)
    ramp4[130:] = 100 * (t[130:] - 1.295) / 1.4  # restarts at 1.295 s, between samples
    np.testing.assert_allclose(heel_strikes_from_ramp(t, ramp4), [t[10], t[100], 1.295], rtol=0, atol=1e-12)


def test_mass_normalisation_and_sign_mapping(tmp_path):
    write_subject_info(tmp_path, {"AB06": 55.0, "AB07": 95.0})
    spec = Spec()
    for s, m in (("AB06", 55.0), ("AB07", 95.0)):
        write_trial(tmp_path, s, labels=walk, mass=m, spec=spec)
    cycles, _ = load(tmp_path)
    a, b = (cycles.y[cycles.subject == i] for i in (6, 7))
    # same N*m/kg from different N*m: the division by each subject's own mass
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)
    np.testing.assert_array_equal(np.unique(cycles.mass), np.float32([55.0, 95.0]))

    # the mapping itself, read off raw columns at heel strike (u = 0): hip_flexion_r_moment is
    # flexor-positive (-0.5*m written), knee_angle_r_moment extensor-positive, ankle dorsiflexor-positive
    raw = {}
    with open(tmp_path / "AB06" / SESSION / "levelground" / "id" / "trial_01.csv") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["Header"]) for r in rows])
    for joint, col in ID_COLUMNS.items():
        raw[joint] = np.interp(spec.t_first, t, [float(r[col]) for r in rows]) / 55.0
    assert raw["hip"] < 0 and raw["ankle"] < 0 and raw["knee"] > 0  # OpenSim signs as written
    y0 = a[0, 0]  # (3,) first cycle, 0 %
    # the cycle's first point vs the raw columns interpolated *linearly* at the same time: equal up to
    # the linear-interpolation error of 200 Hz samples, h^2 w^2 A / 8 <= 6.1e-5 here (w = 2 pi / 1.1 s,
    # A = 0.6 N*m/kg), so atol = 3e-4; a wrong sign would be off by 2|y| >= 0.6
    np.testing.assert_allclose(y0, [-raw["hip"], raw["knee"], -raw["ankle"]], rtol=0, atol=3e-4)
    assert y0[JOINTS.index("hip")] > 0 and y0[JOINTS.index("ankle")] > 0

    # a flexion-positive knee model: the knee target flips, nothing else changes
    opt = CamargoOptions(moment_signs={"hip": -1, "knee": -1, "ankle": -1}, check_signs=False)
    flipped, rep = load(tmp_path, options=opt)
    np.testing.assert_array_equal(flipped.y[..., 1], -cycles.y[..., 1])
    np.testing.assert_array_equal(flipped.y[..., [0, 2]], cycles.y[..., [0, 2]])
    assert set(rep.sign_checks.values()) == {"disabled"}


def test_imu_units_detected_and_converted(tmp_path):
    spec = Spec()
    write_subject_info(tmp_path, {"AB06": MASS, "AB07": MASS})
    write_trial(tmp_path, "AB06", labels=walk, spec=spec)  # g and rad/s
    write_trial(tmp_path, "AB07", labels=walk, spec=spec, acc_scale=1.0, gyro_scale=180 / math.pi)  # m/s^2, deg/s
    cycles, report = load(tmp_path)
    units = {t.subject: (t.acc_units, t.gyro_units) for t in report.trials}
    assert units == {"AB06": ("g", "rad/s"), "AB07": ("m/s^2", "deg/s")}
    want_x, _ = expected(spec, range(spec.n_cycles))
    for sid in (6, 7):  # both converted to m/s^2 and rad/s
        np.testing.assert_allclose(cycles.x[cycles.subject == sid], want_x, rtol=RTOL, atol=ATOL)


def test_explicit_units_override_an_ambiguous_gyro(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    spec = Spec()
    # gyro written in rad/s scaled x12: p99 |omega| ~ 40, plausible neither as rad/s nor as deg/s
    write_trial(tmp_path, labels=walk, spec=spec, gyro_scale=12.0)
    with pytest.raises(DataError, match=r"imu.trial_01\.csv.*Gyro.*ambiguous"):
        load(tmp_path)
    cycles, report = load(tmp_path, gyro_units="deg/s")
    assert report.trials[0].gyro_units == "deg/s"
    want_x, _ = expected(spec, range(spec.n_cycles))
    gyro = [i for i, c in enumerate(CHANNELS) if "_gyro_" in c]
    np.testing.assert_allclose(cycles.x[..., gyro], want_x[..., gyro] * 12.0 * math.pi / 180, rtol=RTOL, atol=ATOL)


def test_nan_cycles_dropped_and_counted_never_filled(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    spec = Spec()
    hs = spec.heel_strikes()

    def off_plate(cols):  # moments NaN during part of cycle 1
        t = cols["Header"]
        cols["ankle_angle_r_moment"][(t > hs[1] + 0.2) & (t < hs[1] + 0.5)] = np.nan

    def dropout(cols):  # an IMU dropout in cycle 3
        t = cols["Header"]
        cols["shank_Gyro_Z"][(t > hs[3] + 0.6) & (t < hs[3] + 0.62)] = np.nan

    write_trial(tmp_path, labels=walk, spec=spec, mutate={"id": off_plate, "imu": dropout})
    cycles, report = load(tmp_path)
    # the NaN-moment cycle (usable IMU) goes to the IMU-only pool, counted; the IMU dropout is dropped
    assert report.dropped_by_reason() == {"imu_nan": 1}
    assert report.dropped() == {("AB06", "level_walk", "imu_nan"): 1}
    assert report.trials[0].pooled == {"level_walk": 1} and report.n_pooled == 1
    assert "IMU-only pool (moments NaN) 1" in report.summary()
    assert report.kept() == {("AB06", "level_walk"): 3}
    want_x, want_y = expected(spec, [0, 2, 4])  # the survivors, untouched
    np.testing.assert_allclose(cycles.x, want_x, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(cycles.y, want_y, rtol=RTOL, atol=ATOL)
    pool_x, _ = expected(spec, [1])  # the pooled cycle's IMU, untouched; it has no moments at all
    np.testing.assert_allclose(report.unlabelled.x, pool_x, rtol=RTOL, atol=ATOL)
    assert not hasattr(report.unlabelled, "y")
    assert report.unlabelled.activity.tolist() == [0] and report.unlabelled.subject.tolist() == [6]
    assert report.sign_checks["AB06"].startswith("skipped")  # 3 level cycles < 5: said, not hidden


def test_duration_and_phase_checks_drop_cycles(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    write_trial(tmp_path, labels=walk, stem="a_normal")
    write_trial(tmp_path, labels=walk, stem="b_slow", spec=Spec(T=2.5, n_cycles=2))

    def gap(cols):  # the phase ramp is missing inside cycle 2
        t = cols["Header"]
        cols["HeelStrike"][(t > 3.0) & (t < 3.2)] = np.nan

    write_trial(tmp_path, labels=walk, stem="c_gap", mutate={"gcRight": gap})
    cycles, report = load(tmp_path, options=CamargoOptions(max_cycle_s=2.0))
    by_trial = {t.trial.split("/")[-1]: (t.kept, t.dropped) for t in report.trials}
    assert by_trial["a_normal"] == ({"level_walk": 5}, {})
    assert by_trial["b_slow"] == ({}, {("level_walk", "duration"): 2})
    assert by_trial["c_gap"] == ({"level_walk": 4}, {("level_walk", "phase_invalid"): 1})
    assert len(cycles) == 9
    assert [t.first_index for t in report.trials] == [0, 5, 5]


def test_ramp_and_stair_direction_from_condition_labels(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    spec = Spec()
    hs = spec.heel_strikes()

    def ramp_labels(t):
        if t < hs[2]:
            return "rampascent"  # cycles 0, 1
        if t < hs[2] + 0.5:
            return "rampascent"
        if t < hs[3]:
            return "rampascent-walk"  # cycle 2 spans two labels
        if t < hs[4]:
            return "idle"  # cycle 3
        return "rampdescent"  # cycle 4

    write_trial(tmp_path, mode="ramp", stem="ramp_1", labels=ramp_labels, spec=spec)
    write_trial(tmp_path, mode="stair", stem="stair_1", spec=spec,
                labels=lambda t: "stairascent" if t < hs[3] else "stairdescent")
    cycles, report = load(tmp_path)
    assert report.kept() == {("AB06", "ramp_ascent"): 2, ("AB06", "ramp_descent"): 1,
                             ("AB06", "stair_ascent"): 3, ("AB06", "stair_descent"): 2}
    assert report.dropped() == {("AB06", "ramp", "label_mixed"): 1, ("AB06", "ramp", "label_excluded"): 1}
    names = [ACTIVITIES[a] for a in cycles.activity]
    assert names == ["ramp_ascent"] * 2 + ["ramp_descent"] + ["stair_ascent"] * 3 + ["stair_descent"] * 2
    assert report.sign_checks["AB06"].startswith("skipped")  # no level cycles to check signs on


def test_ramp_direction_needs_labels_or_an_explicit_rule(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    write_trial(tmp_path, mode="ramp", stem="ramp_ascent_01")
    with pytest.raises(DataError, match=r"conditions.ramp_ascent_01\.csv.*Label"):
        load(tmp_path)
    cycles, report = load(tmp_path, options=CamargoOptions(direction="filename"))
    assert set(cycles.activity.tolist()) == {ACTIVITIES.index("ramp_ascent")}
    assert report.trials[0].labelled_by == "filename"
    cycles, _ = load(tmp_path, options=CamargoOptions(direction={"AB06/ramp/ramp_ascent_01": "descent"}))
    assert set(cycles.activity.tolist()) == {ACTIVITIES.index("ramp_descent")}  # the mapping wins, as told
    with pytest.raises(DataError, match="not in the direction mapping"):
        load(tmp_path, options=CamargoOptions(direction={"other": "ascent"}))
    write_trial(tmp_path, mode="ramp", stem="ramp_02")
    with pytest.raises(DataError, match=r"ramp_02.*file name"):
        load(tmp_path, options=CamargoOptions(direction="filename"))


def test_treadmill_layout_without_session_and_ignored_folders(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS, "AB99": 80.0})  # AB99: in SubjectInfo, not on disk
    write_trial(tmp_path, mode="treadmill", session=None)
    (tmp_path / "AB06" / "osimxml").mkdir()
    (tmp_path / "scripts").mkdir()
    cycles, report = load(tmp_path)
    assert set(cycles.activity.tolist()) == {ACTIVITIES.index("treadmill")} and len(cycles) == 5
    assert report.trials[0].trial == "AB06/treadmill/trial_01" and report.trials[0].labelled_by == "folder"
    assert any("osimxml" in p for p in report.ignored) and any("scripts" in p for p in report.ignored)
    assert "5 cycles kept" in report.summary()


def test_nested_subject_folder_as_unpacked_from_the_release(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    write_trial(tmp_path, mode="treadmill", session=f"AB06/{SESSION}")  # ROOT/AB06/AB06/10_09_18/treadmill
    (tmp_path / "AB06" / "AB06" / "osimxml").mkdir()
    cycles, report = load(tmp_path)
    assert len(cycles) == 5 and report.trials[0].trial == f"AB06/{SESSION}/treadmill/trial_01"
    assert any("osimxml" in p for p in report.ignored)


def test_unlabelled_levelground_is_taken_whole_and_said(tmp_path, caplog):
    write_subject_info(tmp_path, {"AB06": MASS})
    write_trial(tmp_path)
    cycles, report = load(tmp_path)
    assert len(cycles) == 5 and report.trials[0].labelled_by == "unlabelled"
    assert "no conditions table" in caplog.text


def test_subject_split_7_2_1_seeded():
    names = [f"AB{i:02d}" for i in range(6, 16)]
    a = subject_split(names, seed=0)
    assert sorted(np.bincount(list(a.values()), minlength=3).tolist()) == [1, 2, 7]
    assert np.bincount(list(a.values())).tolist() == [7, 2, 1]
    assert subject_split(reversed(names), seed=0) == a  # order of discovery does not matter
    assert subject_split(names, seed=1) != a
    counts22 = np.bincount(list(subject_split([f"S{i}" for i in range(22)], 3).values())).tolist()
    assert counts22 == [16, 4, 2]
    assert np.bincount(list(subject_split(["a", "b", "c"], 0).values())).tolist() == [1, 1, 1]


def test_splits_are_by_subject(tmp_path):
    names = ["AB06", "AB07", "AB08"]
    write_subject_info(tmp_path, dict.fromkeys(names, MASS))
    for s in names:
        write_trial(tmp_path, s, labels=walk, spec=Spec(n_cycles=2))
    cycles, report = load(tmp_path, seed=5)
    for i, s in enumerate(names):
        assert len(set(cycles.split[cycles.subject == 6 + i].tolist())) == 1
    assert sorted(len(v) for v in report.splits.values()) == [1, 1, 1]
    assert {len(cycles.select(n)) for n in ("train", "val", "test")} == {2}
    again, _ = load(tmp_path, seed=5)
    np.testing.assert_array_equal(again.split, cycles.split)
    only, _ = load(tmp_path, subjects=["AB07"])
    assert set(only.subject.tolist()) == {7}


# ----------------------------------------------------------------------------------------------
# errors: each names the file and the column


def _drop(col):
    def f(cols):
        del cols[col]
    return f


def _scale(prefix, k):
    def f(cols):
        for c in cols:
            if prefix in c:
                cols[c] = cols[c] * k
    return f


def _swap_header(cols):
    cols["Header"] = cols["Header"].copy()
    cols["Header"][[100, 101]] = cols["Header"][[101, 100]]


def _shift(cols):
    cols["Header"] = cols["Header"] + 1.0


def _ms(cols):
    cols["Header"] = cols["Header"] * 1000.0


def _text(cols):
    cols["foot_Accel_X"] = [repr(float(v)) for v in cols["foot_Accel_X"]]
    cols["foot_Accel_X"][9] = "abc"


def _empty(cols):
    for c in cols:
        cols[c] = cols[c][:0]


def _fraction(cols):
    cols["HeelStrike"] = cols["HeelStrike"] / 100.0


def _flip(cols):
    cols["ankle_angle_r_moment"] = -cols["ankle_angle_r_moment"]


def _double_norm(cols):
    for c in ID_COLUMNS.values():
        cols[c] = cols[c] / MASS


ERROR_CASES = {
    "imu column missing": ("imu", _drop("thigh_Gyro_Y"), r"imu.trial_01\.csv.*missing column 'thigh_Gyro_Y'"),
    "id column missing": ("id", _drop("knee_angle_r_moment"), r"id.trial_01\.csv.*'knee_angle_r_moment'"),
    "HeelStrike missing": ("gcRight", _drop("HeelStrike"), r"gcRight.trial_01\.csv.*'HeelStrike'"),
    "Header missing": ("imu", _drop("Header"), r"imu.trial_01\.csv.*'Header'"),
    "acc unit unknown": ("imu", _scale("Accel", 3.0), r"imu.trial_01\.csv.*trunk_Accel_X/Y/Z.*unknown accelerometer unit"),
    "gyro unit ambiguous": ("imu", _scale("Gyro", 0.004), r"imu.trial_01\.csv.*Gyro_X/Y/Z.*ambiguous"),
    "empty trial": ("imu", _empty, r"imu.trial_01\.csv.*no data rows"),
    "time not monotonic": ("id", _swap_header, r"id.trial_01\.csv.*'Header' is not strictly increasing"),
    "time bases misaligned": ("id", _shift, r"id.trial_01\.csv.*'Header' spans.*time base"),
    "imu Header in ms": ("imu", _ms, r"imu.trial_01\.csv.*'Header'"),
    "non-numeric cell": ("imu", _text, r"imu.trial_01\.csv.*'foot_Accel_X', line 11.*'abc'"),
    "HeelStrike as 0..1": ("gcRight", _fraction, r"gcRight.trial_01\.csv.*'HeelStrike'.*0\.\.100"),
    "ankle sign inverted": ("id", _flip, r"AB06.*'ankle_angle_r_moment'.*sign -1"),
    "moments already per kg": ("id", _double_norm, r"'ankle_angle_r_moment'.*peak ankle moment"),
    "conditions without Label": ("conditions", _drop("Label"), r"conditions.trial_01\.csv.*'Label'"),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_malformed_input_raises_naming_file_and_column(tmp_path, case):
    table, edit, pattern = ERROR_CASES[case]
    write_subject_info(tmp_path, {"AB06": MASS})
    # short trials keep this fast; the sign checks need their 5 level cycles
    spec = Spec() if "sign" in case or "per kg" in case else Spec(n_cycles=2)
    write_trial(tmp_path, labels=walk, spec=spec, mutate={table: edit})
    with pytest.raises(DataError, match=pattern):
        load(tmp_path)


def test_missing_files_and_subject_info_errors(tmp_path):
    write_subject_info(tmp_path, {"AB07": MASS})
    mdir = write_trial(tmp_path, labels=walk)
    with pytest.raises(DataError, match=r"SubjectInfo\.csv.*'Subject'.*'AB06'.*'Weight'"):
        load(tmp_path)
    write_subject_info(tmp_path, {"AB06": 700.0})  # a weight in N, not a mass in kg
    with pytest.raises(DataError, match=r"SubjectInfo\.csv.*'Weight', line 2.*plausible"):
        load(tmp_path)
    _write_csv(tmp_path / "SubjectInfo.csv", {"Subject": ["AB06"], "Weight_lb": [150.0]})
    with pytest.raises(DataError, match=r"SubjectInfo\.csv.*'Weight' must be in kg"):
        load(tmp_path)
    write_subject_info(tmp_path, {"AB06": MASS})
    (mdir / "id" / "trial_01.csv").unlink()
    with pytest.raises(DataError, match=r"id.trial_01\.csv: file not found"):
        load(tmp_path)
    with pytest.raises(DataError, match=r"subject folder\(s\) \['AB09'\] not found"):
        load(tmp_path, subjects=["AB09"])


def test_bad_arguments_are_rejected(tmp_path):
    write_subject_info(tmp_path, {"AB06": MASS})
    with pytest.raises(ValueError, match="acc_units"):
        load(tmp_path, acc_units="G")
    with pytest.raises(ValueError, match="moment_signs"):
        CamargoOptions(moment_signs={"hip": 1})
    with pytest.raises(ValueError, match="direction"):
        CamargoOptions(direction="guess")
