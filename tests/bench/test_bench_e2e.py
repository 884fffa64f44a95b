"""pdckd-bench end to end on a tiny model (hidden 16) exported with the real pdckd.export pipeline.

One quick bench run (module fixture, a few seconds) feeds every test here: the JSON validates
against schema v1, the table and PNG are written, the gate passes against a baseline of the run's
own ratios and fails (exit 1, metric named) against a tightened one. No speed is asserted.
"""

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from pdckd.bench import cli, gate, machine, schema

HIDDEN = 16


def _teacher_beside(ckpt: Path) -> Path:
    """A random quick-preset teacher checkpoint beside the student's, where pdckd-bench finds it."""
    import torch

    from pdckd.core.checkpoint import save_teacher
    from pdckd.core.teacher import TEACHER_PRESETS, Teacher

    torch.manual_seed(0)
    t = Teacher(TEACHER_PRESETS["quick"]).eval()
    return save_teacher(ckpt.parent / "teacher.pt", t, teacher_key="bench-test", data="bench-test")


@pytest.fixture(scope="module")
def run(tmp_path_factory, make_tiny_model):
    tmp = tmp_path_factory.mktemp("bench")
    # the tests' tiny trained student (tests/conftest.py), exported here with the pipeline's own
    # default-variant rule and a short latency measurement (the bench measures latency itself)
    tiny = make_tiny_model(tmp, hidden=HIDDEN, latency_runs=5, latency_warmup=1, default_variant="auto")
    ckpt, model = tiny.ckpt, tiny.artifacts
    teacher = _teacher_beside(ckpt)
    # the measured run is gated too (against ratios no real run can exceed), so the live path of
    # --check is exercised; pass/fail decisions are then tested on the saved result (--from-json)
    loose = {gate.metric_name(n, d): 1000.0 for n, d in gate.GATE_METRICS}
    lb = gate.make_baseline(loose, 1.25, model={"hidden": HIDDEN, "layers": 1}, source={}, basis="test")
    lb["pinned"] = gate.pin_artifacts(gate.model_artifacts(model), tmp / "loose.json")  # the tiny model's own files
    gate.write_baseline(tmp / "loose.json", lb)
    args = ["--model", str(model), "--quick", "--runs", "30", "--threads", "1", "--quiet", "--no-teacher-onnx",
            "--json", str(tmp / "b.json"), "--png", str(tmp / "b.png"), "--write-baseline", str(tmp / "base.json"),
            "--check", str(tmp / "loose.json")]
    rc = cli.main(args)
    return {"rc": rc, "tmp": tmp, "model": model, "ckpt": ckpt, "teacher": teacher,
            "doc": json.loads((tmp / "b.json").read_text()), "args": args}


def test_run_writes_valid_json_png_and_baseline(run, capsys):
    assert run["rc"] == 0
    doc = run["doc"]
    schema.validate(doc)
    assert doc["schema"] == "pdckd-bench" and doc["schema_version"] == 1 and doc["mode"] == "quick"
    assert doc["gate"]["passed"] and len(doc["gate"]["metrics"]) == len(gate.GATE_METRICS)
    png = run["tmp"] / "b.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    gate.load_baseline(run["tmp"] / "base.json")


def test_every_backend_is_measured_or_skipped_with_a_reason(run):
    lat = run["doc"]["latency"]
    must_run = ("student.ort_fp32", "student.ort_int8", "student.ort_step", "student.runtime", "student.torch_eager",
                "reference.ort_gru", "reference.ort_gru_scan", "reference.numpy_gru", "pinned.ort_fp32",
                "pinned.ort_int8", "pinned.ort_step")
    for b in must_run:
        assert lat[b]["status"] == "ok", (b, lat[b]["reason"])
        assert lat[b]["batch1"]["n"] == 30 and lat[b]["throughput"]["batch"] == 32
    # no --checkpoint/--teacher given: found through the manifest's source checkpoint and beside it
    assert lat["student.torch_eager"]["artifact"] == str(run["ckpt"])
    assert lat["teacher.torch_eager"]["status"] == "ok" and lat["teacher.torch_eager"]["artifact"] == str(run["teacher"])
    assert lat["teacher.ort_fp32"]["status"] == "skipped" and "not requested" in lat["teacher.ort_fp32"]["reason"]
    ov = lat["student.openvino_f32"]
    assert ov["status"] == "ok" or "openvino" in ov["reason"]


def test_the_gate_pairs_are_timed_alone_and_read_by_the_gate(run):
    doc = run["doc"]
    assert set(doc["pairs"]) == {f"{a}/{b}" for a, b in gate.GATE_PAIRS}
    for k, p in doc["pairs"].items():
        assert p["runs"] == 30 and p["num"]["n"] == p["den"]["n"] == 30, k  # --runs 30, each half
    for c in doc["gate"]["metrics"]:  # the gate's measured ratio is the pair's, not the interleaved one's
        (a, sa), (b, sb) = (t.rsplit(".", 1) for t in c["metric"].split("/"))
        p = doc["pairs"][f"{a}/{b}"]
        assert c["measured_ratio"] == pytest.approx(p["num"][f"{sa}_us"] / p["den"][f"{sb}_us"], rel=1e-12, abs=0)
    bad = copy.deepcopy(doc)
    next(iter(bad["pairs"].values()))["den"]["n"] = 29
    with pytest.raises(schema.SchemaError, match=r"\$\.pairs.*den\.n"):
        schema.validate(bad)


def test_in_run_parity_against_pytorch(run):
    lat = run["doc"]["latency"]
    # fp32 paths compute the same float32 function as PyTorch: rounding-level differences only
    # (export's own budget is 1e-4 N*m/kg); atol 1e-5 fails bf16 (~1e-3) and any real mismatch.
    for b in ("student.ort_fp32", "student.ort_step", "student.runtime", "student.openvino_f32"):
        if lat[b]["status"] == "ok":
            assert lat[b]["parity"]["against"] == "student.torch_eager"
            assert lat[b]["parity"]["max_abs"] < 1e-5, b
    # the yardsticks: ONNX's fused GRU and the same GRU written as a Scan of small ops compute the
    # function of the numpy loop (float32 rounding, H = 128: 1e-5 is ~100 ulp of the outputs)
    for b in ("reference.ort_gru", "reference.ort_gru_scan"):
        assert lat[b]["parity"]["against"] == "reference.numpy_gru" and lat[b]["parity"]["max_abs"] < 1e-5, b
    # the pinned copies are timed with the student's runners: the step copy rolled over a cycle
    # computes the fp32 copy's function (rounding only), the int8 copy its quantised one
    assert lat["pinned.ort_step"]["parity"]["against"] == "pinned.ort_fp32"
    assert lat["pinned.ort_step"]["parity"]["max_abs"] < 1e-5
    assert 0 < lat["pinned.ort_int8"]["parity"]["max_abs"] < 0.5
    # int8 weights: quantisation error, bounded but not rounding-level (export verified accuracy)
    assert 0 < lat["student.ort_int8"]["parity"]["max_abs"] < 0.5
    if lat["student.openvino_f32"]["status"] == "ok":
        assert "32" in lat["student.openvino_f32"]["info"]["inference_precision"]


def test_costs_artifacts_and_parity_record(run):
    doc = run["doc"]
    c = doc["costs"]
    assert c["student"]["status"] == "ok" and c["student"]["flops"]["agree"]
    assert c["student"]["params"] == c["student"]["params_analytic"]
    # deployed graph: GRU 3H(24+H)+6H, folded head 3H+3, normalisation 2x24 = numbers stored
    H = HIDDEN
    assert c["student"]["params_deployed"] == 3 * H * (24 + H) + 6 * H + 3 * H + 3 + 48
    assert c["teacher"]["status"] == "ok" and c["reduction_pct"]["params"] == pytest.approx(
        100 * (1 - c["student"]["params"] / c["teacher"]["params"]), rel=1e-12, abs=1e-12)
    man = json.loads((run["model"] / "manifest.json").read_text())
    for v in ("fp32", "int8", "step"):
        a = doc["artifacts"][f"student_{v}"]
        assert a["bytes"] == man["models"][v]["bytes"] and a["matches_manifest"]
    assert doc["parity_manifest"] == man["parity"]
    assert {t["name"] for t in doc["targets"]} >= {"student ort fp32 p50", "step model p50", "cold start"}


def test_machine_record(run):
    m = run["doc"]["machine"]
    assert m["threads"]["requested"] == 1 and m["threads"]["torch_intra_op"] == 1
    assert m["threads"]["onnxruntime_session"]["intra_op_threads"] == 1
    assert m["libraries"]["onnxruntime"] and m["libraries"]["numpy"] and m["cpu_model"]
    # the vector extensions (what an AVX2 vs an AVX-512 host computes differs): a list on Linux
    assert m["simd"] is None or (isinstance(m["simd"], list) and set(m["simd"]) <= set(machine.SIMD_FLAGS))


def _gate(run, tmp, baseline: dict, capsys):
    p = tmp / "gate_base.json"
    gate.write_baseline(p, baseline)
    capsys.readouterr()
    rc = cli.main(["--from-json", str(run["tmp"] / "b.json"), "--check", str(p)])
    return rc, capsys.readouterr()


def test_gate_cli_passes_and_fails(run, tmp_path, capsys):
    base = gate.load_baseline(run["tmp"] / "base.json")
    rc, out = _gate(run, tmp_path, base, capsys)  # a run against the baseline written from itself
    assert rc == 0 and out.out.count("ok student.") == len(gate.GATE_METRICS)
    loose = copy.deepcopy(base)
    for v in loose["metrics"].values():
        v["ratio"] *= 100  # nothing measured can be 100x above its own run
    rc, out = _gate(run, tmp_path, loose, capsys)
    assert rc == 0 and "latency gate passed" in out.out
    tight = copy.deepcopy(base)
    tight["metrics"]["student.ort_fp32.p50/pinned.ort_fp32.p50"]["ratio"] /= 100
    rc, out = _gate(run, tmp_path, tight, capsys)
    assert rc == 1
    assert "REGRESSION student.ort_fp32.p50/pinned.ort_fp32.p50" in out.err and "threshold" in out.err
    assert "latency gate FAILED" in out.err


def test_bad_inputs_exit_2_with_a_named_problem(run, tmp_path, capsys):
    assert cli.main(["--model", str(tmp_path), "--quick", "--quiet"]) == 2
    assert "no manifest.json" in capsys.readouterr().err
    (tmp_path / "b.json").write_text("{")
    assert cli.main(["--model", str(run["model"]), "--quick", "--quiet", "--check", str(tmp_path / "b.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert cli.main(["--from-json", str(tmp_path / "b.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    bad = copy.deepcopy(run["doc"])
    bad["schema_version"] = 9
    (tmp_path / "v9.json").write_text(json.dumps(bad))
    assert cli.main(["--from-json", str(tmp_path / "v9.json")]) == 2
    assert "schema_version" in capsys.readouterr().err
    other = tmp_path / "other.pt"
    other.write_bytes(b"not the checkpoint")
    assert cli.main(["--model", str(run["model"]), "--quick", "--quiet", "--checkpoint", str(other)]) == 2
    assert "sha256 differs" in capsys.readouterr().err


@pytest.mark.parametrize("path,value,match", [
    (("schema_version",), 2, r"\$\.schema_version"),
    (("latency", "student.ort_fp32", "batch1", "p50_us"), -1.0, r"p50_us"),
    (("latency", "student.ort_fp32", "batch1", "p90_us"), 0.0, r"min <= p10 <= p50"),
    (("latency", "student.ort_fp32", "status"), "broken", r"ok\|skipped\|failed"),
    (("latency", "student.ort_fp32", "reason"), "x", r"null for an ok backend"),
    (("machine", "threads", "requested"), 7, r"threads\.requested"),
    (("created_utc",), "yesterday", r"created_utc"),
])
def test_schema_rejects_mutations_naming_the_path(run, path, value, match):
    doc = copy.deepcopy(run["doc"])
    d = doc
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    with pytest.raises(schema.SchemaError, match=match):
        schema.validate(doc)


def test_schema_rejects_missing_keys(run):
    for k in ("latency", "machine", "gate"):
        doc = copy.deepcopy(run["doc"])
        del doc[k]
        with pytest.raises(schema.SchemaError, match=k):
            schema.validate(doc)
    doc = copy.deepcopy(run["doc"])
    doc["latency"]["student.ort_int8"] = {"model": "student", "engine": "onnxruntime", "unit": "cycle",
                                          "artifact": None, "status": "skipped", "reason": ""}
    with pytest.raises(schema.SchemaError, match="reason"):
        schema.validate(doc)


def test_main_job_summary_reads_the_real_bench_and_manifest_layouts(run):
    """pdckd-run's summary is built from a real bench document and a real export manifest."""
    from pdckd.cli.run import summary_table
    from pdckd.core.metrics import evaluate

    rng = np.random.default_rng(0)
    y, x = rng.normal(size=(8, 101, 3)), rng.normal(size=(8, 101, 24))
    metrics = {"test": {name: evaluate(y + s * rng.normal(size=y.shape), y, x=x, duration=np.ones(8))
                        for name, s in (("teacher", 0.1), ("student", 0.2))}}
    manifest = json.loads((run["model"] / "manifest.json").read_text())
    text = summary_table(metrics, run["doc"], manifest, {"train": 1.0})
    b = run["doc"]["latency"]["student.ort_fp32"]["batch1"]
    assert f"| student.ort_fp32 | {b['p50_us']:.0f} | {b['p99_us']:.0f} | {b['min_us']:.0f} |" in text
    assert "| verification | passed |" in text
    assert ("| int8 vs fp32 |" in text) == bool(manifest["parity"].get("int8"))
    for j, name in enumerate(("hip", "knee", "ankle")):
        assert f"| {name} | {metrics['test']['teacher']['r2'][j]:.3f} | {metrics['test']['student']['r2'][j]:.3f} |" in text


def test_main_job_summary_shows_the_external_population_with_intervals(run):
    """With metrics.json's ``external`` (synthetic data), the summary puts it beside the test split:
    R² with the subject-bootstrap intervals and the paired teacher − student difference."""
    from pdckd.cli.run import summary_table
    from pdckd.core.metrics import evaluate, subject_bootstrap_r2

    rng = np.random.default_rng(1)
    y, x = rng.normal(size=(12, 101, 3)), rng.normal(size=(12, 101, 24))
    preds = {"teacher": y + 0.1 * rng.normal(size=y.shape), "student": y + 0.3 * rng.normal(size=y.shape)}
    subj = np.repeat(np.arange(6), 2)
    metrics = {"test": {k: evaluate(p, y, x=x, duration=np.ones(12)) for k, p in preds.items()}}
    metrics["external"] = {"population": {"subjects": 6, "cycles": 12, "fingerprint": "syn-external-k"},
                           **metrics["test"],
                           "r2_ci95": subject_bootstrap_r2(y, preds, subj, pairs=(("teacher", "student"),))}
    manifest = json.loads((run["model"] / "manifest.json").read_text())
    text = summary_table(metrics, run["doc"], manifest, {"train": 1.0})
    assert "### Accuracy on the external population (6 subjects never trained or selected on, 12 cycles" in text
    ci, e = metrics["external"]["r2_ci95"], metrics["external"]
    d = ci["teacher-student"]
    row = (f"| knee | {e['teacher']['r2'][1]:.3f} [{ci['teacher']['lo'][1]:.3f}, {ci['teacher']['hi'][1]:.3f}] | "
           f"{e['student']['r2'][1]:.3f} [{ci['student']['lo'][1]:.3f}, {ci['student']['hi'][1]:.3f}] | "
           f"{e['teacher']['r2'][1] - e['student']['r2'][1]:+.4f} [{d['lo'][1]:+.4f}, {d['hi'][1]:+.4f}] |")
    assert row in text
    assert "student PCE beside the truth's own" in text


def test_simd_flags_read_from_cpuinfo(tmp_path, monkeypatch):
    """simd_flags keeps the SIMD_FLAGS a cpuinfo 'flags' line lists, in SIMD_FLAGS order, and says
    None (not []) when there is no cpuinfo to read."""
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse4_2 avx2 fma avx512f avx512bw foo\n")
    real_open = open
    monkeypatch.setattr("builtins.open", lambda path, *a, **k: real_open(info if path == "/proc/cpuinfo" else path, *a, **k))
    assert machine.simd_flags() == ["sse4_2", "avx2", "fma", "avx512f", "avx512bw"]
    info.unlink()
    assert machine.simd_flags() is None
