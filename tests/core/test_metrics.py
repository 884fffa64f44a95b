"""Metrics on hand-made cases, and PCE fitted identically for every model."""

import json

import numpy as np
import pytest
import torch

from pdckd.core import metrics as M
from pdckd.errors import DataError
from pdckd.core.physics import PhysicsModel
from pdckd.schema import GRAVITY, acc_slice, gyro_slice

# closed-form cases in float64: agreement to rounding (~1e-15 relative); 1e-12 leaves margin
RTOL, ATOL = 1e-12, 1e-12


def target(n=6, t=101, seed=0):
    """Smooth per-joint torque curves with different means and amplitudes, (N, T, 3)."""
    r = np.random.default_rng(seed)
    s = np.linspace(0, 2 * np.pi, t)
    amp, off = np.array([0.6, 0.8, 1.6]), np.array([0.1, 0.2, 0.5])
    ph = r.uniform(0, 1, size=(n, 1, 3))
    return off + amp * np.sin(s[None, :, None] + ph) + 0.1 * r.normal(size=(n, t, 3))


def test_perfect_prediction():
    y = target()
    m = M.evaluate(y, y)
    for k, want in (("r2", 1.0), ("rmse", 0.0), ("nrmse", 0.0), ("pcc", 1.0), ("peak_error_mean", 0.0),
                    ("peak_error_max", 0.0)):
        np.testing.assert_allclose(m[k], want, rtol=RTOL, atol=ATOL, err_msg=k)
    assert m["joints"] == ["hip", "knee", "ankle"]


def test_constant_offset():
    y, c = target(), np.array([0.1, -0.2, 0.3])
    m = M.evaluate(y + c, y)
    flat = y.reshape(-1, 3)
    np.testing.assert_allclose(m["rmse"], np.abs(c), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(m["nrmse"], 100 * np.abs(c) / (flat.max(0) - flat.min(0)), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(m["pcc"], 1.0, rtol=RTOL, atol=ATOL)  # an offset does not change correlation
    np.testing.assert_allclose(m["r2"], 1 - c ** 2 / flat.var(0), rtol=1e-10, atol=ATOL)
    np.testing.assert_allclose(m["peak_error_mean"], np.abs(c), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(m["peak_error_max"], np.abs(c), rtol=RTOL, atol=ATOL)


def test_scaled_prediction():
    y, a = target(), 1.5
    m = M.evaluate(a * y, y)
    flat = y.reshape(-1, 3)
    np.testing.assert_allclose(m["pcc"], 1.0, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(m["rmse"], (a - 1) * np.sqrt((flat ** 2).mean(0)), rtol=1e-10, atol=ATOL)
    np.testing.assert_allclose(m["r2"], 1 - (a - 1) ** 2 * (flat ** 2).sum(0) / ((flat - flat.mean(0)) ** 2).sum(0),
                               rtol=1e-10, atol=ATOL)
    # at the extremum the error is (a − 1)·|τ_peak|: mean/max over cycles of the per-cycle max |τ|
    peak = np.abs(y).max(1)  # (N, J)
    np.testing.assert_allclose(m["peak_error_mean"], (a - 1) * peak.mean(0), rtol=1e-10, atol=ATOL)
    np.testing.assert_allclose(m["peak_error_max"], (a - 1) * peak.max(0), rtol=1e-10, atol=ATOL)


def test_anti_correlated_prediction():
    y = target()
    flat = y.reshape(-1, 3)
    m = M.evaluate(-y, y)
    np.testing.assert_allclose(m["pcc"], -1.0, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(m["r2"], 1 - 4 * (flat ** 2).sum(0) / ((flat - flat.mean(0)) ** 2).sum(0),
                               rtol=1e-10, atol=ATOL)
    assert all(v < 0 for v in m["r2"])  # worse than predicting the mean
    np.testing.assert_allclose(m["peak_error_mean"], 2 * np.abs(y).max(1).mean(0), rtol=1e-10, atol=ATOL)


def test_peak_error_uses_the_true_extremum_of_each_cycle():
    t = np.array([[[0.0], [1.0], [-3.0], [2.0], [0.0]],  # |τ| max at index 2 (a negative extremum)
                  [[1.0], [1.0], [1.0], [1.0], [1.0]]])  # tie: the first index, 0
    p = t.copy()
    p[0, 2, 0] = -2.5  # error 0.5 at the extremum
    p[0, 3, 0] = 10.0  # a large error away from the extremum does not count
    p[1, 0, 0] = 1.2  # error 0.2 at index 0
    p[1, 1, 0] = 5.0
    np.testing.assert_array_equal(M.peak_index(t), [[2], [0]])
    mean, mx = M.peak_error(p, t)
    np.testing.assert_allclose(mean, [0.35], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(mx, [0.5], rtol=RTOL, atol=ATOL)


def test_undefined_cases_are_nan_not_guessed():
    y = target()
    y_const = np.ones_like(y)
    assert np.isnan(M.r2(y, y_const)).all() and np.isnan(M.nrmse(y, y_const)).all()
    assert np.isnan(M.pcc(np.zeros_like(y), y)).all()


def test_bad_input_is_a_data_error():
    y = target()
    with pytest.raises(DataError, match="shapes differ"):
        M.evaluate(y[:, :50], y)
    bad = y.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(DataError, match="NaN"):
        M.rmse(bad, y)
    with pytest.raises(DataError, match=r"\(N, T, J\)"):
        M.peak_error(y[0], y[0])
    with pytest.raises(DataError, match="both x and duration"):
        M.evaluate(y, y, x=np.zeros((6, 101, 24)))
    with pytest.raises(DataError, match="numeric"):
        M.rmse(np.array([["a"]]), np.array([["b"]]))


# ----------------------------------------------------------------------------- PCE
def gait_like_imu(n=8, t=101, seed=0):
    """Smooth multi-harmonic gyro signals and a gravity direction swinging with the segment."""
    r = np.random.default_rng(seed)
    s = np.linspace(0, 2 * np.pi, t)
    x = np.zeros((n, t, 24))
    for seg in ("pelvis", "thigh", "shank", "foot"):
        amp = r.uniform(0.5, 4.0, size=(n, 1, 3, 3))
        ph = r.uniform(0, 2 * np.pi, size=(n, 1, 3, 3))
        h = np.arange(1, 4)[None, None, None, :]
        w = (amp * np.sin(h * s[None, :, None, None] + ph)).sum(-1)  # (n, t, 3)
        x[:, :, gyro_slice(seg)] = w
        theta = 0.4 * np.sin(s + r.uniform(0, 6, size=(n, 1)))  # (n, t) sagittal tilt
        f = GRAVITY * np.stack([np.sin(theta), np.cos(theta), 0.05 * np.ones_like(theta)], -1)
        x[:, :, acc_slice(seg)] = f + 0.5 * r.normal(size=(n, t, 3))
    return x, r.uniform(0.9, 1.4, size=n)


def physics_torque(x, d, seed=0):
    torch.manual_seed(seed)
    m = PhysicsModel()
    with torch.no_grad():
        m.L_diag.normal_(0.0, 0.5)
        m.L_lower.normal_(0.0, 0.5)
        m.g.normal_(0.0, 0.3)
    with torch.no_grad():
        return m(torch.tensor(x), torch.tensor(d)).numpy()


def test_pce_is_zero_for_a_prediction_that_is_exactly_a_rigid_body_torque():
    x, d = gait_like_imu()
    tau = physics_torque(x, d)
    pce, theta = M.pce_fit(tau, x, d)
    scale = np.sqrt((tau ** 2).mean((0, 1)))
    assert (scale > 0.05).all()  # a real signal, not a near-zero one
    # exact fit up to least-squares rounding in float64 (cond(Φ) ~1e3): ~1e-13 of the signal
    np.testing.assert_allclose(pce, 0.0, rtol=0, atol=1e-9 * scale.max())
    assert theta.shape == (3, 9)


def test_pce_is_fitted_identically_for_every_model():
    x, d = gait_like_imu(seed=1)
    r = np.random.default_rng(5)
    model_a = target(n=8, seed=2)
    rigid = physics_torque(x, d, seed=3)
    # adding any rigid-body torque cannot change PCE: every prediction gets its own best rigid body
    np.testing.assert_allclose(M.pce(model_a + rigid, x, d), M.pce(model_a, x, d), rtol=1e-9, atol=1e-12)
    # white noise of σ around a rigid-body torque: PCE ≈ σ·sqrt(1 − 9/(N·T)); 3σ/√(2NT) sampling band
    sigma, n_pts = 0.2, 8 * 101
    noisy = rigid + sigma * r.normal(size=rigid.shape)
    np.testing.assert_allclose(M.pce(noisy, x, d), sigma * np.sqrt(1 - 9 / n_pts), rtol=3 / np.sqrt(2 * n_pts), atol=0)
    # evaluate() uses the same fit: its PCE does not depend on the target, and pce_target is that of y
    m1 = M.evaluate(model_a, rigid, x=x, duration=d)
    m2 = M.evaluate(model_a, model_a, x=x, duration=d)
    np.testing.assert_allclose(m1["pce"], m2["pce"], rtol=0, atol=0)
    np.testing.assert_allclose(m1["pce_target"], 0.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(m2["pce_target"], M.pce(model_a, x, d), rtol=0, atol=0)


def test_evaluate_is_json_ready():
    x, d = gait_like_imu(n=4)
    y = target(n=4)
    m = M.evaluate(y + 0.1, y, x=x, duration=d)
    back = json.loads(json.dumps(m))
    assert set(back) == {"joints", "r2", "rmse", "nrmse", "pcc", "peak_error_mean", "peak_error_max",
                         "pce", "pce_target", "pce_swing", "pce_swing_target"}
    assert all(len(v) == 3 for v in back.values())


def test_by_condition_breaks_r2_down_by_speed_incline_and_step_height():
    """Hand-made: 4 cycles; prediction perfect on cycles 0 and 1, zero on 2 and 3. Speeds 0.5,
    0.9, 0.95, 1.6 m/s -> bins <0.8 (cycle 0), [0.8, 1.1) (cycles 1, 2), >=1.4 (cycle 3), [1.1, 1.4)
    empty and left out. R² of a group = 1 - SS_res/SS_tot over its pooled points, computed here
    independently: 1 for cycle 0; for cycles 1+2 SS_res = Σ y₂² (cycle 1 exact), SS_tot over both.
    Incline: cycles 0, 3 at 0 deg, cycles 1, 2 at 5 deg. rtol 1e-12: same float64 sums."""
    y = target(n=4)
    p = y.copy()
    p[2:] = 0.0
    conds = {"speed": np.array([0.5, 0.9, 0.95, 1.6]), "incline_deg": np.array([0.0, 5.0, 5.0, 0.0], np.float32)}
    out = M.by_condition(p, y, conds)
    assert out["joints"] == ["hip", "knee", "ankle"] and "step_height_m" not in out
    sp = out["speed"]
    assert [(g["lo"], g["hi"], g["n_cycles"]) for g in sp] == [(None, 0.8, 1), (0.8, 1.1, 2), (1.4, None, 1)]

    def r2_of(idx):
        t = y[idx].reshape(-1, 3)
        q = p[idx].reshape(-1, 3)
        return 1 - ((t - q) ** 2).sum(0) / ((t - t.mean(0)) ** 2).sum(0)

    np.testing.assert_allclose(sp[0]["r2"], 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sp[1]["r2"], r2_of([1, 2]), rtol=1e-12, atol=0)
    np.testing.assert_allclose(sp[2]["r2"], r2_of([3]), rtol=1e-12, atol=0)
    inc = out["incline_deg"]
    assert [(g["value"], g["n_cycles"]) for g in inc] == [(0.0, 2), (5.0, 2)]
    np.testing.assert_allclose(inc[0]["r2"], r2_of([0, 3]), rtol=1e-12, atol=0)
    np.testing.assert_allclose(inc[1]["r2"], r2_of([1, 2]), rtol=1e-12, atol=0)
    # an edge value goes to the upper bin; a GaitCycles-like object works as the dict does
    from types import SimpleNamespace
    edge = M.by_condition(p, y, SimpleNamespace(speed=np.array([0.8, 1.1, 1.4, 1.39]), incline_deg=None))
    assert [(g["lo"], g["n_cycles"]) for g in edge["speed"]] == [(0.8, 1), (1.1, 2), (1.4, 1)]
    assert set(M.by_condition(p, y, {})) == {"joints"}
    with pytest.raises(DataError, match="speed"):
        M.by_condition(p, y, {"speed": np.zeros(3)})
