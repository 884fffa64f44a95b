"""``manifest.json``: what the runtime needs to use the artifacts, and the evidence they are right.

Layout: docs/contracts.md ("Exported artifacts"). Written last, after every check has passed, so
a directory with a manifest is a directory whose files were verified.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

FORMAT = "pdckd-onnx"
FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.json"


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while b := f.read(chunk):
            h.update(b)
    return h.hexdigest()


def file_entry(path: Path, **extra: Any) -> dict[str, Any]:
    return {"file": path.name, "sha256": sha256_file(path), "bytes": path.stat().st_size, **extra}


def versions() -> dict[str, str]:
    import numpy
    import onnx
    import onnxruntime
    import torch

    from .. import __version__

    return {"pdckd": __version__, "torch": torch.__version__, "onnx": onnx.__version__,
            "onnxruntime": onnxruntime.__version__, "numpy": numpy.__version__, "python": platform.python_version()}


def utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def write_manifest(directory: Path, manifest: dict[str, Any]) -> Path:
    """Write ``manifest.json`` via a temporary file and rename (never a half-written manifest)."""
    path = directory / MANIFEST_NAME
    tmp = directory / f".{MANIFEST_NAME}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(manifest, f, indent=2, sort_keys=False, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def verify_hashes(directory: Path, manifest: dict[str, Any]) -> list[str]:
    """Problems found re-hashing every model file the manifest lists (empty list: all match)."""
    problems = []
    for key, entry in manifest.get("models", {}).items():
        p = directory / entry["file"]
        if not p.is_file():
            problems.append(f"{key}: {entry['file']} missing")
            continue
        if p.stat().st_size != entry["bytes"]:
            problems.append(f"{key}: {entry['file']} is {p.stat().st_size} B, manifest says {entry['bytes']} B")
        if sha256_file(p) != entry["sha256"]:
            problems.append(f"{key}: {entry['file']} sha256 differs from the manifest")
    return problems
