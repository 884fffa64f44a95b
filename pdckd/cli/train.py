"""``pdckd-train``: train the teacher (or reuse it) and distil a PDC-KD student.

    pdckd-train --out DIR [--preset ...] [--device auto|cpu|cuda|cuda:N|mps] [--amp auto|on|off]
    torchrun --nproc_per_node=N "$(command -v pdckd-train)" --out DIR ...   (data-parallel, pdckd.core.distributed)
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from pdckd.schema import JOINTS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pdckd-train", description=__doc__)
    p.add_argument("--preset", default="default", choices=("quick", "default", "paper"))
    p.add_argument("--data", default="synthetic", help="'synthetic', a GaitCycles .npz, or a Camargo CSV folder")
    p.add_argument("--out", required=True, help="run directory (resumed if it holds an unfinished run)")
    p.add_argument("--sensors", default=None,
                   help="train on a sensor subset, e.g. 'pelvis,thigh,shank' (default: every IMU the data have)")
    p.add_argument("--variant", default="M3", choices=("M0", "M1", "M2", "M3"),
                   help="ablation: M0 labels only, M1 +KD, M2 +Fisher+subspace, M3 +physics (full)")
    p.add_argument("--physics", default="robust", choices=("robust", "naive"))
    p.add_argument("--physics-gate", default="none", choices=("none", "swing"),
                   help="where L_phy applies: none = every sample (the paper's eq. 9), swing = only in the swing "
                        "detected from the foot gyroscope, where the rigid body holds (pdckd.core.gate; needs the foot "
                        "IMU: refused for a sensor set without it)")
    p.add_argument("--unlabelled", default=None, metavar="SPEC",
                   help="IMU-only pool trained on with the label-free terms (KD, physics): synthetic:N (N new "
                        "subjects), a .npz of cycles without moments, map:MAP:ROOT (a mapped recording directory), "
                        "data (the --data import's NaN-moment cycles); several joined by ',' (pdckd.data.unlabelled). "
                        "A pool with more sensors than --sensors is restricted to them; one lacking a sensor is refused")
    p.add_argument("--baseline", default=None, choices=("larger", "fitnets"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--teacher-seed", type=int, default=None,
                   help="the teacher's seed when it is not --seed (e.g. 0: distil from the shipped teacher; a teacher "
                        "is reused only under its own key, which holds this seed)")
    p.add_argument("--threads", type=int, default=2, help="torch intra-op threads (per process under torchrun)")
    p.add_argument("--device", default="auto",
                   help="auto (best available: cuda > mps > cpu), cpu, cuda, cuda:N or mps; an explicit device that is "
                        "not available is an error, never a silent fallback")
    p.add_argument("--amp", default="auto", choices=("auto", "on", "off"),
                   help="bf16 autocast of the teacher's CNN and attention (pdckd.core.device dtype policy); "
                        "auto = on for bf16-capable CUDA, off elsewhere")
    p.add_argument("--student-epochs", type=int, default=None)
    p.add_argument("--teacher-epochs", type=int, default=None)
    p.add_argument("--hidden", type=int, default=None, help="student GRU hidden size")
    p.add_argument("--teacher-preset", default=None,
                   help="teacher architecture instead of the preset's (pdckd.core.teacher.TEACHER_PRESETS, e.g. large)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true", help="print the metrics JSON instead of a table")
    return p


def format_table(metrics: dict) -> str:
    """Test split (and external population, when there is one) per model and joint; PCE beside the truth's."""
    ext = metrics.get("external")
    head = "| model | joint | R² | RMSE (N·m/kg) | PCE (truth) | swing PCE (truth) | Peak err mean |"
    if ext:
        head += " external R² [95 % CI] |"
    rows = [head, "|" + "---|" * (head.count("|") - 1)]
    for model in ("teacher", "student"):
        m = metrics["test"][model]
        for j, name in enumerate(JOINTS):
            pce = "no physics (IMU absent)" if m["pce"][j] is None else (
                f"{m['pce'][j]:.3f} ({m['pce_target'][j]:.3f})")
            sw = m.get("pce_swing", [None] * len(JOINTS))[j]
            swing = "no swing (foot IMU absent)" if sw is None else f"{sw:.3f} ({m['pce_swing_target'][j]:.3f})"
            row = (f"| {model} | {name} | {m['r2'][j]:.3f} | {m['rmse'][j]:.3f} | {pce} | {swing} | "
                   f"{m['peak_error_mean'][j]:.3f} |")
            if ext:
                ci = ext["r2_ci95"][model]
                row += f" {ext[model]['r2'][j]:.3f} [{ci['lo'][j]:.3f}, {ci['hi'][j]:.3f}] |"
            rows.append(row)
    if "sensors" in metrics:
        s = metrics["sensors"]
        rows.append(f"\nsensors: {', '.join(s['sensors'])} ({len(s['channels'])} channels); physics term on "
                    f"{', '.join(s['physics_joints']) or 'no joint'}"
                    + "".join(f"; {j}: none ({why})" for j, why in s["no_physics_term"].items()))
    if ext:
        p = ext["population"]
        rows.append(f"\nexternal population: {p['subjects']} subjects never trained or selected on, {p['cycles']} cycles "
                    f"({p['fingerprint']}); intervals: subject bootstrap")
    if metrics.get("unlabelled"):
        u = metrics["unlabelled"]
        rows.append(f"IMU-only pool: {u['cycles']} cycles ({u['spec']})")
    return "\n".join(rows)


def teacher_line(tinfo: dict) -> str:
    """Reused or retrained, and why: a retrain costs minutes (default) to hours, so say it."""
    if tinfo.get("reused"):
        return f"teacher: reused ({tinfo.get('reason', tinfo['reused'])})"
    return f"teacher: trained in {tinfo['train_seconds']:.0f} s (not reused: {tinfo.get('reason', 'no candidate')})"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from dataclasses import replace

    import torch

    from pdckd.core import distributed as dist
    from pdckd.core.config import make_config
    from pdckd.core.device import DeviceError, resolve_amp, select_device
    from pdckd.core.teacher import teacher_preset
    from pdckd.core.train import run
    from pdckd.data.source import load_cycles_and_pool
    from pdckd.errors import PdckdError, TrainingError

    torch.set_num_threads(args.threads)
    rank = 0
    try:
        try:
            device = select_device(args.device)
            amp = resolve_amp(args.amp, device)
        except ValueError as e:  # an unknown device/amp name: a usage error, not a traceback
            raise DeviceError(str(e)) from e
        device, dinfo = dist.init_from_env(device)
        rank = dinfo.rank
        if dinfo.rank == 0:
            print(f"pdckd-train: device {device}, bf16 autocast {'on' if amp else 'off'}"
                  + (f", {dinfo.world_size} processes ({dinfo.backend})" if dinfo.world_size > 1 else ""),
                  file=sys.stderr, flush=True)
        if args.teacher_preset is not None:
            try:
                teacher_preset(args.teacher_preset)
            except ValueError as e:
                raise TrainingError(str(e)) from e
        try:
            cfg = make_config(args.preset, variant=args.variant, physics=args.physics, baseline=args.baseline,
                              seed=args.seed, student_epochs=args.student_epochs, teacher_epochs=args.teacher_epochs,
                              teacher_preset=args.teacher_preset, physics_gate=args.physics_gate,
                              unlabelled=args.unlabelled, teacher_seed=args.teacher_seed)
        except ValueError as e:  # e.g. --unlabelled with a labels-only variant: a usage error
            raise TrainingError(str(e)) from e
        if args.hidden is not None:
            cfg = replace(cfg, student=replace(cfg.student, hidden=args.hidden))
        data, desc, import_pool = load_cycles_and_pool(args.data, size=cfg.data_size, sensors=args.sensors)
        pool = None
        if cfg.unlabelled is not None:
            from pdckd.data.pool import resolve_pool

            pool = resolve_pool(cfg.unlabelled, size=desc.get("size", cfg.data_size), seed=int(desc.get("seed", 0)),
                                data_pool=import_pool, progress=not args.no_progress)
        elif import_pool is not None and len(import_pool):
            print(f"pdckd-train: the --data import has {len(import_pool)} IMU-only cycles (moments NaN); "
                  "--unlabelled data trains on them", file=sys.stderr)
        metrics = run(cfg, data, args.out, data_desc=desc, progress=not args.no_progress, device=device, amp=amp,
                      pool=pool)
    except PdckdError as e:
        print(f"pdckd-train: error{f' (rank {rank})' if rank else ''}: {e}", file=sys.stderr)
        return 2
    finally:
        dist.shutdown()
    if rank != 0:  # rank 0 alone reports (and alone wrote the files)
        return 0
    if args.json:
        print(json.dumps(metrics, indent=2, default=str))
    else:
        print(format_table(metrics))
        print("\n" + teacher_line(metrics["teacher"]))
        t = metrics["timing"]
        print(f"\nwrote {args.out}/student.pt  (student {t['train_seconds']:.1f} s, total {t['total_seconds']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
