"""The physics loss agrees with the data it is trained on (issue 10).

The PDC-KD operator τ_dyn = s_j (I ω̇ + ω × Iω + gᵀĝ)_z of each joint (``pdckd.core.physics``) is fitted
to the labels in swing, where no ground reaction force acts and the moment is pure segment
dynamics. Independent physics says what must come out: a positive inertia about the sagittal
axis of the size of the distal chain's inertia about the joint (Winter's segment tables, computed
here from ``LegModel``), and for the knee most of the swing moment explained. A flipped joint sign
or a wrong reduction axis must fail — before this test, flipping the knee's sign in
``JOINT_SIGN`` passed the whole suite.
"""

import numpy as np
import pytest
import torch

from pdckd.data import dynamics as dyn
from pdckd.data import synthetic as syn
from pdckd.core.physics import JOINT_SIGN, PhysicsModel, joint_kinematics, newton_euler_regressors
from pdckd.schema import JOINTS, SAGITTAL_AXIS

SPD_CYCLES = 48  # the SPD fit iterates the full operator: ~1400 swing samples are plenty for 9 parameters
EDGE = 8  # samples at each cycle end kept out: the SG filter's one-sided edge rows are less exact


@pytest.fixture(scope="module")
def swing():
    """Ideal sensors (no noise, bias, soft tissue or misalignment): the operator's assumptions."""
    d = syn.generate(syn.SIZES["quick"].noiseless(), progress=False)
    c = d.cycles
    x, dur = torch.from_numpy(c.x).double(), torch.from_numpy(c.duration).double()
    mask = d.cycle_grf[:, :, 1] <= 0.0  # (N, T) right foot off the ground
    mask[:, :EDGE] = mask[:, -EDGE:] = False
    return x, dur, torch.from_numpy(c.y).double(), torch.from_numpy(mask), float(np.mean(c.mass))


def _winter_inertia_per_kg(height=1.72, mass=70.0) -> dict[str, float]:
    """Sagittal inertia of the chain distal to each joint about that joint (leg held straight), per kg."""
    leg = dyn.LegModel.from_subject(height, mass)
    t, s, f = leg.segments()

    def about(seg, offset):  # parallel-axis theorem: I_com + m |offset + com|²
        return seg.inertia + seg.mass * float(((offset + seg.com) ** 2).sum())

    z = np.zeros(2)
    return {"hip": (about(t, z) + about(s, t.distal) + about(f, t.distal + s.distal)) / mass,
            "knee": (about(s, z) + about(f, s.distal)) / mass,
            "ankle": about(f, z) / mass}


def _planar_fit(swing, joint: str, sign: float, axis: int = SAGITTAL_AXIS):
    """Unconstrained least squares of the label on (I_axis·ω̇_axis + gravity): (I, R²)."""
    x, dur, y, mask, _ = swing
    j = JOINTS.index(joint)
    w, wd, g = joint_kinematics(x, dur)
    phi = newton_euler_regressors(w[:, :, j], wd[:, :, j], g[:, :, j], axis=axis)[mask].numpy()
    a = sign * phi[:, [axis, 6, 7, 8]]
    b = y[:, :, j][mask].numpy()
    theta, *_ = np.linalg.lstsq(a, b, rcond=None)
    r2 = 1 - np.sum((a @ theta - b) ** 2) / np.sum((b - b.mean()) ** 2)
    return float(theta[0]), float(r2)


def _spd_fit_r2(swing, joint: str, flip: bool = False) -> tuple[float, float]:
    """Fit the training operator itself (Cholesky SPD inertia, learnable gravity) to one joint."""
    x, dur, y, mask, _ = (a[:SPD_CYCLES] if torch.is_tensor(a) else a for a in swing)
    j = JOINTS.index(joint)
    pm = PhysicsModel(robust=True)
    if flip:
        pm.sign[j] *= -1
    target = y[..., j][mask]
    opt = torch.optim.LBFGS(pm.parameters(), max_iter=60, tolerance_grad=1e-12, tolerance_change=1e-15,
                            line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = ((pm(x, dur)[..., j][mask] - target) ** 2).mean() / target.var()  # scale-free per joint
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        r2 = 1 - float(((pm(x, dur)[..., j][mask] - target) ** 2).sum() / ((target - target.mean()) ** 2).sum())
        return r2, float(pm.inertia()[j, SAGITTAL_AXIS, SAGITTAL_AXIS])


@pytest.mark.parametrize("joint", JOINTS)
def test_swing_inertia_is_positive_and_of_the_size_of_the_distal_chain(swing, joint):
    """The fitted effective inertia is positive with the shipped sign and negative with it flipped.

    Its size is compared with the straight-leg chain inertia about the joint: the knee and ankle
    land within a factor 3 (0.64× and 0.5× measured); the hip's effective inertia is far below the
    whole leg's (0.09×), because in swing the hip moment is dominated by what a thigh gyroscope
    cannot see — the accelerating hip joint and the shank's own rotation (it explains R² ≈ 0.1).
    """
    winter = _winter_inertia_per_kg()[joint]
    i_ok, _ = _planar_fit(swing, joint, JOINT_SIGN[joint])
    i_flipped, _ = _planar_fit(swing, joint, -JOINT_SIGN[joint])
    assert i_ok > 0 > i_flipped
    lo = 0.03 if joint == "hip" else 0.3
    assert lo * winter < i_ok < 3 * winter, f"{joint}: fitted {i_ok:.2e} m² vs chain {winter:.2e} m²"


def test_knee_swing_moment_is_explained_by_the_training_operator(swing):
    """Knee: the SPD operator explains ≥ 0.8 of the swing moment's variance (0.85 measured); with
    the knee's sign flipped the SPD constraint pins the inertia near 0 and R² falls below 0.3 (0.09)."""
    r2, inertia = _spd_fit_r2(swing, "knee")
    r2_flipped, inertia_flipped = _spd_fit_r2(swing, "knee", flip=True)
    assert r2 >= 0.8 and inertia > 1e-3, (r2, inertia)
    assert r2_flipped < 0.3 and inertia_flipped < 1e-4, (r2_flipped, inertia_flipped)


@pytest.mark.parametrize("axis", [0, 1])
def test_a_wrong_reduction_axis_explains_nothing(swing, axis):
    """Planar gait: about the sensor x or y axis there is no inertial term to fit (R² < 0.2 vs 0.85)."""
    _, r2 = _planar_fit(swing, "knee", JOINT_SIGN["knee"], axis=axis)
    assert r2 < 0.2
