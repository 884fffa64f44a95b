"""PNG figures: latency distribution per backend, and the Pareto sweep (latency vs accuracy)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pdckd.io import atomic_savefig


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only: a CI runner has no display
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike) -> Path:
    return atomic_savefig(fig, path, dpi=120, bbox_inches="tight")


def latency_png(doc: dict, samples_ns: dict[str, np.ndarray], path: str | os.PathLike) -> Path:
    """Horizontal box + strip plot of per-call latency (log µs) per backend, p50/p99 annotated."""
    plt = _pyplot()
    names = sorted(samples_ns, key=lambda n: float(np.median(samples_ns[n])))
    fig, ax = plt.subplots(figsize=(9, 0.55 * len(names) + 1.8))
    data = [np.asarray(samples_ns[n], np.float64) / 1e3 for n in names]
    ax.boxplot(data, orientation="horizontal", whis=(1, 99), showfliers=False, widths=0.55)
    rng = np.random.default_rng(0)
    for i, d in enumerate(data, start=1):
        pick = d if d.size <= 2000 else rng.choice(d, 2000, replace=False)
        ax.scatter(pick, i + rng.uniform(-0.18, 0.18, pick.size), s=2, alpha=0.25, color="tab:blue")
        st = doc["latency"][names[i - 1]]["batch1"]
        ax.annotate(f"p50 {st['p50_us']:.0f}  p99 {st['p99_us']:.0f} µs", (st["p99_us"], i),
                    xytext=(6, 4), textcoords="offset points", fontsize=7)
    labels = [f"{n}  (per {doc['latency'][n]['unit']})" for n in names]
    ax.set_yticks(range(1, len(names) + 1), labels, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("latency per call, µs (log; box = quartiles, whiskers = p1..p99)")
    m = doc["machine"]
    ax.set_title(f"pdckd-bench {doc['mode']}: batch 1, {doc['settings']['threads']} threads, {m['cpu_model']}, "
                 f"load avg {m['load_average_start']} -> {m['load_average_end']}", fontsize=8)
    ax.grid(axis="x", which="both", alpha=0.3)
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def pareto_png(rows: list[dict], path: str | os.PathLike, title: str = "") -> Path:
    """Left: mean test R² vs ort fp32 p50 per hidden size. Right: R² per joint vs parameters."""
    plt = _pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    ok = [r for r in rows if r.get("p50_us") is not None and r.get("r2_mean") is not None]
    xs = [r["p50_us"] for r in ok]
    ys = [r["r2_mean"] for r in ok]
    a.plot(xs, ys, "o-", label="p50")
    a.plot([r["min_us"] for r in ok], ys, "x--", alpha=0.6, label="min (least contaminated by other load)")
    a.legend(fontsize=7)
    for r in ok:
        a.annotate(f"H={r['hidden']}", (r["p50_us"], r["r2_mean"]), xytext=(5, -10), textcoords="offset points")
    a.set_xlabel("onnxruntime fp32 latency per cycle, µs (batch 1)")
    a.set_xscale("log")
    a.set_ylabel("test R² (mean of joints)")
    a.grid(alpha=0.3)
    joints = ok[0]["joints"] if ok else []
    for j, name in enumerate(joints):
        b.plot([r["params"] for r in ok], [r["r2"][j] for r in ok], "o-", label=name)
    b.set_xscale("log")
    from matplotlib.ticker import NullFormatter

    b.xaxis.set_minor_formatter(NullFormatter())  # minor labels on a short log axis overlap
    b.set_xlabel("student parameters (log)")
    b.set_ylabel("test R²")
    b.legend()
    b.grid(alpha=0.3, which="both")
    fig.suptitle(title or "student hidden size sweep", fontsize=9)
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def fronts_png(rows: list[dict], path: str | os.PathLike, title: str = "") -> Path:
    """Test R² (mean of joints; bars: 95 % CI over seeds) against onnxruntime p50 latency (bars: 95 %
    CI of the median), one front per variant, sizes annotated."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    labels = {"M0": "labels only (M0)", "M3": "PDC-KD (M3)"}
    for v in sorted({r["variant"] for r in rows}):
        pts = sorted((r for r in rows if r["variant"] == v), key=lambda r: r["hidden"])
        x = [r["p50_us"] for r in pts]
        y = [r["r2_mean"] for r in pts]
        xerr = [[r["p50_us"] - r["p50_ci95_us"][0] for r in pts], [r["p50_ci95_us"][1] - r["p50_us"] for r in pts]]
        yerr = [r["r2_ci95"] or 0.0 for r in pts]
        ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt="o-", capsize=3, label=labels.get(v, v))
        for r in pts:
            ax.annotate(f"H={r['hidden']}", (r["p50_us"], r["r2_mean"]), xytext=(4, -11), textcoords="offset points",
                        fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel("onnxruntime fp32 latency per cycle, µs (batch 1, p50)")
    ax.set_ylabel("test R² (mean of joints), 95 % CI over seeds")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title or "student size fronts", fontsize=8)
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def gateway_png(doc: dict, path: str | os.PathLike) -> Path:
    """Multi-wearer throughput (samples/s of 200 Hz data, log) vs N wearers: model calls batched /
    separate / old path, and end to end batched / separate; the real-time line per core."""
    plt = _pyplot()
    m = doc["multi_wearer"]
    ns = [int(n) for n in m["model_calls"]]
    mc = [m["model_calls"][str(n)]["samples_per_s"] for n in ns]
    e2e = [m["end_to_end"][str(n)] for n in ns]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.plot(ns, [r["batched"] for r in mc], "o-", label="one call per tick (batched)")
    a.plot(ns, [r["separate"] for r in mc], "s--", label="one call per wearer")
    a.plot(ns, [r["separate_old_path"] for r in mc], "^:", label="old path: one call per step")
    a.set(title="per-sample steps, model calls only", xlabel="wearers N", ylabel="samples/s served", xscale="log",
          yscale="log")
    b.plot(ns, [r["batched"]["samples_per_s"] for r in e2e], "o-", label="MultiStreamEstimator")
    b.plot(ns, [r["separate"]["samples_per_s"] for r in e2e], "s--", label="N StreamingEstimators")
    b.axhline(200.0 * m["real_time"]["wearers_one_core"], color="grey", lw=0.8)
    b.set(title="end to end (segmentation + cycles + per-sample)", xlabel="wearers N", ylabel="samples/s processed",
          xscale="log", yscale="log")
    for ax in (a, b):
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"{doc['machine']['cpu_model']}, {m['settings']['threads']} thread, load {m['load_average_start']}",
                 fontsize=9)
    out = _save(fig, path)
    plt.close(fig)
    return out
