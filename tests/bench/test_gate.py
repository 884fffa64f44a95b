"""pdckd.bench.gate / noise / targets on synthetic bench documents: pass, fail, and bad baselines."""

import json
from pathlib import Path

import pytest

from pdckd.bench import gate, noise, targets

BASE_US = {  # plausible per-call minima, µs
    "student.ort_fp32": 300.0, "student.ort_int8": 700.0, "student.ort_step": 17.0, "student.runtime": 320.0,
    "student.openvino_f32": 400.0, "student.torch_eager": 1500.0, "teacher.torch_eager": 9000.0,
    "reference.ort_gru": 290.0, "reference.ort_gru_step": 16.0, "reference.numpy_gru": 2100.0,
    # the gate's denominators: the baseline's copies of the artifacts (same kind of work, not equal figures)
    "pinned.ort_fp32": 290.0, "pinned.ort_int8": 690.0, "pinned.ort_step": 16.5,
}
PINNED = {"dir": "baseline_models", "files": {v: {"file": f"{v}.onnx", "sha256": "0" * 64} for v in gate.PINNED_BACKENDS}}


def make_doc(scale: dict | None = None, factor: float = 1.0, skip: tuple = (), hidden: int = 128) -> dict:
    """A minimal document: every stat = base * factor * scale[backend] (factor = machine speed)."""
    lat = {}
    for name, us in BASE_US.items():
        model, engine = name.split(".")
        if name in skip:
            lat[name] = {"model": model, "engine": engine, "unit": "cycle", "status": "skipped", "reason": "not installed"}
            continue
        v = us * factor * (scale or {}).get(name, 1.0)
        stats = {"n": 150, "min_us": v, "p10_us": v * 1.05, "p50_us": v * 1.1, "p90_us": v * 1.3, "p99_us": v * 2,
                 "max_us": v * 3, "mean_us": v * 1.2, "std_us": v * 0.1}
        lat[name] = {"model": model, "engine": engine, "unit": "sample" if "step" in name else "cycle",
                     "status": "ok", "reason": None, "batch1": stats,
                     "cold_start": {"repeats": 2, "session_ms": 3.0, "first_call_ms": 1.0, "total_ms": 4.0,
                                    "total_ms_first": 5.0, "total_ms_max": 5.0}}
    return {"latency": lat, "model": {"hidden": hidden, "layers": 1, "dir": "x"}, "mode": "quick",
            "settings": {"threads": 2}, "machine": {"cpu_model": "test", "logical_cores": 2, "load_average_start": None,
                                                   "load_average_end": None, "libraries": {}}}


def baseline_of(doc: dict, threshold: float = 1.25) -> dict:
    return gate.make_baseline(gate.measured_ratios(doc), threshold, model=doc["model"],
                              source=gate.source_record(doc, runs=1), basis="test", pinned=PINNED)


def test_identical_run_passes_and_names_every_metric():
    doc = make_doc()
    checks = gate.check(doc, baseline_of(doc))
    assert [c.metric for c in checks] == [gate.metric_name(n, d) for n, d in gate.GATE_METRICS]
    assert all(c.passed for c in checks)
    # ratios are exact quotients of the synthetic figures
    fp32 = checks[0]
    assert fp32.metric == "student.ort_fp32.p50/pinned.ort_fp32.p50"
    assert fp32.measured_ratio == pytest.approx(300.0 / 290.0, rel=1e-12, abs=0)  # same arithmetic both sides


def test_a_uniformly_slower_machine_passes():
    """A CI machine 2.7x slower moves every absolute time, not the in-run ratios."""
    checks = gate.check(make_doc(factor=2.7), baseline_of(make_doc()))
    assert all(c.passed for c in checks)


def test_a_host_phase_that_slows_small_op_graphs_passes():
    """The CI failure of 2026-12-21 as a figure: a busy host slowed the int8 model (a Scan of ~12 small
    nodes per step, dispatch-bound) 1.9x and the fused-GRU yardstick not at all. Against that yardstick
    the int8 ratio moved 1.9x (the old gate failed at 1.77); against the int8 model's own pinned copy,
    which the same phase slows alike, it does not move."""
    slow = {"student.ort_int8": 1.9, "pinned.ort_int8": 1.9, "reference.ort_gru_scan": 1.9}
    assert all(c.passed for c in gate.check(make_doc(scale=slow), baseline_of(make_doc())))
    old = gate.ratio(make_doc(scale=slow), "student.ort_int8.min/reference.ort_gru.min")[0]
    assert old == pytest.approx(1.9 * 700 / 290, rel=1e-12, abs=0)  # what the yardstick metric measured


def test_the_pairs_alternating_measurement_is_what_the_gate_reads():
    """A run's doc["pairs"] (each gated pair timed alone, call by call) decides the ratio; the
    interleaved figures are the fallback for a run without it."""
    doc = make_doc(scale={"student.ort_int8": 1.5})  # the interleaved figures say 1.5x
    m = "student.ort_int8.p50/pinned.ort_int8.p50"
    assert gate.ratio(doc, m)[0] == pytest.approx(1.5 * 700 / 690, rel=1e-12, abs=0)
    st = lambda v: {"n": 50, "min_us": v, "p10_us": v, "p50_us": v, "p90_us": v}  # noqa: E731
    doc["pairs"] = {"student.ort_int8/pinned.ort_int8": {"runs": 50, "num": st(707.0), "den": st(700.0)}}
    assert gate.ratio(doc, m)[0] == pytest.approx(707.0 / 700.0, rel=1e-12, abs=0)
    assert [c.passed for c in gate.check(doc, baseline_of(make_doc()))] == [True] * 4
    assert gate.GATE_PAIRS == tuple((n.rsplit(".", 1)[0], d.rsplit(".", 1)[0]) for n, d in gate.GATE_METRICS)


def test_regression_fails_with_metric_baseline_measured_and_threshold():
    base = baseline_of(make_doc(), threshold=1.25)
    checks = gate.check(make_doc(scale={"student.ort_fp32": 1.30}), base)
    bad = [c for c in checks if not c.passed]
    assert [c.metric for c in bad] == ["student.ort_fp32.p50/pinned.ort_fp32.p50"]
    msg = bad[0].message
    for part in ("REGRESSION", "student.ort_fp32.p50/pinned.ort_fp32.p50", f"{300 / 290:.3f}",
                 f"{300 * 1.3 / 290:.3f}", "1.25"):
        assert part in msg
    # the runtime's overhead ratio is runtime/ort_fp32: a slower fp32 model makes it *smaller*, still passing
    rt = next(c for c in checks if c.metric.startswith("student.runtime"))
    assert rt.passed and rt.measured_ratio < rt.baseline_ratio


def test_threshold_edge_is_inclusive():
    base = baseline_of(make_doc(), threshold=1.25)
    at = gate.check(make_doc(scale={"student.ort_step": 1.25 * (1 - 1e-9)}), base)
    over = gate.check(make_doc(scale={"student.ort_step": 1.25 * (1 + 1e-6)}), base)
    assert all(c.passed for c in at)
    assert [c.passed for c in over] == [True, True, False, True]


def test_improvement_passes_and_says_rebaseline():
    checks = gate.check(make_doc(scale={"student.ort_int8": 0.5}), baseline_of(make_doc()))
    c = next(c for c in checks if "ort_int8" in c.metric)
    assert c.passed and "re-baseline" in c.message


def test_missing_backend_fails_not_passes():
    checks = gate.check(make_doc(skip=("student.ort_int8",)), baseline_of(make_doc()))
    c = next(c for c in checks if "ort_int8" in c.metric)
    assert not c.passed and c.measured_ratio is None
    assert "cannot be measured" in c.message and "not installed" in c.message


def test_baseline_for_another_model_is_refused():
    with pytest.raises(gate.GateError, match="hidden=128.*hidden=64"):
        gate.check(make_doc(hidden=64), baseline_of(make_doc()))


def test_baseline_for_another_thread_count_is_refused():
    doc = make_doc()
    doc["settings"] = {"threads": 2}
    base = baseline_of(make_doc())  # made with threads 2 (make_doc's settings)
    one = make_doc()
    one["settings"] = {"threads": 1}
    with pytest.raises(gate.GateError, match=r"measured with 2 thread\(s\), this run used 1.*--threads 2"):
        gate.check(one, base)
    assert all(c.passed for c in gate.check(doc, base))


def test_gate_record_passed_is_and_of_metrics():
    b = baseline_of(make_doc())
    rec = gate.gate_record(gate.check(make_doc(scale={"student.ort_fp32": 2}), b), "b.json", b)
    assert rec["passed"] is False and sum(not m["passed"] for m in rec["metrics"]) == 1


def test_baseline_roundtrip(tmp_path):
    b = baseline_of(make_doc())
    p = gate.write_baseline(tmp_path / "sub" / "b.json", b)
    assert gate.load_baseline(p) == json.loads(json.dumps(b))
    assert not list((tmp_path / "sub").glob(".*tmp"))  # atomic write leaves no temp file


@pytest.mark.parametrize("mutate,match", [
    (lambda b: b.update(schema="other"), "not a pdckd-bench-baseline"),
    (lambda b: b.update(schema_version=99), "schema_version 99"),
    (lambda b: b.update(threshold=1.0), "threshold must be a number > 1"),
    (lambda b: b.update(metrics={}), "no metrics"),
    (lambda b: b["metrics"].update({"student.ort_fp32.min": {"ratio": 1.0}}), "not a ratio"),
    (lambda b: b["metrics"].update({"student.ort_fp32.p42/pinned.ort_fp32.min": {"ratio": 1.0}}), "p42"),
    (lambda b: b["metrics"].update({"student.ort_fp32.p50/pinned.ort_fp32.p50": {"ratio": -1}}), "positive 'ratio'"),
    (lambda b: b.pop("pinned"), "'pinned' must name"),
    (lambda b: b["pinned"]["files"].pop("int8"), "'pinned' must name"),
    (lambda b: b["pinned"]["files"]["step"].pop("sha256"), "'pinned' must name"),
])
def test_bad_baselines_are_refused_with_a_reason(tmp_path, mutate, match):
    b = baseline_of(make_doc())
    mutate(b)
    p = tmp_path / "b.json"
    p.write_text(json.dumps(b))
    with pytest.raises(gate.GateError, match=match):
        gate.load_baseline(p)


def test_missing_and_corrupt_baseline_files(tmp_path):
    with pytest.raises(gate.GateError, match="not found"):
        gate.load_baseline(tmp_path / "nope.json")
    (tmp_path / "c.json").write_text('{"schema": "pdckd-bench-baseline", ')
    with pytest.raises(gate.GateError, match="not valid JSON"):
        gate.load_baseline(tmp_path / "c.json")


def test_make_baseline_refuses_unmeasured_metrics_and_bad_threshold():
    r = gate.measured_ratios(make_doc(skip=("student.runtime",)))
    with pytest.raises(gate.GateError, match="unmeasured"):
        gate.make_baseline(r, 1.25, model={}, source={}, basis="", pinned=PINNED)
    with pytest.raises(gate.GateError, match="threshold"):
        gate.make_baseline(gate.measured_ratios(make_doc()), 0.9, model={}, source={}, basis="", pinned=PINNED)


def test_committed_baseline_is_valid_and_gates_every_metric():
    b = gate.load_baseline(gate.default_baseline_path())
    assert set(b["metrics"]) == {gate.metric_name(n, d) for n, d in gate.GATE_METRICS}
    # the baseline is the shipped model's (a re-ship re-baselines): its hidden size, not a fixed number
    from pdckd.paths import SHIPPED_MODELS

    shipped = json.loads((SHIPPED_MODELS / "manifest.json").read_text())
    assert b["model"]["hidden"] == shipped["hidden"] and b["threshold"] > 1.0 and b["threshold_basis"]
    assert b["noise"]["repeats"] >= 5  # the threshold was derived from measured run-to-run noise
    assert b["source"]["settings"]["threads"] == gate.GATE_THREADS and b["source"]["mode"] == "quick"
    for k, m in b["metrics"].items():  # each metric's threshold covers its own measured worst deviation
        assert m["threshold"] >= b["noise"]["metrics"][k]["worst_dev"]
    # the pinned copies are committed beside it, byte for byte the ones it was measured against
    pins = gate.pinned_artifacts(b, gate.default_baseline_path())
    assert set(pins) == set(gate.PINNED_BACKENDS) and all(len(p["data"]) == b["pinned"]["files"][v]["bytes"]
                                                          for v, p in pins.items())


# ---------------------------------------------------------------- pinned artifacts


@pytest.fixture
def pinned_baseline(tmp_path, make_tiny_model):
    """A baseline in tmp_path/base/ pinning the tiny model's three files."""
    model = make_tiny_model(tmp_path, hidden=8).artifacts
    b = baseline_of(make_doc())
    b["pinned"] = gate.pin_artifacts(gate.model_artifacts(model), tmp_path / "base" / "b.json")
    return model, gate.write_baseline(tmp_path / "base" / "b.json", b)


def test_pins_are_copied_and_verified_on_their_bytes(pinned_baseline):
    model, path = pinned_baseline
    b = gate.load_baseline(path)
    pins = gate.pinned_artifacts(b, path)
    man = json.loads((model / "manifest.json").read_text())
    for v, p in pins.items():  # the copies are the model's files, byte for byte, and named so
        assert p["data"] == (model / man["models"][v]["file"]).read_bytes() and p["sha256"] == man["models"][v]["sha256"]
    assert pins["step"]["state"] == man["models"]["step"]["state"]  # the step runner's state spec travels along
    assert not list(path.parent.joinpath(gate.PINNED_DIR).glob(".*.tmp"))


def test_a_changed_or_missing_pin_is_refused(pinned_baseline):
    _, path = pinned_baseline
    b = gate.load_baseline(path)
    f = path.parent / gate.PINNED_DIR / b["pinned"]["files"]["int8"]["file"]
    f.write_bytes(f.read_bytes() + b"\0")
    with pytest.raises(gate.GateError, match=r"student_int8\.onnx: sha256 .* not the pinned int8"):
        gate.pinned_artifacts(b, path)
    f.unlink()
    with pytest.raises(gate.GateError, match="pinned int8 model of the baseline not found"):
        gate.pinned_artifacts(b, path)


def test_pinning_refuses_bytes_changed_since_they_were_timed(tmp_path, make_tiny_model):
    model = make_tiny_model(tmp_path, hidden=8).artifacts
    pins = gate.model_artifacts(model)
    pins["fp32"]["sha256"] = "f" * 64  # what a file rewritten after its timing looks like
    with pytest.raises(gate.GateError, match="bytes changed since they were timed"):
        gate.pin_artifacts(pins, tmp_path / "b.json")


def test_a_result_timed_against_other_pins_is_refused():
    doc = make_doc()
    doc["latency"]["pinned.ort_step"]["info"] = {"sha256": "1" * 64}
    with pytest.raises(gate.GateError, match="another pinned step model"):
        gate.check(doc, baseline_of(make_doc()))


# ---------------------------------------------------------------- noise


def test_noise_summary_and_threshold():
    docs = [make_doc(scale={"student.ort_fp32": s}) for s in (1.0, 1.1, 0.95, 1.02, 1.0)]
    summ = noise.summarize(docs)
    m = summ["student.ort_fp32.p50/pinned.ort_fp32.p50"]
    assert m["gated"] and m["median"] == pytest.approx(300 * 1.0 / 290, rel=1e-12, abs=0)
    assert m["worst_dev"] == pytest.approx(1.1, rel=1e-12, abs=0)  # 1.1 / median 1.0
    assert m["spread"] == pytest.approx(1.1 / 0.95, rel=1e-12, abs=0)
    assert not summ["student.ort_fp32.min/pinned.ort_fp32.min"]["gated"]
    th, basis = noise.thresholds_from(summ)
    assert set(th) == {gate.metric_name(n, d) for n, d in gate.GATE_METRICS}
    assert th["student.ort_fp32.p50/pinned.ort_fp32.p50"] == noise.THRESHOLD_FLOOR  # 1 + 2 x 0.1 = 1.2 < floor
    assert "student.ort_fp32 1.100" in basis
    th2, _ = noise.thresholds_from(noise.summarize([make_doc(scale={"student.ort_int8": s}) for s in (1, 1.3, 1)]))
    assert th2["student.ort_int8.p50/pinned.ort_int8.p50"] == pytest.approx(1.6, abs=0.005)  # 1 + 2 x 0.3
    assert th2["student.ort_step.p50/pinned.ort_step.p50"] == noise.THRESHOLD_FLOOR  # noiseless metric
    # a baseline carries the per-metric thresholds and the gate applies them
    b = gate.make_baseline(gate.measured_ratios(make_doc()), 1.6, model={"hidden": 128}, source={}, basis="t",
                           thresholds=th2, pinned=PINNED)
    c = gate.check(make_doc(scale={"student.ort_int8": 1.5, "student.ort_step": 1.3}), b)
    assert [x.passed for x in c] == [True, True, False, True]


def test_noise_needs_a_measured_metric():
    docs = [make_doc(skip=tuple(BASE_US)), make_doc(skip=tuple(BASE_US))]
    with pytest.raises(gate.GateError, match="no gated metric"):
        noise.thresholds_from(noise.summarize(docs))


# ---------------------------------------------------------------- targets


def _costs(t_params: int, s_params: int, t_flops: int, s_flops: int) -> dict:
    one = lambda p, f: {"status": "ok", "params": p, "flops": {"flop_counter": f}}  # noqa: E731
    return {"status": "ok", "teacher": one(t_params, t_flops), "student": one(s_params, s_flops)}


def test_reduction_targets_need_ten_times_fewer_params_and_five_times_fewer_flops():
    doc = make_doc(scale={"teacher.torch_eager": 0.6})  # eager teacher 5400 µs vs student 1500: 3.6x
    doc["latency"]["teacher.ort_fp32"] = {**doc["latency"]["student.ort_fp32"],
                                          "batch1": {**doc["latency"]["student.ort_fp32"]["batch1"], "p50_us": 990.0}}
    doc["costs"] = _costs(2_033_283, 92_931, 590_600_000, 18_560_000)
    t = {x["name"]: x for x in targets.evaluate(doc)}
    assert t["teacher / student params"]["measured"] == pytest.approx(2_033_283 / 92_931, rel=1e-12, abs=0)
    assert t["teacher / student params"]["met"] and t["teacher / student FLOPs"]["met"]
    assert t["student vs teacher, both PyTorch eager"]["measured"] == pytest.approx(3.6, rel=1e-12, abs=0)
    assert t["student vs teacher, both onnxruntime fp32"]["measured"] == pytest.approx(3.0, rel=1e-12, abs=0)
    doc["latency"]["teacher.torch_eager"]["batch1"]["p50_us"] = 2.9 * 1650.0  # below 3x: not met
    assert {x["name"]: x for x in targets.evaluate(doc)}["student vs teacher, both PyTorch eager"]["met"] is False
    # the shipped default teacher of before: 79,747 params vs 92,931 fails both size targets
    doc["costs"] = _costs(79_747, 92_931, 44_810_000, 18_560_000)
    t = {x["name"]: x for x in targets.evaluate(doc)}
    assert t["teacher / student params"]["met"] is False and t["teacher / student FLOPs"]["met"] is False
    doc["costs"] = {"status": "partial", "teacher": {"status": "skipped", "reason": "no teacher checkpoint"},
                    "student": {"status": "ok"}}
    assert {x["name"]: x for x in targets.evaluate(doc)}["teacher / student params"]["met"] is None


def test_targets_are_computed_from_the_run():
    t = {x["name"]: x for x in targets.evaluate(make_doc())}
    assert t["student ort fp32 p50"]["met"] is True  # 330 µs <= 500
    assert t["student ort fp32 p50"]["measured"] == pytest.approx(330.0, rel=1e-12, abs=0)
    assert t["ort fp32 faster than OpenVINO f32"]["met"] is True
    assert t["ort fp32 vs PyTorch eager"]["measured"] == pytest.approx(5.0, rel=1e-12, abs=0)
    # same engine on both sides (issue 11: >= 3x): eager 9000 / 1500 = 6x; no teacher.ort_fp32 in this doc
    assert t["student vs teacher, both PyTorch eager"]["measured"] == pytest.approx(6.0, rel=1e-12, abs=0)
    assert t["student vs teacher, both PyTorch eager"]["met"] is True
    assert t["student vs teacher, both onnxruntime fp32"]["met"] is None
    assert t["step model p50"]["met"] is True  # 17 * 1.1 = 18.7 µs <= 30
    slow = {x["name"]: x for x in targets.evaluate(make_doc(scale={"student.ort_step": 2.0, "student.openvino_f32": 0.5},
                                                            skip=("teacher.torch_eager",)))}
    assert slow["step model p50"]["met"] is False and "1.25x the target" in slow["step model p50"]["note"]
    assert slow["ort fp32 faster than OpenVINO f32"]["met"] is False
    eager = slow["student vs teacher, both PyTorch eager"]
    assert eager["met"] is None and "skipped" in eager["note"]
    assert t["cold start"]["met"] is True and "student.runtime" in t["cold start"]["note"]


def _acc_record(t_r2, s_r2, t_rmse, s_rmse) -> dict:
    return {"status": "ok", "joints": ["hip", "knee", "ankle"], "teacher": {"r2": t_r2, "rmse": t_rmse},
            "student": {"r2": s_r2, "rmse": s_rmse}}


def test_accuracy_target_needs_every_joint_better_on_r2_and_rmse():
    doc = make_doc()
    doc["accuracy"] = _acc_record([0.912, 0.957, 0.991], [0.889, 0.940, 0.984], [0.199, 0.113, 0.043], [0.223, 0.133, 0.056])
    t = {x["name"]: x for x in targets.evaluate(doc)}["teacher more accurate than student"]
    assert t["met"] is True and t["measured"] == pytest.approx(0.991 - 0.984, rel=1e-9)  # the smallest margin
    assert "ankle ΔR² +0.0070" in t["note"]
    doc["accuracy"]["teacher"]["rmse"][2] = 0.057  # ankle RMSE worse: not met even with every R² higher
    assert {x["name"]: x for x in targets.evaluate(doc)}["teacher more accurate than student"]["met"] is False
    doc["accuracy"] = {"status": "mismatch", "reason": "benched teacher has key a"}
    t = {x["name"]: x for x in targets.evaluate(doc)}["teacher more accurate than student"]
    assert t["met"] is None and "key a" in t["note"]
    del doc["accuracy"]
    assert {x["name"]: x for x in targets.evaluate(doc)}["teacher more accurate than student"]["met"] is None


def test_stored_accuracy_ties_the_record_to_the_benched_teacher():
    from pdckd.bench.costs import stored_accuracy
    from pdckd.core.config import make_config

    cfg = make_config("quick", seed=3)
    test = {"teacher": {"joints": ["hip", "knee", "ankle"], "r2": [0.9] * 3, "rmse": [0.1] * 3},
            "student": {"joints": ["hip", "knee", "ankle"], "r2": [0.8] * 3, "rmse": [0.2] * 3}}
    sck = {"metrics": {"config": cfg.to_dict(), "data_fingerprint": "syn-x", "test": test}}
    ok = stored_accuracy(sck, {"teacher_key": cfg.teacher_key(), "data": "syn-x"})
    assert ok["status"] == "ok" and ok["teacher"]["r2"] == [0.9] * 3 and ok["student"]["rmse"] == [0.2] * 3
    other_seed = make_config("quick", seed=4).teacher_key()  # the key of another seed's teacher
    bad = stored_accuracy(sck, {"teacher_key": other_seed, "data": "syn-x"})
    assert bad["status"] == "mismatch" and other_seed in bad["reason"]
    assert stored_accuracy(sck, {"teacher_key": cfg.teacher_key(), "data": "syn-y"})["status"] == "mismatch"
    old = {"metrics": {**sck["metrics"], "config": {"teacher_preset": "gone"}}}  # another version's config
    assert stored_accuracy(old, {"teacher_key": cfg.teacher_key(), "data": "syn-x"})["status"] == "mismatch"
    assert stored_accuracy(None, None)["status"] == "skipped"
    assert stored_accuracy({"metrics": {}}, None)["status"] == "skipped"


def test_stored_accuracy_carries_the_external_population_beside_the_test_split():
    from pdckd.bench.costs import stored_accuracy
    from pdckd.core.config import make_config

    cfg = make_config("quick", seed=3)
    test = {"teacher": {"joints": ["hip", "knee", "ankle"], "r2": [0.9] * 3, "rmse": [0.1] * 3},
            "student": {"joints": ["hip", "knee", "ankle"], "r2": [0.8] * 3, "rmse": [0.2] * 3}}
    ext = {"population": {"subjects": 24, "fingerprint": "syn-external-k"},
           "teacher": {"r2": [0.85] * 3, "rmse": [0.15] * 3}, "student": {"r2": [0.87, 0.8, 0.7], "rmse": [0.2] * 3},
           "r2_ci95": {"teacher": {"lo": [0.8] * 3, "hi": [0.9] * 3}, "student": {"lo": [0.82] * 3, "hi": [0.9] * 3}}}
    sck = {"metrics": {"config": cfg.to_dict(), "data_fingerprint": "syn-x", "test": test, "external": ext}}
    rec = stored_accuracy(sck, {"teacher_key": cfg.teacher_key(), "data": "syn-x"})
    assert rec["external"]["student"]["r2"] == [0.87, 0.8, 0.7]
    assert rec["external"]["teacher"]["r2_ci95"] == [[0.8] * 3, [0.9] * 3]
    assert rec["external"]["population"]["subjects"] == 24
    doc = make_doc()
    doc["accuracy"] = rec
    t = {x["name"]: x for x in targets.evaluate(doc)}["teacher more accurate than student"]
    assert "external population: hip ΔR² -0.0200" in t["note"] and t["met"] is True  # met: the test split's rule
    del sck["metrics"]["external"]
    assert "external" not in stored_accuracy(sck, {"teacher_key": cfg.teacher_key(), "data": "syn-x"})
