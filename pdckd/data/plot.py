"""Figures of the synthetic dataset (matplotlib, Agg backend — no display needed).

* :func:`plot_curves` — mean ± sd over cycles of the three joint moments and four IMU channels,
  one row per activity;
* :func:`plot_reference` — level walking against the literature reference points (joint angles,
  moments, vertical GRF) that the templates were fitted to, plus stair moments.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pdckd.io import atomic_savefig
from pdckd.schema import ACTIVITIES, CHANNELS, JOINTS, SEQ_LEN

from .synthetic import REFERENCES, SyntheticData

IMU_COLUMNS = ("pelvis_acc_y", "thigh_gyro_z", "shank_gyro_z", "foot_acc_x")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike) -> Path:
    return atomic_savefig(fig, path, dpi=100)


def _band(ax, pct, curves, color, label=None):
    mu, sd = curves.mean(0), curves.std(0)
    line, = ax.plot(pct, mu, color=color, lw=1.5, label=label)
    ax.fill_between(pct, mu - sd, mu + sd, color=color, alpha=0.25, lw=0)
    return line


def plot_curves(data: SyntheticData, path: str | os.PathLike) -> Path:
    """Mean ± sd torque and IMU curves per activity (rows) → PNG at ``path``."""
    plt = _pyplot()
    acts = [a for a in range(len(ACTIVITIES)) if (data.cycles.activity == a).any()]
    cols = [("torque", j) for j in range(len(JOINTS))] + [("imu", CHANNELS.index(c)) for c in IMU_COLUMNS]
    fig, axes = plt.subplots(len(acts), len(cols), figsize=(2.6 * len(cols), 1.9 * len(acts)), sharex=True,
                             squeeze=False)
    pct = np.linspace(0, 100, SEQ_LEN)
    for r, a in enumerate(acts):
        sel = data.cycles.activity == a
        for c, (kind, i) in enumerate(cols):
            ax = axes[r, c]
            arr = data.cycles.y[sel, :, i] if kind == "torque" else data.cycles.x[sel, :, i]
            _band(ax, pct, arr, "C0" if kind == "torque" else "C1")
            ax.axhline(0, color="k", lw=0.4)
            if r == 0:
                ax.set_title(f"{JOINTS[i]} moment (N·m/kg)" if kind == "torque"
                             else f"{CHANNELS[i]} ({'rad/s' if 'gyro' in CHANNELS[i] else 'm/s²'})", fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{ACTIVITIES[a]}\nn={int(sel.sum())}", fontsize=8)
            ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("% gait cycle", fontsize=8)
    fig.suptitle(f"pdckd synthetic gait: mean ± sd over cycles (seed {data.config.seed}, "
                 f"{data.config.n_subjects} subjects, {len(data.cycles)} cycles)", fontsize=10)
    fig.tight_layout()
    out = _save(fig, path)
    plt.close(fig)
    return out


def plot_reference(data: SyntheticData, path: str | os.PathLike) -> Path:
    """Level-walk angles, moments and vertical GRF (mean ± sd) with the reference points; stair moments."""
    plt = _pyplot()
    pct = np.linspace(0, 100, SEQ_LEN)
    fig, axes = plt.subplots(3, 3, figsize=(11, 8.5))
    lw = data.cycles.activity == ACTIVITIES.index("level_walk")
    for j, name in enumerate(JOINTS):
        if lw.any():
            _band(axes[0, j], pct, data.cycle_angles[lw, :, j], "C2")
            _band(axes[1, j], pct, data.cycles.y[lw, :, j], "C0")
        axes[0, j].set_title(f"level walk: {name} angle (deg)", fontsize=9)
        axes[1, j].set_title(f"level walk: {name} moment (N·m/kg)", fontsize=9)
    if lw.any():
        _band(axes[2, 0], pct, data.cycle_grf[lw, :, 1] / 9.80665, "C3")
        _band(axes[2, 0], pct, data.cycle_grf[lw, :, 0] / 9.80665, "C4")
    axes[2, 0].set_title("level walk: GRF vertical / AP (BW)", fontsize=9)
    for k, act in enumerate(("stair_ascent", "stair_descent")):
        sel = data.cycles.activity == ACTIVITIES.index(act)
        ax = axes[2, 1 + k]
        if sel.any():
            for j in range(3):
                _band(ax, pct, data.cycles.y[sel, :, j], f"C{j}", label=JOINTS[j])
            ax.legend(fontsize=7)
        ax.set_title(f"{act}: moments (N·m/kg)", fontsize=9)
    for ref in REFERENCES:
        row = {"angle": 0, "moment": 1, "grf": 2}[ref.quantity]
        if ref.activity == "level_walk":
            ax = axes[row, 0 if ref.quantity == "grf" else JOINTS.index(ref.joint)]
        else:
            ax = axes[2, 1 + ("stair_ascent", "stair_descent").index(ref.activity)]
        ax.plot(ref.pct, ref.value, "kx", ms=8, mew=2)
    for ax in axes.ravel():
        ax.axhline(0, color="k", lw=0.4)
        ax.tick_params(labelsize=7)
    fig.suptitle("synthetic (mean ± sd) vs reference points (x): Winter 1991, Bovi 2011", fontsize=10)
    fig.tight_layout()
    out = _save(fig, path)
    plt.close(fig)
    return out
