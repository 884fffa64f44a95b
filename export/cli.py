"""``pdckd-export CHECKPOINT`` — a trained student to verified edge artifacts in one command.

Exit status: 0 written and verified; 1 verification failed (ParityError: every failed check is
listed); 2 bad input (checkpoint, data, output directory, options). On any non-zero exit ``--out``
is left as it was.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from pdckd.errors import PdckdError
from pdckd.runtime.manifest import MANIFEST_NAME

from .errors import ParityError
from .parity import Budget
from .pipeline import DEFAULT_CHOICES, ExportConfig, run_export

EXIT_OK, EXIT_PARITY, EXIT_BAD_INPUT = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdckd-export",
        description="Fold, export (ONNX), quantise (int8) and verify a pdckd student checkpoint; write manifest.json.",
        epilog="Output: built beside --out and moved into place only after every check passed, manifest.json last. "
               "An --out holding a previous export is refused unless --force; other files in --out (e.g. the "
               "checkpoint) are never touched. Exit: 0 ok, 1 verification failed, 2 bad input.")
    p.add_argument("checkpoint", type=Path, help="student checkpoint (.pt) written by pdckd-train")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: the checkpoint's directory, e.g. models/ for models/student.pt)")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset, 17..20 (default 17; 20 is the TorchScript exporter's maximum)")
    p.add_argument("--quantize", choices=("dynamic", "static", "none"), default="dynamic",
                   help="int8 variant: dynamic (default; Scan-form GRU, weights int8), static (QDQ, calibrated on "
                        "training cycles, unrolled GRU), none (fp32 only)")
    p.add_argument("--gru-form", choices=("scan", "unrolled"), default=None,
                   help="MatMul form of the GRU for the int8 model (default: the one the --quantize mode needs)")
    p.add_argument("--per-tensor", action="store_true",
                   help="one int8 scale per weight matrix instead of per output channel (smaller, less accurate)")
    head = p.add_mutually_exclusive_group()
    head.add_argument("--int8-head", action="store_true",
                      help="quantise the folded 3 x H head too (~1 KB smaller; the head's rounding reaches the output "
                           "directly: measured ~3x more int8 error)")
    head.add_argument("--fp32-head", action="store_true", help="keep the head in fp32 (the default; accepted for old scripts)")
    p.add_argument("--data", default=None,
                   help="labelled cycles to verify on: 'synthetic' or a path (default: the data named in the checkpoint)")
    p.add_argument("--size", default=None, help="synthetic data size (default: the checkpoint's, else 'default')")
    p.add_argument("--seed", type=int, default=None, help="data seed (default: the checkpoint's)")
    p.add_argument("--default", dest="default_variant", choices=DEFAULT_CHOICES, default="auto",
                   help="default_variant in the manifest (default auto: chosen on measured latency)")
    p.add_argument("--force", action="store_true", help="replace a previous export in --out")
    p.add_argument("--latency-runs", type=int, default=300, help="timed batch-1 runs per variant (default 300)")
    p.add_argument("--threads", type=int, default=1,
                   help="intra-op threads for the latency measurement (default 1, the runtime's measured default)")
    p.add_argument("--reference-cycles", type=int, default=4,
                   help="cycles checked with ONNX's (slow, independent) reference evaluator (default 4)")
    p.add_argument("--max-val-cycles", type=int, default=None, help="limit the validation cycles (default: all)")
    p.add_argument("--max-abs", type=float, default=Budget.fp32_max_abs, help="fp32 max |error| per joint, N*m/kg")
    p.add_argument("--int8-rmse-rel", type=float, default=Budget.int8_rmse_rel, help="int8 RMSE increase budget (relative)")
    p.add_argument("--int8-r2-drop", type=float, default=Budget.int8_r2_drop, help="int8 R^2 drop budget")
    p.add_argument("--min-compression", type=float, default=Budget.int8_min_compression, help="fp32/int8 bytes of the weight matrices, at least (default %(default)g; the file ratio is reported)")
    p.add_argument("--acc-full-scale-g", type=float, default=16.0,
                   help="accelerometer range recorded in the manifest, g (default 16): the runtime refuses input beyond it")
    p.add_argument("--gyro-full-scale-dps", type=float, default=2000.0,
                   help="gyroscope range recorded in the manifest, deg/s (default 2000)")
    p.add_argument("--no-plot", action="store_true", help="skip latency.png")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON instead of the table")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    return p


def _fmt3(v) -> str:
    return " ".join(f"{x:9.2e}" for x in v)


def render_table(manifest: dict, out: Path) -> str:
    par, var = manifest["parity"], manifest["variants"]
    lines = [f"pdckd-export: {manifest['source_checkpoint']['path']} -> {out}  ({manifest['export_seconds']:.1f} s)", "",
             f"{'file':20s} {'bytes':>9s}  sha256"]
    entries = list(manifest["models"].values()) + list(manifest.get("reports", {}).values())
    for e in entries:
        lines.append(f"{e['file']:20s} {e['bytes']:9d}  {e['sha256'][:16]}")
    lines.append(f"{MANIFEST_NAME:20s} {'':>9s}  (written last)")
    fp = par["fp32_vs_pytorch_unfolded"]
    lines += ["", f"fp32 parity vs PyTorch (unfolded): max |err| N*m/kg, budget {par['budget']['fp32_max_abs']:g}",
              f"{'path':26s} {'cycles':>6s} {'hip':>9s} {'knee':>9s} {'ankle':>9s}  ok"]
    for name, r in fp.items():
        lines.append(f"{name:26s} {r['cycles']:6d} {_fmt3(r['max_abs'])}  {'yes' if r['passed'] else 'NO'}")
    lines += ["", f"variants on {par['n_val_cycles']} validation cycles (batch-1 latency, "
                  f"{next(iter(var.values()))['latency']['threads']} threads, {next(iter(var.values()))['latency']['runs']} runs)",
              f"{'variant':8s} {'bytes':>9s} {'RMSE hip/knee/ankle':>26s} {'R2 hip/knee/ankle':>22s} {'p50 ms':>8s} {'p99 ms':>8s}"]
    for k, v in var.items():
        rmse = "/".join(f"{x:.4f}" for x in v["rmse"]) if "rmse" in v else "-"
        r2 = "/".join(f"{x:.4f}" for x in v["r2"]) if "r2" in v else "-"
        lines.append(f"{k:8s} {v['bytes']:9d} {rmse:>26s} {r2:>22s} {v['latency']['p50_ms']:8.3f} {v['latency']['p99_ms']:8.3f}")
    if par.get("int8"):
        i8 = par["int8"]
        lines.append(f"int8 vs fp32: RMSE {'/'.join(f'{100 * x:+.2f}' for x in i8['rmse_increase_rel'])} % "
                     f"(budget {100 * par['budget']['int8_rmse_rel']:g} %), R2 drop {'/'.join(f'{x:.4f}' for x in i8['r2_drop'])} "
                     f"(budget {par['budget']['int8_r2_drop']:g}), weight matrices {i8['weight_compression']:.2f}x smaller "
                     f"(need {par['budget']['int8_min_compression']:g}x; file {i8['compression']:.2f}x)")
    lines += ["", f"default_variant: {manifest['default_variant']}  ({manifest['default_rule']})", "verification: passed"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = args.out if args.out is not None else args.checkpoint.parent

    def fail(code: int, e: Exception) -> int:
        if args.json:
            print(json.dumps({"ok": False, "error": type(e).__name__, "message": str(e),
                              "mismatches": getattr(e, "mismatches", [])}, indent=2))
        else:
            print(f"pdckd-export: {type(e).__name__}: {e}", file=sys.stderr)
            mism = getattr(e, "mismatches", [])
            if any(m.startswith("int8 ") for m in mism):
                print("pdckd-export: hint: " + ("without --int8-head the tiny head stays fp32 (measured ~3x less int8 "
                      "error); " if args.int8_head else "") + "--quantize none ships fp32 only", file=sys.stderr)
            if any("smaller than fp32" in m for m in mism) and args.quantize == "static":
                print("pdckd-export: hint: static QDQ needs the unrolled GRU (onnxruntime's static quantiser does not "
                      "enter Scan bodies), whose graph outweighs its int8 weights; use --quantize dynamic", file=sys.stderr)
            print(f"pdckd-export: {out} left unchanged", file=sys.stderr)
        return code

    try:
        cfg = ExportConfig(
            opset=args.opset, quantize=args.quantize, gru_form=args.gru_form, per_channel=not args.per_tensor, head_int8=args.int8_head,
            budget=Budget(args.max_abs, args.int8_rmse_rel, args.int8_r2_drop, args.min_compression),
            reference_cycles=args.reference_cycles, max_val_cycles=args.max_val_cycles,
            latency_runs=args.latency_runs, threads=args.threads, default_variant=args.default_variant,
            force=args.force, plot=not args.no_plot, acc_full_scale_g=args.acc_full_scale_g,
            gyro_full_scale_dps=args.gyro_full_scale_dps)
        # one call: --out is checked before any work, the checkpoint read once, then the data loaded
        options = {k: v for k, v in (("size", args.size), ("seed", args.seed)) if v is not None}
        result = run_export(args.checkpoint, out, args.data, cfg=cfg, data_options=options)
    except ParityError as e:
        return fail(EXIT_PARITY, e)
    except PdckdError as e:
        return fail(EXIT_BAD_INPUT, e)
    if args.json:
        print(json.dumps({"ok": True, "out": str(result.out), "manifest": result.manifest}, indent=2))
    else:
        print(render_table(result.manifest, result.out))
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
