"""``manifest.json``, the writing side: what the runtime needs to use the artifacts, and the evidence.

The format is the runtime's (pdckd.runtime.manifest owns its name, version and file name, and the
sha256 both sides compute): the exporter writes what that reader accepts, from the same constants.
Layout: docs/contracts.md ("Exported artifacts"). Written last, after every check has passed, so
a directory with a manifest is a directory whose files were verified.
"""

from __future__ import annotations

import json
import platform
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from pdckd.io import atomic_write_text
from pdckd.runtime.manifest import FORMAT, FORMAT_VERSION, MANIFEST_NAME, sha256_file

__all__ = ["FORMAT", "FORMAT_VERSION", "MANIFEST_NAME", "sha256_file", "file_entry", "versions", "model_metadata",
           "stamp_metadata", "write_manifest", "verify_hashes"]


def file_entry(path: Path, **extra: Any) -> dict[str, Any]:
    return {"file": path.name, "sha256": sha256_file(path), "bytes": path.stat().st_size, **extra}


def versions() -> dict[str, str]:
    import numpy
    import onnx
    import onnxruntime
    import torch

    from pdckd import __version__

    return {"pdckd": __version__, "torch": torch.__version__, "onnx": onnx.__version__,
            "onnxruntime": onnxruntime.__version__, "numpy": numpy.__version__, "python": platform.python_version()}


def model_metadata(seq_sig: dict, checkpoint_sha256: str | None, full_scale: dict,
                   format_version: int, channels: tuple[str, ...] | None = None) -> dict[str, str]:
    """The contract every exported .onnx carries in ``metadata_props`` (onnxruntime:
    ``session.get_modelmeta().custom_metadata_map``; shown by model viewers such as Netron), so a
    gateway handed only the .onnx still knows its inputs. Values are strings (JSON for lists and
    objects). The manifest stays the verified source: these are not hashed separately. ``channels``:
    the model's input channels (default all 24; a sensor subset lists only its own)."""
    from pdckd.schema import (
        CHANNEL_UNITS,
        CHANNELS,
        JOINTS,
        SAMPLE_RATE_HZ,
        SEQ_LEN,
        TORQUE_UNITS,
    )

    chans = CHANNELS if channels is None else tuple(channels)
    return {
        "pdckd.format": FORMAT, "pdckd.format_version": str(format_version),
        "pdckd.channels": json.dumps(list(chans)),
        "pdckd.channel_units": json.dumps([CHANNEL_UNITS[CHANNELS.index(c)] for c in chans]),
        "pdckd.joints": json.dumps(list(JOINTS)), "pdckd.torque_units": TORQUE_UNITS,
        "pdckd.seq_len": str(SEQ_LEN), "pdckd.sample_rate_hz": repr(float(SAMPLE_RATE_HZ)),
        "pdckd.full_scale": json.dumps(full_scale), "pdckd.source_checkpoint_sha256": checkpoint_sha256 or "",
        "pdckd.cycle_signature": json.dumps(seq_sig),
        "pdckd.note": "inputs are raw units in channel order; manifest.json beside this file is the verified source",
    }


def stamp_metadata(path: Path, props: dict[str, str]) -> None:
    """Replace the pdckd.* entries of ``metadata_props`` in an .onnx file (weights stay inline)."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    keep = [(p.key, p.value) for p in model.metadata_props if not p.key.startswith("pdckd.")]
    del model.metadata_props[:]
    for k, v in [*keep, *props.items()]:
        model.metadata_props.add(key=k, value=v)
    onnx.save_model(model, str(path), save_as_external_data=False)


def utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def write_manifest(directory: Path, manifest: dict[str, Any]) -> Path:
    """Write ``manifest.json`` via a temporary file and rename (never a half-written manifest)."""
    text = json.dumps(manifest, indent=2, allow_nan=False) + "\n"  # NaN is not JSON: refuse, never write it
    return atomic_write_text(directory / MANIFEST_NAME, text)


def verify_hashes(directory: Path, manifest: dict[str, Any]) -> list[str]:
    """Problems found re-hashing every model file (and the fault detector) the manifest lists (empty list: all match)."""
    problems = []
    files = dict(manifest.get("models", {}))
    if isinstance(manifest.get("detector"), dict):
        files["detector"] = manifest["detector"]  # the fault detector file, hashed like the models
    for key, entry in files.items():
        p = directory / entry["file"]
        if not p.is_file():
            problems.append(f"{key}: {entry['file']} missing")
            continue
        if p.stat().st_size != entry["bytes"]:
            problems.append(f"{key}: {entry['file']} is {p.stat().st_size} B, manifest says {entry['bytes']} B")
        if sha256_file(p) != entry["sha256"]:
            problems.append(f"{key}: {entry['file']} sha256 differs from the manifest")
    return problems
