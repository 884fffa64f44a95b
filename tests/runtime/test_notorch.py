"""The runtime depends on numpy and onnxruntime only: using it never loads torch, scipy or onnx.

Checked in a fresh interpreter in which importing those packages is made to fail, so even a lazy
import inside a code path the test exercises would surface. Every module of pdckd.runtime (the
replay example included) and of pdckd's base layer is imported there too, so a module no code path
here reaches is covered as well."""

from __future__ import annotations

import subprocess
import sys
import textwrap

HEAVY = ("torch", "scipy", "onnx", "onnxscript", "sklearn", "pandas", "matplotlib", "tqdm", "pdckd.data",
         "pdckd.export", "ray")
BASE = ("pdckd", "pdckd.errors", "pdckd.extras", "pdckd.io", "pdckd.paths", "pdckd.schema", "pdckd.timing")


def _runtime_modules() -> list[str]:
    import pkgutil

    import pdckd.runtime

    return sorted(["pdckd.runtime", *(f"pdckd.runtime.{m.name}" for m in pkgutil.iter_modules(pdckd.runtime.__path__))])


def test_using_the_runtime_never_loads_torch(tmp_path, tiny_artifacts, toy_stream):
    from pdckd.runtime.replay import write_csv
    from pdckd.schema import CHANNELS

    art = tiny_artifacts
    t, x, _ = toy_stream(8.0)
    x[600:620] = float("nan")
    csv = write_csv(tmp_path / "s.csv", t, x, CHANNELS)
    modules = [*BASE, *_runtime_modules()]
    demo = tmp_path / "demo.csv"
    code = textwrap.dedent(f"""
        import importlib.abc, sys
        HEAVY = {HEAVY!r}

        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if any(name == h or name.startswith(h + ".") for h in HEAVY):
                    raise ImportError("runtime must not import " + name)
                return None

        sys.meta_path.insert(0, Block())
        import importlib
        for m in {modules!r}:
            importlib.import_module(m)
        print("IMPORTED", len({modules!r}))
        import numpy as np
        import pdckd.runtime as rt
        from pdckd.runtime.replay import main as replay_main

        est = rt.TorqueEstimator({str(art)!r})
        y = est.predict(np.zeros((2, 101, 24), np.float32), body_mass=70.0)
        assert y.shape == (2, 101, 3)
        assert est.detector is not None  # the fault detector (pdckd.runtime.faults) is numpy-only too
        y, st = est.predict(np.zeros((2, 101, 24), np.float32), return_status=True, policy="withhold")
        assert [s.label for s in st] == ["suspect", "suspect"] and np.isnan(y).all()  # all-zero input: no gravity
        rt.TorqueEstimator({str(art)!r}, variant="int8").predict(np.zeros((101, 24)))
        step = rt.StepModel({str(art)!r})
        se = rt.StreamingEstimator(est, per_sample=True)
        t = np.arange(0, 8, 0.005)
        ph = (t % 1.1) / 1.1
        g = 4 * np.exp(-((ph - 0.8) / 0.08) ** 2) - 1.5 * np.exp(-(((ph + 0.48) % 1 - 0.5) / 0.03) ** 2)
        xs = np.zeros((t.size, 24)); xs[:, 17] = g; xs[100:110] = np.nan
        n = 0
        for i in range(0, t.size, 10):
            n += len(se.push(t[i:i + 10], xs[i:i + 10]).cycles)
        assert n >= 3, n
        try:
            est.predict(np.zeros((3, 3)))
        except rt.InvalidInputError:
            pass
        assert replay_main([{str(csv)!r}, "--model", {str(art)!r}, "--speed", "0"]) == 0
        assert replay_main(["--write-demo", {str(demo)!r}, "--seconds", "2"]) == 0  # the numpy-only demo
        print("HEAVY", sorted(m for m in sys.modules if any(m == h or m.startswith(h + ".") for h in HEAVY)))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "HEAVY []" in out.stdout, out.stdout[-2000:]
    assert f"IMPORTED {len(modules)}" in out.stdout and len(modules) > len(BASE) + 15  # all 19 runtime modules
    assert len(demo.read_text().splitlines()) == 1 + 400  # 2 s at 200 Hz
    assert "cycle" in out.stdout and "event non_finite" in out.stdout
