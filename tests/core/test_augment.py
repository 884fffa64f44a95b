"""Re-mount augmentation: a rigid rotation per sensor, shared by its acc and gyro, plus biases."""

import numpy as np
import torch

from pdckd.core.augment import AugmentConfig, augment_imu, random_rotations


def test_rotations_are_proper_and_bounded():
    R = random_rotations(500, 10.0, torch.Generator().manual_seed(0)).double()
    eye = torch.eye(3, dtype=torch.float64).expand_as(R)
    # float32 construction, checked in float64: 1e-6 is float32 rounding of unit-size entries
    torch.testing.assert_close(R @ R.transpose(1, 2), eye, rtol=0, atol=1e-6)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(500, dtype=torch.float64), rtol=0, atol=1e-6)
    angle = torch.rad2deg(torch.arccos(((R.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)))
    assert angle.max() <= 10.0 + 1e-3 and angle.max() > 8.0


def test_no_bias_means_norm_preserving_and_shared_rotation():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(4, 101, 24)
    y = augment_imu(x, AugmentConfig(max_deg=10, acc_bias=0, gyro_bias=0), g)
    xs, ys = x.view(4, 101, 4, 2, 3), y.view(4, 101, 4, 2, 3)
    # rotation keeps every 3-vector's length (float32 rounding: rtol 1e-5)
    np.testing.assert_allclose(ys.norm(dim=-1), xs.norm(dim=-1), rtol=1e-5, atol=1e-6)
    # the same R maps acc and gyro of one sensor, constant over time: solve R from the acc samples
    for b in range(4):
        for s in range(4):
            A, Y = xs[b, :, s, 0].double(), ys[b, :, s, 0].double()
            R = torch.linalg.lstsq(A, Y).solution.T
            torch.testing.assert_close(xs[b, :, s, 1].double() @ R.T, ys[b, :, s, 1].double(), rtol=1e-4, atol=1e-5)
    assert not torch.allclose(x, y)


def test_zero_config_is_identity_and_bias_is_constant_in_time():
    x = torch.randn(2, 101, 24)
    torch.testing.assert_close(augment_imu(x, AugmentConfig(0, 0, 0)), x, rtol=0, atol=1e-6)
    d = augment_imu(x, AugmentConfig(0, 0.3, 0.03), torch.Generator().manual_seed(2)) - x
    torch.testing.assert_close(d, d[:, :1].expand_as(d), rtol=0, atol=1e-6)
    assert d.abs().max() > 0
