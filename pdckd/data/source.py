"""Resolve a ``--data`` argument to gait cycles: the embedded synthetic set, a saved .npz (e.g. from
``pdckd-data import``), or a Camargo et al. 2021 folder (the .mat release or its CSV export)."""

from __future__ import annotations

import os
from pathlib import Path

from pdckd.errors import DataError

from .dataset import GaitCycles


def load_cycles(spec: str, *, size: str = "default", seed: int = 0, sensors=None) -> tuple[GaitCycles, dict]:
    """Returns (cycles, description). ``spec`` is ``synthetic``, a ``.npz`` path or a Camargo folder.

    For synthetic data the description carries the machine-independent ``fingerprint`` of the
    config (:mod:`pdckd.data.fingerprint`); loaded data are fingerprinted by their rounded values.
    ``sensors`` (names or ``"pelvis,thigh,shank"``; None: as loaded) restricts the cycles to a sensor
    subset (:meth:`GaitCycles.with_sensors`); the description and the fingerprint then say which.

    Raises:
        DataError: unreadable data, or a sensor the data do not have.
    """
    return load_cycles_and_pool(spec, size=size, seed=seed, sensors=sensors)[:2]


def load_cycles_and_pool(spec: str, *, size: str = "default", seed: int = 0, sensors=None):
    """(cycles, description, pool): as :func:`load_cycles`, plus the import's NaN-moment (IMU-only)
    cycles (``UnlabelledCycles`` on the import's channels, ``pdckd-train --unlabelled data``) for a
    recording folder, else None. The description counts them (``nan_moment_cycles``). The pool is not
    restricted to ``sensors`` here: ``pdckd.core.train`` restricts every pool to the training channels.
    """
    if spec == "synthetic" or Path(spec).suffix == ".npz":
        cycles, desc = _load(spec, size, seed)
        pool = None
    else:
        cycles, desc, report = _load(spec, size, seed, with_report=True)
        pool = getattr(report, "unlabelled", None)
        desc["nan_moment_cycles"] = 0 if pool is None else len(pool)
    if sensors is None:
        return cycles, desc, pool
    sub = cycles.with_sensors(sensors)
    if sub.channels == cycles.channels:
        return cycles, desc, pool
    desc = {**desc, "sensors": list(sub.sensors)}
    if desc.get("fingerprint"):  # the synthetic set's identity, narrowed to these sensors
        desc["fingerprint"] = f"{desc['fingerprint']}+{','.join(sub.sensors)}"
    return sub, desc, pool


def _load(spec: str, size: str, seed: int, with_report: bool = False):
    if spec == "synthetic":
        from .cache import load_default
        from .fingerprint import synthetic_fingerprint

        data = load_default(size=size, seed=seed)
        return data.cycles, {"source": "synthetic", "size": size, "seed": seed,
                             "fingerprint": synthetic_fingerprint(data.config.key())}
    path = Path(spec)
    if path.suffix == ".npz":
        if not path.is_file():
            raise DataError(f"{path}: data file not found")
        return GaitCycles.load(path), {"source": "npz", "path": str(path)}
    if path.is_dir():
        from .camargo import load_camargo

        cycles, report = load_camargo(path, seed=seed)
        desc = {"source": "camargo", "path": str(path), "report": getattr(report, "summary", lambda: str(report))()}
        return (cycles, desc, report) if with_report else (cycles, desc)
    raise DataError(f"data {spec!r}: expected 'synthetic', a .npz file of GaitCycles (pdckd-data import MAP ROOT --out "
                    "cycles.npz for other layouts), or a Camargo .mat/CSV folder")


def import_directory(cmap, root: str | os.PathLike, *, seed: int = 0, options=None,
                     progress: bool = True) -> tuple[GaitCycles, object]:
    """Cut every trial under ``root`` that the column map describes into gait cycles.

    Args:
        cmap: a ColumnMap, a map file, or a shipped map's name (``camargo2021``, ``scherpereel2023``).
        root: the data directory. Layout ``camargo`` goes to :func:`pdckd.data.camargo.load_camargo`
            (same cutter); layout ``pattern`` finds trials by the first ``[files]`` template
            (:func:`pdckd.data.mapped.import_pattern`).
        seed: subject split seed. options: the cutter's checks.
    Returns:
        (cycles, report): ``report.trials`` per trial (files read, cycles kept per activity, dropped
        per reason), ``report.ignored``: every data file under root that was not read, and why.
    Raises:
        DataError: an unparseable map, a bad file (naming file and column), no usable cycle.
    """
    from .colmap import ColumnMap, load_map
    from .mapped import ImportOptions, import_pattern

    if not isinstance(cmap, ColumnMap):
        cmap = load_map(cmap)
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: not a directory")
    opt = options or ImportOptions()
    if cmap.layout == "camargo":  # dispatched here, above both loaders: camargo imports mapped, not back
        from .camargo import CamargoOptions, load_camargo

        copt = CamargoOptions(**{f: getattr(opt, f) for f in ImportOptions.__dataclass_fields__})
        return load_camargo(root, seed=seed, options=copt, progress=progress, colmap=cmap)
    return import_pattern(cmap, root, seed=seed, options=opt, progress=progress)
