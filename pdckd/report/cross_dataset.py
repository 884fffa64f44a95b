"""Cross-dataset evaluation: the report's models scored on another dataset, per activity.

The paper develops on Dataset A and validates on Dataset B (Scherpereel et al. 2023), whose
subjects, lab, sensors and processing all differ. ``pdckd-report --test-data B.npz`` scores every
finished run's student (and each seed's teacher) on ALL cycles of that other dataset (every one of
its subjects is unseen), overall and per activity. Dataset B has no foot IMU, so the models must be
trained on the sensors it has: ``--sensors pelvis,thigh,shank`` (the test cycles are restricted to
the training channels; a training sensor the test data lack is an error naming it).

Results go to ``report.json`` under ``cross_dataset`` and to the report's section "Cross-dataset".
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, JOINTS

from .format import f, md_table
from .protocol import run_dir, teacher_dir
from .stats import mean_ci

log = logging.getLogger(__name__)


def load_test_data(spec: str, train) -> tuple[object, dict]:
    """The test-only cycles of ``spec`` (a GaitCycles .npz, a Camargo folder, or ``synthetic``),
    restricted to the training cycles' channels.

    Raises:
        DataError: unreadable data, or a training sensor the test data do not have.
    """
    from pdckd.data.source import load_cycles

    ext, desc = load_cycles(spec)
    missing = [s for s in train.sensors if s not in ext.sensors]
    if missing:
        raise DataError(f"--test-data {spec}: has sensors {list(ext.sensors)}, not {missing}, which the models are "
                        f"trained on; train on what both have, e.g. --sensors {','.join(ext.sensors)}")
    return ext.with_sensors(train.sensors), desc


def _score(model, ext) -> dict:
    import torch

    from pdckd.core.metrics import evaluate
    from pdckd.core.train import predict

    pred = predict(model, torch.from_numpy(ext.x)).numpy()  # (N, T, J)
    res = {"all": {"n_cycles": len(ext), **evaluate(pred, ext.y, x=ext.x, duration=ext.duration,
                                                    channels=ext.channels)}}
    for a, name in enumerate(ACTIVITIES):
        m = ext.activity == a
        if m.any():
            res[name] = {"n_cycles": int(m.sum()),
                         **evaluate(pred[m], ext.y[m], x=ext.x[m], duration=ext.duration[m], channels=ext.channels)}
    return res


def evaluate_cross_dataset(out: Path, specs, ext, desc: dict) -> dict:
    """Score every run with a ``student.pt`` and every seed's teacher on ``ext``; runs without a
    checkpoint (failed) are listed as such."""
    from pdckd.core.checkpoint import load_student, load_teacher

    runs, teachers = {}, {}
    for sp in specs:
        p = run_dir(out, sp) / "student.pt"
        if not p.is_file():
            runs[sp.name] = {"status": "no checkpoint (run failed or not run)"}
            continue
        student, _ = load_student(p)
        runs[sp.name] = {"status": "ok", "group": sp.group, "seed": sp.seed, **_score(student, ext)}
        tp = teacher_dir(out, sp.cfg) / "teacher.pt"
        if sp.seed not in teachers and tp.is_file():
            teachers[sp.seed] = {"status": "ok", **_score(load_teacher(tp)[0], ext)}
    return {"data": desc, "channels": list(ext.channels), "n_cycles": len(ext),
            "n_subjects": int(np.unique(ext.subject).size),
            "activities": {ACTIVITIES[a]: int((ext.activity == a).sum()) for a in np.unique(ext.activity)},
            "runs": runs, "teachers": {str(k): v for k, v in teachers.items()}}


def cross_dataset_section(E: dict) -> str:
    """Markdown: R² per joint on the other dataset, mean ± 95 % CI over seeds, per configuration
    (all cycles) and per activity (M3 and the teacher)."""
    groups: dict[str, list[dict]] = {}
    for r in E["runs"].values():
        if r.get("status") == "ok":
            groups.setdefault(r["group"], []).append(r)
    teachers = [t for t in E["teachers"].values() if t.get("status") == "ok"]
    if teachers:
        groups["teacher"] = teachers

    def cell(rs, key, j):
        vals = [r[key]["r2"][j] for r in rs if key in r]
        if not vals:
            return "—"
        s = mean_ci(vals)
        return f(s["mean"]) + (f" ± {f(s['ci95'])}" if s.get("ci95") is not None else "")

    rows = [[g, str(len(rs))] + [cell(rs, "all", j) for j in range(len(JOINTS))] for g, rs in groups.items()]
    acts = list(E["activities"])
    per_act = []
    for g in ("M3", "teacher"):
        for a in acts:
            if g in groups:
                per_act.append([g, a, str(E["activities"][a])] + [cell(groups[g], a, j) for j in range(len(JOINTS))])
    d = E["data"]
    head = (f"Trained on the report's data, tested on **{d.get('source')} {d.get('path', d.get('size', ''))}**: "
            f"{E['n_cycles']} cycles of {E['n_subjects']} subjects, none seen in training; inputs "
            f"{len(E['channels'])} channels. R² per joint, mean ± 95 % CI over seeds.")
    return "\n".join([head, "", md_table(["configuration", "seeds", *[f"R² {j}" for j in JOINTS]], rows), "",
                      "Per activity:", "",
                      md_table(["model", "activity", "cycles", *[f"R² {j}" for j in JOINTS]], per_act)])
