"""``pdckd-train --unlabelled SPEC``: resolve a SPEC to an IMU-only pool (:mod:`pdckd.data.unlabelled`).

``SPEC`` (:func:`resolve_pool`) is one source or several joined by ``,``:

* ``synthetic:N`` — N synthetic subjects of the ``--data`` size's config, drawn from an index range
  disjoint from every preset's subjects and from the external population
  (:mod:`pdckd.data.population`); their moments are not kept.
* ``PATH.npz`` — an ``UnlabelledCycles`` file (``x``, ``duration``, ``subject``, ``activity``,
  ``mass``; e.g. the ``OUT.unlabelled.npz`` written by ``pdckd-data import``), or a GaitCycles file
  whose moments are then not read (said in the log).
* ``map:MAP:ROOT`` — a recording directory read through a column map (``pdckd.data.source.
  import_directory``): every cycle whose IMU is usable, labelled or not; the labels are not read.
* ``data`` — the cycles of the labelled ``--data`` import whose moments are NaN (off the force plates,
  a broken plate), of training-split subjects and of subjects with no labelled cycle.

From every source, cycles of a validation or test subject (``split`` 1 or 2: e.g. an import's
``OUT.unlabelled.npz``) are left out and counted (``excluded_held_out_cycles``).

The pool is checked against the held-out cycles by ``pdckd.core.train.run``
(:func:`pdckd.data.unlabelled.check_disjoint`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdckd.errors import DataError

from .unlabelled import NO_SPLIT, UnlabelledCycles, pool_fingerprint


def _parse_one(spec: str) -> tuple[str, str]:
    if spec == "data":
        return "data", ""
    if spec.startswith("synthetic:"):
        return "synthetic", spec.split(":", 1)[1]
    if spec.startswith("map:"):
        return "map", spec[4:]
    if spec.endswith(".npz"):
        return "npz", spec
    raise DataError(f"--unlabelled {spec!r}: expected synthetic:N, a .npz of gait cycles without moments, "
                    "map:MAP:ROOT (a column map and its recording directory), or data (the NaN-moment cycles "
                    "of the --data import)")


def resolve_pool(spec: str, *, size: str = "default", seed: int = 0, data_pool: UnlabelledCycles | None = None,
                 progress: bool = True) -> tuple[UnlabelledCycles, dict]:
    """The pool of ``--unlabelled SPEC`` (module docstring) and its description for metrics.json.

    Args:
        size, seed: the ``--data synthetic`` size and seed (the config a ``synthetic:N`` pool walks under).
        data_pool: the NaN-moment cycles of the ``--data`` import (``LoadReport.unlabelled``), for ``data``.
    Returns:
        (pool, desc): ``desc`` has ``spec``, per source its kind, cycles, subjects and counts, and a
        machine-independent ``fingerprint`` of the whole pool.
    Raises:
        DataError: a malformed SPEC, an unreadable file, an empty pool.
    """
    parts, sources = [], []
    for one in [s.strip() for s in str(spec).split(",") if s.strip()]:
        kind, arg = _parse_one(one)
        info: dict = {"spec": one, "kind": kind}
        if kind == "synthetic":
            from .population import load_population

            try:
                n = int(arg)
            except ValueError:
                raise DataError(f"--unlabelled {one!r}: N must be an integer number of subjects") from None
            popn = load_population("pool", size, n, seed=seed, progress=progress)
            p = UnlabelledCycles.from_cycles(popn.cycles, split=NO_SPLIT)
            info.update(size=size, seed=seed, first_subject=popn.subjects[0], fingerprint=popn.fingerprint)
        elif kind == "npz":
            if not Path(arg).is_file():
                raise DataError(f"--unlabelled {arg}: file not found")
            p = UnlabelledCycles.load(arg)
            info.update(path=str(arg))
        elif kind == "map":
            cmap, sep, root = arg.partition(":")
            if not sep or not cmap or not root:
                raise DataError(f"--unlabelled {one!r}: expected map:MAP:ROOT (a map name or .toml, then a directory)")
            from .source import import_directory

            cycles, report = import_directory(cmap, root, progress=progress)
            extra = getattr(report, "unlabelled", None)
            p = UnlabelledCycles.concat([UnlabelledCycles.from_cycles(cycles, split=NO_SPLIT)]
                                        + ([_no_split(extra)] if extra is not None else []))
            info.update(map=cmap, root=root, labelled_cycles=len(cycles), nan_moment_cycles=len(extra) if extra else 0)
        else:  # data
            if data_pool is None:
                raise DataError("--unlabelled data: the --data source has no NaN-moment cycles to pool (only an "
                                "imported recording directory keeps them; a .npz or synthetic data have none)")
            p = data_pool
        held = np.isin(p.split, (1, 2))  # a validation/test subject's IMU is never trained on
        if held.any():
            p = p.take(np.flatnonzero(~held))
        info.update(excluded_held_out_cycles=int(held.sum()), cycles=len(p), subjects=int(np.unique(p.subject).size))
        parts.append(p)
        sources.append(info)
    pool = UnlabelledCycles.concat(parts)
    if not len(pool):
        raise DataError(f"--unlabelled {spec!r}: the pool is empty ({sources})")
    return pool, {"spec": str(spec), "sources": sources, "cycles": len(pool), "fingerprint": pool_fingerprint(pool)}


def _no_split(p: UnlabelledCycles) -> UnlabelledCycles:
    return UnlabelledCycles(p.x, p.duration, p.subject, p.activity, p.mass, np.full(len(p), NO_SPLIT, np.int8),
                            channels=p.channels)


__all__ = ["resolve_pool"]
