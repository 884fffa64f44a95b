"""pdckd-report end to end on the quick preset (1 epoch each, 2 seeds): every table and figure, the
JSON of raw numbers, a crashing run reported while the others finish, reruns served from the cache;
plus the scheduler's handling of dying workers and the statistics behind the verdicts."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from pdckd.report import jobs as rj
from pdckd.report import paper
from pdckd.report import protocol as rp
from pdckd.report import stats as rs
from pdckd.report.cli import main

ARGS = ["--preset", "quick", "--seeds", "2", "--student-epochs", "1", "--teacher-epochs", "1",
        "--workers", "2", "--bench", "off", "--no-progress"]
BROKEN = "M1/seed1"


def _strict_json(path: Path):
    def refuse(c):
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """One report whose M1/seed1 run crashes in its worker (an unreadable resume state in its dir)."""
    out = tmp_path_factory.mktemp("report")
    spec = next(sp for sp in rp.protocol("quick", [0, 1], student_epochs=1, teacher_epochs=1) if sp.name == BROKEN)
    bad = rp.run_dir(out, spec) / "student_state.pt"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"this is not a torch checkpoint")
    rc = main([*ARGS, "--out", str(out)])
    return out, rc, bad


def test_report_has_every_table_and_figure(first):
    out, rc, _ = first
    md = (out / "report.md").read_text()
    for header in ("## Table 1", "## Table 2", "## Table 3", "## Table 4", "## Table 6", "## Table A3",
                   "## Table A4", "### Fig. 7", "### Fig. 8", "### Fig. 10", "### Predicted vs true torque curves",
                   "## What our data supports", "## Runs"):
        assert header in md, header
    assert md.count("different data: compare patterns, not digits") >= 9  # top, every table, the figures
    for png in ("fig7_pce_epochs.png", "fig8_inertia.png", "fig10_seed_spread.png", "torque_curves.png",
                "tableA4_noise.png"):
        assert (out / "figures" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
        assert f"figures/{png}" in md
    assert "Not drawn" not in md and "**Not built**" not in md


def test_crashed_run_is_reported_and_the_others_finish(first):
    out, rc, _ = first
    assert rc == 1  # report written, some run failed
    R = _strict_json(out / "report.json")
    runs = R["runs"]
    assert len(runs) == 14
    assert runs[BROKEN]["status"] == "failed"
    assert "CheckpointError" in runs[BROKEN]["error"] and "cannot resume" in runs[BROKEN]["error"]
    assert all(r["status"] == "ok" for n, r in runs.items() if n != BROKEN)
    md = (out / "report.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith(f"| {BROKEN} |"))
    assert "**FAILED**" in row and "CheckpointError" in row
    # the failed run is left out of its group's statistics, not filled in
    assert R["tables"]["table3"]["groups"]["M1"]["n_seeds"] == 1
    assert R["tables"]["table3"]["groups"]["M0"]["n_seeds"] == 2


def test_json_holds_the_numbers(first):
    out, _, _ = first
    R = _strict_json(out / "report.json")
    for name, r in R["runs"].items():
        if r["status"] != "ok":
            continue
        for model in ("student", "teacher"):
            for k in ("r2", "rmse", "nrmse", "pcc", "pce", "peak_error_mean"):
                v = r["test"][model][k]
                assert len(v) == 3 and all(np.isfinite(v)), (name, model, k)
        assert r["extras"]["noise"]["sigmas"] == [0.0, 0.1, 0.2, 0.5, 1.0]
        assert len(r["history"]) == 1 and len(r["history"][0]["val"]["pce"]) == 3
        assert r["resources"]["peak_rss_mb"] > r["resources"]["start_rss_mb"] > 0
        assert r["timing"]["train_seconds"] > 0
    # a run's own metrics are what the tables aggregate: recompute one cell independently
    hip_r2 = [R["runs"][f"M0/seed{s}"]["test"]["student"]["r2"][0] for s in (0, 1)]
    cell = R["tables"]["table3"]["groups"]["M0"]["joints"]["hip"]["r2"]
    # exact same floats in, mean/sd of two numbers out: only float rounding differs
    np.testing.assert_allclose([cell["mean"], cell["sd"]], [np.mean(hip_r2), np.std(hip_r2, ddof=1)], rtol=1e-12, atol=1e-15)
    assert R["tables"]["table1"]["rows"][0]["r2"]["teacher"]["n"] == 2
    c = R["costs"]
    assert c["status"] == "ok" and c["cost"]["teacher"]["params"] > c["cost"]["student"]["params"] > 0
    assert c["cost"]["student"]["params"] == c["cost"]["student"]["params_analytic"]
    assert len(R["tables"]["tableA4"]["rows"]) == 5
    assert R["params"]["larger"] > 10 * R["params"]["M0"]  # 0.62 M vs the quick student
    assert {"Table 1", "Table 3", "Table 4", "Table 6", "Table A4", "Fig. 7", "Fig. 10"} <= {c["table"] for c in R["claims"]}
    assert all(isinstance(c["verdict"], str) and c["verdict"] for c in R["claims"])
    m = R["teachers"]["0"]
    assert m["status"] == "ok" and set(m["per_activity"]) <= set(paper.ACTIVITY_LABEL)


def test_rerun_reuses_cached_runs_and_retries_the_failed_one(first):
    out, _, bad = first
    before = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/metrics.json")}
    teachers = {p: p.stat().st_mtime_ns for p in (out / "teachers").glob("*/teacher.pt")}
    assert len(before) == 13 and len(teachers) == 2
    bad.unlink()  # the cause of the crash is gone: the next invocation retries that run only
    rc = main([*ARGS, "--out", str(out)])
    assert rc == 0
    R = _strict_json(out / "report.json")
    assert R["jobs_run_now"] == [BROKEN]
    assert all(r["status"] == "ok" for r in R["runs"].values())
    assert all(r["cached"] for n, r in R["runs"].items() if n != BROKEN) and not R["runs"][BROKEN]["cached"]
    assert {p: p.stat().st_mtime_ns for p in before} == before  # nothing retrained
    assert {p: p.stat().st_mtime_ns for p in teachers} == teachers
    assert R["tables"]["table3"]["groups"]["M1"]["n_seeds"] == 2


def test_kd_gain_vs_student_size_table(first):
    """--sizes adds M0/M3 runs at other student sizes (the cached runs are not retrained) and the
    table "KD gain vs student size"; one cell recomputed here from the runs' own numbers."""
    out = first[0]
    rc = main([*ARGS, "--sizes", "8", "32", "--out", str(out)])
    assert rc in (0, 1)  # 1 only if the broken run of the first report is still broken
    R = _strict_json(out / "report.json")
    assert R["sizes"] == [8, 32] and R["base_hidden"] == 32
    assert sorted(R["jobs_run_now"]) in (sorted(f"{v}-h8/seed{s}" for v in ("M0", "M3") for s in (0, 1)),
                                         sorted([*(f"{v}-h8/seed{s}" for v in ("M0", "M3") for s in (0, 1)), BROKEN]))
    assert R["runs"]["M3-h8/seed1"]["config"]["student"]["hidden"] == 8
    t = R["tables"]["kd_size"]
    for h, m0, m3 in ((8, "M0-h8", "M3-h8"), (32, "M0", "M3")):  # the preset's size is the M0/M3 groups
        d = [R["runs"][f"{m3}/seed{s}"]["test"]["student"]["peak_error_mean"][2]
             - R["runs"][f"{m0}/seed{s}"]["test"]["student"]["peak_error_mean"][2] for s in (0, 1)]
        cell = t[f"h{h}/ankle"]["peak_error_mean"]
        np.testing.assert_allclose(cell["delta"], np.mean(d), rtol=1e-12, atol=1e-15)  # float rounding only
        assert cell["n"] == 2 and cell["ci95"] is not None
    md = (out / "report.md").read_text()
    assert "## KD gain vs student size" in md and "ΔPeak Error" in md
    assert sum(c["table"] == "KD gain vs student size" for c in R["claims"]) == 2 * 3  # sizes × joints


def test_workers_that_die_or_raise_are_reported(tmp_path):
    """A worker killed by a signal, one that exits without an outcome, one that raises: all three
    recorded as failed with the reason; the pool goes on to the end."""
    jobs = [rj.Job("exit3", "x", tmp_path / "a", (), target=os._exit, target_args=(3,)),
            rj.Job("killed", "x", tmp_path / "b", (), target=signal.raise_signal, target_args=(signal.SIGKILL,)),
            rj.Job("raise", "run", tmp_path / "c", ("too", "few"))]  # child_main: TypeError in the job body
    res = rj.execute(jobs, workers=2, threads=1)
    assert {n: o.status for n, o in res.items()} == {"exit3": "failed", "killed": "failed", "raise": "failed"}
    assert "exited with code 3" in res["exit3"].error
    assert "killed by SIGKILL" in res["killed"].error
    assert res["raise"].error.startswith("TypeError") and "Traceback" in res["raise"].record["traceback"]


def test_paired_difference_matches_scipy_and_verdicts_follow_it():
    a = {0: 0.91, 1: 0.93, 2: 0.95, 3: 0.90}
    b = {0: 0.89, 1: 0.90, 2: 0.93, 3: 0.88, 9: 0.5}  # seed 9 has no partner: ignored
    p = rs.paired(a, b)
    ci = sps.ttest_rel([a[s] for s in range(4)], [b[s] for s in range(4)]).confidence_interval(0.95)
    # the same t interval two ways; float64 rounding only
    np.testing.assert_allclose([p["delta"] - p["ci95"], p["delta"] + p["ci95"]], [ci.low, ci.high], rtol=1e-10, atol=1e-12)
    assert p["n"] == 4 and rs.resolved(p)
    assert rs.verdict_better(p, +1) == "supported" and rs.verdict_better(p, -1) == "contradicted"
    noisy = rs.paired({0: 1.0, 1: 2.0, 2: 0.5}, {0: 1.5, 1: 1.0, 2: 0.7})
    assert rs.verdict_better(noisy, +1) == "not supported (within seed noise)"
    assert rs.verdict_better(rs.paired({0: 1.0}, {0: 0.5}), +1).startswith("not testable")
    assert rs.verdict_better(rs.paired({}, {}), +1).startswith("no data")
    tiny = rs.paired({0: 1.0, 1: 1.0 + 1e-9}, {0: 1.0 - 1e-7, 1: 1.0 - 1e-7 + 1e-9})  # resolved but 1e-7: no effect
    assert rs.resolved(tiny) and rs.verdict_better(tiny, +1).startswith("not supported (negligible")
    eq = rs.paired({0: 0.951, 1: 0.952, 2: 0.950}, {0: 0.950, 1: 0.951, 2: 0.949})  # Δ = 0.001 exactly each seed
    assert rs.verdict_marginal(eq, 0.005) == "supported" and rs.verdict_no_gain(eq, +1, 0.005) == "supported"
    assert rs.verdict_marginal(noisy, 0.005).startswith("not supported (CI wider")


@pytest.mark.slow
def test_latency_rows_from_the_bench(first):
    """Table 2 with pdckd.bench (export + a tiny interleaved run, ~15 s): only the cost job runs."""
    out = first[0]
    args = [a for a in ARGS if a not in ("--bench", "off")]
    main([*args, "--bench", "tiny", "--out", str(out)])
    R = _strict_json(out / "report.json")
    assert R["jobs_run_now"] == ["costs"] or BROKEN in R["jobs_run_now"]
    lat = R["costs"]["latency"]
    for name in ("student.ort_fp32", "student.torch_eager", "teacher.torch_eager"):
        assert lat[name]["status"] == "ok" and lat[name]["p50_us"] > 0, name
    md = (out / "report.md").read_text()
    assert "| student.ort_fp32 | cycle |" in md and "FPS" in md


def test_a_failed_teacher_blocks_its_seed_and_the_report_still_renders(tmp_path):
    """Nothing trains (the only teacher cannot resume): every table and figure says why it is empty."""
    cfg = rp.protocol("quick", [0], student_epochs=1, teacher_epochs=1)[0].cfg
    bad = rp.teacher_dir(tmp_path, cfg) / "teacher_state.pt"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"garbage")
    assert main([*ARGS, "--seeds", "1", "--out", str(tmp_path)]) == 1  # the later --seeds wins
    R = _strict_json(tmp_path / "report.json")
    assert R["teachers"]["0"]["status"] == "failed" and "CheckpointError" in R["teachers"]["0"]["error"]
    assert all(r["status"] == "failed" and "teacher of seed 0 failed" in r["error"] for r in R["runs"].values())
    assert R["costs"]["status"] == "failed"
    md = (tmp_path / "report.md").read_text()
    assert "## Table 3" in md and "Not measured" in md
    assert md.count("Not drawn: ValueError: no finished") == 6  # every figure, with the reason
    assert not list((tmp_path / "runs").glob("*/metrics.json"))
    assert {c["verdict"].split(" (")[0] for c in R["claims"]} <= {"no data", "not testable"}


def test_teacher_seed_shares_one_teacher_across_seeds(tmp_path):
    """--teacher-seed 0: one teacher job (not one per seed), every run of both seeds distils it, and the
    student seeds still differ (they vary the students only)."""
    specs = rp.protocol("quick", [0, 1], student_epochs=1, teacher_epochs=1, teacher_seed=0)
    tcfg = {s: next(sp.cfg for sp in specs if sp.seed == s) for s in (0, 1)}
    plan = lambda t: rj.teacher_jobs(tmp_path, t, "fp", tmp_path / "d.npz", "cpu", estimate_s=1.0, history=True)
    jobs, names = plan(tcfg)
    assert [j.name for j in jobs] == ["teacher/seed0"] and names == {0: "teacher/seed0", 1: "teacher/seed0"}
    jobs, names = plan({s: rp.protocol("quick", [s])[0].cfg for s in (0, 1)})
    assert len(jobs) == 2 and names == {0: "teacher/seed0", 1: "teacher/seed1"}  # without it: one per seed
    assert main([*ARGS, "--teacher-seed", "0", "--out", str(tmp_path)]) == 0
    (tdir,) = (tmp_path / "teachers").iterdir()
    assert json.loads((tdir / "info.json").read_text())["seed"] == 0
    R = _strict_json(tmp_path / "report.json")
    assert R["teacher_seed"] == 0 and all(r["status"] == "ok" for r in R["runs"].values())
    ino = (tdir / "teacher.pt").stat().st_ino
    for sp in specs:
        d = rp.run_dir(tmp_path, sp)
        assert (d / "teacher.pt").stat().st_ino == ino, sp.name  # the shared teacher, linked in
        assert json.loads((d / "metrics.json").read_text())["teacher"]["reused"], sp.name
    m = {sp.seed: json.loads((rp.run_dir(tmp_path, sp) / "metrics.json").read_text())["test"]["student"]["r2"]
         for sp in specs if sp.group == "M0"}
    assert m[0] != m[1]  # the seeds still vary the students
