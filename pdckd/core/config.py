"""Training presets: frozen dataclass configs, saved into every checkpoint.

``quick`` runs in seconds (tests), ``default`` is the README's main job on 2 CPU cores, ``paper``
uses the paper's sizes and schedule (teacher ~32 M parameters, 200 student epochs) for a bigger
machine. The paper's loss weights and optimiser (§3.5, App. C) are the defaults everywhere.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace

from .augment import AugmentConfig
from .losses import LossWeights
from .student import StudentConfig

VARIANTS = ("M0", "M1", "M2", "M3")  # labels / +KD / +Fisher+subspace / +physics (paper Table 3)
BASELINES = ("larger", "fitnets")  # paper Table 6
PHYSICS = ("robust", "naive")  # Cholesky SPD inertia vs unconstrained (paper Table 4)
PHYSICS_GATES = ("none", "swing")  # L_phy everywhere (paper eq. 9) vs only in detected swing (pdckd.core.gate)
#: fields added after the run keys of earlier runs were recorded, with the value that leaves a key as it was
_KEY_NEUTRAL = {"physics_gate": "none", "unlabelled": None, "teacher_seed": None}


@dataclass(frozen=True)
class TrainConfig:
    preset: str
    data_size: str  # synthetic dataset size used with --data synthetic
    teacher_preset: str
    student: StudentConfig
    teacher_epochs: int
    student_epochs: int
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-2
    warmup_epochs: int = 10
    clip_norm: float = 1.0
    subspace_k: int = 32  # rank of the teacher principal subspace P_T = U_k U_k^T
    weights: LossWeights = field(default_factory=LossWeights)
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # sensor re-mount augmentation (augment.py)
    variant: str = "M3"
    physics: str = "robust"
    baseline: str | None = None
    seed: int = 0
    physics_gate: str = "none"  # where L_phy applies: "none" = every sample (eq. 9), "swing" (pdckd.core.gate)
    unlabelled: str | None = None  # --unlabelled SPEC: the IMU-only pool (pdckd.data.unlabelled), None = no pool
    # the teacher's seed when it is not the student's: students of several seeds distilled from one teacher
    # (the shipped one, seed 0) vary only what a user who retrains the student varies; None = ``seed``
    teacher_seed: int | None = None

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; expected one of {VARIANTS}")
        if self.physics not in PHYSICS:
            raise ValueError(f"unknown physics {self.physics!r}; expected one of {PHYSICS}")
        if self.baseline is not None and self.baseline not in BASELINES:
            raise ValueError(f"unknown baseline {self.baseline!r}; expected one of {BASELINES}")
        if self.physics_gate not in PHYSICS_GATES:
            raise ValueError(f"unknown physics gate {self.physics_gate!r}; expected one of {PHYSICS_GATES}")
        if self.physics_gate != "none" and (self.variant != "M3" or self.baseline is not None):
            raise ValueError(f"physics_gate {self.physics_gate!r} gates the physics term, which only variant M3 "
                             f"(no baseline) has; got variant {self.variant}, baseline {self.baseline}")
        if self.unlabelled is not None and (self.variant == "M0" or self.baseline == "larger"):
            raise ValueError(f"an unlabelled pool ({self.unlabelled!r}) needs a label-free loss term (KD from M1 on, "
                             "physics in M3); labels-only training (M0, larger) would never use it")

    def to_dict(self) -> dict:
        return asdict(self)

    def teacher_key(self) -> str:
        """Hash of what determines the teacher: a teacher trained under another key is not reused.

        It covers the teacher's architecture (the preset's ``TeacherConfig``), not only its name:
        editing ``TEACHER_PRESETS`` must retrain the teacher, never reuse one of another shape.
        """
        return teacher_key_of(self.to_dict())

    def run_key(self) -> str:
        """Hash of the whole config. Fields added later are left out at their neutral value
        (``_KEY_NEUTRAL``), so runs recorded before them keep their key (and are resumed, not redone)."""
        d = {k: v for k, v in self.to_dict().items() if not (k in _KEY_NEUTRAL and v == _KEY_NEUTRAL[k])}
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def teacher_key_of(config: dict) -> str:
    """:meth:`TrainConfig.teacher_key` of a stored ``TrainConfig.to_dict()`` (e.g. a checkpoint's
    ``config``), so a reader can tell which teacher a student was distilled from without the class."""
    from .teacher import TEACHER_PRESETS  # torch is already loaded by .student

    arch = asdict(TEACHER_PRESETS[config["teacher_preset"]])
    blob = json.dumps({"t": config["teacher_preset"], "arch": arch, "e": config["teacher_epochs"],
                       "b": config["batch_size"], "lr": config["lr"], "wd": config["weight_decay"],
                       "seed": teacher_seed_of(config), "aug": config["augment"]}, sort_keys=True, default=list)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def teacher_seed_of(config: dict) -> int:
    """The seed the teacher of a stored config was (or is to be) trained with: ``teacher_seed``, else ``seed``."""
    ts = config.get("teacher_seed")
    return int(config["seed"] if ts is None else ts)


#: 0.620 M parameters (2-layer GRU, hidden 244, with adapter and head): the paper's "Larger
#: Student" baseline (Table 6, ~0.62 M), trained on labels only like "Student (no KD)".
LARGER_STUDENT = StudentConfig(hidden=244, layers=2)

# ``default`` is sized for the 20-minute budget on 2 CPU cores: a shorter schedule than the
# paper's 200 epochs, so a higher peak lr (2e-3) and a proportionally shorter warm-up. Its teacher
# is the 2.0 M-parameter ``large`` preset (21.9x the student's parameters, 31.8x its FLOPs): trained
# once (most of an hour on 2 cores, measured: docs/results/2026-12-17_docstring_measurements.md#pdckdcoreconfig),
# shipped as models/teacher_large.pt and reused by the main job.
PRESETS: dict[str, TrainConfig] = {
    "quick": TrainConfig(preset="quick", data_size="quick", teacher_preset="quick",
                         student=StudentConfig(hidden=32), teacher_epochs=3, student_epochs=4,
                         batch_size=32, lr=2e-3, warmup_epochs=1, subspace_k=8),
    "default": TrainConfig(preset="default", data_size="default", teacher_preset="large",
                           student=StudentConfig(hidden=128), teacher_epochs=25, student_epochs=40,
                           batch_size=64, lr=2e-3, warmup_epochs=4),
    "paper": TrainConfig(preset="paper", data_size="default", teacher_preset="paper",
                         student=StudentConfig(hidden=128), teacher_epochs=100, student_epochs=200,
                         batch_size=64, warmup_epochs=10),
}


RECIPE_HELP = "VARIANT[+U<N>][+swing], e.g. M0, M3, M3+U16, M3+U64+swing"


def recipe_overrides(name: str) -> dict:
    """A recipe name -> TrainConfig overrides: ``VARIANT[+U<N>][+swing]`` is the loss variant, an
    IMU-only pool of N synthetic subjects (``unlabelled="synthetic:N"``) and the swing-gated physics
    term. The one spelling the study (``pdckd-bench pareto --variants``) and the main job share.

    Raises:
        ValueError: not a recipe, or a combination no loss has (a pool without a label-free term,
            a gate without the physics term).
    """
    import re

    m = re.fullmatch(r"(M[0-3])(?:\+U(\d+))?(\+swing)?", name)
    if not m:
        raise ValueError(f"recipe {name!r}: expected {RECIPE_HELP}")
    variant, pool, swing = m.group(1), m.group(2), m.group(3)
    if pool is not None and (int(pool) < 1 or variant == "M0"):
        raise ValueError(f"recipe {name!r}: +U<N> needs N >= 1 and a label-free term (M1..M3)")
    if swing and variant != "M3":
        raise ValueError(f"recipe {name!r}: +swing gates the physics term, which only M3 has")
    return {"variant": variant, "unlabelled": f"synthetic:{int(pool)}" if pool else None,
            "physics_gate": "swing" if swing else "none"}


def make_config(preset: str, **overrides) -> TrainConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; expected one of {tuple(PRESETS)}")
    cfg = PRESETS[preset]
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if overrides.get("baseline") == "larger":
        overrides.setdefault("student", LARGER_STUDENT)
    return replace(cfg, **overrides)
