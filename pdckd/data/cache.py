"""``load_default``: the embedded synthetic dataset, generated once and cached on disk.

Cache layout, in ``$PDCKD_CACHE`` or ``~/.cache/pdckd`` (or ``cache_dir``):

* ``synthetic-<size>-<key>.npz`` — every array of :class:`~pdckd.data.synthetic.SyntheticData`
  (streams and their ground truth concatenated, with offsets);
* ``synthetic-<size>-<key>.json`` — the manifest: config, generator version, key, size in bytes
  and sha256 of the ``.npz``.

``key`` hashes the config and :data:`~pdckd.data.synthetic.GENERATOR_VERSION`. The manifest also
records :func:`generator_source_digest`, the hash of the generator's source files: a cache written
by other generator code (an edit without a version bump, another worktree's work in progress
sharing ``~/.cache/pdckd``) is regenerated, never loaded — the models shipped before 2026-12-15
were trained on such a stale cache (docs/results/2026-12-12_stale_cache/README.md). Both files are
written to a temporary name, flushed to disk and renamed, the manifest last: an interrupted
generation leaves no manifest (or an old one whose hash does not match), so it is never loaded as
complete. On load the manifest's key and the file's size and sha256 are checked before any array
is read; any mismatch or read error is logged and the dataset regenerated.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
import zipfile
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np

from pdckd.errors import DataError
from pdckd.io import atomic_savez, atomic_write_bytes, sha256_file

from .dataset import CONDITIONS, GaitCycles, GaitStream
from .synthetic import (
    GENERATOR_VERSION,
    SIZES,
    StreamTruth,
    SynthConfig,
    SyntheticData,
    generate,
)

log = logging.getLogger(__name__)

_TRUTH_SAMPLE = ("joint_angle_deg", "segment_angle", "grf", "cop", "hip_pos", "torque_left", "grf_left", "cop_left")
_TRUTH_STREAM = ("walk_start", "misalign", "sites", "height", "stance_fraction", "n_saturated", "condition")


def default_cache_dir() -> Path:
    env = os.environ.get("PDCKD_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "pdckd"


def cache_paths(cfg: SynthConfig, size: str, cache_dir: str | os.PathLike | None = None) -> tuple[Path, Path]:
    root = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    stem = f"synthetic-{size}-{cfg.key()}"
    return root / f"{stem}.npz", root / f"{stem}.json"



def _to_arrays(data: SyntheticData) -> dict[str, np.ndarray]:
    a = {f"cycles_{k}": v for k, v in data.cycles._arrays().items()}  # absent conditions left out
    a.update(cycle_stream=data.cycle_stream, cycle_start=data.cycle_start, cycle_angles=data.cycle_angles,
             cycle_grf=data.cycle_grf)
    st = data.streams
    a["stream_offsets"] = np.concatenate([[0], np.cumsum([s.t.size for s in st])]).astype(np.int64)
    a["hs_offsets"] = np.concatenate([[0], np.cumsum([s.heel_strikes.size for s in st])]).astype(np.int64)
    a["stream_t"] = np.concatenate([s.t for s in st])
    a["stream_imu"] = np.concatenate([s.imu for s in st])
    a["stream_torque"] = np.concatenate([s.torque for s in st])
    a["stream_heel_strikes"] = np.concatenate([s.heel_strikes for s in st])
    a["stream_subject"] = np.array([s.subject for s in st], dtype=np.int32)
    a["stream_activity"] = np.array([s.activity for s in st], dtype=np.int32)
    a["stream_mass"] = np.array([s.mass for s in st], dtype=np.float64)
    for n in _TRUTH_SAMPLE:
        a[f"truth_{n}"] = np.concatenate([getattr(tr, n) for tr in data.truth])
    for n in _TRUTH_STREAM:
        a[f"truth_{n}"] = np.array([getattr(tr, n) for tr in data.truth])
    return a


def _from_arrays(z, cfg: SynthConfig, seconds: float) -> SyntheticData:
    cycles = GaitCycles(**{f.name: z[f"cycles_{f.name}"] for f in fields(GaitCycles)  # KeyError if a required one is missing
                           if f.name != "channels" and (f.name not in CONDITIONS or f"cycles_{f.name}" in z)})
    off, hso = z["stream_offsets"], z["hs_offsets"]
    t, imu, tq, hs = z["stream_t"], z["stream_imu"], z["stream_torque"], z["stream_heel_strikes"]
    per_sample = {n: z[f"truth_{n}"] for n in _TRUTH_SAMPLE}
    per_stream = {n: z[f"truth_{n}"] for n in _TRUTH_STREAM}
    subj, act, mass = z["stream_subject"], z["stream_activity"], z["stream_mass"]
    streams, truth = [], []
    for i in range(subj.size):
        sl = slice(int(off[i]), int(off[i + 1]))
        streams.append(GaitStream(t=t[sl], imu=imu[sl], torque=tq[sl], heel_strikes=hs[int(hso[i]):int(hso[i + 1])],
                                  subject=int(subj[i]), activity=int(act[i]), mass=float(mass[i])))
        kw = {n: v[sl] for n, v in per_sample.items()}
        kw.update({n: (v[i] if v.ndim > 1 else float(v[i])) for n, v in per_stream.items()})
        kw.update(n_saturated=int(kw["n_saturated"]), condition=tuple(float(c) for c in kw["condition"]))
        truth.append(StreamTruth(**kw))
    data = SyntheticData(cfg, cycles, streams, truth, z["cycle_stream"], z["cycle_start"], z["cycle_angles"],
                         z["cycle_grf"], seconds)
    if data.cycle_stream.shape != (len(cycles),) or (data.cycle_stream >= len(streams)).any():
        raise DataError("cycle_stream does not index the streams")
    return data


#: modules whose source decides the synthetic arrays
_GENERATOR_MODULES = ("synthetic", "gait_patterns", "dynamics", "imu_sim", "dataset", "wholebody", "conditions",
                      "split")


def generator_source_digest() -> str:
    """sha256 of the generator's source files (plus pdckd/schema.py), line endings normalised.

    Guards the cache only: the data identity itself stays the config and GENERATOR_VERSION, which
    ``tests/data/test_synthetic_golden.py`` pins to the generated values."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for p in [here / f"{m}.py" for m in _GENERATOR_MODULES] + [here.parent / "schema.py"]:
        h.update(p.name.encode())
        h.update(p.read_bytes().replace(b"\r\n", b"\n"))
    return h.hexdigest()[:16]


def save_synthetic(data: SyntheticData, npz_path: Path, manifest_path: Path, size: str) -> None:
    """Write data then manifest, each atomically (module docstring)."""
    arrays = _to_arrays(data)
    atomic_savez(npz_path, **arrays)
    manifest = {
        "format": "pdckd-synthetic", "generator_version": GENERATOR_VERSION, "key": data.config.key(),
        "generator_source": generator_source_digest(),
        "size": size, "config": asdict(data.config), "npz": npz_path.name,
        "bytes": npz_path.stat().st_size, "sha256": sha256_file(npz_path),
        "n_cycles": len(data.cycles), "n_streams": len(data.streams),
        "generation_seconds": data.generation_seconds, "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    atomic_write_bytes(manifest_path, json.dumps(manifest, indent=1).encode())


def verify_manifest(npz_path: Path, manifest_path: Path, expect: dict[str, object]) -> dict:
    """The manifest of a cached array file, after checking that it describes this file for this request.

    The one owner of the cache's reuse decision (datasets here, populations in pdckd.data.population):
    every ``expect`` entry (config key, format, generator version) must match, the manifest must have
    been written by this generator code (:func:`generator_source_digest`, never raw float bytes), and
    the file must have the manifest's size and sha256.

    Raises:
        DataError: naming the manifest or file and the first check that failed.
    """
    if not manifest_path.is_file():
        raise DataError(f"{manifest_path}: no manifest (generation never completed)")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"{manifest_path}: unreadable manifest: {e}") from e
    wrong = [f"{k} {manifest.get(k)!r}, need {v!r}" for k, v in expect.items() if manifest.get(k) != v]
    if wrong:
        raise DataError(f"{manifest_path}: written for another config or generator version ({'; '.join(wrong)})")
    digest = generator_source_digest()
    if manifest.get("generator_source") != digest:
        raise DataError(f"{manifest_path}: written by other generator code (source {manifest.get('generator_source')}, "
                        f"this code {digest})")
    if not npz_path.is_file():
        raise DataError(f"{npz_path}: data file missing")
    if npz_path.stat().st_size != manifest.get("bytes"):
        raise DataError(f"{npz_path}: size {npz_path.stat().st_size} != {manifest.get('bytes')} in the manifest (truncated?)")
    if sha256_file(npz_path) != manifest.get("sha256"):
        raise DataError(f"{npz_path}: sha256 mismatch with the manifest (corrupt file)")
    return manifest


def load_synthetic(npz_path: Path, manifest_path: Path, cfg: SynthConfig) -> SyntheticData:
    """Load a cached dataset; raises DataError naming the problem if it is absent, foreign or corrupt."""
    manifest = verify_manifest(npz_path, manifest_path, {"key": cfg.key(), "generator_version": GENERATOR_VERSION})
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            return _from_arrays(z, cfg, float(manifest.get("generation_seconds", float("nan"))))
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as e:
        raise DataError(f"{npz_path}: cannot read cached dataset: {e}") from e


def load_or_generate(size: str = "default", seed: int = 0, cache_dir: str | os.PathLike | None = None, *,
                     use_cache: bool = True, progress: bool = True) -> tuple[SyntheticData, bool]:
    """(dataset, whether it came from the cache). See :func:`load_default`."""
    if size not in SIZES:
        raise DataError(f"unknown dataset size {size!r}; expected one of {sorted(SIZES)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DataError(f"seed must be a non-negative integer, got {seed!r}")
    cfg = replace(SIZES[size], seed=int(seed))
    if not use_cache:
        return generate(cfg, progress=progress), False
    npz, man = cache_paths(cfg, size, cache_dir)
    if man.exists() or npz.exists():
        try:
            data = load_synthetic(npz, man, cfg)
            log.info("loaded cached synthetic dataset %s (%d cycles)", npz, len(data.cycles))
            return data, True
        except DataError as e:
            log.warning("cache unusable, regenerating: %s", e)
    data = generate(cfg, progress=progress)
    try:
        save_synthetic(data, npz, man, size)
        log.info("cached synthetic dataset at %s", npz)
    except OSError as e:  # a read-only home must not stop the data from being used
        log.warning("could not write the dataset cache %s: %s", npz, e)
    return data, False


def load_default(size: str = "default", seed: int = 0, cache_dir: str | os.PathLike | None = None, *,
                 use_cache: bool = True, progress: bool = True) -> SyntheticData:
    """The embedded synthetic dataset of a preset size (``"default"`` or ``"quick"``), cached.

    Loads ``$PDCKD_CACHE`` (or ``~/.cache/pdckd``, or ``cache_dir``) when a complete, verified cache
    of exactly this config exists; otherwise generates and rewrites the cache.
    """
    return load_or_generate(size, seed, cache_dir, use_cache=use_cache, progress=progress)[0]
