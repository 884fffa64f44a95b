"""Resolve a ``--data`` argument to gait cycles: the embedded synthetic set, a saved .npz (e.g. from
``pdckd-data import``), or a Camargo et al. 2021 folder (the .mat release or its CSV export)."""

from __future__ import annotations

from pathlib import Path

from pdckd.errors import DataError

from .dataset import GaitCycles


def load_cycles(spec: str, *, size: str = "default", seed: int = 0) -> tuple[GaitCycles, dict]:
    """Returns (cycles, description). ``spec`` is ``synthetic``, a ``.npz`` path or a Camargo folder.

    For synthetic data the description carries the machine-independent ``fingerprint`` of the
    config (:mod:`pdckd.data.fingerprint`); loaded data are fingerprinted by their rounded values.
    """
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
        return cycles, {"source": "camargo", "path": str(path), "report": getattr(report, "summary", lambda: str(report))()}
    raise DataError(f"data {spec!r}: expected 'synthetic', a .npz file of GaitCycles (pdckd-data import MAP ROOT --out "
                    "cycles.npz for other layouts), or a Camargo .mat/CSV folder")
