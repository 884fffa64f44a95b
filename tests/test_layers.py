"""The architecture as checked rules (docs/design.md §2, §7): layers, no import cycles, one home per job.

Every ``import`` statement of the package is read with ``ast`` — module-level and lazy (inside a
function) alike, since a lazy upward import is still an upward dependency. A rule broken here is a
design change: move the code to its layer instead of widening the table.
"""

from __future__ import annotations

import ast
import sys
import tomllib
from pathlib import Path

import pytest

from pdckd.paths import REPO_ROOT

#: package name -> source folder, as pyproject.toml's package-dir maps them (the card's top level:
#: the core in pdckd/, export/, runtime/ and bench/ beside it)
PACKAGE_DIR = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]["package-dir"]

#: layer of each top-level part; a module may import only its own layer and those below
LAYER = {"base": 1, "runtime": 2, "data": 3, "core": 3, "export": 4, "bench": 5, "report": 6, "cli": 7}
BASE = {"pdckd", "pdckd.errors", "pdckd.io", "pdckd.paths", "pdckd.schema", "pdckd.sensors", "pdckd.extras", "pdckd.timing"}


def _modules() -> dict[str, Path]:
    """Every module of the package, named by its import name (a mapped folder's files under its package)."""
    out = {}
    for pkg, folder in PACKAGE_DIR.items():
        root = REPO_ROOT / folder
        for p in sorted(root.rglob("*.py")):
            parts = pkg.split(".") + list(p.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


MODULES = _modules()


def _part(mod: str) -> str:
    if mod in BASE:
        return "base"
    part = mod.split(".")[1]
    assert part in LAYER, f"{mod}: a new top-level part of pdckd must be given a layer in this test"
    return part


def _imports(mod: str, path: Path) -> set[str]:
    """The pdckd modules ``mod`` imports: ``from X import name`` counts as importing X.name when that
    is a module (a submodule import needs only the package's __init__ to have started), else X."""
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "pdckd")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            if src.split(".")[0] != "pdckd":
                continue
            subs = [f"{src}.{a.name}" for a in node.names if f"{src}.{a.name}" in MODULES]
            found.update(subs)
            if len(subs) < len(node.names):
                found.add(src)
    found.discard(mod)
    return found


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def test_every_import_points_down_or_sideways():
    up = [f"{m} (layer {LAYER[_part(m)]}, {_part(m)}) imports {d} (layer {LAYER[_part(d)]}, {_part(d)})"
          for m, deps in GRAPH.items() for d in sorted(deps) if d in MODULES and LAYER[_part(d)] > LAYER[_part(m)]]
    assert up == []


def test_every_import_resolves_to_a_module_of_the_package():
    unknown = [f"{m} imports {d}" for m, deps in GRAPH.items() for d in sorted(deps) if d not in MODULES]
    assert unknown == []


def test_no_import_cycles():
    """Tarjan's strongly connected components over the module graph: every component is one module."""
    index, low, stack, on, sccs = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH.get(v, ()):
            if w not in MODULES:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            sccs.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in MODULES:
        if v not in index:
            visit(v)
    assert [c for c in sccs if len(c) > 1] == []


def test_the_checker_sees_upward_and_circular_imports(tmp_path):
    """The rule test on a tiny tree of its own: it must flag what it exists to flag."""
    global MODULES, GRAPH
    saved = MODULES, GRAPH
    try:
        MODULES = {"pdckd.runtime.a": tmp_path / "a.py", "pdckd.core.b": tmp_path / "b.py"}
        (tmp_path / "a.py").write_text("def f():\n    from pdckd.core import b\n")  # lazy and upward
        (tmp_path / "b.py").write_text("from pdckd.runtime import a\n")
        GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}
        with pytest.raises(AssertionError, match="pdckd.runtime.a .* imports pdckd.core.b"):
            test_every_import_points_down_or_sideways()
        with pytest.raises(AssertionError, match=r"pdckd.core.b', 'pdckd.runtime.a"):
            test_no_import_cycles()
    finally:
        MODULES, GRAPH = saved


# ------------------------------------------------------------------------ one home per job

#: (call pattern, the one module allowed to make it, why)
WRITERS = {
    "os.replace": "an atomic rename",
    "tempfile.mkstemp": "a temporary file beside the destination",
    ".write_text": "a non-atomic text write",
    ".write_bytes": "a non-atomic byte write",
    "torch.save": "a checkpoint write",
    "np.savez": "an archive write",
    "np.save": "an array write",
    "os.rename": "a rename",
    "shutil.copy": "a non-atomic copy",
    "shutil.copy2": "a non-atomic copy",
    "shutil.copyfile": "a non-atomic copy",
    ".savefig": "a figure write",
    "open(w)": "a file opened for writing",
}
#: the staging directory of the export is a different job (whole-directory swap: pdckd.export.outdir)
ALLOWED = {"pdckd/io.py": set(WRITERS), "export/outdir.py": {"os.replace"},
           # a job's log.txt grows while the job runs (it is read for the failure tail): a stream, not a result;
           # /proc/self/clear_refs resets the peak-RSS count of a Ray worker between jobs: a kernel control file
           "pdckd/report/jobs.py": {"open(w)"}}


def _write_calls(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Attribute):
            owner = f.value.id if isinstance(f.value, ast.Name) else None
            if f"{owner}.{f.attr}" in WRITERS:
                yield f"{owner}.{f.attr}", node.lineno
            elif f.attr in ("write_text", "write_bytes", "savefig"):
                yield f".{f.attr}", node.lineno
        elif isinstance(f, ast.Name) and f.id == "open":
            mode = node.args[1] if len(node.args) > 1 else next((k.value for k in node.keywords if k.arg == "mode"), None)
            if isinstance(mode, ast.Constant) and isinstance(mode.value, str) and set(mode.value) & set("wax"):
                yield "open(w)", node.lineno


def _bad_writes(modules: dict[str, Path], root: Path = REPO_ROOT) -> list[str]:
    bad = []
    for p in modules.values():
        rel = p.relative_to(root).as_posix()
        for what, line in _write_calls(p):
            if what not in ALLOWED.get(rel, set()):
                bad.append(f"{rel}:{line}: {what} ({WRITERS[what]}): use pdckd.io")
    return bad


def test_files_are_written_only_through_pdckd_io():
    assert _bad_writes(MODULES) == []


def test_the_writer_rule_sees_each_kind_of_write(tmp_path):
    src = tmp_path / "pdckd" / "x.py"
    src.parent.mkdir()
    src.write_text("import os, shutil, torch\nimport numpy as np\n"
                   "def f(p, fig, a):\n    os.replace(p, p)\n    shutil.copy2(p, p)\n    torch.save(a, p)\n"
                   "    np.savez(p, a=a)\n    p.write_text('x')\n    fig.savefig(p)\n    open(p, 'w')\n"
                   "    open(p)\n    'a'.replace('a', 'b')\n")  # the last two read or are str methods: not writes
    found = sorted(w.split(": ")[1].split(" (")[0] for w in _bad_writes({"pdckd.x": src}, tmp_path))
    assert found == sorted(["os.replace", "shutil.copy2", "torch.save", "np.savez", ".write_text", ".savefig", "open(w)"])


def _literal_homes(text: str) -> list[str]:
    return sorted(p.relative_to(REPO_ROOT).as_posix() for p in MODULES.values()
                  if any(isinstance(n, ast.Constant) and n.value == text
                         for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))))


@pytest.mark.parametrize("literal, home", [
    ("pdckd-teacher", "pdckd/core/checkpoint.py"),  # the teacher checkpoint format
    ("pdckd-student", "pdckd/core/checkpoint.py"),  # the student checkpoint format
    ("pdckd-onnx", "runtime/manifest.py"),  # the manifest format (the exporter imports it)
    ("manifest.json", "runtime/manifest.py"),
    ("pdckd-fault-detector", "runtime/faults.py"),  # the fault detector file (the exporter imports it)
])
def test_each_format_is_named_in_one_module(literal, home):
    assert _literal_homes(literal) == [home]


def _callers(name: str) -> list[str]:
    out = []
    for p in MODULES.values():
        for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(n, ast.Call) and (getattr(n.func, "attr", None) == name or getattr(n.func, "id", None) == name):
                out.append(p.relative_to(REPO_ROOT).as_posix())
    return sorted(set(out))


def _attribute_users(attr: str) -> list[str]:
    return sorted(p.relative_to(REPO_ROOT).as_posix() for p in MODULES.values()
                  if any(isinstance(n, ast.Attribute) and n.attr == attr
                         for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))))


def _definers(name: str) -> list[str]:
    return sorted(p.relative_to(REPO_ROOT).as_posix() for p in MODULES.values()
                  if any(isinstance(n, (ast.FunctionDef, ast.ClassDef)) and n.name == name
                         for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))))


def test_one_owner_for_sessions_timers_and_splits():
    assert _callers("InferenceSession") == ["runtime/session.py"]  # settings applied in one place
    assert _callers("SessionOptions") == ["runtime/session.py"]
    assert _attribute_users("perf_counter_ns") == ["pdckd/timing.py"]  # the one latency clock
    for fn in ("split_counts", "subject_split"):
        assert _definers(fn) == ["pdckd/data/split.py"]

def _third_party_importers(top: str) -> list[str]:
    """Modules of the package with an ``import top`` / ``from top[.x] import`` anywhere (lazy ones included)."""
    out = []
    for p in MODULES.values():
        for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            names = ([a.name for a in n.names] if isinstance(n, ast.Import)
                     else [n.module or ""] if isinstance(n, ast.ImportFrom) and not n.level else [])
            if any(x == top or x.startswith(top + ".") for x in names):
                out.append(p.relative_to(REPO_ROOT).as_posix())
    return sorted(set(out))


def test_ray_has_one_home():
    """Ray (the [cluster] extra) is the Ray executor's business only: no other module, the runtime and
    the base layer included, may import it (tests/test_package.py: the CLIs do not load it either)."""
    assert _third_party_importers("ray") == ["pdckd/report/ray_exec.py"]

# The torch-free runtime (every runtime and base module imports, and runs, with torch, scipy, onnx,
# matplotlib, tqdm, pdckd.data and pdckd.export blocked): tests/runtime/test_notorch.py.
