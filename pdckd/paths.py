"""Where the repository's shipped artifacts live. Pure Python (pathlib only).

``models/`` sits next to the ``pdckd`` package in a source checkout (an editable install); a wheel
does not carry it, so every caller checks that the file it wants exists and says so when it does not.
"""

from pathlib import Path

#: the repository root of a source checkout (the folder holding ``pdckd/``, ``models/``, ``tests/``)
REPO_ROOT = Path(__file__).resolve().parent.parent
#: the shipped teacher, student and exported artifacts (``models/manifest.json``, ``teacher_large.pt``, ...)
SHIPPED_MODELS = REPO_ROOT / "models"
