"""What ``pdckd-report`` runs: the paper's protocol as run specs, where each one's files live, and
when it counts as done.

Protocol (paper §4.3–4.4): for every seed, seven configurations that share data, epochs, loss
weights and seed — only the part under test differs, nothing is tuned per variant:

    M0, M1, M2, M3            ablation (Table 3); M3 is the full PDC-KD student (Tables 1, 2, A3, A4)
    M3-naive                  M3 with an unconstrained inertia (Table 4)
    larger, fitnets           baselines (Table 6); "Student (no KD)" of Table 6 is M0

One teacher per seed is trained first (its key depends on the seed) and shared by the seven runs
of that seed through a hard link, so no run trains its own.

Layout of the output directory::

    data/cycles-<fingerprint>.npz   the one GaitCycles file every run reads
    teachers/<teacher_key>/         teacher.pt, info.json (test metrics overall and per activity)
    runs/<run_key>/                 pdckd.core.train.run's files (metrics.json, student.pt, student_history.json),
                                    extras.json (per activity, noise sensitivity, physics, curves),
                                    resources.json (peak RSS of the training process)
    costs/<key>/                    costs.json (params, FLOPs, latency), bench.json, models/ (export)
    every job dir also holds job.json (outcome of the last attempt) and log.txt (its output);
    with --executor ray also task.json (the Ray attempt: number, pid, node, shared filesystem or not)

Directories are keyed by config hash, so the done-checks here are the whole cache: a run is done
when ``runs/<run_key>/metrics.json`` exists (written last, atomically, by ``pdckd.core.train.run``)
and reruns never retrain it. Running the specs is pdckd.report.jobs' business.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pdckd.core.config import TrainConfig, make_config

from .errors import ReportError

#: configuration groups of the protocol, in report order, as make_config overrides
GROUPS: dict[str, dict[str, Any]] = {
    "M0": {"variant": "M0"},
    "M1": {"variant": "M1"},
    "M2": {"variant": "M2"},
    "M3": {"variant": "M3"},
    "M3-naive": {"variant": "M3", "physics": "naive"},
    # the baselines ignore the variant (train.py); it is set to what they do, so configs read truly
    "larger": {"variant": "M0", "baseline": "larger"},
    "fitnets": {"variant": "M1", "baseline": "fitnets"},
}

#: Table A4: Gaussian input noise, in units of each channel's training-split std (paper App. D)
NOISE_SIGMAS = (0.0, 0.1, 0.2, 0.5, 1.0)
NOISE_SEED = 12345  # one draw, shared by every run and σ (common random numbers: smoother curves)
EXTRAS_VERSION = 2


# ----------------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class RunSpec:
    group: str
    seed: int
    cfg: TrainConfig

    @property
    def name(self) -> str:
        return f"{self.group}/seed{self.seed}"

    @property
    def key(self) -> str:
        return self.cfg.run_key()


#: the variants trained at every extra student size of ``pdckd-report --sizes`` (KD gain vs size)
SIZE_VARIANTS = ("M0", "M3")


def size_group(variant: str, hidden: int) -> str:
    """Name of the report group of ``variant`` at student size ``hidden`` (pdckd-report --sizes)."""
    return f"{variant}-h{hidden}"


def protocol(preset: str, seeds: list[int], *, student_epochs: int | None = None,
             teacher_epochs: int | None = None, groups: tuple[str, ...] = tuple(GROUPS),
             sizes: tuple[int, ...] = (), teacher_preset: str | None = None,
             teacher_seed: int | None = None) -> list[RunSpec]:
    """Every run of the protocol. Epoch overrides apply to every group alike (never per variant).

    ``sizes``: extra student hidden sizes; each adds an M0 and an M3 group ``M0-h<H>``/``M3-h<H>``
    (:func:`size_group`) with the same teacher, data and schedule. The preset's own size is
    already the protocol's M0/M3 groups and adds nothing. ``teacher_seed``: every run distils the
    teacher of that seed (TrainConfig.teacher_seed) instead of its own seed's."""
    from dataclasses import replace

    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise ReportError(f"unknown run groups {unknown}; expected some of {list(GROUPS)}")
    if any(int(h) < 1 for h in sizes):
        raise ReportError(f"student sizes (--sizes) must be >= 1, got {list(sizes)}")
    mk = lambda s, g: make_config(preset, seed=s, student_epochs=student_epochs, teacher_epochs=teacher_epochs,
                                  teacher_preset=teacher_preset, teacher_seed=teacher_seed, **GROUPS[g])
    specs = [RunSpec(g, s, mk(s, g)) for s in seeds for g in groups]
    base = make_config(preset).student.hidden
    for s in seeds:
        for h in sorted({int(h) for h in sizes} - {base}):
            for v in SIZE_VARIANTS:
                cfg = mk(s, v)
                specs.append(RunSpec(size_group(v, h), s, replace(cfg, student=replace(cfg.student, hidden=h))))
    return specs


def run_dir(out: Path, spec: RunSpec) -> Path:
    return out / "runs" / spec.key


def teacher_dir(out: Path, cfg: TrainConfig) -> Path:
    return out / "teachers" / cfg.teacher_key()


def read_json(path: Path) -> Any:
    import json

    with open(path, encoding="utf-8") as f:
        return json.load(f)


def run_done(out: Path, spec: RunSpec, fingerprint: str) -> bool:
    """metrics.json present ⇒ trained. Raises if it was trained on other data than this report's."""
    m = run_dir(out, spec) / "metrics.json"
    if not m.is_file():
        return False
    fp = read_json(m).get("data_fingerprint")
    if fp != fingerprint:
        raise ReportError(f"{m}: run {spec.name} was trained on data {fp}, this report uses {fingerprint}; "
                          "use another output directory (pdckd-report --out) for other data")
    return True


def extras_done(out: Path, spec: RunSpec) -> bool:
    p = run_dir(out, spec) / "extras.json"
    return p.is_file() and read_json(p).get("version") == EXTRAS_VERSION


def teacher_done(out: Path, cfg: TrainConfig, fingerprint: str) -> bool:
    d = teacher_dir(out, cfg)
    info = d / "info.json"
    return (d / "teacher.pt").is_file() and info.is_file() and read_json(info).get("data_fingerprint") == fingerprint


# ----------------------------------------------------------------------------------- data


def stage_data(data, out: Path, desc: dict | None = None) -> tuple[Path, str]:
    """Write the cycles once as ``data/cycles-<values hash>.npz`` (atomic); every job reads that file.

    Returns (path, fp): fp is the data identity the runs record (the loader's machine-independent
    fingerprint where it gave one, so the shipped teacher is shared); the file name carries the
    rounded-values hash that every job checks the file against.
    """
    from pdckd.data.fingerprint import data_fingerprint, values_fingerprint

    path = out / "data" / f"cycles-{values_fingerprint(data)}.npz"
    if not path.is_file():
        data.save(path)
    return path, data_fingerprint(data, desc)


def load_data(path: str):
    """The staged cycles, checked against the values hash in their file name (the identity the
    runs record is the loader's fingerprint, which the arrays alone cannot re-derive)."""
    from pdckd.data.dataset import GaitCycles
    from pdckd.data.fingerprint import values_fingerprint
    from pdckd.errors import DataError

    data = GaitCycles.load(path)
    want = Path(path).stem.removeprefix("cycles-")
    got = values_fingerprint(data)
    if got != want:
        raise DataError(f"{path}: data values hash {got}, expected {want} (file changed under the report?)")
    return data
