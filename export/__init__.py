"""pdckd.export: student checkpoint -> folded, verified, quantised ONNX artifacts with a manifest.

Public API (imported lazily, so ``import pdckd.export`` stays cheap)::

    run_export(checkpoint, out, data=None, cfg=ExportConfig(), data_desc=None, data_options=None)
        -> ExportResult                          data: GaitCycles, a spec ("synthetic", a path) or
                                                 None (the data the checkpoint names)
    ExportConfig, Budget                         frozen configs (options, pass/fail limits)
    FoldedStudent, StepStudent, fold_head         the adapter fold (exact algebra)
    build_matmul_gru                             the GRU as MatMul ops (quantisable)
    ExportError, OutputDirError, ParityError      errors (CheckpointError: pdckd.errors)
    main                                          the ``pdckd-export`` CLI

Layout of the artifacts: docs/contracts.md ("Exported artifacts").
"""

from __future__ import annotations

import importlib

_API = {
    "run_export": "pipeline", "ExportConfig": "pipeline", "ExportResult": "pipeline",
    "Budget": "parity", "FoldedStudent": "fold", "StepStudent": "fold", "fold_head": "fold",
    "build_matmul_gru": "gru_ops", "ExportError": "errors", "OutputDirError": "errors",
    "ParityError": "errors", "main": "cli",
}
__all__ = sorted(_API)


def __getattr__(name: str):
    if name in _API:
        return getattr(importlib.import_module(f".{_API[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
