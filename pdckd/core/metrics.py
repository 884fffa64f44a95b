"""Evaluation metrics, per joint, defined once (paper §4.1; docs/design.md §6). Numpy in, numpy out.

Inputs are torques ``(N, T, J)`` in N·m/kg (N cycles, T time steps, J joints). Unless stated,
a metric pools all N·T points of a joint (one value per joint over the evaluated set):

* R²    = 1 − Σ(τ − τ̂)² / Σ(τ − τ̄)², τ̄ the pooled mean of the target (can be < 0).
* RMSE  = sqrt(mean (τ̂ − τ)²), N·m/kg.
* NRMSE = 100 · RMSE / (max τ − min τ), % of the target's range over all cycles and time steps.
* PCC   = Pearson correlation of the pooled τ̂ and τ.
* Peak Error: per cycle n and joint j the extremum is t* = argmax_t |τ(n, t, j)| of the TRUE torque
  (first index on ties); the error is |τ̂(n, t*, j) − τ(n, t*, j)|. Reported as the mean and the
  max over cycles.
* PCE (physical-consistency error): the residual RMS of the Newton–Euler consistency equation
  τ̂ ≈ e_zᵀ(I ω̇ + ω × (I ω)) + gᵀĝ (pdckd.core.physics), with the physics parameters FITTED, per joint,
  by linear least squares over all the evaluated cycles and time steps: τ_dyn is linear in the 6
  entries of a symmetric I and the 3 gravity coefficients, Φ (N·T, 9) from the IMU alone (same SG
  kinematics and gravity direction as training). PCE = RMS(τ̂ − Φθ̂) = ‖(1 − H)τ̂‖/√(NT), H the hat
  matrix of Φ. Φ does not depend on the model, so every model (teacher, M0–M3, baselines) is held to
  the same best-fitting rigid body and PCE is comparable across them: it measures the part of a
  prediction that no rigid-body model of the distal segment can explain. ``pce_target`` is the same
  quantity for the labels (the floor set by the data, e.g. by ground-reaction forces).

Undefined cases (zero variance of target or prediction, zero target range) give NaN, never a guess.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from pdckd.data.dataset import CONDITIONS
from pdckd.errors import DataError
from pdckd.schema import CHANNELS, JOINTS
from pdckd.sensors import physics_joints, segments_of

from .physics import REGRESSOR_NAMES, joint_kinematics, newton_euler_regressors

__all__ = ["r2", "rmse", "nrmse", "pcc", "peak_index", "peak_error", "pce_fit", "pce", "evaluate", "by_condition",
           "SPEED_EDGES", "subject_bootstrap_r2", "BOOTSTRAP_RESAMPLES"]


def _arr(a, name: str, *, allow_nan: bool = False) -> np.ndarray:
    """float64 copy of a real array; NaN/inf refused (``allow_nan``: NaN allowed, inf still refused)."""
    a = np.asarray(a)
    if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
        raise DataError(f"{name} must be a real numeric array, got dtype {a.dtype}")
    a = a.astype(np.float64)
    if np.isinf(a).any() if allow_nan else not np.isfinite(a).all():
        raise DataError(f"{name} contains {'inf' if allow_nan else 'NaN/inf'}")
    return a


def _pair(pred, target, ndim: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    p, t = _arr(pred, "pred"), _arr(target, "target")
    if p.shape != t.shape:
        raise DataError(f"pred and target shapes differ: {p.shape} vs {t.shape}")
    if ndim is not None and p.ndim != ndim:
        raise DataError(f"expected (N, T, J) torques, got shape {p.shape}")
    if p.ndim < 2 or p.size == 0:
        raise DataError(f"expected torques (..., J) with at least one point, got shape {p.shape}")
    J = p.shape[-1]
    return p.reshape(-1, J), t.reshape(-1, J)  # (M, J) pooled points


def _div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    out = np.full(np.shape(num), np.nan)
    ok = den > 0
    out[ok] = num[ok] / den[ok]
    return out


def r2(pred, target) -> np.ndarray:
    """Coefficient of determination per joint (J,), pooled over cycles and time."""
    p, t = _pair(pred, target)
    ss_res = ((t - p) ** 2).sum(0)
    ss_tot = ((t - t.mean(0)) ** 2).sum(0)
    return 1.0 - _div(ss_res, ss_tot)


def rmse(pred, target) -> np.ndarray:
    """Root mean square error per joint (J,), N·m/kg."""
    p, t = _pair(pred, target)
    return np.sqrt(((p - t) ** 2).mean(0))


def nrmse(pred, target) -> np.ndarray:
    """RMSE as % of the target range (max − min over all cycles and time steps), per joint (J,)."""
    _, t = _pair(pred, target)
    return 100.0 * _div(rmse(pred, target), t.max(0) - t.min(0))


def pcc(pred, target) -> np.ndarray:
    """Pearson correlation of pooled prediction and target, per joint (J,)."""
    p, t = _pair(pred, target)
    pc, tc = p - p.mean(0), t - t.mean(0)
    r = _div((pc * tc).sum(0), np.sqrt((pc ** 2).sum(0) * (tc ** 2).sum(0)))
    return np.clip(r, -1.0, 1.0)  # rounding can overshoot |r| = 1 by an ulp; NaN stays NaN


def peak_index(target) -> np.ndarray:
    """(N, J) time index of each cycle's torque extremum: argmax_t |τ_true| (first on ties)."""
    t = _arr(target, "target")
    if t.ndim != 3:
        raise DataError(f"expected (N, T, J) torques, got shape {t.shape}")
    return np.abs(t).argmax(axis=1)


def peak_error(pred, target) -> tuple[np.ndarray, np.ndarray]:
    """Absolute error at each cycle's true extremum; returns (mean over cycles (J,), max (J,))."""
    _pair(pred, target, ndim=3)
    p, t = _arr(pred, "pred"), _arr(target, "target")
    idx = peak_index(t)[:, None, :]  # (N, 1, J)
    err = np.abs(np.take_along_axis(p, idx, 1) - np.take_along_axis(t, idx, 1))[:, 0, :]  # (N, J)
    return err.mean(0), err.max(0)


def _design(x, duration, channels: Sequence[str] | None = None) -> np.ndarray:
    """Newton-Euler design matrix (N, T, J', 9) of the joints with a distal IMU in ``channels``
    (default: schema.CHANNELS; J' = J then)."""
    xa, d = _arr(x, "x"), _arr(duration, "duration")
    w, wd, g = joint_kinematics(torch.from_numpy(xa), torch.from_numpy(d),
                                channels=CHANNELS if channels is None else channels)  # (N, T, J', 3) float64
    return newton_euler_regressors(w, wd, g).numpy()  # (N, T, J', 9)


def _physics_index(channels: Sequence[str] | None) -> list[int]:
    if channels is None or tuple(channels) == CHANNELS:
        return list(range(len(JOINTS)))
    return [JOINTS.index(j) for j in physics_joints(segments_of(channels))]


def _fit(p: np.ndarray, Phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint least squares of p (N, T, J) on Phi (N, T, J, P): residual RMS (J,), θ̂ (J, P)."""
    if Phi.shape[:3] != p.shape:
        raise DataError(f"pred {p.shape} and IMU design {Phi.shape[:3]} must share (N, T, J)")
    J, n_par = p.shape[2], Phi.shape[3]
    if p.shape[0] * p.shape[1] < n_par:
        raise DataError(f"PCE fits {n_par} parameters per joint and needs at least that many points")
    out, theta = np.empty(J), np.empty((J, n_par))
    # A (N*T, 9) is tall and skinny: multi-threaded BLAS only adds hand-off cost, which made each fit
    # far slower on a loaded 2-core machine (measured: docs/results/2026-12-17_docstring_measurements.md#pdckdcoremetrics),
    # so the fit runs single-threaded.
    with threadpool_limits(1):
        for j in range(J):
            A, b = Phi[:, :, j].reshape(-1, n_par), p[:, :, j].reshape(-1)
            theta[j] = np.linalg.lstsq(A, b, rcond=None)[0]
            out[j] = np.sqrt(np.mean((b - A @ theta[j]) ** 2))
    return out, theta


def pce_fit(pred, x, duration, channels: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """PCE per joint (J,) and the fitted parameters θ̂ (J, 9) (order: physics.REGRESSOR_NAMES).

    ``pred`` (N, T, J) N·m/kg, ``x`` (N, T, C) raw IMU in the order of ``channels`` (default the 24
    of schema.CHANNELS), ``duration`` (N,) s. A joint without its distal IMU in ``channels`` has no
    physics model: NaN there.
    """
    p = _arr(pred, "pred")
    if p.ndim != 3:
        raise DataError(f"expected (N, T, J) torques, got shape {p.shape}")
    idx = _physics_index(channels)
    if len(idx) == p.shape[2]:
        return _fit(p, _design(x, duration, channels))
    out, theta = np.full(p.shape[2], np.nan), np.full((p.shape[2], len(REGRESSOR_NAMES)), np.nan)
    if idx:
        out[idx], theta[idx] = _fit(p[..., idx], _design(x, duration, channels))
    return out, theta


def pce(pred, x, duration, channels: Sequence[str] | None = None) -> np.ndarray:
    """Physical-consistency error per joint (J,), N·m/kg (module docstring)."""
    return pce_fit(pred, x, duration, channels)[0]


def evaluate(pred, target, x=None, duration=None, channels: Sequence[str] | None = None) -> dict:
    """All metrics, per joint: ``{"joints": [...], metric: [J floats], ...}`` (JSON-ready).

    Keys: r2, rmse, nrmse, pcc, peak_error_mean, peak_error_max, and with ``x`` and ``duration``
    also pce and pce_target, and pce_swing / pce_swing_target: the same fit restricted to the swing
    samples detected from the IMU (pdckd.core.gate, where the gated physics term applies). A model's
    PCE is read beside the truth's: below it, the prediction is biased towards the rigid body, not better.
    Values are lists in the order of ``joints``. ``channels``: x's sensor set (default the 24 channels);
    a joint without its distal IMU gets pce None (no physics model) and the key ``pce_joints`` lists
    the joints that have one; without a foot IMU there is no swing detection, so pce_swing and
    pce_swing_target are None for every joint.
    """
    _pair(pred, target, ndim=3)
    pe_mean, pe_max = peak_error(pred, target)
    res = {"joints": list(JOINTS[:np.shape(pred)[-1]]), "r2": r2(pred, target), "rmse": rmse(pred, target),
           "nrmse": nrmse(pred, target), "pcc": pcc(pred, target),
           "peak_error_mean": pe_mean, "peak_error_max": pe_max}
    if (x is None) != (duration is None):
        raise DataError("PCE needs both x and duration (or neither)")
    if x is not None:
        idx = _physics_index(channels)
        Phi = _design(x, duration, channels)  # model-independent: built once, used for every prediction
        from .gate import has_gate_channel, swing_mask_np

        ch = CHANNELS if channels is None else tuple(channels)
        sw = swing_mask_np(_arr(x, "x"), ch) if has_gate_channel(ch) else None  # (N, T) bool
        if len(idx) == len(JOINTS):
            res["pce"] = _fit(_arr(pred, "pred"), Phi)[0]
            res["pce_target"] = _fit(_arr(target, "target"), Phi)[0]
            if sw is not None:
                Phi_sw = Phi[sw][:, None]  # (M, 1, J, P)
                res["pce_swing"] = _fit(_arr(pred, "pred")[sw][:, None], Phi_sw)[0]
                res["pce_swing_target"] = _fit(_arr(target, "target")[sw][:, None], Phi_sw)[0]
        else:  # a sensor subset: PCE only where the distal IMU is present
            Phi_sw = Phi[sw][:, None] if sw is not None else None  # (M, 1, J', P)
            for key, a in (("pce", pred), ("pce_target", target)):
                v = np.full(len(JOINTS), np.nan)
                vs = np.full(len(JOINTS), np.nan)
                if idx:
                    v[idx] = _fit(_arr(a, key)[..., idx], Phi)[0]
                    if sw is not None:
                        vs[idx] = _fit(_arr(a, key)[..., idx][sw][:, None], Phi_sw)[0]
                res[key] = v
                res[key.replace("pce", "pce_swing", 1)] = vs
            out = {k: (v if k == "joints" else [None if e != e else float(e) for e in v]) for k, v in res.items()}
            out["pce_joints"] = [JOINTS[i] for i in idx]
            return out
    return {k: (v if k == "joints" else [float(e) for e in v]) for k, v in res.items()}


#: walking-speed bin edges, m/s: slow < 0.8 <= moderate < 1.1 <= typical < 1.4 <= fast
SPEED_EDGES = (0.8, 1.1, 1.4)


def _condition_arrays(src, n: int) -> dict[str, np.ndarray]:
    """{name: (n,) float64} for the conditions ``src`` (GaitCycles-like or a dict) carries."""
    get = src.get if isinstance(src, dict) else (lambda k: getattr(src, k, None))
    out = {}
    for k in CONDITIONS:
        v = get(k)
        if v is None:
            continue
        v = _arr(v, k, allow_nan=True)  # NaN: not stated for that cycle (grouped nowhere)
        if v.shape != (n,):
            raise DataError(f"{k} must be ({n},) (one value per cycle), got {v.shape}")
        out[k] = v
    return out


def _speed_groups(v: np.ndarray) -> list[tuple[dict, np.ndarray]]:
    edges = (-np.inf, *SPEED_EDGES, np.inf)
    bins = np.digitize(v, SPEED_EDGES)  # 0 .. len(SPEED_EDGES); a value on an edge goes to the upper bin
    known = ~np.isnan(v)  # NaN: a cycle whose speed the source does not state (digitize puts it in the last bin)
    return [({"lo": None if np.isinf(edges[b]) else edges[b], "hi": None if np.isinf(edges[b + 1]) else edges[b + 1]},
             (bins == b) & known) for b in range(len(edges) - 1)]


def _value_groups(v: np.ndarray) -> list[tuple[dict, np.ndarray]]:
    r = np.round(v, 6)  # float32 storage noise must not split one condition into two
    return [({"value": float(u)}, r == u) for u in np.unique(r[~np.isnan(r)])]  # NaN: not stated, no group


def by_condition(pred, target, cycles_or_arrays) -> dict:
    """R² per joint, per walking condition: speed bins (edges :data:`SPEED_EDGES` m/s, a value on
    an edge in the upper bin), each incline value and each step-height value.

    ``pred``, ``target``: (N, T, J) N·m/kg; ``cycles_or_arrays``: a GaitCycles (or anything with
    ``speed``/``incline_deg``/``step_height_m`` attributes) or a dict of those (N,) arrays. A
    condition that is absent (None) is left out; so is an empty group. Returns
    ``{"joints": [...], cond: [{"lo"/"hi" or "value", "n_cycles", "r2": [J floats]}, ...]}``.
    R² is pooled over the group's cycles and time steps (as :func:`r2`; NaN if the group's target
    has no variance).
    """
    p, t = _pair(pred, target, ndim=3)
    n = np.shape(pred)[0]
    p, t = p.reshape(n, -1, p.shape[-1]), t.reshape(n, -1, t.shape[-1])  # (N, T, J)
    out: dict = {"joints": list(JOINTS[:p.shape[-1]])}
    for k, v in _condition_arrays(cycles_or_arrays, n).items():
        groups = _speed_groups(v) if k == "speed" else _value_groups(v)
        out[k] = [{**g, "n_cycles": int(m.sum()), "r2": [float(e) for e in r2(p[m], t[m])]}
                  for g, m in groups if m.any()]
    return out


#: resamples of :func:`subject_bootstrap_r2`: the 2.5/97.5 % quantiles of 2,000 draws move by
#: < 0.1 of the interval's own width between bootstrap seeds (Efron & Tibshirani 1993, ch. 13)
BOOTSTRAP_RESAMPLES = 2000


def subject_bootstrap_r2(target, preds: dict, subject, *, n_boot: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                         pairs: tuple[tuple[str, str], ...] = ()) -> dict:
    """95 % percentile intervals of pooled R² per joint, resampling whole subjects (cluster bootstrap).

    Cycles of one subject are correlated (same body, sensors, conditions), so the subject, not the
    cycle, is the unit of resampling: a cycle bootstrap would give intervals as if 3,000 cycles were
    3,000 independent walkers. Each draw takes S subjects with replacement and pools their cycles'
    sufficient statistics (n, Σy, Σy², Σ(y − ŷ)² per subject and joint), so R² is exactly the pooled
    R² of :func:`r2` on the resampled set. ``pairs`` (a, b): the interval of R²(a) − R²(b) on the same
    draws (the paired form: both models see the same subjects in every draw).

    Args:
        target: (N, T, J) N·m/kg; preds: name -> (N, T, J); subject: (N,) ids.
    Returns:
        ``{"n_subjects", "n_boot", "seed", name: {"lo": [J], "hi": [J], "width": [J]}, "a-b": {...}}``.
    Raises:
        DataError: shapes that differ, fewer than 2 subjects.
    """
    t = _arr(target, "target")
    subj = np.asarray(subject)
    if t.ndim != 3 or subj.shape != (t.shape[0],):
        raise DataError(f"subject_bootstrap_r2: need target (N, T, J) and subject (N,), got {t.shape}, {subj.shape}")
    ids, inv = np.unique(subj, return_inverse=True)
    S = ids.size
    if S < 2:
        raise DataError(f"subject_bootstrap_r2: need at least 2 subjects, got {S}")

    def per_subject(a: np.ndarray) -> np.ndarray:  # (N, T, J) -> (S, J) sums over each subject's cycles and time
        out = np.zeros((S, a.shape[-1]))
        np.add.at(out, inv, a.sum(1))
        return out

    n = per_subject(np.ones_like(t))
    sy, syy = per_subject(t), per_subject(t * t)
    sse = {}
    for name, p in preds.items():
        pa = _arr(p, f"preds[{name!r}]")
        if pa.shape != t.shape:
            raise DataError(f"subject_bootstrap_r2: preds[{name!r}] {pa.shape} vs target {t.shape}")
        sse[name] = per_subject((pa - t) ** 2)
    rng = np.random.default_rng([seed, 20])
    W = np.stack([np.bincount(rng.integers(0, S, S), minlength=S) for _ in range(n_boot)]).astype(np.float64)  # (B, S)
    N, Y, YY = W @ n, W @ sy, W @ syy  # (B, J)
    sst = YY - Y * Y / N
    boot = {name: 1.0 - (W @ e) / sst for name, e in sse.items()}  # (B, J) each

    def interval(v: np.ndarray) -> dict:
        lo, hi = np.quantile(v, [0.025, 0.975], axis=0)
        return {"lo": [float(e) for e in lo], "hi": [float(e) for e in hi], "width": [float(e) for e in hi - lo]}

    out: dict = {"n_subjects": int(S), "n_boot": int(n_boot), "seed": int(seed)}
    out.update({name: interval(v) for name, v in boot.items()})
    for a, b in pairs:
        out[f"{a}-{b}"] = interval(boot[a] - boot[b])
    return out
