"""The built wheel is the package: every module of the mapped folders, the package data, nothing else.

pyproject.toml maps ``pdckd.export``, ``pdckd.runtime`` and ``pdckd.bench`` to the top-level folders
``export/``, ``runtime/``, ``bench/`` and lists the packages by hand, so a new subpackage or data file
that is not listed would be missing from a wheel while the editable install (which reads the
folders) still works. These tests read the wheel the ``wheel`` fixture builds (tests/conftest.py).
The runtime-only install from the same wheel: tests/runtime/test_gateway_install.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import textwrap
import tomllib
import zipfile
from pathlib import Path

from pdckd.paths import REPO_ROOT

SETUPTOOLS = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def _source_files() -> set[str]:
    """Each file the checkout's mapped folders hold, as its path inside the installed package."""
    out = set()
    for pkg, folder in SETUPTOOLS["package-dir"].items():
        root = REPO_ROOT / folder
        for p in root.rglob("*"):
            rel = p.relative_to(root)
            if p.is_file() and "__pycache__" not in rel.parts and p.suffix != ".pyc":
                if pkg == "pdckd" and rel.parts[0] in ("export", "runtime", "bench"):
                    continue  # (never both: the folders moved out of pdckd/)
                out.add("/".join([*pkg.split("."), *rel.parts]))
    return out


def test_every_mapped_folder_with_an_init_is_a_listed_package():
    found = set()
    for pkg, folder in SETUPTOOLS["package-dir"].items():
        for init in (REPO_ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO_ROOT / folder).parts
            found.add(".".join([*pkg.split("."), *rel]))
    assert sorted(found) == sorted(SETUPTOOLS["packages"])


def test_wheel_holds_every_module_and_data_file_and_nothing_else(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = [n for n in z.namelist() if not n.split("/")[0].endswith(".dist-info")]
    assert {n.split("/")[0] for n in names} == {"pdckd"}
    have = set(names)
    want = {f for f in _source_files() if f.endswith((".py", ".toml", ".json")) or f.endswith("/demo_walk.npz")}
    assert sorted(want - have) == [], "in the source tree, missing from the wheel"
    assert sorted(have - _source_files()) == [], "in the wheel, not in the source tree"
    # the package data the code opens by path: the shipped column maps, the CI gate's baseline and its
    # pinned models, and the runtime's demo walk (the README's runtime-only snippet reads it)
    assert {"pdckd/data/maps/camargo2021.toml", "pdckd/data/maps/scherpereel2023.toml",
            "pdckd/bench/baseline.json", "pdckd/runtime/demo_walk.npz",
            *(f"pdckd/bench/baseline_models/{f}" for f in ("student.onnx", "student_int8.onnx",
                                                           "student_step.onnx"))} <= have


def test_every_module_imports_from_the_installed_wheel(wheel, tmp_path):
    """A fresh venv with the wheel installed (``--no-deps``); the third-party packages of ``[all]``
    come from this environment through a .pth line (a .pth *line* adds a path but runs none of that
    directory's .pth files, so the checkout's editable finder does not come along). Each module must
    import, and from the venv's copy, not from the checkout."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps",
                        "--target", str(site), str(wheel)], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    (site / "dev_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    code = textwrap.dedent("""
        import importlib, pkgutil, sys, pdckd
        site = sys.argv[1]
        bad = []
        for m in pkgutil.walk_packages(pdckd.__path__, "pdckd."):
            if m.name.endswith("__main__"):
                continue  # runs a CLI on import
            mod = importlib.import_module(m.name)
            if not mod.__file__.startswith(site):
                bad.append(f"{m.name} from {mod.__file__}")
        from pdckd.data.colmap import load_map
        load_map("camargo2021"); load_map("scherpereel2023")
        from pdckd.bench.gate import default_baseline_path
        assert str(default_baseline_path()).startswith(site) and default_baseline_path().is_file()
        from pdckd.bench.gate import load_baseline, pinned_artifacts
        pins = pinned_artifacts(load_baseline(default_baseline_path()), default_baseline_path())  # hashes checked
        assert all(str(p["path"]).startswith(site) for p in pins.values())
        print(len(sys.modules), bad)
    """)
    r = subprocess.run([str(py), "-c", code, str(site)], capture_output=True, text=True, timeout=300,
                       env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("[]"), r.stdout
