"""Data identity that is the same on every machine.

A teacher (or a report run) is reused only when it was trained on the same data. The identity of
the data must therefore not depend on the CPU that produced it: the synthetic generator's arrays
differ in their last float bits between CPUs (libm's sin/cos, BLAS reduction order), so a hash of
raw float bytes made the shipped teacher unusable on every new machine.

* Synthetic data are identified by what determines them: the generator config and
  ``GENERATOR_VERSION`` (``SynthConfig.key()``). Same key → same arrays to float32 rounding.
* Loaded data (a ``.npz``, a recording) are identified by their values rounded to
  :data:`ROUND_DECIMALS` decimals in their own units (m/s², rad/s, N·m/kg, s): far below sensor
  noise, so a float64 → float32 round trip or a re-export of the same recording keeps the identity.

numpy only: this module is imported by the data layer, not by torch code.
"""

from __future__ import annotations

import hashlib

import numpy as np

#: decimals kept before hashing loaded data (1e-4 m/s², rad/s, N·m/kg, s)
ROUND_DECIMALS = 4
SYNTHETIC_PREFIX = "syn-"


def synthetic_fingerprint(config_key: str) -> str:
    """Identity of a synthetic set from its config key (config + generator version)."""
    return SYNTHETIC_PREFIX + config_key


def values_fingerprint(cycles) -> str:
    """Hash of a GaitCycles' inputs, labels, durations and split, rounded to ROUND_DECIMALS.

    ``+ 0.0`` folds −0.0 into 0.0, which rounding small negatives produces.
    """
    h = hashlib.sha256()
    for a in (cycles.x, cycles.y, cycles.duration):
        r = np.round(np.asarray(a, dtype=np.float64), ROUND_DECIMALS) + 0.0
        h.update(np.ascontiguousarray(r).tobytes())
    h.update(np.ascontiguousarray(cycles.split, dtype=np.int8).tobytes())
    return h.hexdigest()[:16]


def data_fingerprint(cycles, desc: dict | None = None) -> str:
    """The identity recorded with every model: ``desc['fingerprint']`` when the loader stated one
    (synthetic data, a report's staged file), else the rounded-values hash."""
    if desc and desc.get("fingerprint"):
        return str(desc["fingerprint"])
    return values_fingerprint(cycles)
