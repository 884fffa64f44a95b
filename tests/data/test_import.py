"""Reading recordings as released: MATLAB tables (.mat), OpenSim .sto/.mot, and any layout through a
column map. Trials are written here from the analytic signals of test_camargo (so the value every
resampled point must take is known), in each format, and must give the same cycles."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pdckd.cli.data import main as data_main
from pdckd.data.camargo import load_camargo
from pdckd.data.colmap import load_map
from pdckd.data.dataset import GaitCycles
from pdckd.data.source import import_directory
from pdckd.data.tables import read_table
from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, CHANNELS, JOINTS
from test_camargo import ATOL, MASS, RTOL, SESSION, Spec, _tables, expected, walk, write_subject_info, write_trial

def _write_mat(path: Path, cols: dict) -> None:
    """One MATLAB table in a .mat file, as the release stores each table (variable 'data')."""
    matio = pytest.importorskip("matio")  # the [import] extra (Python >= 3.11)
    path.parent.mkdir(parents=True, exist_ok=True)
    matio.save_to_mat(str(path), {"data": pd.DataFrame({k: (v if isinstance(v, list) else np.asarray(v))
                                                        for k, v in cols.items()})}, version="v7")


def test_mat_release_and_csv_export_give_identical_cycles(tmp_path):
    spec = Spec()
    csv_root, mat_root = tmp_path / "csv", tmp_path / "mat"
    write_subject_info(csv_root, {"AB06": MASS})
    write_trial(csv_root, labels=walk, spec=spec)
    mdir = mat_root / "AB06" / SESSION / "levelground"
    for name, cols in _tables(spec, MASS, 1 / 9.80665, 1.0, walk).items():
        _write_mat(mdir / name / "trial_01.mat", cols)
    _write_mat(mat_root / "SubjectInfo.mat", {"Subject": ["AB06"], "Weight": np.array([MASS])})
    c_csv, r_csv = load_camargo(csv_root, progress=False)
    c_mat, r_mat = load_camargo(mat_root, progress=False)
    # identical: both formats hold the same float64 cells and go through one cutter
    for f in ("x", "y", "duration", "activity", "mass", "split"):
        assert np.array_equal(getattr(c_csv, f), getattr(c_mat, f)), f
    assert r_csv.trials[0].kept == r_mat.trials[0].kept == {"level_walk": 5}
    assert r_mat.trials[0].files[0].endswith(".mat")
    # and right (independent truth: the analytic signals; tolerance as in test_camargo)
    x, y = expected(spec, range(5))
    np.testing.assert_allclose(c_mat.x, x, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(c_mat.y, y, rtol=RTOL, atol=ATOL)


def test_mat_errors_name_file_and_column(tmp_path):
    cols = {"Header": np.arange(10) / 200.0, "x": np.ones(10)}
    _write_mat(tmp_path / "t.mat", cols)
    with pytest.raises(DataError, match=r"t\.mat.*missing column 'y'.*Header, x"):
        read_table(tmp_path / "t.mat", ("y",))
    (tmp_path / "bad.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(DataError, match=r"bad\.mat"):
        read_table(tmp_path / "bad.mat", ("x",))
    _write_mat(tmp_path / "txt.mat", {"Header": np.arange(3) / 200.0, "x": ["1.5", "abc", "2"]})
    with pytest.raises(DataError, match=r"txt\.mat.*'x', line 3.*'abc'"):
        read_table(tmp_path / "txt.mat", ("x",))


def write_sto(path: Path, cols: dict, *, in_degrees: str = "no", n_rows: int | None = None) -> None:
    """An OpenSim storage file as inverse dynamics writes it (header, endheader, tab-separated)."""
    names = list(cols)
    data = np.stack([np.asarray(cols[c], np.float64) for c in names], axis=1)
    head = ["Inverse Dynamics Generalized Forces", "version=1", f"nRows={n_rows or data.shape[0]}",
            f"nColumns={len(names)}", f"inDegrees={in_degrees}", "endheader", "\t".join(names)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(head + ["\t".join("%.17g" % v for v in row) for row in data]) + "\n")


def test_opensim_sto_reader(tmp_path):
    t = np.arange(5) / 200.0
    write_sto(tmp_path / "id.sto", {"time": t, "knee_angle_r_moment": t * 3})
    tab = read_table(tmp_path / "id.sto", ("time", "knee_angle_r_moment"))
    np.testing.assert_array_equal(tab["knee_angle_r_moment"], t * 3)  # %.17g round-trips float64 exactly
    assert tab.meta["version"] == "1" and tab.meta["indegrees"] == "no"
    write_sto(tmp_path / "n.sto", {"time": t}, n_rows=7)
    with pytest.raises(DataError, match=r"n\.sto.*nrows=7 but the file has 5"):
        read_table(tmp_path / "n.sto", ("time",))
    write_sto(tmp_path / "d.mot", {"time": t}, in_degrees="maybe")
    with pytest.raises(DataError, match=r"d\.mot.*inDegrees=maybe"):
        read_table(tmp_path / "d.mot", ("time",))
    (tmp_path / "h.sto").write_text("version=1\ntime\tx\n0\t1\n")
    with pytest.raises(DataError, match=r"h\.sto.*endheader"):
        read_table(tmp_path / "h.sto", ("time",))
    with pytest.raises(DataError, match=r"id\.sto.*missing column 'hip'"):
        read_table(tmp_path / "id.sto", ("hip",))


# ----------------------------------------------------------------------------------------------
# a lab's own layout through a column map

# the lab's IMU: axes permuted and negated relative to pdckd (lab X = our -y, lab Y = our z,
# lab Z = our x), gyro in deg/s, acc in m/s^2; our channel c <- sign * lab column
_LAB_AXIS = {"x": ("Z", 1), "y": ("X", -1), "z": ("Y", 1)}


def _lab_col(ch: str) -> tuple[str, int]:
    seg, kind, ax = ch.split("_")
    lab_ax, sign = _LAB_AXIS[ax]
    return f"{seg.upper()}_{'ACC' if kind == 'acc' else 'GYR'}_{lab_ax}", sign


MAP = """
[map]
name = "lab"
layout = "pattern"
time = "time"
unconfirmed = ["the force plate's sign"]

[files]
imu = "{subject}/{trial}/imu.csv"
moments = "{subject}/{trial}/id.sto"
grf = "{subject}/{trial}/grf.csv"

[channels]
%s

[units]
acc = "m/s^2"
gyro = "deg/s"

[moments]
hip = "-hip_flexion_r_moment"
knee = "knee_angle_r_moment"
ankle = "-ankle_angle_r_moment"

[heel_strike]
source = "force"
table = "grf"
column = "FY"
threshold_n = 20

[mass]
values = { S01 = %r }

[activity]
rules = [["walk", "level_walk"]]
"""


def _channel_lines() -> str:
    out = []
    for c in CHANNELS:
        col, sign = _lab_col(c)
        out.append(f'{c} = "{"-" if sign < 0 else ""}{col}"')
    return "\n".join(out)


def write_lab_trial(root: Path, spec: Spec, trial: str = "walk_01") -> None:
    tabs = _tables(spec, MASS, 1.0, 1.0, None)  # acc in m/s^2 and gyro in rad/s, our axes
    imu = tabs["imu"]
    lab = {"time": imu["Header"]}
    for c in CHANNELS:
        col, sign = _lab_col(c)
        seg, kind, ax = c.split("_")
        src = {"pelvis": "trunk"}.get(seg, seg) + ("_Accel_" if kind == "acc" else "_Gyro_") + ax.upper()
        v = np.asarray(imu[src]) * (180.0 / np.pi if kind == "gyro" else 1.0)
        lab[col] = v * sign  # our = sign * lab  ->  lab = sign * our
    d = root / "S01" / trial
    d.mkdir(parents=True)
    pd.DataFrame(lab).to_csv(d / "imu.csv", index=False, float_format="%.17g")
    idt = tabs["id"]
    write_sto(d / "id.sto", {"time": idt["Header"], **{k: v for k, v in idt.items() if k != "Header"}})
    # vertical force: 700 N in stance (first 60 % of each cycle), 0 in swing; heel strikes off-grid
    t = imu["Header"]
    ph = np.mod(t - spec.t_first, spec.T) / spec.T
    f = np.where((t >= spec.t_first) & (ph < 0.6), 700.0, 0.0)
    # ramp over one sample so that the interpolated 20 N crossing lands exactly on the heel strike
    pd.DataFrame({"time": t, "FY": _force_with_exact_onsets(t, f, spec)}).to_csv(d / "grf.csv", index=False,
                                                                                   float_format="%.17g")


def _force_with_exact_onsets(t, f, spec: Spec) -> np.ndarray:
    """Put the sample before each contact onset on the line through (t_hs, 20 N) and the onset sample,
    so linear interpolation of the 20 N crossing returns the true heel strike."""
    f = f.copy()
    for hs in spec.heel_strikes():
        i = int(np.searchsorted(t, hs))  # first sample at/after the heel strike: f = 700
        if i <= 0 or i >= t.size or f[i] == 0:
            continue
        slope = (700.0 - 20.0) / (t[i] - hs) if t[i] > hs else 1e9
        f[i - 1] = 20.0 - slope * (hs - t[i - 1])  # below 20: still swing
    return f


def test_column_map_import_of_a_lab_layout_csv_sto_force(tmp_path):
    spec = Spec(tail=0.4)  # the last contact must last min_stance_s (0.2 s) to count
    root = tmp_path / "data"
    write_lab_trial(root, spec)
    (root / "S01" / "notes.csv").write_text("a\n1\n")  # a data file no template describes
    mp = tmp_path / "lab.toml"
    mp.write_text(MAP % (_channel_lines(), MASS))
    cycles, report = import_directory(mp, root, progress=False)
    # heel strikes at the true (off-grid) times: the 5 full cycles, nothing dropped but the tail
    x, y = expected(spec, range(5))
    assert len(cycles) == 5 and set(cycles.activity.tolist()) == {ACTIVITIES.index("level_walk")}
    np.testing.assert_allclose(cycles.duration, spec.T, rtol=0, atol=1e-6)  # float32 of 1.1 s
    np.testing.assert_allclose(cycles.x, x, rtol=RTOL, atol=ATOL)  # axes permuted back, deg/s -> rad/s
    np.testing.assert_allclose(cycles.y, y, rtol=RTOL, atol=ATOL)  # N*m from .sto, signs, / mass
    t = report.trials[0]
    assert t.trial == "S01/walk_01" and t.gyro_units == "deg/s" and len(t.files) == 3
    assert any("notes.csv" in p for p in report.ignored)
    assert "the force plate's sign" in report.summary()


def test_import_cli_writes_cycles_and_per_file_report(tmp_path, capsys):
    spec = Spec(tail=0.4)
    root = tmp_path / "data"
    write_lab_trial(root, spec)
    write_lab_trial(root, Spec(n_cycles=2, tail=0.4), trial="walk_02")
    mp = tmp_path / "lab.toml"
    mp.write_text(MAP % (_channel_lines(), MASS))
    out = tmp_path / "out" / "cycles.npz"
    assert data_main(["import", str(mp), str(root), "--out", str(out), "--quiet"]) == 0
    cycles = GaitCycles.load(out)
    rep = json.loads(out.with_suffix(".report.json").read_text())
    assert len(cycles) == 7 and rep["n_kept"] == 7
    assert [t["kept"] for t in rep["trials"]] == [{"level_walk": 5}, {"level_walk": 2}]
    assert "S01/walk_02: kept 2" in capsys.readouterr().out


def test_detector_heel_strikes_on_a_synthetic_stream(tmp_path):
    """Heel strikes from pdckd.runtime's detector (no labels): cycles within 30 ms of the truth."""
    from pdckd.data.synthetic import SynthConfig, sample_subject, simulate_trial

    cfg = SynthConfig(n_subjects=3, cycles_per_trial=8)
    st, tr, hs = simulate_trial(cfg, sample_subject(cfg, 0), ACTIVITIES.index("level_walk"))
    d = tmp_path / "data" / "S01" / "walk"
    d.mkdir(parents=True)
    cols = {"time": st.t, **{c: st.imu[:, i] for i, c in enumerate(CHANNELS)},
            **{j: st.torque[:, i] * st.mass for i, j in enumerate(JOINTS)}}
    pd.DataFrame(cols).to_csv(d / "all.csv", index=False, float_format="%.9g")
    mp = tmp_path / "m.toml"
    mp.write_text(_one_file_map(st.mass))
    cycles, report = import_directory(mp, tmp_path / "data", progress=False)
    # every steady true cycle must be found, its duration within 30 ms
    assert len(cycles) >= len(hs) - 1
    true_d = np.diff(hs)
    for d_ in true_d:
        assert np.min(np.abs(cycles.duration - d_)) < 0.03
    assert report.trials[0].heel_strikes >= len(hs)


BAD_MAPS = {
    "toml syntax": ("[map\nname = 1", r"m\.toml: cannot parse the column map.*line 1"),
    "unknown channel": ("[map]\nname='a'\n[files]\nimu='{subject}/x.csv'\n[channels]\npelvis_acc_w='a'\n",
                        r"m\.toml: \[channels\] \['pelvis_acc_w'\] match no pdckd channel"),
    "missing channels": ("[map]\nname='a'\n[files]\nimu='{subject}/x.csv'\n[channels]\npelvis_acc_x='a'\n",
                         r"m\.toml: \[channels\] missing channel\(s\) \['pelvis_acc_y'"),
    "unknown section": ("[map]\nname='a'\n[channel]\n", r"m\.toml: unknown section\(s\) \['channel'\]"),
}


@pytest.mark.parametrize("case", list(BAD_MAPS))
def test_bad_maps_raise_naming_the_key(tmp_path, case):
    text, pattern = BAD_MAPS[case]
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(DataError, match=pattern):
        load_map(tmp_path / "m.toml")


def _lab_map(tmp_path, **edits) -> Path:
    text = MAP % (_channel_lines(), MASS)
    for old, new in edits.items():
        assert old in text
        text = text.replace(old, new)
    (tmp_path / "lab.toml").write_text(text)
    return tmp_path / "lab.toml"


@pytest.mark.parametrize("old,new,pattern", [
    ('gyro = "deg/s"', 'gyro = "rad/s"', r"imu\.csv: columns PELVIS_GYR_.*|imu\.csv: columns .*GYR.*wrong gyroscope unit"),
    ('acc = "m/s^2"', 'acc = "g"', r"imu\.csv: columns .*ACC.*wrong accelerometer unit"),
    ('knee = "knee_angle_r_moment"', 'knee = "knee_moment"', r"id\.sto: missing column 'knee_moment'"),
    ('column = "FY"', 'column = "Fz"', r"grf\.csv: missing column 'Fz'"),
    ('rules = [["walk", "level_walk"]]', 'rules = [["walk", "walking"]]', r"lab\.toml: \[activity\].*'walking'"),
    ('values = { S01', 'values = { S02', r"no body mass for subject 'S01'"),
])
def test_bad_files_raise_naming_file_and_column(tmp_path, old, new, pattern):
    write_lab_trial(tmp_path / "data", Spec(n_cycles=2))
    with pytest.raises(DataError, match=pattern):
        import_directory(_lab_map(tmp_path, **{old: new}), tmp_path / "data", progress=False)


def test_unmatched_trials_are_listed_not_dropped_silently(tmp_path):
    write_lab_trial(tmp_path / "data", Spec(n_cycles=2))
    write_lab_trial(tmp_path / "data", Spec(n_cycles=2), trial="jump_01")
    cycles, report = import_directory(_lab_map(tmp_path), tmp_path / "data", progress=False)
    assert len(report.trials) == 1 and any("jump_01" in p and "no [activity] rule" in p for p in report.ignored)


def test_shipped_maps_parse_and_camargo_loader_uses_its_map():
    cam = load_map("camargo2021")
    b = load_map("scherpereel2023")
    assert cam.layout == "camargo" and cam.heel_strike.kind == "phase"
    assert b.heel_strike.kind == "force" and b.unconfirmed  # written from the description: says what is unchecked
    from pdckd.data import camargo

    assert camargo.ID_COLUMNS["knee"] == cam.moments["knee"].column and camargo.CAMARGO_MOMENT_SIGNS["hip"] == -1


def _one_file_map(mass: float, extra: str = "") -> str:
    return textwrap.dedent(f"""
        [map]
        name = "one-file"
        [files]
        imu = "{{subject}}/{{trial}}/all.csv"
        [channels]
        {chr(10).join(f'{c} = "{c}"' for c in CHANNELS)}
        [moments]
        table = "imu"
        hip = "hip"
        knee = "knee"
        ankle = "ankle"
        [heel_strike]
        source = "detector"
        [mass]
        values = {{ S01 = {mass} }}
        [activity]
        default = "level_walk"
    """) + extra


def test_importer_calibrates_a_remounted_recording(tmp_path):
    """[calibration]: sensors re-mounted by 40 deg (generator misalignment 0, so the truth is the
    re-mount itself) are rotated back: the fitted rotation angle is 40 deg within the stated 5 deg,
    and the heel-strike detector (which runs on the calibrated shank rate) finds the strides."""
    from dataclasses import replace as dc_replace

    from pdckd.data.synthetic import SynthConfig, sample_subject, simulate_trial
    from pdckd.report.calibration_eval import _axis_rotation, _remount

    cfg = dc_replace(SynthConfig(n_subjects=3, cycles_per_trial=8), misalign_max_deg=0.0)
    st, tr, hs = simulate_trial(cfg, sample_subject(cfg, 1), ACTIVITIES.index("level_walk"))
    rots = np.stack([_axis_rotation(np.random.default_rng(k), 40.0) for k in range(4)])
    imu = _remount(st.imu, rots)
    d = tmp_path / "data" / "S01" / "walk"
    d.mkdir(parents=True)
    cols = {"time": st.t, **{c: imu[:, i] for i, c in enumerate(CHANNELS)},
            **{j: st.torque[:, i] * st.mass for i, j in enumerate(JOINTS)}}
    pd.DataFrame(cols).to_csv(d / "all.csv", index=False, float_format="%.9g")
    cal = f"[calibration]\nstanding = [0.2, {tr.walk_start - 0.1}]\nwalking = [{hs[0]}, {hs[-1]}]\n"
    (tmp_path / "m.toml").write_text(_one_file_map(st.mass, cal))
    cycles, report = import_directory(tmp_path / "m.toml", tmp_path / "data", progress=False)
    angles = report.trials[0].calibration_deg
    assert all(abs(a - 40.0) < 5.0 for a in angles.values()), angles
    assert len(cycles) >= len(hs) - 1
    # without calibration the detector sees the re-mounted shank: a 40-deg tilt of its axis
    (tmp_path / "m.toml").write_text(_one_file_map(st.mass))
    _, raw_report = import_directory(tmp_path / "m.toml", tmp_path / "data", progress=False)
    assert raw_report.trials[0].calibration_deg is None


def test_pdckd_data_import_with_the_shipped_camargo_map(tmp_path):
    """The Camargo loader is the camargo2021 map: `pdckd-data import camargo2021 ROOT` gives its cycles."""
    write_subject_info(tmp_path / "d", {"AB06": MASS})
    write_trial(tmp_path / "d", labels=walk)
    out = tmp_path / "c.npz"
    assert data_main(["import", "camargo2021", str(tmp_path / "d"), "--out", str(out), "--quiet"]) == 0
    via_map = GaitCycles.load(out)
    direct, _ = load_camargo(tmp_path / "d", progress=False)
    assert np.array_equal(via_map.x, direct.x) and np.array_equal(via_map.y, direct.y) and len(direct) == 5


def test_per_kg_moments_and_nan_force_cycles_counted(tmp_path):
    """per_kg = true takes the moments as they are (no division by mass); NaN force inside a cycle
    drops that cycle as phase_invalid (counted, never filled)."""
    spec = Spec(tail=0.4)
    root = tmp_path / "data"
    write_lab_trial(root, spec)
    d = root / "S01" / "walk_01"
    sto = read_table(d / "id.sto", ("time", "hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment"))
    write_sto(d / "id.sto", {k: (v / MASS if k != "time" else v) for k, v in sto.columns.items()})
    grf = pd.read_csv(d / "grf.csv")
    mid = spec.t_first + 2.5 * spec.T  # inside cycle 2 (0-based), in its swing
    grf.loc[(grf["time"] - mid).abs() < 0.01, "FY"] = np.nan
    grf.to_csv(d / "grf.csv", index=False, float_format="%.17g")
    mp = _lab_map(tmp_path, **{"[moments]": "[moments]\nper_kg = true"})
    cycles, report = import_directory(mp, root, progress=False)
    x, y = expected(spec, [0, 1, 3, 4])
    np.testing.assert_allclose(cycles.y, y, rtol=RTOL, atol=ATOL)
    assert report.trials[0].dropped == {("level_walk", "phase_invalid"): 1}
    assert report.dropped_by_reason() == {"phase_invalid": 1}


def test_nan_moment_cycles_go_to_the_imu_only_pool_file_and_specs(tmp_path, capsys):
    """A cycle whose moments are NaN (off the plate) but whose IMU is usable: not in the labelled file,
    counted as pooled, written to OUT.unlabelled.npz with its IMU untouched, and usable as
    --unlabelled OUT.unlabelled.npz or map:MAP:ROOT (which also takes the labelled cycles' IMU)."""
    from pdckd.data.pool import resolve_pool
    from pdckd.data.unlabelled import UnlabelledCycles

    spec = Spec(tail=0.4)
    root = tmp_path / "data"
    write_lab_trial(root, spec)
    d = root / "S01" / "walk_01"
    sto = read_table(d / "id.sto", ("time", "hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment"))
    cols = dict(sto.columns)
    t = cols["time"]
    mid = spec.t_first + 2.5 * spec.T  # inside cycle 2 (0-based)
    cols["knee_angle_r_moment"] = np.where(np.abs(t - mid) < 0.05, np.nan, cols["knee_angle_r_moment"])
    write_sto(d / "id.sto", cols)
    mp = tmp_path / "lab.toml"
    mp.write_text(MAP % (_channel_lines(), MASS))
    out = tmp_path / "out" / "cycles.npz"
    assert data_main(["import", str(mp), str(root), "--out", str(out), "--quiet"]) == 0
    assert "1 IMU-only cycles" in capsys.readouterr().out
    rep = json.loads(out.with_suffix(".report.json").read_text())
    assert rep["n_kept"] == 4 and rep["n_pooled"] == 1 and rep["trials"][0]["pooled"] == {"level_walk": 1}
    assert rep["dropped_by_reason"] == {}
    pool = UnlabelledCycles.load(out.with_suffix(".unlabelled.npz"))
    x, _ = expected(spec, [2])
    np.testing.assert_allclose(pool.x, x, rtol=RTOL, atol=ATOL)
    got, desc = resolve_pool(str(out.with_suffix(".unlabelled.npz")), progress=False)
    assert len(got) == 1
    got, desc = resolve_pool(f"map:{mp}:{root}", progress=False)
    assert len(got) == 5 and desc["sources"][0]["labelled_cycles"] == 4 and desc["sources"][0]["nan_moment_cycles"] == 1
