"""Dataset cache: hit, atomic writes, corrupt or interrupted caches are never loaded; the CLI."""

import json

import numpy as np
import pytest

from pdckd.cli import data as cli_data
from pdckd.data import cache as C
from pdckd.data import synthetic as S
from pdckd.errors import DataError

TINY = S.SynthConfig(n_subjects=3, cycles_per_trial=1, activities=("level_walk",))


@pytest.fixture(autouse=True)
def tiny_quick(monkeypatch):
    """'quick' becomes a 3-trial dataset so that every regeneration here takes a fraction of a second."""
    monkeypatch.setitem(S.SIZES, "quick", TINY)
    monkeypatch.setattr(C, "SIZES", S.SIZES)


def _same(a, b):
    for f in ("x", "y", "duration", "subject", "activity", "mass", "split", "speed", "incline_deg", "step_height_m"):
        np.testing.assert_array_equal(getattr(a.cycles, f), getattr(b.cycles, f))
    assert [(t.n_saturated, t.condition) for t in a.truth] == [(t.n_saturated, t.condition) for t in b.truth]
    assert len(a.streams) == len(b.streams)
    for sa, sb in zip(a.streams, b.streams):
        np.testing.assert_array_equal(sa.imu, sb.imu)
        np.testing.assert_array_equal(sa.heel_strikes, sb.heel_strikes)
    np.testing.assert_array_equal(a.truth[0].misalign, b.truth[0].misalign)


def test_second_load_comes_from_the_cache(tmp_path):
    first, hit1 = C.load_or_generate("quick", 0, tmp_path, progress=False)
    npz, man = C.cache_paths(TINY, "quick", tmp_path)
    assert npz.is_file() and man.is_file() and not hit1
    second, hit2 = C.load_or_generate("quick", 0, tmp_path, progress=False)
    assert hit2
    _same(first, second)
    meta = json.loads(man.read_text())
    assert meta["key"] == TINY.key() and meta["n_cycles"] == len(first.cycles)
    assert not list(tmp_path.glob(".*tmp*")), "no temporary files left behind"


def test_conditions_and_saturation_survive_the_cache(tmp_path):
    first, _ = C.load_or_generate("quick", 0, tmp_path, progress=False)
    second, hit = C.load_or_generate("quick", 0, tmp_path, progress=False)
    assert hit and second.cycles.speed is not None and second.cycles.speed.dtype == np.float32
    assert all(isinstance(t.n_saturated, int) and isinstance(t.condition, tuple) and len(t.condition) == 3
               for t in second.truth)
    _same(first, second)
    # a dataset whose cycles carry no conditions round-trips with None (nothing invented)
    bare = S.replace(first, cycles=S.replace(first.cycles, speed=None, incline_deg=None, step_height_m=None))
    arrays = C._to_arrays(bare)
    assert "cycles_speed" not in arrays
    back = C._from_arrays(arrays, TINY, 0.0)
    assert back.cycles.speed is None and back.cycles.incline_deg is None and back.cycles.step_height_m is None
    np.testing.assert_array_equal(back.cycles.x, first.cycles.x)


def test_env_var_sets_the_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("PDCKD_CACHE", str(tmp_path / "env"))
    C.load_default("quick", 0, progress=False)
    assert list((tmp_path / "env").glob("synthetic-quick-*.json"))


def test_seed_and_config_change_the_key():
    assert S.replace(TINY, seed=1).key() != TINY.key()
    assert S.replace(TINY, acc_noise_std=0.06).key() != TINY.key()
    assert S.SynthConfig(**{**TINY.__dict__}).key() == TINY.key()


@pytest.mark.parametrize("damage", ["truncate", "flip_byte", "no_manifest", "foreign_manifest", "garbage",
                                    "other_generator_code"])
def test_damaged_cache_is_regenerated_not_loaded(tmp_path, damage):
    good, _ = C.load_or_generate("quick", 0, tmp_path, progress=False)
    npz, man = C.cache_paths(TINY, "quick", tmp_path)
    raw = npz.read_bytes()
    if damage == "truncate":  # an interrupted copy / a full disk
        npz.write_bytes(raw[: len(raw) // 2])
    elif damage == "flip_byte":  # silent corruption inside an array
        b = bytearray(raw)
        b[len(b) // 2] ^= 0xFF
        npz.write_bytes(bytes(b))
    elif damage == "no_manifest":  # generation interrupted after the data, before the manifest
        man.unlink()
    elif damage == "foreign_manifest":
        meta = json.loads(man.read_text())
        meta["key"] = "0" * 16
        man.write_text(json.dumps(meta))
    elif damage == "other_generator_code":  # same config and version, written by edited generator code
        meta = json.loads(man.read_text())
        meta["generator_source"] = "0" * 16
        man.write_text(json.dumps(meta))
    else:
        man.write_text("{not json")
    with pytest.raises(DataError):
        C.load_synthetic(npz, man, TINY)
    again, hit = C.load_or_generate("quick", 0, tmp_path, progress=False)
    assert not hit
    _same(good, again)
    C.load_synthetic(npz, man, TINY)  # rewritten cache is complete and verified


def test_generator_source_digest_follows_the_generator_files(monkeypatch, tmp_path):
    """An edit of a generator module changes the digest; the digest ignores line endings."""
    import shutil
    from pathlib import Path

    fake = tmp_path / "pdckd" / "data"
    fake.mkdir(parents=True)
    for m in C._GENERATOR_MODULES:
        shutil.copy(Path(C.__file__).with_name(f"{m}.py"), fake / f"{m}.py")
    shutil.copy(Path(C.__file__).parent.parent / "schema.py", fake.parent / "schema.py")
    monkeypatch.setattr(C, "__file__", str(fake / "cache.py"))
    before = C.generator_source_digest()
    p = fake / "imu_sim.py"
    p.write_bytes(p.read_bytes().replace(b"\n", b"\r\n"))
    assert C.generator_source_digest() == before
    p.write_bytes(p.read_bytes() + b"\n# an edit\n")
    assert C.generator_source_digest() != before


def test_interrupted_write_leaves_nothing_loadable(tmp_path, monkeypatch):
    def boom(f, **arrays):
        f.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(C.np, "savez", boom)
    with pytest.raises(KeyboardInterrupt):
        C.load_or_generate("quick", 0, tmp_path, progress=False)
    npz, man = C.cache_paths(TINY, "quick", tmp_path)
    assert not npz.exists() and not man.exists()
    assert not list(tmp_path.iterdir()), "temporary file removed"
    monkeypatch.undo()
    monkeypatch.setitem(S.SIZES, "quick", TINY)
    _, hit = C.load_or_generate("quick", 0, tmp_path, progress=False)
    assert not hit and man.exists()


def test_bad_arguments_are_named(tmp_path):
    with pytest.raises(DataError, match="unknown dataset size"):
        C.load_default("huge", cache_dir=tmp_path)
    with pytest.raises(DataError, match="seed"):
        C.load_default("quick", seed=-1, cache_dir=tmp_path)


def test_cli_writes_summary_and_pngs(tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli_data.main(["--size", "quick", "--seed", "0", "--out", str(out), "--cache-dir", str(tmp_path / "c"),
                        "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "cycles per split and activity" in text and "joint moment ranges" in text and "generated in" in text
    summary = json.loads((out / "dataset_summary.json").read_text())
    assert summary["n_cycles"] == TINY.n_subjects * TINY.cycles_per_trial
    assert set(summary["torque_range"]) == {"hip", "knee", "ankle"}
    assert sum(sum(v.values()) for v in summary["cycles_per_split_activity"].values()) == summary["n_cycles"]
    assert summary["reference_agreement"] and not summary["from_cache"]
    for png in ("dataset_curves.png", "dataset_reference.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    args = ["--size", "quick", "--out", str(out), "--quiet", "--no-plots"]
    assert cli_data.main(args + ["--cache-dir", str(tmp_path / "c")]) == 0
    assert "loaded from cache" in capsys.readouterr().out
    assert cli_data.main(args + ["--no-cache"]) == 0
    assert "generated in" in capsys.readouterr().out
    assert not (tmp_path / "c2").exists()
