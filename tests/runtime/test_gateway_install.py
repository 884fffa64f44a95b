"""The gateway install, tested as a gateway installs it: a fresh venv with numpy + onnxruntime and
the package alone (no torch, scipy, onnx), running the README's runtime example end to end.

The venv gets numpy and onnxruntime through pip (whatever index pip is configured with; here a
local one) and the package as a built wheel (the session fixture ``wheel`` of ``tests/conftest.py``
builds it from a copy of the sources) with ``--no-deps``, so nothing the dev environment has can leak in (no
``--system-site-packages``). Measured here: ~10-15 s, so not behind the slow marker.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pdckd.paths import REPO_ROOT as ROOT
from pdckd.paths import SHIPPED_MODELS


def readme_block(marker: str, lang: str = "bash") -> str:
    """The first ```lang block after ``<!-- marker -->`` in README.md (as .ci/run extracts it)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(rf"<!-- {marker} -->\s*```{lang}\n(.*?)```", text, re.S)
    assert m, f"README.md has no ```{lang} block after <!-- {marker} -->"
    return m.group(1).strip()


def _run(cmd, cwd: Path, env: dict, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout,
                          shell=isinstance(cmd, str))


@pytest.fixture(scope="module")
def gateway(tmp_path_factory, wheel):
    """(venv bin dir, working directory holding a copy of models/, env)."""
    tmp = tmp_path_factory.mktemp("gateway")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    r = _run([*pip, "numpy", "onnxruntime"], tmp, env)
    if r.returncode and re.search(r"No matching distribution|Could not find a version", r.stderr):
        pytest.skip(f"pip cannot obtain numpy/onnxruntime here (no index reachable): {r.stderr.strip()[-300:]}")
    assert r.returncode == 0, r.stderr
    r = _run([*pip, "--no-deps", str(wheel)], tmp, env)
    assert r.returncode == 0, r.stderr
    work = tmp / "work"
    (work / "models").mkdir(parents=True)
    for p in SHIPPED_MODELS.iterdir():
        if p.suffix in (".onnx", ".json") and p.name != "metrics.json":
            shutil.copy2(p, work / "models" / p.name)
    return venv / "bin", work, {**env, "PATH": f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"}


def test_gateway_venv_has_the_base_dependencies_only(gateway):
    bindir, work, env = gateway
    r = _run([str(bindir / "python"), "-c", "import importlib.util as u; "
              "print(sorted(m for m in ('torch', 'scipy', 'onnx', 'onnxscript', 'tqdm', 'matplotlib') if u.find_spec(m)))"],
             work, env)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr


def test_readme_runtime_example_runs_end_to_end(gateway):
    bindir, work, env = gateway
    cmd = readme_block("runtime-example")
    r = _run(["bash", "-c", f"set -eo pipefail; {cmd}"], work, env)
    assert r.returncode == 0, f"{cmd}\n{r.stdout}\n{r.stderr}"
    assert "Traceback" not in r.stderr
    cycles = re.findall(r"^cycle +\d+ .* ood [\d.]+.*$", r.stdout, re.M)
    assert len(cycles) >= 12, r.stdout  # the demo walk: ~16 s of walking at ~1.1 s per stride, all detected
    assert re.search(r"^done: 4000 samples, \d+ cycles, 0 events", r.stdout, re.M), r.stdout
    # a walker, not noise: every stride after gait initiation is ok and its peaks are human (< 2 N·m/kg)
    steady = cycles[2:]
    assert all(c.endswith("status ok") for c in steady), r.stdout
    peaks = [float(v) for c in steady for v in re.findall(r"(?:hip|knee) ([+-][\d.]+)", c)]
    assert len(peaks) == 2 * len(steady) and max(map(abs, peaks)) < 2.0, r.stdout


def test_readme_embedding_snippet_runs_without_torch(gateway):
    bindir, work, env = gateway
    code = readme_block("runtime-embedding", "python")
    r = _run([str(bindir / "python"), "-c", code], work, env)
    assert r.returncode == 0, f"{r.stdout}\n{r.stderr}"
    assert "torque (101, 3)" in r.stdout and "wearers served: 4" in r.stdout, r.stdout
    assert "status ok" in r.stdout, r.stdout  # the demo walk's steady stride is gait the detector accepts


def test_extra_features_name_their_extra(gateway):
    bindir, work, env = gateway
    r = _run([str(bindir / "pdckd-export"), "models/student.pt"], work, env)
    assert r.returncode == 2 and "pip install 'pdckd[export]'" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = _run([str(bindir / "pdckd-data"), "stream", "x.csv"], work, env)  # the physics-based demo stream
    assert r.returncode == 2 and "pip install 'pdckd[train]'" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (work / "x.csv").exists()
