"""Parameter / FLOP counting: FlopCounterMode and the analytic shape model must agree.

Tolerance: exact (rtol = atol = 0). Both methods count the same set of operations — the
multiply-accumulates of matrix products, 2 FLOPs each, no bias/normalisation/activation terms — so
any difference at all means one of them missed or double-counted a layer.
"""

import json
from dataclasses import replace

import pytest
import torch
from torch import nn

from pdckd.core.cwt import matmul_flops
from pdckd.core.flops import ModelCost, analytic_breakdown, analytic_flops, analytic_params, count_flops, count_params, model_cost
from pdckd.core.student import Student, StudentConfig
from pdckd.core.teacher import TEACHER_PRESETS, Teacher

T = 101


def test_tiny_linear_by_hand():
    lin = nn.Linear(5, 7)
    x = torch.randn(1, 11, 5)
    assert count_flops(lin, x) == 2 * 11 * 5 * 7 == 770
    assert analytic_flops(lin, seq_len=11) == 770
    assert count_params(lin) == analytic_params(lin) == 5 * 7 + 7


def test_tiny_gru_by_hand():
    gru = nn.GRU(3, 4, batch_first=True)
    x = torch.randn(2, 6, 3)
    # per step and sample: input gates 3H x in, recurrent gates 3H x H: 2 * 6 * 2 * 3*4 * (3 + 4)
    assert count_flops(gru, x) == 2 * 2 * 6 * 12 * 7 == 2016
    assert analytic_flops(gru, seq_len=6, batch=2) == 2016
    assert count_params(gru) == analytic_params(gru) == 12 * 7 + 2 * 12
    gru2 = nn.GRU(3, 4, num_layers=2, batch_first=True)  # layer 2 reads the 4-wide hidden state
    assert count_flops(gru2, x) == analytic_flops(gru2, 6, 2) == 2016 + 2 * 2 * 6 * 12 * 8


@pytest.mark.parametrize("hidden", [64, 128, 256])
def test_student_both_ways(hidden):
    m = Student(StudentConfig(hidden=hidden))
    c = model_cost(m)
    assert c.agree and c.params == c.params_analytic and c.flops == c.flops_analytic
    h = hidden
    assert c.params == 3 * h * (24 + h) + 6 * h + (h * 256 + 256) + (256 * 3 + 3)
    assert c.flops == 2 * T * (3 * h * (24 + h) + h * 256 + 256 * 3)
    assert c.cwt_flops == 0 and c.network_flops == c.flops


def test_teacher_quick_both_ways_and_breakdown():
    m = Teacher(TEACHER_PRESETS["quick"])
    c = model_cost(m)
    assert c.params == c.params_analytic and c.flops == c.flops_analytic
    assert sum(c.breakdown.values()) == c.flops
    assert c.breakdown["cwt"] == matmul_flops(m.cwt.cfg, T, 24) == c.cwt_flops and c.cwt_in_flops
    # attention matmuls are visible to the counter (our explicit-matmul attention block)
    assert c.breakdown["attn_scores"] == c.breakdown["attn_mix"] == 2 * T * T * m.cfg.d_model * m.cfg.n_layers
    json.dumps(c.to_dict())  # plain types only


def test_teacher_fft_method_keeps_cwt_out_of_flops():
    cfg = TEACHER_PRESETS["quick"]
    m = Teacher(replace(cfg, cwt=replace(cfg.cwt, method="fft")))
    c = model_cost(m)
    ref = model_cost(Teacher(cfg))
    assert c.flops == c.flops_analytic == ref.flops - ref.cwt_flops  # FFTs are invisible to flop_counter
    assert not c.cwt_in_flops and c.cwt_flops > 0 and c.network_flops == ref.network_flops


def test_batch_scales_linearly_and_modes_restored():
    m = Teacher(TEACHER_PRESETS["quick"]).train()
    before = {k: v.clone() for k, v in m.state_dict().items()}
    x = torch.randn(3, T, 24)
    assert count_flops(m, x) == 3 * count_flops(m, x[:1]) == analytic_flops(m, T, batch=3)
    assert m.training  # restored
    for k, v in m.state_dict().items():  # BatchNorm running stats untouched by counting
        assert torch.equal(v, before[k]), k


def test_paper_preset_scale():
    """Paper Table 2: 32.24 M parameters, 3257.21 M "FLOPs" (= MACs, ~101 per weight: one per
    time step). Our paper preset must land within 5 % / 10 % without the CWT preprocessing."""
    m = Teacher(TEACHER_PRESETS["paper"])
    p = count_params(m)
    assert p == analytic_params(m)
    assert abs(p / 32.24e6 - 1) < 0.05, p
    net_macs = (analytic_flops(m) - analytic_breakdown(m)["cwt"]) // 2
    assert abs(net_macs / 3257.21e6 - 1) < 0.10, net_macs
    student = Student(StudentConfig(hidden=128))
    assert count_params(student) / p < 0.02  # the ">= 98 % fewer parameters"


@pytest.mark.slow
def test_paper_preset_flop_counter_agrees():
    m = Teacher(TEACHER_PRESETS["paper"])
    c = model_cost(m)
    assert c.agree, (c.flops, c.flops_analytic)


def test_unknown_layers_are_refused():
    with pytest.raises(TypeError, match="Embedding"):
        analytic_params(nn.Sequential(nn.Embedding(4, 3)))
    with pytest.raises(TypeError, match="Conv1d"):
        analytic_flops(nn.Conv1d(2, 2, 3))


def test_model_cost_record():
    c = ModelCost(name="x", params=10, params_analytic=10, flops=100, flops_analytic=100, cwt_flops=30, cwt_in_flops=True)
    assert c.macs == 50 and c.network_flops == 70 and c.network_macs == 35 and c.agree
    assert not replace(c, flops_analytic=99).agree


def test_training_step_flops_by_hand_and_the_time_formula():
    from pdckd.core.flops import expected_seconds, train_step_rate

    from types import SimpleNamespace

    torch.manual_seed(0)
    mlp = nn.Sequential(nn.Linear(5, 7), nn.Tanh(), nn.Linear(7, 3))
    mlp.cfg = SimpleNamespace(n_channels=5)  # what example_input reads
    r = train_step_rate(mlp, batch=4, steps=2, warmup=0, seq_len=11)
    rows = 4 * 11
    fwd = 2 * rows * (5 * 7 + 7 * 3)
    # backward: layer 2 needs grad of its input (2·rows·7·3) and of its weight (2·rows·7·3); layer 1,
    # whose input needs no grad, only of its weight (2·rows·5·7)
    bwd = 2 * rows * (7 * 3 + 7 * 3 + 5 * 7)
    assert r.flops_per_step == fwd + bwd
    assert len(r.seconds) == 2 and all(s > 0 for s in r.seconds) and r.rate == r.flops_per_step / r.median_s
    # T = E · ceil(N / B) · F / R: 10 epochs of 2304 cycles at batch 64 = 360 steps
    assert expected_seconds(2e9, 1e12, 10, 2304, 64) == pytest.approx(360 * 2e-3, rel=1e-12)
    assert expected_seconds(1.0, 1.0, 1, 65, 64) == 2.0  # a partial last batch is a step


def test_rate_cli_on_the_quick_teacher(tmp_path, capsys):
    from pdckd.core.flops import main

    rc = main(["--rate", "--teacher", "quick", "--train-preset", "quick", "--steps", "2", "--device", "cpu",
               "--threads", "1", "--json", str(tmp_path / "r.json")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "achieved rate R =" in out and "T = E·⌈N/B⌉·F_step/R" in out
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["batch"] == 32 and doc["amp"] is False and doc["rate_flops_per_s"] > 0
    # the counted step is more than one forward pass (backward counted too) and at most 3 of them
    fwd = count_flops(Teacher(TEACHER_PRESETS["quick"]), torch.randn(32, T, 24))
    assert fwd < doc["flops_per_step"] <= 3 * fwd
    assert main(["--rate", "--device", "cuda:7"]) == 2 or torch.cuda.device_count() > 7
