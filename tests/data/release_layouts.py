"""Trials from pdckd's own generator written in the exact layouts the real datasets are released in.

Never the real data (we may not redistribute it): each writer takes a synthetic stream
(:func:`pdckd.data.synthetic.simulate_trial`) and writes the files, names, units, variables and
sign conventions of one release, so a test can import them through the shipped map and compare the
cycles with the generator's own truth.

* :func:`write_camargo_trial` — Camargo et al. 2021: ``ROOT/<subj>/<date>/<mode>/{imu,id,gcRight,
  conditions}/<trial>.mat|.csv``, every table a MATLAB table in variable ``data`` with a ``Header``
  time column; IMU in g and rad/s (``{trunk,thigh,shank,foot}_{Accel,Gyro}_{X,Y,Z}``); ``id``
  moments in N*m with OpenSim signs (hip and ankle flexor/dorsiflexor positive); ``gcRight.HeelStrike``
  a 0..100 %% ramp; ``conditions`` holding ``labels`` (Header, Label) for levelground/ramp/stair and
  ``speed`` (Header, Speed) for the treadmill; ``SubjectInfo.mat`` variable ``data`` (Subject,
  Weight, Height).
* :func:`write_dataset_b_trial` — Scherpereel et al. 2023 ProcessedData:
  ``ROOT/<subj>/<task>/<subj>_<task>_{imu_real,moment_filt,grf}.csv`` with a ``time`` column; seven
  real IMUs ``{RShank,RAThigh,RPThigh,LAThigh,LPThigh,LPelvis,RPelvis}_{ACCX..GYROZ}`` in m/s^2 and
  deg/s and no foot IMU; the virtual IMUs ``<subj>_<task>_imu_sim.csv`` (``{Pelvis,LThigh,RThigh,
  LShank,RShank,LFoot,RFoot}_V_{ACCX..GYROZ}``, with a foot); moments already per kg;
  ``RForceY_Vertical`` in N; optionally a broken right plate (force and right moments NaN).

``walking_only=True`` starts every trial at the end of the generator's quiet standing, so no sample
is truly still: the case that used to defeat unit detection.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from pdckd.data.synthetic import SIZES, sample_subject, simulate_trial
from pdckd.schema import ACTIVITIES, CHANNELS, GRAVITY

SESSION = "10_09_18"
#: pdckd activity -> (Camargo mode folder, conditions label)
CAMARGO_MODE = {"level_walk": ("levelground", "walk"), "ramp_ascent": ("ramp", "rampascent"),
                "ramp_descent": ("ramp", "rampdescent"), "stair_ascent": ("stair", "stairascent"),
                "stair_descent": ("stair", "stairdescent"), "treadmill": ("treadmill", None)}
CAMARGO_SENSOR = {"pelvis": "trunk", "thigh": "thigh", "shank": "shank", "foot": "foot"}
#: pdckd activity -> a Dataset B task folder the shipped map assigns to it
DATASET_B_TASK = {"treadmill": "normal_walk_1_1-2", "ramp_ascent": "incline_walk_1_up10",
                  "ramp_descent": "incline_walk_1_down10", "stair_ascent": "stairs_1_1_up",
                  "stair_descent": "stairs_1_1_down"}
DATASET_B_IMUS = ("RShank", "RAThigh", "RPThigh", "LAThigh", "LPThigh", "LPelvis", "RPelvis")
#: OpenSim coordinate moment column and its sign relative to pdckd's (extensor/plantarflexor +)
OPENSIM = {"hip": ("hip_flexion_r_moment", -1), "knee": ("knee_angle_r_moment", 1), "ankle": ("ankle_angle_r_moment", -1)}


def generator_trial(activity: str, subject: int = 0, seed: int = 7, cycles: int = 6, walking_only: bool = True):
    """(stream, truth) of one generator trial; with ``walking_only`` cut to start at the end of the
    quiet standing (times re-based to 0). Quick-size config with another seed than the training sets."""
    cfg = replace(SIZES["quick"], seed=seed, cycles_per_trial=cycles)
    s, tr, _ = simulate_trial(cfg, sample_subject(cfg, subject), ACTIVITIES.index(activity))
    keep = s.t >= (tr.walk_start + 0.05 if walking_only else -np.inf)
    t0 = s.t[keep][0]
    cut = {"t": s.t[keep] - t0, "imu": s.imu[keep].astype(np.float64), "torque": s.torque[keep].astype(np.float64),
           "heel_strikes": s.heel_strikes[s.heel_strikes >= s.t[keep][0]] - t0, "mass": float(s.mass),
           "grf_up": tr.grf[keep, 1] * float(s.mass), "height": float(tr.height)}
    return cut


def _ramp(t: np.ndarray, hs: np.ndarray) -> np.ndarray:
    """gcRight.HeelStrike: 0 before the first heel strike, then 0 -> 100 % per stride (the last
    stride's period continues the ramp after the last heel strike)."""
    out = np.zeros_like(t)
    periods = np.diff(hs)
    for k, h in enumerate(hs):
        T = periods[min(k, periods.size - 1)]
        m = (t >= h) & (t < (hs[k + 1] if k + 1 < hs.size else np.inf))
        out[m] = np.minimum(100.0 * (t[m] - h) / T, 100.0)
    return out


def _save(path: Path, cols: dict, fmt: str, variable: str = "data") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(cols)
    if fmt == "csv":
        df.to_csv(path.with_suffix(".csv"), index=False, float_format="%.17g")
    else:
        import matio  # the [import] extra

        matio.save_to_mat(str(path.with_suffix(".mat")), {variable: df}, version="v7")


def belt_speed(t: np.ndarray) -> np.ndarray:
    """The treadmill trials' belt speed, m/s: a ramp from 1.0 to 1.4 over the trial (each cycle's
    mean differs, so the importer's per-cycle averaging is tested, not a constant)."""
    return 1.0 + 0.4 * (t - t[0]) / (t[-1] - t[0])


def write_camargo_subject_info(root: Path, masses: dict[str, float], fmt: str = "mat") -> None:
    _save(root / "SubjectInfo", {"Subject": list(masses), "Weight": [float(m) for m in masses.values()],
                                 "Height": [1.75] * len(masses)}, fmt)


def write_camargo_trial(root: Path, trial: dict, activity: str, subject: str = "AB06", stem: str = "trial_01",
                        fmt: str = "mat") -> Path:
    """Write one generator trial in the Camargo release layout; returns the mode folder."""
    mode, label = CAMARGO_MODE[activity]
    mdir = root / subject / SESSION / mode
    t = trial["t"]
    imu = {"Header": t}
    for c, name in enumerate(CHANNELS):
        seg, kind, ax = name.split("_")
        col = f"{CAMARGO_SENSOR[seg]}_{'Accel' if kind == 'acc' else 'Gyro'}_{ax.upper()}"
        imu[col] = trial["imu"][:, c] / (GRAVITY if kind == "acc" else 1.0)  # g, rad/s
    _save(mdir / "imu" / stem, imu, fmt)
    ident = {"Header": t}
    for j, (col, sign) in enumerate(OPENSIM.values()):
        ident[col] = trial["torque"][:, j] * trial["mass"] * sign  # N*m, OpenSim signs
    _save(mdir / "id" / stem, ident, fmt)
    _save(mdir / "gcRight" / stem, {"Header": t, "HeelStrike": _ramp(t, trial["heel_strikes"])}, fmt)
    if label is None:  # treadmill: the conditions file holds the belt speed, not labels
        _save(mdir / "conditions" / stem, {"Header": t, "Speed": belt_speed(t)}, fmt, variable="speed")
    else:
        _save(mdir / "conditions" / stem, {"Header": t, "Label": [label] * t.size}, fmt, variable="labels")
    return mdir


#: the virtual IMUs of *_imu_sim.csv, in the file's column order (1-6 pelvis, ..., 37-42 right foot)
DATASET_B_VIRTUAL = ("Pelvis_V", "LThigh_V", "RThigh_V", "LShank_V", "RShank_V", "LFoot_V", "RFoot_V")


def write_dataset_b_trial(root: Path, trial: dict, activity: str, subject: str = "AB06",
                          broken_plate: bool = False) -> Path:
    """Write one generator trial in the Dataset B ProcessedData layout; returns the task folder.

    The generator has one IMU per segment (right leg): RPelvis/LPelvis <- pelvis, RAThigh/RPThigh <-
    thigh, RShank <- shank; the left thigh sensors get the right thigh's signals half a stride later
    (the shipped map does not read them). The foot IMU is not written: Dataset B has none.
    """
    task = DATASET_B_TASK[activity]
    d = root / subject / task
    d.mkdir(parents=True, exist_ok=True)
    t = trial["t"]
    half = int(round(0.5 * np.median(np.diff(trial["heel_strikes"])) * 200.0))
    src = {"RShank": "shank", "RAThigh": "thigh", "RPThigh": "thigh", "LAThigh": "thigh", "LPThigh": "thigh",
           "LPelvis": "pelvis", "RPelvis": "pelvis"}
    cols = {"time": t}
    for imu in DATASET_B_IMUS:
        seg = src[imu]
        for kind, tag in (("acc", "ACC"), ("gyro", "GYRO")):
            for ax in "xyz":
                v = trial["imu"][:, CHANNELS.index(f"{seg}_{kind}_{ax}")]
                if imu.startswith("L"):
                    v = np.roll(v, half)
                cols[f"{imu}_{tag}{ax.upper()}"] = v * (180.0 / np.pi if kind == "gyro" else 1.0)  # m/s^2, deg/s
    pd.DataFrame(cols).to_csv(d / f"{subject}_{task}_imu_real.csv", index=False, float_format="%.17g")
    virt = {"time": t}  # the simulated IMUs (with a foot): left sensors half a stride later
    for imu in DATASET_B_VIRTUAL:
        seg = imu[1:-2].lower() if imu[0] in "LR" else "pelvis"
        for kind, tag in (("acc", "ACC"), ("gyro", "GYRO")):
            for ax in "xyz":
                v = trial["imu"][:, CHANNELS.index(f"{seg}_{kind}_{ax}")]
                virt[f"{imu}_{tag}{ax.upper()}"] = (np.roll(v, half) if imu[0] == "L" else v) * (
                    180.0 / np.pi if kind == "gyro" else 1.0)
    pd.DataFrame(virt).to_csv(d / f"{subject}_{task}_imu_sim.csv", index=False, float_format="%.17g")
    mom = {"time": t}
    for j, (col, sign) in enumerate(OPENSIM.values()):
        v = trial["torque"][:, j] * sign  # already per kg, as released
        mom[col] = np.full_like(v, np.nan) if broken_plate else v
        mom[col.replace("_r_", "_l_")] = np.roll(trial["torque"][:, j] * sign, half)
    pd.DataFrame(mom).to_csv(d / f"{subject}_{task}_moment_filt.csv", index=False, float_format="%.17g")
    f = np.full_like(t, np.nan) if broken_plate else trial["grf_up"]
    pd.DataFrame({"time": t, "RForceX": np.zeros_like(t), "RForceY_Vertical": f,
                  "LForceY_Vertical": np.roll(trial["grf_up"], half)}).to_csv(
        d / f"{subject}_{task}_grf.csv", index=False, float_format="%.17g")
    return d
