"""External test population and synthetic IMU-only pool: disjoint from every preset, fixed identity,
cut like the preset's data, and never touching the preset's dataset or its key."""

from dataclasses import replace

import numpy as np
import pytest

from pdckd.data import population as P
from pdckd.data.cache import cache_paths, load_default
from pdckd.data.synthetic import SIZES, sample_subject
from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES


@pytest.mark.parametrize("size", sorted(SIZES))
def test_external_and_pool_subjects_are_disjoint_from_every_preset(size):
    cfg = SIZES[size]
    preset = set(P.preset_subjects(cfg))
    ext = set(P.subject_range("external", P.EXTERNAL_SUBJECTS[size]))
    pool = set(P.subject_range("pool", P.MAX_POOL))  # the largest pool a spec may ask for
    assert len(ext) >= (24 if size == "default" else 4)
    assert not preset & ext and not preset & pool and not ext & pool
    # the largest external population allowed still stops below the pool's first index
    assert max(P.subject_range("external", P.POOL_FIRST - P.EXTERNAL_FIRST)) < P.POOL_FIRST
    # a subject's draws are seeded by its index: different indices are different people
    h_ext = {round(sample_subject(cfg, i).height, 6) for i in sorted(ext)[:5]}
    h_pre = {round(sample_subject(cfg, i).height, 6) for i in sorted(preset)[:5]}
    assert not h_ext & h_pre


def test_bad_population_requests_are_refused():
    with pytest.raises(DataError, match="positive integer"):
        P.subject_range("pool", 0)
    with pytest.raises(DataError, match="at most"):
        P.subject_range("pool", P.MAX_POOL + 1)
    with pytest.raises(DataError, match="role"):
        P.subject_range("train", 3)
    with pytest.raises(DataError, match="needs its number"):
        P.load_population("pool", "quick")
    with pytest.raises(DataError, match="would not be new"):  # a config whose subjects reach the external range
        P.generate_population(replace(SIZES["quick"], n_subjects=P.EXTERNAL_FIRST + 1), "external", range(P.EXTERNAL_FIRST, P.EXTERNAL_FIRST + 1))


def test_quick_external_population_is_labelled_all_activities_test_split_and_cached():
    from pdckd.data.cache import default_cache_dir

    tmp_path = default_cache_dir()  # the shared cache: generated once (~25 s), as every run that reports it
    pop = P.load_population("external", "quick", cache_dir=tmp_path, progress=False)
    c = pop.cycles
    assert pop.subjects == tuple(P.subject_range("external", P.EXTERNAL_SUBJECTS["quick"]))
    assert sorted(set(c.subject.tolist())) == list(pop.subjects)
    assert sorted(set(c.activity.tolist())) == list(range(len(ACTIVITIES)))
    assert (c.split == 2).all() and np.isfinite(c.y).all() and np.abs(c.y).max() > 0.1
    assert len(c) == len(pop.subjects) * len(ACTIVITIES) * SIZES["quick"].cycles_per_trial
    again = P.load_population("external", "quick", cache_dir=tmp_path, progress=False)  # from the cache
    np.testing.assert_array_equal(again.cycles.x, c.x)
    assert again.fingerprint == pop.fingerprint == f"syn-external-{pop.key}"
    # identity from the config key and the index range, not from the arrays' bytes
    assert pop.key == P.population_key(SIZES["quick"], "external", P.subject_range("external", 5))
    assert pop.key != P.population_key(SIZES["quick"], "external", P.subject_range("external", 6))
    assert pop.key != P.population_key(SIZES["quick"], "pool", P.subject_range("pool", 5))
    # its own files: the preset's cache file names (keyed by SynthConfig.key()) are not among them
    mine = {p.name for p in tmp_path.glob(f"population-external-quick-{pop.key}.*")}
    assert len(mine) == 2 and not mine & {p.name for p in cache_paths(SIZES["quick"], "quick", tmp_path)}


def test_population_cache_from_other_generator_code_is_regenerated(tmp_path, monkeypatch):
    pop = P.load_population("pool", "quick", 1, cache_dir=tmp_path, progress=False)
    import pdckd.data.cache as cache

    monkeypatch.setattr(cache, "generator_source_digest", lambda: "other-code")
    calls = []
    real = P.generate_population
    monkeypatch.setattr(P, "generate_population", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = P.load_population("pool", "quick", 1, cache_dir=tmp_path, progress=False)
    assert calls == [1]
    np.testing.assert_array_equal(again.cycles.x, pop.cycles.x)


def test_population_cycles_are_cut_exactly_like_the_preset_dataset():
    """Generated for a preset's own subject (index 0), the population code gives that subject's
    cycles of the preset dataset: the populations differ from it only in who walks."""
    cfg = SIZES["quick"]
    mine = P.generate_population(replace(cfg, activities=("level_walk",)), "pool", range(0, 1), progress=False)
    data = load_default("quick", progress=False).cycles
    want = data.take(np.flatnonzero((data.subject == 0) & (data.activity == 0)))
    # same code, same draws: equal up to the last float bits libm may differ in between the CPU that
    # wrote the shared cache and this one (pdckd.data.fingerprint): 1e-5 relative of float32 values
    np.testing.assert_allclose(mine.x, want.x, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(mine.y, want.y, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(mine.duration, want.duration, rtol=1e-6, atol=0)


@pytest.mark.parametrize("damage", ["truncate", "flip", "manifest_key"])
def test_damaged_population_cache_is_named_and_regenerated(damage, tmp_path, monkeypatch, caplog):
    # the population shares the dataset cache's manifest check (pdckd.data.cache.verify_manifest)
    pop = P.load_population("pool", "quick", 1, cache_dir=tmp_path, progress=False)
    npz, = tmp_path.glob("population-pool-*.npz")
    man = npz.with_suffix(".json")
    if damage == "truncate":
        npz.write_bytes(npz.read_bytes()[:-100])
    elif damage == "flip":
        raw = bytearray(npz.read_bytes())
        raw[len(raw) // 2] ^= 0xFF
        npz.write_bytes(bytes(raw))
    else:
        man.write_text(man.read_text().replace(pop.key, "0" * len(pop.key)))
    calls = []
    real = P.generate_population
    monkeypatch.setattr(P, "generate_population", lambda *a, **k: calls.append(1) or real(*a, **k))
    with caplog.at_level("WARNING"):
        again = P.load_population("pool", "quick", 1, cache_dir=tmp_path, progress=False)
    assert calls == [1]
    why = {"truncate": "truncated", "flip": "sha256 mismatch", "manifest_key": "another config"}[damage]
    assert why in caplog.text and (npz.name in caplog.text or man.name in caplog.text)
    np.testing.assert_array_equal(again.cycles.x, pop.cycles.x)
