"""Wall time of one small study with the local and the Ray executor (issue 23).

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python docs/results/2026-12-20_ray_executor.py --reps 3 \
        --json docs/results/2026-12-20_ray_executor.json

The study: ``pdckd-bench pareto`` on the quick preset with its own epochs (teacher 3, student 4),
hidden 16 and 32, variants M0 and M3, one seed: 4 student runs and 1 teacher, then the fp32 export
and 200 interleaved latency runs per size (the same in every configuration). Each repetition runs
every configuration once, in rotated order, in a fresh output directory (nothing reused; the data
cache ~/.cache/pdckd is warm). Configurations:

* ``local``: ``--executor local`` (runs one after another in the CLI's process; 1 torch thread:
  the command is run with OMP_NUM_THREADS=1, which torch's default thread count follows);
* ``ray-t1``: ``--executor ray --threads 1`` (a local Ray with 2 CPUs: two 1-CPU runs at a time);
* ``ray-t2``: ``--executor ray --threads 2`` (one 2-CPU run at a time, as local).

Also recorded: the 1-minute load average before and after each command (the machine is shared),
and for Ray the wall time of every job as its task measured it (job.json).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STUDY = ["--hidden", "16", "32", "--variants", "M0", "M3", "--seeds", "1", "--preset", "quick", "--runs", "200",
         "--threads", "1"]
CONFIGS = {"local": ["--executor", "local"], "ray-t1": ["--executor", "ray", "--threads", "1"],
           "ray-t2": ["--executor", "ray", "--threads", "2"]}


def load1() -> float:
    return os.getloadavg()[0]


def one(name: str, out: Path) -> dict:
    exe = Path(sys.executable).with_name("pdckd-bench")
    cmd = [str(exe), "pareto", *STUDY, *CONFIGS[name], "--out", str(out), "--json", str(out / "fronts.json")]
    l0 = load1()
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rec = {"config": name, "cmd": " ".join(cmd[1:]), "rc": p.returncode, "wall_s": wall, "load1_before": l0,
           "load1_after": load1()}
    if p.returncode != 0:
        rec["stderr_tail"] = p.stderr[-2000:]
    jobs = {}
    for j in sorted(out.rglob("job.json")):
        d = json.loads(j.read_text())
        jobs[str(j.parent.relative_to(out))] = round(d["wall_seconds"], 2)
    rec["job_wall_s"] = jobs
    return rec


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    a = ap.parse_args()
    names = list(a.configs)
    rows = []
    with tempfile.TemporaryDirectory(prefix="pdckd-ray-bench-") as tmp:
        for r in range(a.reps):
            order = names[r % len(names):] + names[:r % len(names)]  # rotated: drift in the load hits all alike
            for name in order:
                rec = one(name, Path(tmp) / f"{name}-{r}")
                rec["rep"] = r
                rows.append(rec)
                print(f"rep {r} {name}: {rec['wall_s']:.1f} s (rc {rec['rc']}, load {rec['load1_before']:.1f} -> "
                      f"{rec['load1_after']:.1f})", flush=True)
                a.json.write_text(json.dumps({"partial": True, "rows": rows}, indent=1) + "\n")  # survives a stop
    summary = {}
    for name in names:
        w = sorted(x["wall_s"] for x in rows if x["config"] == name and x["rc"] == 0)
        if w:
            summary[name] = {"n": len(w), "min_s": w[0], "median_s": w[len(w) // 2], "max_s": w[-1]}
    doc = {"created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "study": STUDY, "configs": CONFIGS,
           "cpus": os.cpu_count(), "rows": rows, "summary": summary}
    a.json.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
