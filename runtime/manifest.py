"""Read and verify an exported model directory (docs/contracts.md, "Exported artifacts").

A directory holds ``manifest.json`` and the ONNX files it lists, each with its sha256. Nothing is
trusted before it is checked: the manifest's format and version, the fields the runtime relies on,
and the hash of the model file about to be loaded. A model file is read once; its sha256 is taken
of those bytes and the same bytes go to onnxruntime (``ModelFile.data``), so what runs is what was
verified; a model that keeps tensors in external data files is refused. Every failure is a
:class:`ModelLoadError` naming the file and what was expected.

Format version 2 (pdckd-export since issue 14) adds ``full_scale`` (sensor ranges), ``input_stats``
(training statistics for the out-of-distribution score) and the ``steps`` model (many grid steps
of many streams per call). A version-1 manifest is refused with the command that re-exports it.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pdckd.io import sha256_file  # noqa: F401  (the manifest's hash; exporters import it from here)

from .errors import ModelLoadError
from .modelbytes import WireError, external_tensors
from .plausibility import FullScale, InputStats

MANIFEST_NAME = "manifest.json"
FORMAT = "pdckd-onnx"
FORMAT_VERSION = 2  # 2: full_scale, input_stats, the steps model, metadata_props in every .onnx (the exporter writes these)
_REQUIRED = ("format", "format_version", "inputs", "outputs", "channels", "joints", "torque_units",
             "seq_len", "sample_rate_hz", "models", "full_scale", "input_stats")


@dataclass(frozen=True)
class ModelFile:
    """One verified model file of a manifest."""

    variant: str  # "fp32", "int8", "step", ...
    path: Path
    sha256: str
    entry: dict  # the manifest's entry, e.g. {"file", "sha256", "bytes", "state": {...}}
    data: bytes = field(default=b"", repr=False, compare=False)  # the verified bytes: load these, not the path


@dataclass(frozen=True)
class Manifest:
    """The parts of ``manifest.json`` the runtime uses, validated; ``raw`` keeps the whole dict."""

    directory: Path
    channels: tuple[str, ...]
    channel_units: tuple[str, ...]
    joints: tuple[str, ...]
    torque_units: str
    seq_len: int
    sample_rate_hz: float
    input_name: str
    output_name: str
    default_variant: str
    full_scale: FullScale
    input_stats: InputStats
    raw: dict

    @property
    def variants(self) -> tuple[str, ...]:
        return tuple(self.raw["models"])

    def model(self, variant: str) -> ModelFile:
        """The entry of one variant, with its sha256 verified against the file on disk."""
        models = self.raw["models"]
        if variant not in models:
            raise ModelLoadError(f"{self.directory / MANIFEST_NAME}: no model variant {variant!r}; "
                                 f"expected one of {sorted(models)}")
        entry = models[variant]
        if not isinstance(entry, dict) or not isinstance(entry.get("file"), str) or not isinstance(entry.get("sha256"), str):
            raise ModelLoadError(f"{self.directory / MANIFEST_NAME}: models.{variant} must have string "
                                 f"'file' and 'sha256', got {entry!r}")
        name = entry["file"]
        if Path(name).name != name:  # a manifest must not point outside its own directory
            raise ModelLoadError(f"{self.directory / MANIFEST_NAME}: models.{variant}.file {name!r} "
                                 "must be a plain file name inside the model directory")
        path = self.directory / name
        data = read_verified(path, entry["sha256"])
        return ModelFile(variant=variant, path=path, sha256=entry["sha256"].lower(), entry=entry, data=data)


def read_verified(path: Path, expected: str) -> bytes:
    """The file's bytes, read once, after checking their sha256 and that the model keeps no tensor
    in an external data file (onnxruntime would open that one by path, unverified)."""
    if not path.is_file():
        raise ModelLoadError(f"{path}: model file not found (listed in {MANIFEST_NAME})")
    data = path.read_bytes()
    got = hashlib.sha256(data).hexdigest()
    if got != expected.strip().lower():
        raise ModelLoadError(f"{path}: sha256 mismatch: file has {got}, manifest expects {expected} "
                             "(file modified, truncated or from another export)")
    try:
        ext = external_tensors(data)
    except WireError as e:
        raise ModelLoadError(f"{path}: not a well-formed ONNX protobuf ({e})") from None
    if ext:
        raise ModelLoadError(f"{path}: {len(ext)} tensor(s) stored in external data files ({', '.join(ext[:3])}"
                             f"{', ...' if len(ext) > 3 else ''}); the runtime loads only self-contained models, "
                             "whose every byte the manifest's sha256 covers (re-export with weights inline)")
    return data


def _io_entry(m: dict, key: str, path: Path) -> dict:
    ios = m[key]
    if not isinstance(ios, list) or not ios or not isinstance(ios[0], dict) or not isinstance(ios[0].get("name"), str):
        raise ModelLoadError(f"{path}: {key!r} must be a non-empty list of {{'name', 'shape', 'dtype'}}, got {ios!r}")
    return ios[0]


def read_manifest(directory: str | os.PathLike) -> Manifest:
    """Load and validate ``directory/manifest.json``; raises ModelLoadError naming the problem."""
    directory = Path(directory)
    path = directory / MANIFEST_NAME
    if not directory.is_dir():
        raise ModelLoadError(f"{directory}: model directory not found")
    if not path.is_file():
        raise ModelLoadError(f"{path}: manifest not found; expected the {MANIFEST_NAME} written by pdckd-export")
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelLoadError(f"{path}: not valid JSON (corrupt or truncated?): {e}") from e
    if not isinstance(m, dict):
        raise ModelLoadError(f"{path}: expected a JSON object, got {type(m).__name__}")
    if m.get("format") != FORMAT:
        raise ModelLoadError(f"{path}: format {m.get('format')!r}, expected {FORMAT!r}")
    if m.get("format_version") != FORMAT_VERSION:
        old = isinstance(m.get("format_version"), int) and m.get("format_version") < FORMAT_VERSION
        raise ModelLoadError(f"{path}: unsupported format_version {m.get('format_version')!r}; this runtime reads "
                             f"version {FORMAT_VERSION}" + (" (it adds sensor full-scale limits, training input "
                             "statistics and the multi-step model): re-export the checkpoint with "
                             "`pdckd-export CHECKPOINT --out DIR --force`" if old else ""))
    missing = [k for k in _REQUIRED if k not in m]
    if missing:
        raise ModelLoadError(f"{path}: manifest lacks required fields {missing}")
    channels = m["channels"]
    if not isinstance(channels, list) or not channels or not all(isinstance(c, str) for c in channels) \
            or len(set(channels)) != len(channels):
        raise ModelLoadError(f"{path}: 'channels' must be a list of distinct names, got {channels!r}")
    units = m.get("channel_units", [""] * len(channels))
    if not isinstance(units, list) or len(units) != len(channels):
        raise ModelLoadError(f"{path}: 'channel_units' must list one unit per channel ({len(channels)})")
    joints = m["joints"]
    if not isinstance(joints, list) or not joints or not all(isinstance(j, str) for j in joints):
        raise ModelLoadError(f"{path}: 'joints' must be a non-empty list of names, got {joints!r}")
    seq_len, rate = m["seq_len"], m["sample_rate_hz"]
    if not isinstance(seq_len, int) or isinstance(seq_len, bool) or seq_len < 2:
        raise ModelLoadError(f"{path}: 'seq_len' must be an integer >= 2, got {seq_len!r}")
    if not isinstance(rate, (int, float)) or isinstance(rate, bool) or not rate > 0:
        raise ModelLoadError(f"{path}: 'sample_rate_hz' must be a positive number, got {rate!r}")
    if not isinstance(m["models"], dict) or not m["models"]:
        raise ModelLoadError(f"{path}: 'models' must map variant names to files, got {m['models']!r}")
    inp, out = _io_entry(m, "inputs", path), _io_entry(m, "outputs", path)
    shape = inp.get("shape")
    if not isinstance(shape, list) or len(shape) != 3 or shape[1] != seq_len or shape[2] != len(channels):
        raise ModelLoadError(f"{path}: input shape {shape!r} disagrees with seq_len {seq_len} and "
                             f"{len(channels)} channels; expected ['batch', {seq_len}, {len(channels)}]")
    default = m.get("default_variant", "fp32")
    if default not in m["models"]:
        raise ModelLoadError(f"{path}: default_variant {default!r} is not one of {sorted(m['models'])}")
    return Manifest(directory=directory, channels=tuple(channels), channel_units=tuple(str(u) for u in units),
                    joints=tuple(joints), torque_units=str(m["torque_units"]), seq_len=seq_len,
                    sample_rate_hz=float(rate), input_name=inp["name"], output_name=out["name"],
                    default_variant=default, full_scale=FullScale.from_manifest(m["full_scale"], str(path)),
                    input_stats=InputStats.from_manifest(m["input_stats"], len(channels), str(path)), raw=m)


def resolve(model_dir_or_onnx: str | os.PathLike, variant: str | None) -> tuple[Manifest, ModelFile]:
    """Accept a model directory or one of its ``.onnx`` files; return the manifest and the verified
    file of the requested variant (the manifest's default when ``variant`` is None)."""
    p = Path(model_dir_or_onnx)
    if p.suffix == ".onnx" or p.is_file():
        man = read_manifest(p.parent)
        by_file = {e.get("file"): v for v, e in man.raw["models"].items() if isinstance(e, dict)}
        if p.name not in by_file:
            raise ModelLoadError(f"{p}: file not listed in {p.parent / MANIFEST_NAME}; listed: {sorted(k for k in by_file if k)}")
        if variant is not None and by_file[p.name] != variant:
            raise ModelLoadError(f"{p}: is variant {by_file[p.name]!r} in the manifest, but variant={variant!r} was asked")
        return man, man.model(by_file[p.name])
    man = read_manifest(p)
    return man, man.model(variant if variant is not None else man.default_variant)


def state_spec(model: ModelFile) -> tuple[str, list[Any]]:
    """(name, shape) of a step model's recurrent state input, from its manifest entry."""
    st = model.entry.get("state")
    if not isinstance(st, dict) or not isinstance(st.get("name"), str) or not isinstance(st.get("shape"), list) \
            or len(st["shape"]) != 3:
        raise ModelLoadError(f"{model.path}: manifest entry of the step model needs "
                             f"'state': {{'name': ..., 'shape': [layers, 'batch', hidden]}}, got {st!r}")
    return st["name"], st["shape"]
