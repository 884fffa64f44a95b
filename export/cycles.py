"""Which labelled cycles the export verifies on: the data the checkpoint was trained on, or ``--data``.

The trainer records its data in ``checkpoint["train"]["data"]`` as the description returned by
``pdckd.data.source.load_cycles`` (``{"source": "synthetic", "size": ..., "seed": ...}``,
``{"source": "npz", "path": ...}`` or ``{"source": "camargo", "path": ...}``). Parity uses that
data's ``val`` split; static quantisation calibrates on its ``train`` split.
"""

from __future__ import annotations

from typing import Any

from pdckd.data.dataset import GaitCycles

from .errors import ExportError


def spec_from_checkpoint(ckpt: dict[str, Any]) -> tuple[str, dict[str, Any]] | None:
    """(spec, kwargs) for load_cycles from the checkpoint's training metadata, or None if it names no data."""
    desc = (ckpt.get("train") or {}).get("data") or {}
    if not isinstance(desc, dict):
        return None
    src = desc.get("source")
    extra = {"sensors": list(desc["sensors"])} if desc.get("sensors") else {}  # trained on a sensor subset
    if src == "synthetic":
        return "synthetic", {"size": str(desc.get("size", "default")), "seed": int(desc.get("seed", 0)), **extra}
    if src in ("npz", "camargo") and desc.get("path"):
        return str(desc["path"]), {"seed": int(desc.get("seed", 0)), **extra}
    return None


def resolve_cycles(ckpt: dict[str, Any], data: str | None, *, size: str | None = None,
                   seed: int | None = None) -> tuple[GaitCycles, dict[str, Any]]:
    """Load the labelled cycles to verify on. ``data`` (``synthetic`` or a path) overrides the checkpoint."""
    if data is None:
        found = spec_from_checkpoint(ckpt)
        if found is None:
            raise ExportError("the checkpoint does not say which data it was trained on; name it: data='synthetic' or "
                              "a path to a GaitCycles .npz or a Camargo folder (pdckd-export --data)")
        spec, kw = found
    else:
        spec, kw = data, {}
    if size is not None:
        kw["size"] = size
    if seed is not None:
        kw["seed"] = seed
    try:
        from pdckd.data.source import load_cycles
    except ImportError as e:
        raise ExportError(f"cannot load data {spec!r}: pdckd.data is incomplete in this install ({e})") from e
    try:
        return load_cycles(spec, **kw)
    except ImportError as e:  # e.g. the synthetic generator or Camargo loader module missing
        raise ExportError(f"cannot load data {spec!r}: {e}") from e
