"""The adapter fold is exact algebra: W = W_head W_S, b = W_head b_S + b_head (docs/design.md §4)."""

import pytest
import torch

from pdckd.export.fold import FoldedStudent, StepStudent, fold_head, folded_weights
from pdckd.core.student import Student, StudentConfig


def _student(hidden=16, layers=1, seed=0):
    torch.manual_seed(seed)
    s = Student(StudentConfig(hidden=hidden, layers=layers)).eval()
    s.set_normalization(torch.randn(24) * 3, torch.rand(24) * 4 + 0.5)  # non-trivial, so the in-graph normalisation matters
    return s


def test_fold_is_the_float64_product_rounded_once():
    s = _student()
    w, b = fold_head(s)
    w64 = s.head.weight.double() @ s.adapter.weight.double()
    b64 = s.head.weight.double() @ s.adapter.bias.double() + s.head.bias.double()
    # exact: the fold is computed in float64 and rounded to float32 once, so equality is bitwise
    assert torch.equal(w, w64.float()) and torch.equal(b, b64.float())
    assert w.shape == (3, 16) and b.shape == (3,)


@pytest.mark.parametrize("layers", [1, 2])
def test_folded_student_matches_unfolded(layers):
    s = _student(layers=layers)
    f = FoldedStudent(s)
    x = torch.randn(4, 101, 24) * 5 + 2
    with torch.no_grad():
        y0, y1 = s(x), f(x)
    # tol: outputs are O(1); the only difference is float32 rounding of (W_head W_S) h vs W_head (W_S h),
    # ~256 products summed, so ~1e-6 abs; 1e-5 leaves 10x margin and is 10x below the 1e-4 export budget.
    torch.testing.assert_close(y1, y0, rtol=1e-5, atol=1e-5)
    assert all(256 not in p.shape for p in f.parameters()), "anchor-dimension weights must be gone after the fold"
    assert sum(p.numel() for p in f.parameters()) < sum(p.numel() for p in s.parameters())


def test_step_student_rolled_equals_sequence():
    f = FoldedStudent(_student(layers=2))
    step = StepStudent(f)
    x = torch.randn(3, 101, 24)
    h = torch.zeros(2, 3, 16)
    outs = []
    with torch.no_grad():
        for t in range(101):
            y, h = step(x[:, t], h)
            outs.append(y)
        seq = f(x)
    # tol: same kernels, one step at a time vs the fused sequence call; float32 rounding only
    torch.testing.assert_close(torch.stack(outs, 1), seq, rtol=1e-5, atol=1e-6)


def test_folded_weights_layout():
    w = folded_weights(FoldedStudent(_student(hidden=8, layers=2)))
    assert w.hidden == 8 and w.n_channels == 24 and w.n_joints == 3 and len(w.layers) == 2
    assert w.layers[0].w_ih.shape == (24, 24) and w.layers[1].w_ih.shape == (24, 8)  # (3H, C_in)
    assert w.layers[1].w_hh.shape == (24, 8) and w.head_w.shape == (3, 8)
