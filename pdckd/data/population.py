"""Synthetic subjects outside a preset's dataset: the external test population and the IMU-only pool.

A synthetic subject is fully determined by ``(SynthConfig, index)``: every random draw of
:mod:`pdckd.data.synthetic` is seeded by ``[cfg.seed, stream, index, ...]`` (``sample_subject``,
``trial_condition``, ``simulate_trial_internals``). A preset's dataset uses the indices
``0 .. n_subjects - 1``. This module draws subjects from two index ranges no preset can reach:

* **external** — ``EXTERNAL_FIRST + k``, ``k < EXTERNAL_SUBJECTS[size]`` (24 for ``default``, 5 for
  ``quick``): labelled, all six activities, the size's own config (noise, cycles per trial). It is
  never trained on and never used for model selection (the training loop only ever sees the
  train/val splits of ``--data``); it is only evaluated, beside the internal test split.
* **pool** — ``POOL_FIRST + k``, ``k < N`` (``--unlabelled synthetic:N``): the same subjects'
  IMU without their moments (:class:`pdckd.data.unlabelled.UnlabelledCycles`).

Disjointness is by construction (the index ranges), checked here against the size's
``n_subjects`` (a config that reaches ``EXTERNAL_FIRST`` is refused), and proven in
``tests/data/test_population.py`` for every preset. The preset's own dataset, its cache file and
its key (``SynthConfig.key()``) are untouched: a population is generated and cached on its own,
keyed by the size's config key plus the population's role and index range (never by float bytes),
and guarded by the generator's source digest like the main cache (:mod:`pdckd.data.cache`).

Identity: ``population_fingerprint`` is ``"syn-<role>-<key>"``, the same on every machine.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from pdckd.errors import DataError
from pdckd.io import atomic_write_bytes, sha256_file

from .dataset import CONDITIONS, SPLITS, GaitCycles
from .synthetic import SIZES, SynthConfig, resample_cycles, sample_subject, simulate_trial

log = logging.getLogger(__name__)

#: subject index of the external population's first subject (far above any preset's n_subjects)
EXTERNAL_FIRST = 100_000
#: subject index of the synthetic IMU-only pool's first subject
POOL_FIRST = 200_000
#: the most subjects a synthetic pool may have (keeps its range below nothing else, and runs sane)
MAX_POOL = 10_000
#: external subjects per dataset size: ≥ 24 for the study's resolution, a few for the quick preset's tests
EXTERNAL_SUBJECTS = {"default": 24, "quick": 5}
ROLES = ("external", "pool")
_FORMAT = "pdckd-population"


@dataclass(frozen=True)
class Population:
    """One generated population: its cycles, the subject indices and its machine-independent identity."""

    role: str  # "external" | "pool"
    size: str  # dataset size whose config generated it
    subjects: tuple[int, ...]  # synthetic subject indices (GaitCycles.subject holds the same values)
    key: str  # sha256 of (size's config key, role, index range)[:16]
    cycles: GaitCycles  # split: all "test" for external, all "train" for the pool

    @property
    def fingerprint(self) -> str:
        return population_fingerprint(self.role, self.key)


def population_fingerprint(role: str, key: str) -> str:
    return f"syn-{role}-{key}"


def subject_range(role: str, n: int) -> range:
    """The subject indices of a population of ``n`` subjects in ``role`` (module docstring)."""
    if role not in ROLES:
        raise DataError(f"population role must be one of {ROLES}, got {role!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise DataError(f"a {role} population needs a positive integer number of subjects, got {n!r}")
    if role == "pool" and n > MAX_POOL:
        raise DataError(f"an unlabelled synthetic pool has at most {MAX_POOL} subjects, got {n}")
    first = EXTERNAL_FIRST if role == "external" else POOL_FIRST
    if role == "external" and n > POOL_FIRST - EXTERNAL_FIRST:
        raise DataError(f"an external population has at most {POOL_FIRST - EXTERNAL_FIRST} subjects, got {n}")
    return range(first, first + int(n))


def preset_subjects(cfg: SynthConfig) -> range:
    """The subject indices of a preset's dataset (train, val and test splits together)."""
    return range(cfg.n_subjects)


def _check_disjoint(cfg: SynthConfig) -> None:
    if cfg.n_subjects > EXTERNAL_FIRST:
        raise DataError(f"n_subjects {cfg.n_subjects} reaches the external population's indices "
                        f"(from {EXTERNAL_FIRST}): its subjects would not be new")


def population_key(cfg: SynthConfig, role: str, subjects: range) -> str:
    blob = json.dumps({"format": _FORMAT, "base": cfg.key(), "role": role, "first": subjects.start,
                       "n": len(subjects)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _trial_job(job: tuple[SynthConfig, int, int]):
    cfg, s, a = job
    stream, truth, hs = simulate_trial(cfg, sample_subject(cfg, s), a)
    return (resample_cycles(stream.t, stream.imu, hs), resample_cycles(stream.t, stream.torque, hs),
            np.diff(hs), float(stream.mass), np.asarray(truth.condition, np.float32))


def generate_population(cfg: SynthConfig, role: str, subjects: range, *, progress: bool = True,
                        workers: int | None = None) -> GaitCycles:
    """Generate the cycles of ``subjects`` under ``cfg`` (deterministic; ``workers`` changes only speed).

    Every trial is one subject x one activity of ``cfg.activities``, cut like the preset's dataset
    (``synthetic.generate``), so the population differs from it only in who walks.
    """
    from tqdm.auto import tqdm

    from .synthetic import ACTIVITIES

    _check_disjoint(cfg)
    acts = [ACTIVITIES.index(a) for a in cfg.activities]
    jobs = [(cfg, s, a) for s in subjects for a in acts]
    workers = (1 if len(jobs) < 24 else max(1, min(2, os.cpu_count() or 1))) if workers is None else int(workers)
    bar = dict(total=len(jobs), desc=f"synthetic {role} population", unit="trial", disable=not progress, leave=False)
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers) as pool:
            results = list(tqdm(pool.imap(_trial_job, jobs, chunksize=2), **bar))
    else:
        results = [_trial_job(j) for j in tqdm(jobs, **bar)]
    split = SPLITS.index("test") if role == "external" else SPLITS.index("train")
    xs, ys, durs, subj, act, mass, conds = ([] for _ in range(7))
    for (_, s, a), (x, y, d, m, c) in zip(jobs, results):
        k = len(d)
        xs.append(x)
        ys.append(y)
        durs.append(d)
        subj.append(np.full(k, s))
        act.append(np.full(k, a))
        mass.append(np.full(k, m))
        conds.append(np.tile(c, (k, 1)))
    return GaitCycles(
        x=np.concatenate(xs).astype(np.float32), y=np.concatenate(ys).astype(np.float32),
        duration=np.concatenate(durs).astype(np.float32), subject=np.concatenate(subj).astype(np.int32),
        activity=np.concatenate(act).astype(np.int32), mass=np.concatenate(mass).astype(np.float32),
        split=np.full(sum(len(d) for d in durs), split, np.int8),
        **dict(zip(CONDITIONS, np.concatenate(conds).T)),
    )



def _paths(root: Path, role: str, size: str, key: str) -> tuple[Path, Path]:
    stem = f"population-{role}-{size}-{key}"
    return root / f"{stem}.npz", root / f"{stem}.json"


def _load_cached(npz: Path, man: Path, key: str) -> GaitCycles:
    from .cache import verify_manifest

    verify_manifest(npz, man, {"format": _FORMAT, "key": key})
    return GaitCycles.load(npz)


def load_population(role: str, size: str = "default", n: int | None = None, *, seed: int = 0,
                    cache_dir: str | os.PathLike | None = None, use_cache: bool = True,
                    progress: bool = True) -> Population:
    """The ``role`` population of dataset size ``size``, generated once and cached beside the dataset.

    Args:
        role: ``"external"`` (labelled test population) or ``"pool"`` (IMU-only training pool).
        size: the dataset size (``pdckd.data.synthetic.SIZES``) whose config the subjects walk under.
        n: subjects; default ``EXTERNAL_SUBJECTS[size]`` for ``external``, required for ``pool``.
        seed: the dataset seed (as ``load_default``): the config's seed, so the population is new
            subjects of the same generator and noise model as the data it is compared with.
    Raises:
        DataError: an unknown size or role, a bad ``n``, a config whose subjects reach these indices.
    """
    from .cache import default_cache_dir, generator_source_digest

    if size not in SIZES:
        raise DataError(f"unknown dataset size {size!r}; expected one of {sorted(SIZES)}")
    if n is None:
        if role != "external":
            raise DataError("a pool population needs its number of subjects (synthetic:N)")
        n = EXTERNAL_SUBJECTS[size]
    cfg = replace(SIZES[size], seed=int(seed))
    subjects = subject_range(role, n)
    _check_disjoint(cfg)
    key = population_key(cfg, role, subjects)
    root = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    npz, man = _paths(root, role, size, key)
    digest = generator_source_digest()
    cycles = None
    if use_cache and (man.exists() or npz.exists()):
        try:
            cycles = _load_cached(npz, man, key)
            log.info("loaded cached %s population %s (%d cycles)", role, npz, len(cycles))
        except DataError as e:
            log.warning("population cache unusable, regenerating: %s", e)
    if cycles is None:
        t0 = time.perf_counter()
        cycles = generate_population(cfg, role, subjects, progress=progress)
        if use_cache:
            try:
                root.mkdir(parents=True, exist_ok=True)
                cycles.save(npz)
                manifest = {"format": _FORMAT, "key": key, "role": role, "size": size, "base_key": cfg.key(),
                            "config": asdict(cfg), "first_subject": subjects.start, "n_subjects": len(subjects),
                            "generator_source": digest, "npz": npz.name, "bytes": npz.stat().st_size,
                            "sha256": sha256_file(npz), "n_cycles": len(cycles),
                            "generation_seconds": time.perf_counter() - t0,
                            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
                atomic_write_bytes(man, json.dumps(manifest, indent=1).encode())
            except OSError as e:  # a read-only home must not stop the population from being used
                log.warning("could not write the population cache %s: %s", npz, e)
    return Population(role, size, tuple(subjects), key, cycles)


def external_for(desc: dict | None, *, progress: bool = True) -> Population | None:
    """The external population that belongs to a ``--data`` description (pdckd.data.source.load_cycles):
    the size's for synthetic data, None for real recordings (they have no external population)."""
    if not desc or desc.get("source") != "synthetic":
        return None
    return load_population("external", desc.get("size", "default"), seed=int(desc.get("seed", 0)), progress=progress)


__all__ = ["EXTERNAL_FIRST", "POOL_FIRST", "MAX_POOL", "EXTERNAL_SUBJECTS", "Population", "population_fingerprint",
           "subject_range", "preset_subjects", "population_key", "generate_population", "load_population",
           "external_for"]
