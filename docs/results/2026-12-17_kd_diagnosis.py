"""Why PDC-KD does not beat labels-only training on generator-v3 data: three probes on seed 0.

    python docs/results/2026-12-17_kd_diagnosis.py runs/pareto > docs/results/2026-12-17_kd_diagnosis.json

1. The physics operator's reach. L_phy pulls the student towards τ_dyn = e_zᵀ(Iω̇ + ω×Iω) + gᵀĝ of
   the distal segment's IMU (pdckd.core.physics). Fit that rigid body to the TRUE moments by least
   squares (the best any learned I, g can do, pdckd.core.metrics' PCE fit) and report the share of the
   labels' variance it explains: over the whole cycle, in early stance (5–55 % of the cycle) and in
   late swing (70–95 %). A loss whose best case explains little of the label pulls away from it.
2. Who is more "physical" than the truth. PCE of each model's test predictions against the labels'
   own PCE (pce_target): a prediction more consistent with the rigid body than the truth itself is
   biased towards it.
3. What output KD can carry. The teacher's error on the TRAIN split (where its outputs are the KD
   targets) against its test error, and against the labels-only student's test error.
Plus the weighted loss terms of the M3 run's first and last epoch (its student_history.json) and the
floor of the logged L_subspace (a constant: only the excess over it has a gradient).
"""
import json
import sys
from pathlib import Path

import numpy as np
import torch

from pdckd.core.checkpoint import load_student, read_checkpoint
from pdckd.data.source import load_cycles
from pdckd.core.losses import TERM_WEIGHT, LossWeights
from pdckd.core.metrics import _design, evaluate
from pdckd.schema import JOINTS
from pdckd.core.teacher import Teacher, TeacherConfig
from pdckd.core.train import predict

torch.set_num_threads(1)
root = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/pareto")
data, _ = load_cycles("synthetic", size="default")
tr, te = data.select("train"), data.select("test")
T = te.y.shape[1]
phases = {"cycle": slice(0, T), "stance 5-55 %": slice(5, 56), "swing 70-95 %": slice(70, 96)}


def explained(y: np.ndarray, Phi: np.ndarray) -> dict:
    """Share of var(y) explained by the best rigid body, per joint, fitted within each phase window."""
    out = {}
    for name, sl in phases.items():
        row = []
        for j in range(len(JOINTS)):
            A = Phi[:, sl, j].reshape(-1, Phi.shape[-1])
            b = y[:, sl, j].reshape(-1).astype(np.float64)
            res = b - A @ np.linalg.lstsq(A, b, rcond=None)[0]
            row.append(float(1.0 - res.var() / b.var()))
        out[name] = row
    return out


Phi_te = _design(te.x, te.duration)  # (N, T, J, 9)
doc = {"joints": list(JOINTS), "n_test_cycles": int(len(te.y)), "rigid_body_explains_truth": explained(te.y, Phi_te)}

runs = {"M0 h128": root / "seed0/M0/h128", "M3 h128": root / "seed0/M3/h128"}
models = {}
for name, d in runs.items():
    models[name] = load_student(d / "student.pt")[0].eval()
ck = read_checkpoint(root / "seed0/M3/h128/teacher.pt", expect_format="pdckd-teacher")
teacher = Teacher(TeacherConfig(**ck["config"]))
teacher.load_state_dict(ck["state_dict"])
models["teacher"] = teacher.eval()

with torch.no_grad():
    pred = {k: predict(m, torch.from_numpy(te.x)).numpy() for k, m in models.items()}
    t_train = predict(teacher, torch.from_numpy(tr.x)).numpy()
doc["test"] = {}
for k, p in pred.items():
    e = evaluate(p, te.y, x=te.x, duration=te.duration)
    doc["test"][k] = {"r2": e["r2"], "rmse": e["rmse"], "pce": e["pce"], "pce_target": e["pce_target"],
                      "rigid_body_explains_prediction": explained(p, Phi_te)["cycle"]}
et = evaluate(t_train, tr.y)
doc["teacher_train_split"] = {"r2": et["r2"], "rmse": et["rmse"], "n_cycles": int(len(tr.y))}

hist = json.loads((runs["M3 h128"] / "student_history.json").read_text())
w = LossWeights()


def weighted(loss: dict) -> dict:
    """Each logged term times its weight in the total (TERM_WEIGHT; the data term has none)."""
    return {k: v * (1.0 if TERM_WEIGHT.get(k) is None else getattr(w, TERM_WEIGHT[k])) for k, v in loss.items() if k != "total"}


last = hist[-1]["loss"]
doc["m3_last_epoch_weighted_terms"] = weighted(last)
doc["m3_first_epoch_weighted_terms"] = weighted(hist[0]["loss"])
# L_subspace is logged literally (eq. 6): it includes the G_S-independent floor ‖G_T − P_T G_T P_T‖²_F
# (pdckd.core.losses.subspace_floor), so only its excess over the floor pulls on the student.
from pdckd.core import losses as L
from pdckd.core.config import make_config

G_T = L.gram(teacher.proj.weight.detach().float())
P_T = L.subspace_projector(G_T, make_config("default").subspace_k)
floor = float(L.subspace_floor(G_T, P_T))
doc["subspace_floor_raw"] = floor
doc["m3_last_epoch_subspace_excess_raw"] = last["subspace"] - floor
print(json.dumps(doc, indent=1))
