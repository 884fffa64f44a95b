"""The per-sample work of many wearers in one tick as array operations ("lanes"): checks,
heel-strike state machine, phase-grid interpolation. Used by MultiStreamEstimator.

    run_lanes(streams, staged, T (G, n) float64, X (G, n, C)) -> None   (fills ``staged``)

Why: after the model calls were batched (issue 14) each wearer's per-sample Python (a state
machine step and a grid check per sample, ~5-10 µs) was the larger cost of a tick. Here the G
wearers of a tick whose packets have the same length n are processed column by column: sample j
of every wearer is one array operation per state-machine branch, so the Python cost of a tick
is ~n x (a few dozen numpy calls), nearly independent of G.

Contract: bitwise the results of each wearer's own StreamingEstimator. Every float operation is
the scalar code's, in the same order, on the same IEEE types (float64 for times and the detector,
the samples' dtype for the grid interpolation, as numpy's weak-scalar rule makes the scalar code
do), so equal inputs give equal bits. The rare, branchy transitions are not duplicated: a wearer
whose next sample would confirm a heel-strike candidate (TROUGH -> SEEK, then ``_accept``) or
clear a stale swing history leaves the lanes *before* that sample; its state is written back to
its StreamingEstimator and that wearer's scalar loop finishes the block (``_process_samples``).
So the lanes handle only SEEK / PEAK / TROUGH tracking, the PEAK -> TROUGH crossing, phase-clock
expiry and grid steps; heel strikes, cycles and stepper restarts stay in one place.

State lives in the StreamingEstimator objects between ticks (gathered into arrays at the start of
a tick, written back at its end: ~3 µs per wearer), so every other use of a stream (faults,
calibration, reset, ``counts``) keeps working unchanged.
"""

from __future__ import annotations

import numpy as np

from .segmentation import PEAK, SEEK, TROUGH

NO_REF = -2  # stepper reference "no estimate" (None in PhaseStepper); HELD is -1, tape indices >= 0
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


def run_lanes(streams: list, staged: list, T: np.ndarray, X: np.ndarray) -> None:
    """Process one block (n <= config.block samples) of each of G wearers that passed ``all_good``.

    streams: G StreamingEstimators (same config, same model); staged: their _Staged of this push;
    T (G, n) float64 s; X (G, n, C) raw samples (one dtype). Afterwards each wearer's state is as
    if its own ``_ingest`` had run on the block; ``staged[g]`` holds its events, heel strikes,
    pending cycles and, in per-sample mode, ``per_arrays`` (or ``per`` for a wearer that left the
    lanes). Precondition: every stream's fault is None and ``_last_t`` may be set to T[:, -1].
    """
    G, n = T.shape
    s0 = streams[0]
    cfg = s0._det.cfg
    L1 = float(s0.estimator.seq_len - 1)
    for g, s in enumerate(streams):  # counts and clock, as _ingest's fast path
        s.counts["samples"] += n
        s.counts["accepted"] += n
        s._last_t = float(T[g, -1])
    # calibration (per wearer: its own rotations), then the ring buffer
    if any(s.calibration is not None for s in streams):
        X = X.copy() if X.dtype == np.float64 else X.astype(np.result_type(X.dtype, np.float32))
        for g, s in enumerate(streams):
            if s.calibration is not None:
                X[g] = s.calibration.apply(X[g])
    for g, s in enumerate(streams):
        s._ring.append(T[g], X[g])
    S = cfg.sign * X[:, :, s0._g].astype(np.float64)  # (G, n) detector input, as update() computes it

    # ---- gather: detector state (G,) arrays
    dets = [s._det for s in streams]
    rows = [(d._state, d._pk, d._pk_t, d._cross_t, d._zc_t, d._min, d._min_t, d._thr, d._last_peak_t,
             bool(d._peaks), d._prev is not None, _opt(d._prev, 0), _opt(d._prev, 1),
             d._before is not None, _opt(d._before, 0), _opt(d._before, 1),
             d._after is not None, _opt(d._after, 0), _opt(d._after, 1)) for d in dets]
    A = np.array(rows, np.float64).T  # (19, G)
    st = A[0].astype(np.int64)
    pk, pk_t, cross_t, zc_t, mn, mn_t, thr, last_pk_t = (A[i].copy() for i in range(1, 9))
    has_peaks = A[9] > 0
    prev_ok, prev_t, prev_s = A[10] > 0, A[11].copy(), A[12].copy()
    bef_ok, bef_t, bef_s = A[13] > 0, A[14].copy(), A[15].copy()
    aft_ok, aft_t, aft_s = A[16] > 0, A[17].copy(), A[18].copy()

    alive = np.ones(G, bool)
    start_at = np.full(G, n)  # column where a wearer's scalar loop takes over (n: never)
    sps = [s._stepper for s in streams] if s0._stepper is not None else None
    if sps is not None:
        srows = [(sp._t0 is not None, 0.0 if sp._t0 is None else sp._t0, sp._k,
                  NO_REF if sp._y is None else sp._y, sp.duration, sp._prev is not None,
                  _opt(sp._prev, 0), sp.tape.n) for sp in sps]
        B = np.array(srows, np.float64).T  # (8, G)
        sa, t0, kk, yref, dur = B[0] > 0, B[1].copy(), B[2].astype(np.int64), B[3].astype(np.int64), B[4].copy()
        sp_ok, sp_t, tn = B[5] > 0, B[6].copy(), B[7].astype(np.int64)
        PX = np.zeros((G, X.shape[2]), X.dtype)  # (G, C) the stepper's previous sample
        for g, sp in enumerate(sps):
            if sp._prev is not None:
                if sp._prev[1].dtype != X.dtype or sp.trace is not None:  # mixed dtypes / tracing: scalar
                    alive[g] = False
                    start_at[g] = 0
                else:
                    PX[g] = sp._prev[1]
        per_ref = np.full((G, n), NO_SAMPLE, np.int64)  # (G, n) tape reference per sample
        per_ph = np.zeros((G, n))  # (G, n) phase per sample
        stage_w: list[np.ndarray] = []  # grid inputs recorded: wearer indices (m,), rows (m, C)
        stage_x: list[np.ndarray] = []
        max_cycle = sps[0].max_cycle_s

    def put_back(idx) -> None:
        """Write the lanes' state of wearers ``idx`` into their objects (detector, stepper, tape)."""
        for g in idx:
            d = dets[g]
            d._state, d._pk, d._pk_t, d._cross_t, d._zc_t = int(st[g]), float(pk[g]), float(pk_t[g]), \
                float(cross_t[g]), float(zc_t[g])
            d._min, d._min_t = float(mn[g]), float(mn_t[g])
            d._prev = (float(prev_t[g]), float(prev_s[g])) if prev_ok[g] else None
            d._before = (float(bef_t[g]), float(bef_s[g])) if bef_ok[g] else None
            d._after = (float(aft_t[g]), float(aft_s[g])) if aft_ok[g] else None
            if sps is None:
                continue
            sp = sps[g]
            sp._t0 = float(t0[g]) if sa[g] else None
            sp._k = int(kk[g])
            sp._y = None if yref[g] == NO_REF else int(yref[g])
            sp._prev = (float(sp_t[g]), PX[g]) if sp_ok[g] else None
        if sps is not None and stage_w:
            w_all = np.concatenate(stage_w)
            x_all = np.concatenate(stage_x)
            for g in idx:
                sel = np.flatnonzero(w_all == g)
                if sel.size:
                    tp = sps[g].tape
                    need = tp.n + sel.size
                    while tp._x.shape[0] < need:
                        tp._x = np.concatenate([tp._x, np.empty_like(tp._x)])
                    if not tp._rows:
                        tp._rows.append([0, False])
                    tp._x[tp.n:need] = x_all[sel]  # cast to float32, as StepTape.add does
                    tp.n = need

    for j in range(n):
        if not alive.any():
            break
        tj, sj = T[:, j], S[:, j]
        seek, peak, tro = alive & (st == SEEK), alive & (st == PEAK), alive & (st == TROUGH)
        lower = sj < mn
        # eventful transitions at this sample leave the lanes (state written back before the sample)
        ev = (seek & has_peaks & (tj - last_pk_t > cfg.stale_s)) | \
             (tro & ((~lower & (sj >= mn + cfg.rise)) | (tj - cross_t > cfg.trough_window_s)))
        if ev.any():
            idx = np.flatnonzero(ev)
            put_back(idx)
            alive[idx] = False
            start_at[idx] = j
            seek &= alive
            tro &= alive
        # SEEK: a mid-swing candidate starts a peak
        go = seek & (sj > thr)
        st[go], pk[go], pk_t[go] = PEAK, sj[go], tj[go]
        # PEAK: track the maximum; the crossing of crossing_level x peak ends the swing
        up = peak & (sj > pk)
        pk[up], pk_t[up] = sj[up], tj[up]
        lv = cfg.crossing_level * pk
        cr = peak & ~up & (sj <= lv)
        if cr.any():
            c = np.flatnonzero(cr)
            interp = prev_ok[c] & (prev_s[c] > lv[c])
            with np.errstate(divide="ignore", invalid="ignore"):
                zc = prev_t[c] + (tj[c] - prev_t[c]) * (prev_s[c] - lv[c]) / (prev_s[c] - sj[c])
            zc_t[c] = np.where(interp, zc, tj[c])
            st[c], cross_t[c], mn[c], mn_t[c] = TROUGH, tj[c], sj[c], tj[c]
            bef_ok[c], bef_t[c], bef_s[c], aft_ok[c] = prev_ok[c], prev_t[c], prev_s[c], False
        # TROUGH: track the minimum (its bracketing samples for the "minimum" timing)
        lw = tro & lower
        if lw.any():
            mn[lw], mn_t[lw] = sj[lw], tj[lw]
            bef_ok[lw], bef_t[lw], bef_s[lw], aft_ok[lw] = prev_ok[lw], prev_t[lw], prev_s[lw], False
        sa2 = tro & ~lower & ~aft_ok
        aft_ok[sa2], aft_t[sa2], aft_s[sa2] = True, tj[sa2], sj[sa2]
        prev_ok[alive], prev_t[alive], prev_s[alive] = True, tj[alive], sj[alive]

        if sps is None:
            continue
        # phase stepper (PhaseStepper.advance): expiry, then every grid time up to t
        act = alive & sa
        exp = act & (tj - t0 > max_cycle)
        if exp.any():
            sa[exp], kk[exp], yref[exp], sp_ok[exp] = False, 0, NO_REF, False
            act &= ~exp
        idx = np.flatnonzero(act)
        if idx.size:
            xj = X[idx, j]  # (m, C)
            ti, pt, pok, px = tj[idx], sp_t[idx], sp_ok[idx], PX[idx]
            t0i, di, ki = t0[idx], dur[idx], kk[idx]
            while True:
                tg = t0i + ki * di / L1  # as _grid_time: t0 + k * D / (seq_len - 1)
                m = tg <= ti
                if not m.any():
                    break
                sel = np.flatnonzero(m)
                xg = xj[sel].copy()  # no previous sample: the sample itself
                held = pok[sel] & (tg[sel] <= pt[sel])
                xg[held] = px[sel][held]  # grid point at/before the previous sample
                lin = pok[sel] & ~held
                if lin.any():
                    li = sel[lin]
                    w = (tg[li] - pt[li]) / (ti[li] - pt[li])  # float64, as in advance()
                    w = w.astype(xj.dtype)  # numpy's weak-scalar rule: a float times a float32 array is float32
                    xg[lin] = px[li] + w[:, None] * (xj[li] - px[li])
                wg = idx[sel]
                stage_w.append(wg)
                stage_x.append(xg)
                yref[wg] = tn[wg]
                tn[wg] += 1
                ki[sel] += 1
            kk[idx] = ki
            sp_t[idx], PX[idx], sp_ok[idx] = ti, xj, True
            rec = idx[yref[idx] != NO_REF]
            per_ref[rec, j] = yref[rec]
            per_ph[rec, j] = np.maximum(kk[rec] - 1, 0) / L1

    put_back(np.flatnonzero(alive))
    for g, s in enumerate(streams):
        stg = staged[g]
        if sps is not None:
            r = per_ref[g]
            keep = r != NO_SAMPLE
            if start_at[g] == n:
                stg.per_arrays = (T[g][keep], r[keep], per_ph[g][keep])
            else:  # the scalar loop appends to the list form: the lanes' part first
                stg.per.extend(zip(T[g][keep].tolist(), r[keep].tolist(), per_ph[g][keep].tolist()))
        if start_at[g] < n:
            s._process_samples(T[g], X[g], int(start_at[g]), stg.events, stg.heel_strikes, stg.pending, stg.per)
