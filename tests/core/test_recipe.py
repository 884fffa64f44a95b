"""Recipes and the teacher's seed: the spelling the study and the main job share, and students of
several seeds distilled from one teacher (``teacher_seed``)."""

from __future__ import annotations

import pytest
import torch

from pdckd.cli.run import MAIN_HIDDEN, MAIN_RECIPE, train_argv
from pdckd.cli.train import build_parser
from pdckd.core.config import make_config, recipe_overrides
from pdckd.core.train import get_teacher
from pdckd.data.cache import load_default


def test_recipes_parse_and_impossible_ones_are_refused():
    assert recipe_overrides("M3+U16+swing") == {"variant": "M3", "unlabelled": "synthetic:16", "physics_gate": "swing"}
    assert recipe_overrides("M1+U4") == {"variant": "M1", "unlabelled": "synthetic:4", "physics_gate": "none"}
    for bad, why in (("M0+U16", "label-free"), ("M2+swing", "only M3"), ("M3+U0", "N >= 1"), ("M4", "expected")):
        with pytest.raises(ValueError, match=why):
            recipe_overrides(bad)


def test_main_job_argv_trains_the_shipped_recipe_and_size(tmp_path):
    a = build_parser().parse_args(train_argv("default", tmp_path, 2, MAIN_RECIPE, MAIN_HIDDEN))
    over = recipe_overrides(MAIN_RECIPE)
    assert (a.variant, a.unlabelled, a.physics_gate, a.hidden) == (
        over["variant"], over["unlabelled"], over["physics_gate"], MAIN_HIDDEN)
    b = build_parser().parse_args(train_argv("quick", tmp_path, 1, "M3+U2+swing", 16))
    assert (b.variant, b.unlabelled, b.physics_gate, b.hidden, b.preset) == ("M3", "synthetic:2", "swing", 16, "quick")


def test_teacher_seed_keys_the_teacher_not_the_student():
    base, other = make_config("default"), make_config("default", seed=2)
    shared = make_config("default", seed=2, teacher_seed=0)
    assert shared.teacher_key() == base.teacher_key() != other.teacher_key()
    assert shared.run_key() not in (base.run_key(), other.run_key())  # a run of its own
    # a config without the field keeps the run key it had before the field existed
    assert make_config("default", teacher_seed=None).run_key() == base.run_key()


def test_a_teacher_seed_trains_the_teacher_that_seed_would(tmp_path):
    """seed 1 with teacher_seed 0 trains (initialisation, shuffling) exactly seed 0's teacher, and a
    second run of another student seed reuses it instead of training its own."""
    data = load_default(size="quick", seed=0).cycles
    t0, _ = get_teacher(make_config("quick", teacher_epochs=1, seed=0), data, tmp_path / "a", progress=False)
    cfg1 = make_config("quick", teacher_epochs=1, seed=1, teacher_seed=0)
    t1, info = get_teacher(cfg1, data, tmp_path / "b", progress=False)
    assert info["reused"] is None
    for (k, v), v1 in zip(t0.state_dict().items(), t1.state_dict().values()):
        assert torch.equal(v, v1), k  # same seed, same data order: the same bits
    _, again = get_teacher(make_config("quick", teacher_epochs=1, seed=2, teacher_seed=0), data, tmp_path / "b",
                           progress=False)
    assert again["reused"] is not None
