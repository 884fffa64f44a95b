"""What the external population resolves: 95 % interval widths of R² on it, beside the internal split.

    python docs/results/2026-12-20_external_population.py [--size default] [--models models] > OUT.json

For the shipped teacher and student (``--models``; they must be trained on the ``--size`` data of
this checkout: checked by the data fingerprint), on the internal test split and on the external
population (pdckd.data.population):

* R² per joint and the 95 % subject-bootstrap interval (pdckd.core.metrics.subject_bootstrap_r2,
  2,000 draws): the resolution one run gets from the population's subjects;
* the paired teacher − student difference on the same draws: the resolution of a paired comparison
  of two models (the form the study's recipe comparisons take, there additionally over seeds);
* the internal split's bootstrap is shown for contrast only: with 2 subjects a subject bootstrap has
  3 distinct draws and its "interval" is not a confidence interval.

Also records the data keys (SynthConfig.key() of the preset, the population key) so a reader can check
that the teacher's training data did not change.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--size", default="default")
    p.add_argument("--models", type=Path, default=Path("models"))
    a = p.parse_args()
    torch.set_num_threads(1)
    from pdckd.bench.machine import load_average, machine_record
    from pdckd.core.checkpoint import load_student, read_checkpoint, teacher_from_checkpoint
    from pdckd.core.metrics import evaluate, subject_bootstrap_r2
    from pdckd.core.train import predict
    from pdckd.data.population import load_population
    from pdckd.data.source import load_cycles
    from pdckd.data.synthetic import SIZES

    t0 = time.perf_counter()
    data, desc = load_cycles("synthetic", size=a.size)
    pop = load_population("external", a.size)
    gen_s = time.perf_counter() - t0
    tpath = a.models / "teacher_large.pt"
    tck = read_checkpoint(tpath, expect_format="pdckd-teacher")
    teacher = teacher_from_checkpoint(tck, tpath).eval()
    student, sck = load_student(a.models / "student.pt")
    fp = desc["fingerprint"]
    if tck.get("data") != fp or (sck.get("metrics") or {}).get("data_fingerprint") != fp:
        raise SystemExit(f"the models in {a.models} were not trained on this checkout's {a.size} data ({fp})")
    out = {"command": f"python docs/results/2026-12-20_external_population.py --size {a.size} --models {a.models}",
           "machine": machine_record(1), "data_key": SIZES[a.size].key(), "data_fingerprint": fp,
           "population": {"key": pop.key, "fingerprint": pop.fingerprint, "subjects": len(pop.subjects),
                          "first_subject": pop.subjects[0], "cycles": len(pop.cycles)},
           "data_and_population_seconds": gen_s, "sets": {}}
    for name, c in (("test", data.select("test")), ("external", pop.cycles)):
        preds = {"teacher": predict(teacher, torch.from_numpy(c.x)).numpy(),
                 "student": predict(student, torch.from_numpy(c.x)).numpy()}
        m = {k: evaluate(v, c.y, x=c.x, duration=c.duration) for k, v in preds.items()}
        ci = subject_bootstrap_r2(c.y, preds, c.subject, pairs=(("teacher", "student"),))
        out["sets"][name] = {"subjects": int(np.unique(c.subject).size), "cycles": len(c),
                             "metrics": {k: {q: v[q] for q in ("r2", "rmse", "pce", "pce_target", "pce_swing",
                                                               "pce_swing_target")} for k, v in m.items()},
                             "r2_ci95": ci}
    out["load_average_end"] = load_average()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
