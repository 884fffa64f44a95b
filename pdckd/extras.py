"""Console scripts that need an optional extra say which one, instead of a traceback.

``pip install pdckd`` installs numpy + onnxruntime only (the gateway runtime), yet every console
script of the package is installed with it. A script whose torch/scipy/onnx/... imports fail
prints the extra that provides them and exits with status 2. Pure Python: importing this module
imports nothing else.
"""

from __future__ import annotations

import importlib
import sys

#: top-level modules of the optional dependencies -> the smallest extra that installs them
EXTRA_OF = {"torch": "train", "scipy": "train", "tqdm": "train", "matplotlib": "train", "threadpoolctl": "train",
            "onnx": "export", "onnxscript": "export", "psutil": "bench", "openvino": "openvino",
            "pywt": "dev", "pytest": "dev", "hypothesis": "dev", "matio": "import",
            "ray": "cluster"}


def missing_extra(e: ModuleNotFoundError) -> str | None:
    """The extra that provides the module an ImportError is about, or None if it is not ours."""
    return EXTRA_OF.get((e.name or "").split(".")[0])


def extra_message(what: str, e: ModuleNotFoundError, extra: str | None = None) -> str | None:
    """The message for a missing optional dependency; ``extra`` overrides the module's own extra
    (a command needs all of its extra, not just the module that failed first). None: not ours."""
    if missing_extra(e) is None:
        return None
    return (f"{what} needs the optional dependency {e.name!r}, which `pip install pdckd` (the runtime only) "
            f"does not install: pip install 'pdckd[{extra or missing_extra(e)}]'")


def _run(prog: str, module: str, extra: str) -> int:
    try:  # a CLI may import its heavy dependencies lazily, inside main: both places are covered
        return importlib.import_module(module).main()
    except ModuleNotFoundError as e:
        msg = extra_message(prog, e, extra)
        if msg is None:
            raise
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return 2


def pdckd_data() -> int:
    return _run("pdckd-data", "pdckd.cli.data", "train")


def pdckd_train() -> int:
    return _run("pdckd-train", "pdckd.cli.train", "train")


def pdckd_export() -> int:
    return _run("pdckd-export", "pdckd.export.cli", "export")


def pdckd_bench() -> int:
    return _run("pdckd-bench", "pdckd.cli.bench", "bench")


def pdckd_report() -> int:
    return _run("pdckd-report", "pdckd.report.cli", "all")


def pdckd_run() -> int:
    return _run("pdckd-run", "pdckd.cli.run", "all")
