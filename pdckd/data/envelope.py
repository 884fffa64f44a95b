"""The physiological envelope of every cycle: per-cycle peaks against published per-condition ranges.

A mean curve that matches the literature can hide cycles no person produces (issue 25: generator v3
had hip moments up to 8 N·m/kg in level walking). This module measures the *tails*: for each cycle it
takes the peak features gait papers report — hip, knee, ankle extensor/flexor moment peaks (N·m/kg,
internal moments, extensor/plantarflexor +, ``pdckd.schema``), the vertical ground force's first and
second peak and the fore-aft braking and propulsive peaks (body weights) — and compares them, per
activity and condition bin, with a reference mean and between-subject SD.

References (group means and SDs of healthy adults; values are approximate, read from the figures and
tables of these sources and rounded; the SDs are widened to cover the spread *between* the studies, so
mean ± 3 SD is a plausibility bound, not a normative band):

* level walking and treadmill by speed — Winter (1991) *The Biomechanics and Motor Control of Human
  Gait*, normal cadence; Lelas et al. (2003) Gait Posture 17:106 (peak moments regressed on speed,
  0.5–2.0 m/s); Fukuchi, Fukuchi & Duarte (2018) PeerJ 6:e4640 (overground and treadmill at several
  speeds; treadmill kinetics close to overground); Nilsson & Thorstensson (1989) Acta Physiol Scand
  136:217 (ground force peaks vs speed);
* ramps by incline — McIntosh et al. (2006) J Biomech 39:2491 (0–10°); Lay, Hass & Gregor (2006)
  J Biomech 39:1621 (8.5° and 21°); Camargo et al. (2021) J Biomech 119:110320 (5.2–18°);
* stairs by step height — Riener, Rabuffetti & Frigo (2002) Gait Posture 15:32; Protopapadaki et al.
  (2007) Clin Biomech 22:203; Camargo et al. (2021) (102–178 mm).

Ground force peaks are read from the right foot's force as the plate measures it (the truth, not
low-passed) and in the plate's frame (:func:`plate_frame_grf`): on the ramps a plate set into the ramp
measures along and normal to its surface, and the ramp references are in that frame; moments are the labels (inverse dynamics of 6 Hz low-passed inputs,
``dynamics.LABEL_CUTOFF_HZ``, the force zeroed off the plate, ``dynamics.plate_force``), as the
references were computed.

Run: ``pdckd-data envelope [--size default] [--out DIR]`` (table, JSON, PNG of every cycle against the
reference bands); measured: ``docs/results/2026-12-20_physiological_v4.md`` (definition, causes) to
``2026-12-21_physiological_v9.md`` (the current generator). Why a peak is what it is:
``pdckd-data decompose`` (:mod:`pdckd.data.decompose`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES, GRAVITY, SEQ_LEN

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Feature:
    """One per-cycle peak: the max (or min) of a curve inside a window of the cycle (percent)."""

    name: str
    quantity: str  # "moment" (N·m/kg, column of y) or "grf" (BW, column of the right foot's force)
    column: int  # moment: hip 0, knee 1, ankle 2; grf: fore-aft 0, vertical 1
    kind: str  # "max" or "min"
    window: tuple[int, int]  # percent of the cycle, inclusive


#: the peaks gait papers tabulate. The GRF windows split the right foot's stance (heel strike at 0 %,
#: toe-off at ~56–70 %): first vertical peak and braking in its first half, second peak and propulsion
#: in its second half.
FEATURES = (
    Feature("hip_ext", "moment", 0, "max", (0, 100)),
    Feature("hip_flex", "moment", 0, "min", (0, 100)),
    Feature("knee_ext", "moment", 1, "max", (0, 100)),
    Feature("knee_flex", "moment", 1, "min", (0, 100)),
    Feature("ankle_pf", "moment", 2, "max", (0, 100)),
    Feature("ankle_df", "moment", 2, "min", (0, 100)),
    Feature("grf_v1", "grf", 1, "max", (0, 30)),
    Feature("grf_v2", "grf", 1, "max", (30, 75)),
    Feature("grf_brake", "grf", 0, "min", (0, 35)),
    Feature("grf_prop", "grf", 0, "max", (30, 75)),
)
FEATURE_NAMES = tuple(f.name for f in FEATURES)

_LEVEL, _RAMP, _STAIR = "Winter 1991; Lelas 2003; Fukuchi 2018", "McIntosh 2006; Lay 2006; Camargo 2021", \
    "Riener 2002; Protopapadaki 2007; Camargo 2021"


def _ref(hip_ext, hip_flex, knee_ext, knee_flex, ankle_pf, ankle_df, v1, v2, brake, prop) -> dict:
    """(mean, sd) per feature, in FEATURES' order."""
    return dict(zip(FEATURE_NAMES, (hip_ext, hip_flex, knee_ext, knee_flex, ankle_pf, ankle_df, v1, v2, brake, prop)))


_SLOW = _ref((0.45, 0.20), (-0.50, 0.20), (0.35, 0.20), (-0.25, 0.12), (1.25, 0.20), (-0.10, 0.08),
             (1.02, 0.07), (1.05, 0.07), (-0.12, 0.04), (0.13, 0.04))
_NORMAL = _ref((0.65, 0.25), (-0.70, 0.22), (0.55, 0.25), (-0.30, 0.12), (1.45, 0.20), (-0.15, 0.08),
               (1.12, 0.08), (1.08, 0.07), (-0.19, 0.05), (0.19, 0.04))
_FAST = _ref((0.95, 0.30), (-0.95, 0.28), (0.80, 0.30), (-0.40, 0.15), (1.55, 0.22), (-0.22, 0.10),
             (1.30, 0.12), (1.10, 0.08), (-0.27, 0.06), (0.25, 0.05))

#: activity -> (bin variable, [(upper bound of the bin, bin name, reference, source), ...]); a cycle
#: falls in the first bin whose bound exceeds its condition value
REFERENCE = {
    "level_walk": ("speed", [(1.0, "slow <1.0 m/s", _SLOW, _LEVEL), (1.4, "normal 1.0-1.4 m/s", _NORMAL, _LEVEL),
                             (np.inf, "fast >=1.4 m/s", _FAST, _LEVEL)]),
    "treadmill": ("speed", [(1.0, "slow <1.0 m/s", _SLOW, _LEVEL), (1.4, "normal 1.0-1.4 m/s", _NORMAL, _LEVEL),
                            (np.inf, "fast >=1.4 m/s", _FAST, _LEVEL)]),
    "ramp_ascent": ("incline_deg", [
        (10.0, "<=10 deg", _ref((1.00, 0.30), (-0.60, 0.25), (0.70, 0.30), (-0.30, 0.15), (1.55, 0.25), (-0.10, 0.08),
                               (1.10, 0.10), (1.05, 0.08), (-0.12, 0.05), (0.25, 0.06)), _RAMP),
        (np.inf, ">10 deg", _ref((1.30, 0.35), (-0.50, 0.25), (0.85, 0.35), (-0.30, 0.15), (1.60, 0.30), (-0.10, 0.08),
                                 (1.08, 0.10), (1.05, 0.10), (-0.10, 0.05), (0.30, 0.07)), _RAMP)]),
    "ramp_descent": ("incline_deg", [
        (10.0, "<=10 deg", _ref((0.55, 0.25), (-0.55, 0.25), (1.00, 0.30), (-0.30, 0.15), (1.25, 0.25), (-0.12, 0.08),
                               (1.15, 0.10), (1.00, 0.08), (-0.25, 0.06), (0.12, 0.05)), _RAMP),
        (np.inf, ">10 deg", _ref((0.50, 0.25), (-0.50, 0.25), (1.35, 0.35), (-0.30, 0.15), (1.15, 0.30), (-0.12, 0.08),
                                 (1.20, 0.12), (0.98, 0.10), (-0.30, 0.07), (0.10, 0.05)), _RAMP)]),
    "stair_ascent": ("step_height_m", [
        (0.14, "<=127 mm", _ref((0.80, 0.30), (-0.40, 0.20), (1.00, 0.30), (-0.25, 0.15), (1.30, 0.25), (-0.10, 0.08),
                                (1.08, 0.10), (1.10, 0.10), (-0.12, 0.05), (0.15, 0.06)), _STAIR),
        (np.inf, ">=152 mm", _ref((1.00, 0.35), (-0.40, 0.20), (1.20, 0.35), (-0.25, 0.15), (1.35, 0.25), (-0.10, 0.08),
                                  (1.10, 0.10), (1.12, 0.10), (-0.12, 0.05), (0.18, 0.06)), _STAIR)]),
    "stair_descent": ("step_height_m", [
        (0.14, "<=127 mm", _ref((0.55, 0.25), (-0.45, 0.20), (1.05, 0.30), (-0.20, 0.15), (1.25, 0.30), (-0.10, 0.08),
                                (1.35, 0.20), (1.02, 0.10), (-0.15, 0.06), (0.12, 0.05)), _STAIR),
        (np.inf, ">=152 mm", _ref((0.60, 0.25), (-0.45, 0.20), (1.25, 0.35), (-0.20, 0.15), (1.30, 0.30), (-0.10, 0.08),
                                  (1.50, 0.22), (1.02, 0.10), (-0.18, 0.06), (0.12, 0.05)), _STAIR)]),
}


#: activity -> the ramp's direction: +1 the surface rises in the walking direction, -1 it falls
RAMP_DIRECTION = {"ramp_ascent": 1.0, "ramp_descent": -1.0}


def plate_frame_grf(cycles, grf_bw: np.ndarray) -> np.ndarray:
    """(N, 101, 2) the right foot's force as the plate under it measures it: (shear along the walking
    surface, + forward; force normal to it), body weights. Level ground and stairs: the world frame
    (fore-aft, vertical) unchanged. Ramps: rotated by the incline, as a plate set into the ramp reads it.

    Why: the ramp references are plate-frame figures, and the world frame cannot produce them. At a
    steady speed the world-frame fore-aft impulse of a stance is zero (the generator's ramp cycles:
    mean fore-aft force 0.000 BW), yet the references ask for braking -0.30 against propulsion +0.10 BW
    on steep descents (and -0.10 against +0.30 on ascents): the shear a ramp plate reads, whose mean
    over a cycle is ±0.5 × sin(incline) BW (each foot carries half the body weight over a stride). In
    the surface frame the generator's ramp force peaks sit on the references
    (docs/results/2026-12-21_physiological_v7.md).

    Args:
        cycles: GaitCycles with ``incline_deg`` (magnitude; the activity gives the direction).
        grf_bw: (N, 101, 2) fore-aft, vertical in body weights, world frame.

    Raises:
        DataError: a ramp cycle without a finite incline, or shapes that do not match the cycles.
    """
    g = np.asarray(grf_bw, np.float64)
    if g.shape != (len(cycles), SEQ_LEN, 2):
        raise DataError(f"ground force must be ({len(cycles)}, {SEQ_LEN}, 2), got {g.shape}")
    direction = np.zeros(len(cycles))
    for name, d in RAMP_DIRECTION.items():
        direction[np.asarray(cycles.activity) == ACTIVITIES.index(name)] = d
    ramp = direction != 0
    if not ramp.any():
        return g
    inc = None if cycles.incline_deg is None else np.asarray(cycles.incline_deg, np.float64)
    if inc is None or not np.isfinite(inc[ramp]).all():
        raise DataError("ramp cycles need a finite incline_deg to read their ground force in the ramp's frame")
    a = np.radians(np.where(ramp, inc, 0.0)) * direction  # (N,) surface angle, + rising ahead
    c, s = np.cos(a)[:, None], np.sin(a)[:, None]
    fx, fy = g[..., 0], g[..., 1]
    return np.stack([fx * c + fy * s, fy * c - fx * s], axis=-1)


def peak_features(y: np.ndarray, grf_bw: np.ndarray) -> np.ndarray:
    """(N, F) per-cycle peaks of :data:`FEATURES`.

    Args:
        y: (N, 101, 3) moments, N·m/kg.
        grf_bw: (N, 101, 2) the right foot's ground force (fore-aft, vertical), body weights.

    Raises:
        DataError: shapes that are not (N, 101, 3) and (N, 101, 2) of one N.
    """
    y, g = np.asarray(y, np.float64), np.asarray(grf_bw, np.float64)
    if y.ndim != 3 or y.shape[1:] != (SEQ_LEN, 3) or g.shape != y.shape[:2] + (2,):
        raise DataError(f"need moments (N, {SEQ_LEN}, 3) and ground force (N, {SEQ_LEN}, 2), got {y.shape}, {g.shape}")
    out = np.empty((y.shape[0], len(FEATURES)))
    for i, f in enumerate(FEATURES):
        src = y if f.quantity == "moment" else g
        seg = src[:, f.window[0]: f.window[1] + 1, f.column]  # (N, w)
        out[:, i] = seg.max(1) if f.kind == "max" else seg.min(1)
    return out


def condition_bins(activity: str, cond: np.ndarray) -> list[tuple[str, np.ndarray, dict, str]]:
    """[(bin name, mask over ``cond``, reference, source), ...] of one activity's cycles."""
    if activity not in REFERENCE:
        raise DataError(f"no envelope reference for activity {activity!r}; have {sorted(REFERENCE)}")
    edges = REFERENCE[activity][1]
    lower = -np.inf
    out = []
    for upper, name, ref, src in edges:
        out.append((name, (cond >= lower) & (cond < upper), ref, src))
        lower = upper
    return out


def _binned(cycles, grf_n_per_kg: np.ndarray):
    """Per activity present and each of its non-empty condition bins: (activity, bin name, peak
    features (n, F), outside mean ± 3 SD (n, F) bool, reference, source)."""
    if cycles.speed is None:
        raise DataError("the envelope bins cycles by their condition: these cycles carry none")
    feats = peak_features(cycles.y, plate_frame_grf(cycles, np.asarray(grf_n_per_kg) / GRAVITY))  # (N, F)
    for a in sorted(int(x) for x in np.unique(cycles.activity)):
        name = ACTIVITIES[a]
        sel = cycles.activity == a
        for bin_name, mask, ref, src in condition_bins(name, np.asarray(getattr(cycles, REFERENCE[name][0]))[sel]):
            if mask.any():
                f = feats[sel][mask]
                mean, sd = (np.array([ref[fn][k] for fn in FEATURE_NAMES]) for k in (0, 1))
                yield name, bin_name, f, np.abs(f - mean) > 3 * sd, ref, src


def envelope_table(cycles, grf_n_per_kg: np.ndarray) -> list[dict]:
    """One row per activity × condition bin × feature present in ``cycles`` (a GaitCycles with its
    conditions): n, p1/p50/p99, reference mean/sd and the share of cycles outside mean ± 3 SD.

    Args:
        cycles: GaitCycles with ``speed``, ``incline_deg``, ``step_height_m``.
        grf_n_per_kg: (N, 101, 2) the right foot's ground force per kg (``SyntheticData.cycle_grf``).
    """
    rows = []
    for name, bin_name, f, out, ref, src in _binned(cycles, grf_n_per_kg):
        for i, fname in enumerate(FEATURE_NAMES):
            v = f[:, i]
            rows.append({"activity": name, "bin": bin_name, "feature": fname, "n": int(v.size),
                         "p1": float(np.percentile(v, 1)), "p50": float(np.median(v)),
                         "p99": float(np.percentile(v, 99)), "ref_mean": ref[fname][0], "ref_sd": ref[fname][1],
                         "outside_3sd": float(out[:, i].mean()), "source": src})
    return rows


def cycles_outside(cycles, grf_n_per_kg: np.ndarray) -> dict[str, float]:
    """Per activity: the share of cycles with at least one peak feature outside its reference's mean ± 3 SD."""
    acc: dict[str, list[int]] = {}
    for name, _, _, out, _, _ in _binned(cycles, grf_n_per_kg):
        a = acc.setdefault(name, [0, 0])
        a[0] += int(out.any(1).sum())
        a[1] += out.shape[0]
    return {name: bad / n for name, (bad, n) in acc.items()}


def feature_outside(rows: list[dict]) -> dict[tuple[str, str], float]:
    """(activity, feature) -> share of cycles outside mean ± 3 SD, cycle-weighted over the bins."""
    acc: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        a = acc.setdefault((r["activity"], r["feature"]), [0.0, 0.0])
        a[0] += r["outside_3sd"] * r["n"]
        a[1] += r["n"]
    return {k: bad / n for k, (bad, n) in acc.items()}


def activity_outside(rows: list[dict]) -> dict[str, float]:
    """Per activity: the largest share of cycles outside mean ± 3 SD over its features
    (:func:`feature_outside`) — the worst feature, which the tests bound."""
    out: dict[str, float] = {}
    for (act, _), share in feature_outside(rows).items():
        out[act] = max(out.get(act, 0.0), share)
    return out


def format_table(rows: list[dict]) -> str:
    """Markdown: activity × bin × feature, p1/p50/p99 beside the reference and the share outside."""
    lines = ["| activity | bin | feature | n | p1 | p50 | p99 | ref mean ± sd | outside ±3 SD |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['activity']} | {r['bin']} | {r['feature']} | {r['n']} | {r['p1']:+.2f} | {r['p50']:+.2f} | "
                     f"{r['p99']:+.2f} | {r['ref_mean']:+.2f} ± {r['ref_sd']:.2f} | {100 * r['outside_3sd']:.1f} % |")
    return "\n".join(lines)


def plot_envelope(cycles, grf_n_per_kg: np.ndarray, path) -> None:
    """PNG: every cycle of each activity (rows) — hip, knee, ankle moment, vertical and fore-aft force
    (columns) — with the reference bands of the peaks (mean ± 3 SD, widest over the activity's bins)
    drawn over the features' windows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pdckd.io import atomic_savefig

    g = plate_frame_grf(cycles, np.asarray(grf_n_per_kg) / GRAVITY)
    acts = sorted(int(x) for x in np.unique(cycles.activity))
    cols = [("hip moment", "moment", 0), ("knee moment", "moment", 1), ("ankle moment", "moment", 2),
            ("vertical GRF (ramps: normal)", "grf", 1), ("fore-aft GRF (ramps: shear)", "grf", 0)]
    fig, axes = plt.subplots(len(acts), len(cols), figsize=(3.2 * len(cols), 2.3 * len(acts)), squeeze=False)
    pct = np.linspace(0, 100, SEQ_LEN)
    for r, a in enumerate(acts):
        name, sel = ACTIVITIES[a], cycles.activity == a
        bins = REFERENCE[name][1]
        for c, (title, q, col) in enumerate(cols):
            ax = axes[r, c]
            src = cycles.y[sel, :, col] if q == "moment" else g[sel, :, col]
            ax.plot(pct, src.T, color="0.2", lw=0.3, alpha=0.25)
            for f in FEATURES:
                if f.quantity != q or f.column != col:
                    continue
                lo = min(ref[f.name][0] - 3 * ref[f.name][1] for _, _, ref, _ in bins)
                hi = max(ref[f.name][0] + 3 * ref[f.name][1] for _, _, ref, _ in bins)
                ax.fill_between(f.window, lo, hi, color="tab:green" if f.kind == "max" else "tab:blue", alpha=0.18, lw=0)
            if r == 0:
                ax.set_title(title + (" (N·m/kg)" if q == "moment" else " (BW)"), fontsize=9)
            if c == 0:
                ax.set_ylabel(name, fontsize=9)
            ax.tick_params(labelsize=7)
    fig.suptitle("every cycle against the reference peak bands (mean ± 3 SD; green: max, blue: min)", fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def label_spectrum(cfg, trials, *, band_hz: tuple[float, ...] = (6.0, 10.0)) -> list[dict]:
    """What the labels' 6 Hz pipeline removes: for each (subject, activity) trial, the share of each
    joint's moment power (Welch, steady strides) above each frequency of ``band_hz``, for the raw
    inverse dynamics of the body (unfiltered kinematics and force) and for the labels.

    Real joint moments carry little power above ~6 Hz (Winter 2009 §3.4: 99 % of walking kinematics'
    power lies below it), so a raw share of several percent marks content a lab would not see."""
    from scipy.signal import welch

    from . import dynamics as dyn
    from . import synthetic as S

    out = []
    for subj_i, act in trials:
        subj = S.sample_subject(cfg, subj_i)
        stream, _, steady, it = S.simulate_trial_internals(cfg, subj, ACTIVITIES.index(act))
        raw = dyn.newton_euler(it.leg, it.motion, it.grf, it.cop_foot).schema_moments(subj.mass)
        part = (stream.t >= steady[0]) & (stream.t < steady[-1])
        row = {"subject": subj_i, "activity": act}
        for name, y in (("raw", raw[part]), ("labels", stream.torque[part].astype(np.float64))):
            f, p = welch(y - y.mean(0), fs=cfg.fs, nperseg=512, axis=0)  # (F,), (F, 3)
            for hz in band_hz:
                row[f"{name}_above_{hz:g}hz"] = (p[f > hz].sum(0) / p.sum(0)).tolist()  # per joint
        out.append(row)
    return out
