"""Figures of ``pdckd-report`` (PNG, matplotlib Agg), one function per figure of the paper.

Each takes the collected report data ``R`` (pdckd.report.cli) and writes one file; ``make_figures``
runs them all and records a failing one instead of losing the report.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable

import numpy as np

from pdckd.io import atomic_savefig
from pdckd.schema import JOINTS

from .tables import by_seed, ok_runs, ok_teachers, student_metric

log = logging.getLogger(__name__)

COLORS = {"truth": "black", "teacher": "tab:blue", "M3": "tab:red", "M0": "tab:gray"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    atomic_savefig(fig, path, dpi=110, bbox_inches="tight")
    _plt().close(fig)


def _num(rows) -> np.ndarray:
    """float array of metric values; None (a joint without its distal IMU has no PCE) -> NaN, which
    matplotlib leaves out of the plot."""
    return np.array(rows, dtype=object).astype(float)


def fig7_pce_epochs(R: dict, path: Path) -> str:
    """Validation PCE per epoch and joint: M3 (solid) and M0 (dashed), mean and min–max over seeds."""
    if not any(r.get("history") for g in ("M3", "M0") for r in ok_runs(R, g).values()):
        raise ValueError("no finished M3 or M0 run")
    plt = _plt()
    fig, axes = plt.subplots(1, len(JOINTS), figsize=(12, 3.6), sharex=True, constrained_layout=True)
    for group, style in (("M3", "-"), ("M0", "--")):
        runs = [r for r in ok_runs(R, group).values() if r.get("history")]
        if not runs:
            continue
        n = min(len(r["history"]) for r in runs)
        ep = np.arange(1, n + 1)
        for j, ax in enumerate(axes):
            A = _num([[h["val"]["pce"][j] for h in r["history"][:n]] for r in runs])  # (S, E); NaN: no physics model
            ax.plot(ep, A.mean(0), style, color=COLORS[group], marker="o" if n < 6 else None,
                    label=f"{group} (mean of {len(runs)} seeds)")
            if len(runs) > 1:
                ax.fill_between(ep, A.min(0), A.max(0), color=COLORS[group], alpha=0.15, lw=0)
    tgt = [r["test"]["student"]["pce_target"] for r in ok_runs(R, "M3").values()]
    for j, ax in enumerate(axes):
        if tgt:
            ax.axhline(np.mean(_num([t[j] for t in tgt])), color="k", ls=":", lw=1, label="labels' own PCE (test)")
        ax.set_title(JOINTS[j])
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("validation PCE (N·m/kg)")
    axes[-1].legend(fontsize=8)
    fig.suptitle("PCE during training (cf. paper Fig. 7); band = min–max over seeds")
    _save(fig, path)
    return ("Validation-set PCE per epoch for M3 (full PDC-KD) and M0 (labels only); the dotted line is the PCE of "
            "the true torques, the level the data set (forces that no rigid body of the distal segment explains, e.g. "
            "ground reaction); a prediction below it is smoother than the truth, not better.")


def fig8_inertia(R: dict, path: Path, group: str = "M3") -> str:
    """Learned I_eff per joint: mean and sd over seeds (paper Fig. 8 shows the ankle)."""
    plt = _plt()
    mats = [np.asarray(r["extras"]["physics"]["I"], dtype=np.float64) for r in ok_runs(R, group).values()
            if (r.get("extras") or {}).get("physics", {}).get("I") is not None]
    if not mats:
        raise ValueError(f"no finished {group} run with learned physics")
    A = np.stack(mats)  # (S, J, 3, 3)
    mean = A.mean(0)
    sd = A.std(0, ddof=1) if len(A) > 1 else None
    fig, axes = plt.subplots(2, len(JOINTS), figsize=(14, 7.5), constrained_layout=True)
    for j, jn in enumerate(JOINTS):
        for row, (M, title, cmap) in enumerate(((mean[j], "mean", "RdBu_r"), (sd[j] if sd is not None else None, "sd", "viridis"))):
            ax = axes[row, j]
            ax.set_xticks(range(3), ["x", "y", "z"])
            ax.set_yticks(range(3), ["x", "y", "z"])
            if M is None:
                ax.text(0.5, 0.5, "1 seed: no sd", ha="center", va="center", transform=ax.transAxes)
                continue
            lim = np.abs(M).max() or 1.0
            im = ax.imshow(M, cmap=cmap, vmin=-lim if row == 0 else 0, vmax=lim)
            for (a, b), v in np.ndenumerate(M):
                ax.text(b, a, f"{v:.3g}", ha="center", va="center", fontsize=8,
                        color="white" if (row == 1 and v < 0.5 * lim) else "black")
            ax.set_title(f"{jn}: {title} over {len(A)} seeds")
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
    fig.suptitle(f"Learned equivalent inertia I_eff = L Lᵀ ({group}, sensor frame; cf. paper Fig. 8)")
    _save(fig, path)
    return (f"Learned equivalent inertia matrix of each joint's distal segment in its sensor frame ({group}): "
            "mean (top) and standard deviation (bottom) across seeds.")


def fig10_seed_spread(R: dict, path: Path) -> str:
    """RMSE and Peak Error of M3 across seeds, per joint (paper Fig. 10)."""
    plt = _plt()
    runs = ok_runs(R, "M3")
    if not runs:
        raise ValueError("no finished M3 run")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for ax, key, label in ((axes[0], "rmse", "RMSE (N·m/kg)"), (axes[1], "peak_error_mean", "Peak Error (N·m/kg)")):
        data = [list(by_seed(runs, student_metric(key, j)).values()) for j in range(len(JOINTS))]
        ax.boxplot(data, medianprops={"color": "red"})
        ax.set_xticks(range(1, len(JOINTS) + 1), JOINTS)
        for i, d in enumerate(data, start=1):
            ax.scatter(np.full(len(d), i) + np.linspace(-0.08, 0.08, len(d)) if len(d) > 1 else [i] * len(d), d,
                       s=14, color="k", zorder=3)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"Spread across {len(runs)} seeds, M3 student, test split (cf. paper Fig. 10); red = median")
    _save(fig, path)
    return "RMSE (left) and mean Peak Error (right) of the M3 student across seeds, one point per seed."


def fig_torque_curves(R: dict, path: Path, test) -> str:
    """True vs teacher vs M3 student torque, the first test cycle of each activity (seed: the lowest finished)."""
    plt = _plt()
    runs = ok_runs(R, "M3")
    if not runs:
        raise ValueError("no finished M3 run")
    seed = min(runs)
    cyc = runs[seed]["extras"]["curves"]["cycles"]
    tcur = {c["index"]: c["pred"] for c in (ok_teachers(R).get(seed, {}).get("curves") or {}).get("cycles", [])}
    fig, axes = plt.subplots(len(cyc), len(JOINTS), figsize=(11, 1.9 * len(cyc) + 0.6), sharex=True, squeeze=False,
                             constrained_layout=True)
    pct = np.linspace(0, 100, test.y.shape[1])
    for r, c in enumerate(cyc):
        i = c["index"]
        for j, jn in enumerate(JOINTS):
            ax = axes[r, j]
            ax.plot(pct, test.y[i, :, j], color=COLORS["truth"], lw=1.6, label="true")
            if i in tcur:
                ax.plot(pct, np.asarray(tcur[i])[:, j], color=COLORS["teacher"], lw=1, label="teacher")
            ax.plot(pct, np.asarray(c["pred"])[:, j], color=COLORS["M3"], lw=1, ls="--", label="student M3")
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_title(jn)
            if j == 0:
                ax.set_ylabel(f"{c['activity']}\nN·m/kg", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("% gait cycle")
    axes[0, -1].legend(fontsize=7)
    fig.suptitle(f"Predicted vs true joint moments, test cycles (seed {seed})")
    _save(fig, path)
    return f"True, teacher and M3 student joint moments for the first test cycle of each activity (seed {seed})."


def fig_noise(R: dict, path: Path) -> str:
    """Table A4 as a plot: RMSE vs input noise σ, per joint, mean and min–max over seeds."""
    plt = _plt()
    runs = [r for r in ok_runs(R, "M3").values() if (r.get("extras") or {}).get("noise")]
    if not runs:
        raise ValueError("no finished M3 run with the noise evaluation")
    sig = np.array(runs[0]["extras"]["noise"]["sigmas"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for j, jn in enumerate(JOINTS):
        for ax, key in ((axes[0], "rmse"), (axes[1], "pce")):
            A = _num([[row[key][j] for row in r["extras"]["noise"]["rows"]] for r in runs])  # (S, σ)
            line, = ax.plot(sig, A.mean(0), marker="o", label=jn)
            if len(runs) > 1:
                ax.fill_between(sig, A.min(0), A.max(0), color=line.get_color(), alpha=0.15, lw=0)
    for ax, lab in ((axes[0], "RMSE (N·m/kg)"), (axes[1], "PCE (N·m/kg)")):
        ax.set_xlabel("input noise σ (× channel std)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Noise sensitivity of the M3 student (cf. paper Table A4)")
    _save(fig, path)
    return "RMSE and PCE of the M3 student as Gaussian input noise grows (σ in units of each channel's std)."


FIGURES: dict[str, tuple[str, Callable]] = {
    "fig7": ("fig7_pce_epochs.png", fig7_pce_epochs),
    "fig8": ("fig8_inertia.png", fig8_inertia),
    "fig8_naive": ("fig8_inertia_naive.png", lambda R, p: fig8_inertia(R, p, group="M3-naive")),
    "fig10": ("fig10_seed_spread.png", fig10_seed_spread),
    "curves": ("torque_curves.png", None),
    "noise": ("tableA4_noise.png", fig_noise),
}


def make_figures(R: dict, out_dir: Path, test) -> dict[str, dict]:
    """Every figure into ``out_dir``; {name: {"file", "caption"} or {"error"}} (relative file names)."""
    res = {}
    for name, (fname, fn) in FIGURES.items():
        path = out_dir / fname
        try:
            cap = fig_torque_curves(R, path, test) if name == "curves" else fn(R, path)
            res[name] = {"file": fname, "caption": cap}
        except Exception as e:  # a figure without data must not cost the report: say why it is missing
            log.warning("figure %s not drawn: %s", name, e)
            res[name] = {"file": None, "error": f"{type(e).__name__}: {e}"}
    return res
