"""The per-sample work of many wearers in one tick as array operations ("lanes"): checks,
heel-strike state machine, phase-grid interpolation. Used by MultiStreamEstimator.

    run_lanes(streams, staged, T (G, n) float64, X (G, n, C)) -> None   (fills ``staged``)

Why: after the model calls were batched (issue 14) each wearer's per-sample Python (a state
machine step and a grid check per sample, ~5-10 µs) was the larger cost of a tick. Here the G
wearers of a tick whose packets have the same length n are processed column by column: sample j
of a block is handled at once: (G, n) arrays, running maxima/minima along time, grid times of the
whole block. The Python cost of a tick is a few dozen numpy calls plus ~5 µs per wearer
(gathering and writing back its state), nearly independent of n.

Contract: bitwise the results of each wearer's own StreamingEstimator. Every float operation is
the scalar code's, in the same order, on the same IEEE types (float64 for times and the detector,
the samples' dtype for the grid interpolation, as numpy's weak-scalar rule makes the scalar code
do; maxima and minima are exact), so equal inputs give equal bits. The transitions are not
duplicated: a wearer whose block holds any state change of the detector (SEEK -> PEAK, the
crossing PEAK -> TROUGH, a confirmed candidate, a stale history) or the end of its phase clock
is left untouched and handed back (``run_lanes`` returns it) to its own ``_ingest``. With about
three transitions per ~220-sample stride, ~15 % of the wearers of a 10-sample tick take that
path; everything else (tracking the state, grid steps, per-sample references) is array work.

State lives in the StreamingEstimator objects between ticks (gathered into arrays at the start of
a tick, written back at its end: ~3 µs per wearer), so every other use of a stream (faults,
calibration, reset, ``counts``) keeps working unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .faults import sample_status
from .phase_stepper import HELD
from .segmentation import PEAK, SEEK, TROUGH

NO_REF = -2  # stepper reference "no estimate" (None in PhaseStepper); HELD is -1, step indices >= 0
NO_SAMPLE = -3  # per-sample record slot without an estimate


def all_good(streams, T: np.ndarray, X: np.ndarray, limits: np.ndarray, max_gap: float) -> np.ndarray:
    """(G,) bool: StreamingEstimator._all_good for each wearer at once (no fault in progress is the
    caller's precondition). T (G, n) float64, X (G, n, C). Does not update any state."""
    G, n = T.shape
    last = np.array([np.nan if s._last_t is None else s._last_t for s in streams])  # (G,)
    d0 = T[:, 0] - last
    ok = np.isnan(last) | ((0.0 < d0) & (d0 <= max_gap))
    if n > 1:
        d = T[:, 1:] - T[:, :-1]  # (G, n-1)
        ok &= (d.min(axis=1) > 0.0) & (d.max(axis=1) <= max_gap)  # False for NaN too
    else:
        ok &= np.isfinite(T[:, 0])
    ok &= (np.abs(X) < limits).all(axis=(1, 2))  # NaN < limit is False: covers NaN, inf, saturation
    return ok



def _opt(v, i, default=0.0):
    return default if v is None else v[i]


def cnt_all(G: int, act: np.ndarray, cnt: np.ndarray) -> np.ndarray:
    out = np.zeros(G, np.int64)
    out[act] = cnt
    return out


@dataclass
class LaneSteps:
    """What ``run_lanes`` leaves for the tick's model call and for ``finish``: the kept wearers
    (positions ``pos`` (G,) in the streams given), their per-sample references (G, n) (this push's
    step index, HELD, or NO_SAMPLE) and phases, and the grid steps as model rows: ``x`` (K, R, C)
    float32 (zero past a row's length), ``lens`` (R,) int32 >= 1, ``h`` (L, R, H) the rows' states;
    ``step_row`` (G,) a wearer's row (-1: none), ``cnt`` (G,) its steps."""

    pos: np.ndarray
    T: np.ndarray
    per_ref: np.ndarray | None
    per_ph: np.ndarray | None
    step_row: np.ndarray | None
    cnt: np.ndarray | None
    x: np.ndarray | None
    lens: np.ndarray | None
    h: np.ndarray | None


def finish(ls: LaneSteps, streams: list, y: np.ndarray | None, h_out: np.ndarray | None) -> list:
    """PushResults of the kept wearers, in ``ls.pos`` order, from the model call's outputs for the
    lanes' rows (y (K, R, J), h_out (L, R, H)); updates each stepper's held output and state as
    PhaseStepper.finish and run_tapes do. A kept wearer had no transition: no cycle, event or heel
    strike, so only its per-sample estimates remain."""
    from .streaming import PushResult, SampleEstimates

    G = ls.pos.size
    if ls.per_ref is None:  # cycles only
        return [PushResult([], [], [], None) for _ in range(G)]
    ests = [streams[g] for g in ls.pos.tolist()]
    sps = [e._stepper for e in ests]
    J = sps[0].held.shape[0]
    K = 0 if y is None else y.shape[0]
    Y = np.empty((G, K + 1, J), np.float32)  # (G, K+1, J): this push's outputs per wearer, then the held one
    Y[:, K] = np.stack([sp.held for sp in sps])
    rows = np.flatnonzero(ls.step_row >= 0)
    if rows.size:
        Y[rows, :K] = y.transpose(1, 0, 2)  # rows are in wearer order
    ref = np.where(ls.per_ref == HELD, K, ls.per_ref)  # (G, n)
    tq = Y[np.arange(G)[:, None], np.maximum(ref, 0)]  # (G, n, J)
    has = ls.per_ref != NO_SAMPLE
    full, empty = has.all(axis=1).tolist(), (~has).all(axis=1).tolist()
    cnt, srow = ls.cnt.tolist(), ls.step_row.tolist()
    e_t, e_y, e_p, e_s = np.empty(0), np.empty((0, J), np.float32), np.empty(0), np.empty(0, "<U9")
    out = []
    for i, sp in enumerate(sps):
        if cnt[i]:
            sp.held = Y[i, cnt[i] - 1]  # a view: Y is this tick's own array and is never written again
            sp.tape.h = h_out[:, srow[i]]
        if empty[i]:
            se = SampleEstimates(e_t, e_y, e_p, e_s)
        else:
            ti, yi, pi = (ls.T[i], tq[i], ls.per_ph[i]) if full[i] else (ls.T[i][has[i]], tq[i][has[i]], ls.per_ph[i][has[i]])
            # no cycle ends in an array-path block: every sample carries the last emitted cycle's status,
            # withheld under the "withhold" policy, as StreamingEstimator._complete does
            labels, hold = sample_status(ti, [], ests[i]._last_status)
            if ests[i].policy == "withhold" and hold.any():
                yi = np.where(hold[:, None], np.float32(np.nan), yi)
            se = SampleEstimates(ti, yi, pi, labels)
        out.append(PushResult([], [], [], se))
    return out


def run_lanes(streams: list, staged: list, T: np.ndarray, X: np.ndarray) -> "tuple[list[int], LaneSteps | None]":
    """Process one block (n <= config.block samples) of each of G wearers that passed ``all_good``.

    streams: G StreamingEstimators (same config, same model); staged: their _Staged of this push;
    T (G, n) float64 s; X (G, n, C) raw samples (one dtype). Returns the positions of the wearers
    whose block holds a state transition (untouched, for the caller to run through ``_ingest``)
    and a LaneSteps for the others (None if none is left): their grid steps go into the tick's
    model call, then ``finish`` makes their results. Every kept wearer's state is then as if its
    own ``_ingest`` and ``_complete`` had run. Precondition: every stream's fault is None.
    """
    G, n = T.shape
    s0 = streams[0]
    cfg = s0._det.cfg
    L1 = float(s0.estimator.seq_len - 1)
    cal = [s.calibration for s in streams]
    if any(c is not None for c in cal):  # per wearer: its own rotations; the detector sees calibrated data
        X = X.copy() if X.dtype == np.float64 else X.astype(np.result_type(X.dtype, np.float32))
        for g, c in enumerate(cal):
            if c is not None:
                X[g] = c.apply(X[g])
    S = cfg.sign * X[:, :, s0._g].astype(np.float64)  # (G, n) detector input, as update() computes it
    tl = T[:, -1]

    # ---- detector: SEEK -> PEAK -> TROUGH within the block as array ops; a confirmation falls back
    dets = [s._det for s in streams]
    A = np.array([(d._state, d._pk, d._pk_t, d._cross_t, d._zc_t, d._min, d._min_t, d._thr,
                   d._last_peak_t if d._peaks else np.inf, d._prev is not None, _opt(d._prev, 0), _opt(d._prev, 1),
                   d._before is not None, _opt(d._before, 0), _opt(d._before, 1),
                   d._after is not None, _opt(d._after, 0), _opt(d._after, 1)) for d in dets], np.float64).T  # (18, G)
    st, pk, pk_t, cross_t, zc_t, mn, mn_t, thr, last_pk_t = A[:9]
    prev_ok, prev_t, prev_s = A[9] > 0, A[10], A[11]
    bef_ok, bef_t, bef_s, aft_ok, aft_t, aft_s = A[12] > 0, A[13], A[14], A[15] > 0, A[16], A[17]
    cols, r = np.arange(n), np.arange(G)
    seek = st == SEEK
    trans = seek & (tl - last_pk_t > cfg.stale_s)  # a stale history (conservative: t increases in the block)
    # SEEK: the first sample above the threshold starts a swing peak
    over = S > thr[:, None]
    j1 = np.where(over.any(axis=1), over.argmax(axis=1), n)
    go = seek & (j1 < n)
    j1c = np.minimum(j1, n - 1)
    pk = np.where(go, S[r, j1c], pk)
    pk_t = np.where(go, T[r, j1c], pk_t)
    st = np.where(go, PEAK, st)
    a = np.where(go, j1 + 1, 0)  # first column of the current state's segment
    # PEAK: running maximum; the first sample at or below crossing_level x peak ends the swing
    inp = st == PEAK
    seg = inp[:, None] & (cols >= a[:, None])
    Sp = np.where(seg, S, -np.inf)
    M = np.maximum.accumulate(np.concatenate([pk[:, None], Sp], axis=1), axis=1)  # (G, n+1): M[:, c] up to column c-1
    crossm = seg & (S <= cfg.crossing_level * M[:, 1:])
    j2 = np.where(crossm.any(axis=1), crossm.argmax(axis=1), n)
    crossed = j2 < n
    newmax = seg & (cols < j2[:, None]) & (Sp > M[:, :-1])
    jm = np.where(newmax, cols, -1).max(axis=1)
    pk_t = np.where(jm >= 0, T[r, np.maximum(jm, 0)], pk_t)
    pk = np.where(inp, M[r, j2], pk)  # the peak up to the crossing (or the block's end)
    j2c = np.minimum(j2, n - 1)
    lv = cfg.crossing_level * pk
    first = j2c == 0  # the sample before the crossing: the detector's stored one, else the block's
    pv_ok = np.where(first, prev_ok, True)
    pv_t = np.where(first, prev_t, T[r, j2c - 1])
    pv_s = np.where(first, prev_s, S[r, j2c - 1])
    tc, sc = T[r, j2c], S[r, j2c]
    with np.errstate(divide="ignore", invalid="ignore"):
        zc = pv_t + (tc - pv_t) * (pv_s - lv) / (pv_s - sc)  # as update(): linear between the samples
    zc_t = np.where(crossed, np.where(pv_ok & (pv_s > lv), zc, tc), zc_t)
    cross_t, mn, mn_t = np.where(crossed, tc, cross_t), np.where(crossed, sc, mn), np.where(crossed, tc, mn_t)
    bef_ok, bef_t, bef_s = np.where(crossed, pv_ok, bef_ok), np.where(crossed, pv_t, bef_t), np.where(crossed, pv_s, bef_s)
    aft_ok = aft_ok & ~crossed
    st = np.where(crossed, TROUGH, st)
    a = np.where(crossed, j2 + 1, a)
    # TROUGH: running minimum; a confirmation (rise above it, or the window's end) falls back
    it = st == TROUGH
    seg = it[:, None] & (cols >= a[:, None])
    Sq = np.where(seg, S, np.inf)
    Mn = np.minimum.accumulate(np.concatenate([mn[:, None], Sq], axis=1), axis=1)  # (G, n+1)
    conf = seg & ((S >= Mn[:, 1:] + cfg.rise) | (T - cross_t[:, None] > cfg.trough_window_s))
    trans |= conf.any(axis=1)
    newmin = seg & (Sq < Mn[:, :-1])
    jn = np.where(newmin, cols, -1).max(axis=1)
    has = jn >= 0
    jnc = np.maximum(jn, 0)
    mn, mn_t = np.where(has, S[r, jnc], mn), np.where(has, T[r, jnc], mn_t)
    bfirst = jnc == 0
    bef_ok = np.where(has, np.where(bfirst, prev_ok, True), bef_ok)
    bef_t = np.where(has, np.where(bfirst, prev_t, T[r, jnc - 1]), bef_t)
    bef_s = np.where(has, np.where(bfirst, prev_s, S[r, jnc - 1]), bef_s)
    # the sample after the last minimum; with no new minimum, the segment's first sample if none was held
    ja = np.where(has, jnc + 1, np.where(aft_ok, n, a))
    set_a = it & (ja < n)
    jac = np.minimum(ja, n - 1)
    aft_t, aft_s = np.where(set_a, T[r, jac], aft_t), np.where(set_a, S[r, jac], aft_s)
    aft_ok = np.where(it & has, set_a, aft_ok | set_a)

    sps = [s._stepper for s in streams] if s0._stepper is not None else None
    if sps is not None:
        B = np.array([(sp._t0 is not None, 0.0 if sp._t0 is None else sp._t0, sp._k,
                       NO_REF if sp._y is None else sp._y, sp.duration, sp._prev is not None,
                       -np.inf if sp._prev is None else sp._prev[0], sp.tape.n) for sp in sps], np.float64).T
        sa, t0, kk, yref, dur, sp_ok, sp_t, tn = B[0] > 0, B[1], B[2], B[3], B[4], B[5] > 0, B[6], B[7]
        trans |= sa & (tl - t0 > sps[0].max_cycle_s)  # the phase clock runs out in this block
        trans |= tn != 0  # a tape with steps already recorded (not in a tick: pushes clear them)
        for g, sp in enumerate(sps):
            if sp._prev is not None and sa[g] and sp._prev[1].dtype != X.dtype:  # mixed dtypes: scalar
                trans[g] = True
    back = np.flatnonzero(trans)
    keep = np.flatnonzero(~trans)
    if keep.size == 0:
        return back.tolist(), None
    if back.size:  # the lanes go on with the wearers that stay
        k_ = keep
        T, X, S, tl = T[k_], X[k_], S[k_], tl[k_]
        if sps is not None:
            sa, t0, kk, yref, dur, sp_ok, sp_t, tn = (a[k_] for a in (sa, t0, kk, yref, dur, sp_ok, sp_t, tn))
    G = keep.size
    tll = tl.tolist()
    for i, g in enumerate(keep.tolist()):  # counts, clock and ring buffer, as _ingest's fast path
        s = streams[g]
        c = s.counts
        c["samples"] += n
        c["accepted"] += n
        s._last_t = tll[i]
        r = s._ring
        h = r._head
        if h + n <= r.capacity:  # RingBuffer.append, inlined for the common case
            r._t[h:h + n] = T[i]
            r._x[h:h + n] = X[i]
            r._head = (h + n) % r.capacity
            r._len = min(r._len + n, r.capacity)
        else:
            r.append(T[i], X[i])

    # ---- detector write-back
    V = np.stack([st, pk, pk_t, cross_t, zc_t, mn, mn_t, bef_t, bef_s, aft_t, aft_s])[:, keep].T.tolist()
    F = np.stack([bef_ok, aft_ok])[:, keep].T.tolist()
    Tl = T.tolist()
    last_s = S[:, -1].tolist()
    only_prev = (seek & ~go)[keep].tolist()  # stayed in SEEK all block: nothing but the previous sample changed
    for i, g in enumerate(keep.tolist()):
        d = dets[g]
        d._prev = (Tl[i][-1], last_s[i])
        if only_prev[i]:
            continue
        v, f = V[i], F[i]
        d._state, d._pk, d._pk_t, d._cross_t, d._zc_t, d._min, d._min_t = int(v[0]), v[1], v[2], v[3], v[4], v[5], v[6]
        d._before = (v[7], v[8]) if f[0] else None
        d._after = (v[9], v[10]) if f[1] else None

    if sps is None:
        return back.tolist(), LaneSteps(keep, T, None, None, None, None, None, None, None)
    # ---- phase stepper: every grid time t0 + k * D / (seq_len - 1) up to the block's last sample
    act = np.flatnonzero(sa)  # positions (in the kept wearers) with a running phase clock
    per_ref = np.full((G, n), NO_SAMPLE, np.int64)  # (G, n) tape reference per sample
    per_ph = np.zeros((G, n))  # (G, n) phase per sample
    if act.size:
        ta, ka, t0a, da = T[act], kk[act], t0[act], dur[act]  # (m, n), (m,) ...
        tla = tl[act]
        nmax = int(np.max(np.floor((tla - t0a) * L1 / da) - ka)) + 3  # grid steps a block can hold, with margin
        K = max(nmax, 1)
        kg = ka[:, None] + np.arange(K)  # (m, K) grid indices
        tg = t0a[:, None] + kg * da[:, None] / L1  # (m, K) as _grid_time
        valid = tg <= tla[:, None]
        cnt = valid.sum(axis=1)  # (m,) steps taken in this block
        # the sample that takes grid step k: the first with t >= tg (the previous one took all <= its t)
        si = (ta[:, None, :] < tg[:, :, None]).sum(axis=2)  # (m, K) in 0..n (n: beyond, invalid)
        si = np.minimum(si, n - 1)
        # previous sample of si: si - 1 in the block, or the stepper's stored one for si = 0
        Xa = X[act]  # (m, n, C)
        zero = np.zeros(X.shape[2], X.dtype)
        PX = np.stack([zero if sps[g]._prev is None else sps[g]._prev[1] for g in keep[act].tolist()])  # (m, C)
        Xe = np.concatenate([PX[:, None], Xa], axis=1)  # (m, n+1, C)
        Te = np.concatenate([sp_t[act][:, None], ta], axis=1)  # (m, n+1)
        pok = np.concatenate([sp_ok[act][:, None], np.ones((act.size, n), bool)], axis=1)  # (m, n+1)
        r = np.arange(act.size)[:, None]
        xi, px = Xa[r, si], Xe[r, si]  # (m, K, C) the sample, the one before
        ti, pt, ok = ta[r, si], Te[r, si], pok[r, si]  # (m, K)
        with np.errstate(divide="ignore", invalid="ignore"):
            w = ((tg - pt) / (ti - pt)).astype(X.dtype)  # float64 as in advance(); a float times a float32
        xg = px + w[:, :, None] * (xi - px)  # array is float32 (numpy's weak-scalar rule), as there
        held = ok & (tg <= pt)
        xg = np.where(held[:, :, None], px, xg)  # grid point at/before the previous sample
        xg = np.where(ok[:, :, None], xg, xi)  # no previous sample: the sample itself
        # per sample: steps taken up to and including it; its reference is the last of them
        upto = np.cumsum(np.eye(n + 1, n, dtype=np.int64)[np.where(valid, si, n)].sum(axis=1), axis=1)  # (m, n)
        ya = yref[act].astype(np.int64)
        # references: this push's step index (0..cnt-1), HELD (-1: the output held from earlier), or none
        refs = np.where(upto > 0, upto - 1, np.where(ya == NO_REF, NO_SAMPLE, HELD)[:, None])
        per_ref[act] = refs
        per_ph[act] = np.maximum(ka[:, None] + upto - 1, 0) / L1
        cl = cnt.tolist()
        rows = [i for i, c in enumerate(cl) if c]  # positions in act with grid steps: rows of the model call
        for i, g in enumerate(keep[act].tolist()):
            sp = sps[g]
            if cl[i]:
                sp._k += cl[i]
                sp._y = HELD  # after the call the newest output is held (PhaseStepper.finish)
            sp._prev = (Tl[act[i]][-1], Xa[i, -1])
        step_row = np.full(G, -1)
        if rows:
            ra = np.asarray(rows)
            step_row[act[ra]] = np.arange(ra.size)
            xs = np.where(valid[ra, :, None], xg[ra], 0).astype(np.float32)  # (R, K, C): cast as StepTape.add; padding 0
            lanes_x = np.ascontiguousarray(xs.transpose(1, 0, 2))  # (K, R, C) time-major, the model's layout
            lanes_h = np.stack([sps[g].tape.h for g in keep[act[ra]].tolist()], axis=1)  # (L, R, H)
            return back.tolist(), LaneSteps(keep, T, per_ref, per_ph, step_row, cnt_all(G, act, cnt), lanes_x,
                                            cnt[ra].astype(np.int32), lanes_h)
    return back.tolist(), LaneSteps(keep, T, per_ref, per_ph, np.full(G, -1), np.zeros(G, np.int64), None, None, None)
