"""Issue 11 (1-prep): large-teacher candidates by params / FLOPs / training-step time on this machine.

    nice -n 5 python docs/results/2026-12-15_large_teacher_candidates.py [--rounds 6]

Steps of the candidates are interleaved round-robin (rotating order), as pdckd.bench times its
backends, so load from other processes on a shared CPU is spread over all candidates alike.
A step = forward + backward + clip + AdamW of 64 random cycles (pdckd.core.flops.train_step_rate's
step); FLOPs counted by FlopCounterMode (forward + backward).
"""

import argparse
import math
import statistics
import time

import torch

from pdckd.core.flops import model_cost, train_step_rate
from pdckd.core.teacher import TEACHER_PRESETS, Teacher, TeacherConfig, _cwt

CANDIDATES = {
    "A_attn (32 sc, 32/64, d192 x3)": TeacherConfig(cwt=_cwt(32), stem_width=32, widths=(32, 64), d_model=192,
                                                    n_heads=6, n_layers=3, ffn_mult=4, dropout=0.1),
    "B_wide (24 sc, 32/64/128, d256 x2)": TeacherConfig(cwt=_cwt(24), stem_width=32, widths=(32, 64, 128), d_model=256,
                                                        n_heads=8, n_layers=2, ffn_mult=4, dropout=0.1),
    "C_cnn (32 sc, 64/128 x2 blocks, d192 x2)": TeacherConfig(cwt=_cwt(32), stem_width=32, widths=(64, 128),
                                                              blocks_per_stage=2, d_model=192, n_heads=6, n_layers=2,
                                                              ffn_mult=4, dropout=0.1),
    "D = large (32 sc, 32/64/128, d256 x2)": TEACHER_PRESETS["large"],
    "default (shipped)": TEACHER_PRESETS["default"],
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--n-train", type=int, default=2304)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    models = {k: Teacher(c) for k, c in CANDIDATES.items()}
    # FLOPs per step and one warm-up step each (train_step_rate with 1 timed step)
    flops = {k: train_step_rate(m, batch=64, steps=1, warmup=1).flops_per_step for k, m in models.items()}
    x = torch.randn(64, 101, 24)
    y = torch.randn(64, 101, 3)
    opts = {k: torch.optim.AdamW(m.parameters(), lr=1e-4) for k, m in models.items()}
    times = {k: [] for k in models}
    keys = list(models)
    for r in range(a.rounds):
        for k in keys[r % len(keys):] + keys[:r % len(keys)]:
            m, opt = models[k], opts[k]
            t0 = time.perf_counter()
            opt.zero_grad(set_to_none=True)
            ((m(x) - y) ** 2).sum(-1).mean().backward()
            torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0)
            opt.step()
            times[k].append(time.perf_counter() - t0)
    steps = math.ceil(a.n_train / 64)
    print(f"| candidate | params | MFLOPs/cycle (CWT) | GFLOP/step fwd+bwd | step s median (min) | GFLOP/s | s/epoch ({a.n_train} cycles) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for k, m in models.items():
        c = model_cost(m)
        med = statistics.median(times[k])
        print(f"| {k} | {c.params:,} | {c.flops / 1e6:.1f} ({c.cwt_flops / 1e6:.1f}) | {flops[k] / 1e9:.1f} | "
              f"{med:.3f} ({min(times[k]):.3f}) | {flops[k] / med / 1e9:.0f} | {steps * med:.1f} |")


if __name__ == "__main__":
    main()
