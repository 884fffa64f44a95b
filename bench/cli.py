"""``pdckd-bench``: latency, params/FLOPs, bytes and parity of every runtime, in one run; CI gate.

    pdckd-bench [--model DIR] [--checkpoint student.pt] [--teacher teacher.pt] [--threads 2]
                [--json PATH] [--png PATH] [--check [BASELINE]] [--write-baseline PATH] [--quick]
                [--from-json RESULT]

The subcommands ``pdckd-bench noise`` (pdckd.bench.noise) and ``pdckd-bench pareto``
(pdckd.report.pareto) are dispatched by pdckd.cli.bench, the console script's entry point.

Exit status: 0 done (gate passed, if asked); 1 the gate found a regression; 2 bad input (missing or
corrupt model, checkpoint or baseline).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path

from pdckd.io import atomic_write_json, sha256_file
from pdckd.paths import SHIPPED_MODELS
from pdckd.runtime.manifest import MANIFEST_NAME

from .errors import BenchInputError

log = logging.getLogger(__name__)

#: the product setting: the runtime's measured session default (pdckd.runtime.session, 1 intra-op
#: thread on the 2-core class); the gate runs at gate.GATE_THREADS instead
DEFAULT_THREADS = 1


def add_bench_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, default=None,
                   help=f"exported model directory with manifest.json (default: {SHIPPED_MODELS} if present)")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="student.pt for PyTorch eager and params/FLOPs (default: the manifest's source "
                        "checkpoint, if it exists and its sha256 matches)")
    p.add_argument("--teacher", type=Path, default=None,
                   help="teacher.pt (default: teacher.pt beside the student checkpoint, if present)")
    p.add_argument("--threads", type=int, default=None,
                   help="intra-op threads for every engine (default 1, the runtime's measured default; with --check: the baseline's, 1 for the "
                        "committed one; pdckd-bench noise: 1)")
    p.add_argument("--quick", action="store_true", help="CI mode: 200 timed runs per backend instead of 1000")
    p.add_argument("--runs", type=int, default=None, help="timed batch-1 runs per backend (overrides the mode)")
    p.add_argument("--no-teacher-onnx", action="store_true", help="do not export and time the teacher in onnxruntime")
    p.add_argument("--pinned", type=Path, default=None, metavar="DIR",
                   help="time this model directory's fp32/int8/step files as the gate's pinned.* denominators "
                        "(default: with --check, the baseline's pinned copies; with --write-baseline, --model's own)")
    p.add_argument("--no-gateway", action="store_true",
                   help="skip the gateway sections (multi-wearer throughput at N=1,8,32,128; per-sample path)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pdckd-bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bench_args(p)
    p.add_argument("--json", type=Path, default=None, help="write the result document (schema pdckd-bench v1) here")
    p.add_argument("--png", type=Path, default=None, help="write the latency-distribution plot here")
    p.add_argument("--check", nargs="?", const="default", default=None, metavar="BASELINE",
                   help="gate against a baseline of in-run ratios (no value: the committed bench/baseline.json); "
                        "exit 1 on a regression")
    p.add_argument("--write-baseline", type=Path, default=None, metavar="PATH",
                   help="write this run's gate ratios as a baseline (prefer `pdckd-bench noise --write-baseline`)")
    p.add_argument("--threshold", type=float, default=None,
                   help="threshold for --write-baseline (default: gate.DEFAULT_THRESHOLD, from measured noise)")
    p.add_argument("--from-json", type=Path, default=None, metavar="RESULT",
                   help="do not measure: re-read a result written by --json (e.g. to gate it against another "
                        "baseline, or to write a baseline from it)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    return p


def load_result(path: Path) -> dict:
    from . import schema

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BenchInputError(f"--from-json {path}: file not found") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BenchInputError(f"--from-json {path}: not valid JSON: {e}") from e
    try:
        schema.validate(doc)
    except schema.SchemaError as e:
        raise BenchInputError(f"--from-json {path}: not a pdckd-bench v1 result: {e}") from e
    return doc



def resolve_inputs(model: Path | None, checkpoint: Path | None, teacher: Path | None):
    """(model_dir, checkpoint, teacher, notes): defaults filled in, explicit paths checked."""
    notes: list[str] = []
    if model is None:
        if (SHIPPED_MODELS / MANIFEST_NAME).is_file():
            model = SHIPPED_MODELS
        else:
            raise BenchInputError(f"no --model given and no shipped model at {SHIPPED_MODELS}/manifest.json")
    model = Path(model)
    if not (model / MANIFEST_NAME).is_file():
        raise BenchInputError(f"{model}: no manifest.json; expected a directory written by pdckd-export")
    try:
        manifest = json.loads((model / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BenchInputError(f"{model / MANIFEST_NAME}: not valid JSON: {e}") from e
    src = manifest.get("source_checkpoint") or {}
    want = src.get("sha256")
    if checkpoint is not None:
        if not checkpoint.is_file():
            raise BenchInputError(f"--checkpoint {checkpoint}: file not found")
        if want and sha256_file(checkpoint) != want:
            raise BenchInputError(f"--checkpoint {checkpoint}: sha256 differs from the manifest's source checkpoint "
                                  f"({want[:12]}…): these artifacts were not exported from it")
    else:
        cands = []
        if src.get("path"):
            p = Path(src["path"])
            cands += [p] if p.is_absolute() else [model / p, Path.cwd() / p]
        cands += [model / "student.pt", model.parent / "student.pt"]
        for c in cands:
            if c.is_file() and (not want or sha256_file(c) == want):
                checkpoint = c
                break
            if c.is_file():
                notes.append(f"{c}: not the manifest's source checkpoint (sha256 differs), not used")
    if teacher is not None and not teacher.is_file():
        raise BenchInputError(f"--teacher {teacher}: file not found")
    if teacher is None and checkpoint is not None and (checkpoint.parent / "teacher.pt").is_file():
        teacher = checkpoint.parent / "teacher.pt"
    return model, checkpoint, teacher, notes


def run_bench(args, *, progress=None, pinned: dict | None = None) -> tuple[dict, dict]:
    """The whole single-run bench: returns (document, batch-1 samples). No gate, no output files.
    ``pinned``: the gate's denominators (gate.pinned_artifacts / gate.model_artifacts), or None."""
    from pdckd.core.checkpoint import load_student, load_teacher

    from . import costs, gate, harness, targets

    model, ckpt, teacher, notes = resolve_inputs(args.model, args.checkpoint, args.teacher)
    for n in notes:
        log.warning("%s", n)
    settings = harness.BenchSettings.quick(args.threads) if args.quick else harness.BenchSettings(threads=args.threads)
    if args.runs is not None:
        from dataclasses import replace

        settings = replace(settings, runs=args.runs)
    with tempfile.TemporaryDirectory(prefix="pdckd-bench-") as wd:
        res = harness.run(model, ckpt, teacher, settings, workdir=Path(wd), progress=progress,
                          with_teacher_onnx=not args.no_teacher_onnx, pinned=pinned, pairs=gate.GATE_PAIRS)
        doc = res.doc
        fp32 = doc["latency"]["student.ort_fp32"]
        student, sck = load_student(ckpt) if ckpt else (None, None)
        tmod, tck = load_teacher(teacher) if teacher else (None, None)
        doc["costs"] = costs.model_costs(student, tmod, Path(fp32["artifact"]) if fp32.get("artifact") else None)
        doc["accuracy"] = costs.stored_accuracy(sck, tck)
        t_onnx = doc["latency"].get("teacher.ort_fp32", {}).get("artifact")
        doc["artifacts"] = costs.artifact_records(
            json.loads((model / MANIFEST_NAME).read_text()), model,
            {"student_checkpoint": ckpt, "teacher_checkpoint": teacher,
             "teacher_onnx": Path(t_onnx) if t_onnx else None})
    if t_onnx:  # the exported teacher lived in the temporary directory only
        doc["latency"]["teacher.ort_fp32"]["artifact"] = "(temporary export)"
        doc["artifacts"]["teacher_onnx"]["file"] = "(temporary export)"
    doc["model"]["notes"] = notes
    if not getattr(args, "no_gateway", False):
        from . import multi

        mcfg = multi.MultiSettings.quick() if args.quick else multi.MultiSettings()
        doc["per_sample"] = multi.per_sample(model, mcfg, progress)
        doc["multi_wearer"] = multi.multi_wearer(model, mcfg, progress)
    doc["targets"] = targets.evaluate(doc)
    doc["gate"] = None
    return doc, res.samples_ns


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.from_json is not None and args.png is not None:
        parser.error("--png needs the per-call samples of a live run; it cannot be used with --from-json")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from pdckd.errors import PdckdError

    from . import gate, plot, schema, table

    progress = None if args.quiet else (lambda msg: print(f"pdckd-bench: {msg}", file=sys.stderr, flush=True))
    try:
        baseline = None
        if args.check is not None:
            bpath = gate.default_baseline_path() if args.check == "default" else Path(args.check)
            baseline = gate.load_baseline(bpath)  # fail before minutes of timing, not after
            if args.threads is None:
                args.threads = (baseline.get("source") or {}).get("settings", {}).get("threads")
        if args.threads is None:
            args.threads = DEFAULT_THREADS
        if args.threads < 1:
            raise BenchInputError(f"--threads {args.threads}: must be >= 1")
        # a live check times the baseline's pinned copies; a re-read result (--from-json) carries the
        # hashes of the pins it timed, which gate.check compares with the baseline's
        pinned = gate.pinned_artifacts(baseline, bpath) if baseline is not None and args.from_json is None else None
        if args.pinned is not None:
            if baseline is not None:
                raise BenchInputError("--pinned with --check: the gate divides by the baseline's own pinned copies")
            pinned = gate.model_artifacts(args.pinned)
        if args.from_json is not None:
            doc, samples = load_result(args.from_json), {}
            doc["gate"] = None
        else:
            if pinned is None and args.write_baseline:  # a new baseline pins the artifacts it measures
                pinned = gate.model_artifacts(args.model if args.model is not None else SHIPPED_MODELS)
            doc, samples = run_bench(args, progress=progress, pinned=pinned)
        if baseline is not None:
            checks = gate.check(doc, baseline, str(bpath))
            doc["gate"] = gate.gate_record(checks, str(bpath), baseline)
        schema.validate(doc)  # never write a document that breaks its own schema
    except PdckdError as e:  # the root: bench, gate, schema, runtime, checkpoint errors alike
        print(f"pdckd-bench: error: {e}", file=sys.stderr)
        return 2
    print(table.render(doc))
    if args.json:
        atomic_write_json(args.json, doc)
        print(f"wrote {args.json}")
    if args.png:
        plot.latency_png(doc, samples, args.png)
        print(f"wrote {args.png}")
        if "multi_wearer" in doc:
            gp = plot.gateway_png(doc, args.png.with_name(f"{args.png.stem}_gateway.png"))
            print(f"wrote {gp}")
    if args.write_baseline:
        th = args.threshold if args.threshold is not None else gate.DEFAULT_THRESHOLD
        try:
            ratios = gate.measured_ratios(doc)
            pins = gate.timed_pins(doc)
            b = gate.make_baseline(ratios, th, model=doc["model"], source=gate.source_record(doc, runs=1),
                                   basis=f"single run; threshold {th} given" if args.threshold is not None
                                   else gate.DEFAULT_THRESHOLD_BASIS)
            gate.write_baseline(args.write_baseline, b, pins)  # pins copied only once all else is valid
        except gate.GateError as e:
            print(f"pdckd-bench: error: {e}", file=sys.stderr)
            return 2
        print(f"wrote baseline {args.write_baseline}")
    if doc["gate"] is not None:
        for c in doc["gate"]["metrics"]:
            print(c["message"], file=sys.stdout if c["passed"] else sys.stderr)
        if not doc["gate"]["passed"]:
            print(f"pdckd-bench: latency gate FAILED against {doc['gate']['baseline']}", file=sys.stderr)
            return 1
        print(f"pdckd-bench: latency gate passed against {doc['gate']['baseline']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
