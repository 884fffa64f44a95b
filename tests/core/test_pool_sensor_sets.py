"""The IMU-only pool, the swing gate and the external population on sensor subsets (issues 20 + 21).

No training: every refusal here happens before the teacher stage, and the restrictions are checked
column by column against the 24-channel arrays (exact equality: restricting only selects columns).
"""

from dataclasses import replace

import numpy as np
import pytest
import torch

from pdckd.core import gate as G
from pdckd.core import train as T
from pdckd.core.config import make_config
from pdckd.core.metrics import evaluate
from pdckd.core.student import Student
from pdckd.data.population import Population
from pdckd.data.source import load_cycles
from pdckd.data.unlabelled import UnlabelledCycles, pool_fingerprint
from pdckd.errors import DataError, TrainingError
from pdckd.schema import CHANNELS
from pdckd.sensors import channels_of

NO_FOOT = ("pelvis", "thigh", "shank")  # Dataset B's set


@pytest.fixture(scope="module")
def quick():
    return load_cycles("synthetic", size="quick")[0]


def _cols(sensors) -> list[int]:
    return [CHANNELS.index(c) for c in channels_of(sensors)]


def test_pool_carries_its_channels_through_save_load_restriction_and_concat(quick, tmp_path):
    full = UnlabelledCycles.from_cycles(quick.select("train").take(np.arange(6)))
    sub = UnlabelledCycles.from_cycles(quick.with_sensors(NO_FOOT).select("train").take(np.arange(6)))
    assert full.channels == CHANNELS and sub.channels == channels_of(NO_FOOT) and sub.x.shape[1:] == (101, 18)
    sub.save(tmp_path / "p.npz")
    back = UnlabelledCycles.load(tmp_path / "p.npz")
    assert back.channels == sub.channels and np.array_equal(back.x, sub.x)
    full.save(tmp_path / "f.npz")
    with np.load(tmp_path / "f.npz") as z:
        assert "channels" not in z.files  # the 24-channel file is unchanged from issue 20's format
    r = full.with_sensors("thigh,shank")
    assert r.sensors == ("thigh", "shank") and np.array_equal(r.x, full.x[..., _cols(("thigh", "shank"))])
    assert np.array_equal(r.subject, full.subject) and np.array_equal(r.split, full.split)
    with pytest.raises(DataError, match=r"has sensors \['pelvis', 'thigh', 'shank'\].*missing \['foot'\]"):
        sub.with_sensors("shank,foot")
    with pytest.raises(DataError, match="different sensors"):
        UnlabelledCycles.concat([full, sub])
    with pytest.raises(DataError, match=r"\(N, 101, 18\)"):
        UnlabelledCycles(x=full.x, duration=full.duration, subject=full.subject, activity=full.activity,
                         mass=full.mass, split=full.split, channels=sub.channels)


def test_a_superset_pool_is_restricted_and_a_pool_lacking_a_training_sensor_is_refused(quick, tmp_path):
    data = quick.with_sensors(NO_FOOT)
    full = UnlabelledCycles.from_cycles(quick.select("train").take(np.arange(6)))
    desc = {"spec": "p.npz", "fingerprint": pool_fingerprint(full)}
    got, gdesc = T._pool_on_channels(full, desc, data)
    assert got.channels == data.channels and np.array_equal(got.x, full.x[..., _cols(NO_FOOT)])
    assert gdesc["sensors"] == list(NO_FOOT) and gdesc["fingerprint"] == pool_fingerprint(got) != desc["fingerprint"]
    same, sdesc = T._pool_on_channels(got, gdesc, data)
    assert same is got and sdesc is gdesc
    # through run(): a 3-IMU pool for a 24-channel run is refused before any training, naming both sets
    cfg = make_config("quick", student_epochs=1, teacher_epochs=1, variant="M1", unlabelled="p.npz")
    small = full.with_sensors(NO_FOOT)
    with pytest.raises(DataError, match=r"pool has sensors \['pelvis', 'thigh', 'shank'\], the training cycles "
                                        r"\['pelvis', 'thigh', 'shank', 'foot'\]; it lacks \['foot'\]"):
        T.run(cfg, quick, tmp_path, progress=False, pool=(small, desc), external=None)
    assert not (tmp_path / "teacher.pt").exists()


def test_swing_gate_reads_the_foot_in_any_set_and_is_refused_without_it(quick, tmp_path):
    x = torch.from_numpy(quick.x[:16].copy())
    with_foot = ("thigh", "shank", "foot")
    assert torch.equal(G.toe_off_index(x[..., _cols(with_foot)], channels_of(with_foot)), G.toe_off_index(x))
    with pytest.raises(DataError, match="no foot IMU"):
        G.toe_off_index(x[..., _cols(NO_FOOT)], channels_of(NO_FOOT))
    with pytest.raises(DataError, match=r"\(B, T, 18\)"):
        G.toe_off_index(x, channels_of(NO_FOOT))
    cfg = make_config("quick", student_epochs=1, teacher_epochs=1, physics_gate="swing")
    with pytest.raises(TrainingError, match=r"foot gyroscope \(foot_gyro_z\).*\['pelvis', 'thigh', 'shank'\]"):
        T.run(cfg, quick.with_sensors(NO_FOOT), tmp_path, progress=False, external=None)
    assert not (tmp_path / "teacher.pt").exists()


def test_swing_pce_and_the_external_population_on_a_subset(quick):
    te = quick.select("test")
    sub = te.with_sensors(NO_FOOT)
    m = evaluate(te.y, te.y, x=sub.x, duration=sub.duration, channels=sub.channels)
    assert m["pce_swing"] == [None] * 3 and m["pce_swing_target"] == [None] * 3  # no foot: no swing detection
    assert m["pce"][2] is None and m["pce"][0] is not None and m["pce_joints"] == ["hip", "knee"]
    wf = te.with_sensors(("thigh", "shank", "foot"))
    m = evaluate(te.y, te.y, x=wf.x, duration=wf.duration, channels=wf.channels)
    assert all(v is not None and np.isfinite(v) for v in m["pce_swing"])
    # the external population (four IMUs) is scored on the training channels
    subj = np.unique(quick.subject)[:3]  # the subject bootstrap needs at least two subjects
    pc = quick.take(np.flatnonzero(np.isin(quick.subject, subj)))
    pop = Population(role="external", size="quick", subjects=tuple(int(s) for s in subj), key="k", cycles=pc)
    student = Student(replace(make_config("quick").student, n_channels=18))
    ext = T._external_metrics(pop, {"student": student}, sub.channels)
    assert ext["population"]["sensors"] == list(NO_FOOT) and ext["population"]["cycles"] == len(pc)
    assert ext["student"]["pce"][2] is None and ext["student"]["pce_swing"] == [None] * 3
    full = T._external_metrics(pop, {"student": Student(make_config("quick").student)}, CHANNELS)
    assert "sensors" not in full["population"] and None not in full["student"]["pce_swing"]
