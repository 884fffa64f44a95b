"""Packaging contracts: the light entry points import nothing heavy."""

import subprocess
import sys
import textwrap


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_import_pdckd_and_runtime_never_loads_torch():
    out = _run("""
        import sys
        import pdckd, pdckd.schema, pdckd.runtime
        print(sorted(m for m in ("torch", "scipy", "onnx", "ray") if m in sys.modules))
    """)
    assert out == "[]", f"light import pulled in heavy modules: {out}"


def test_the_study_clis_load_ray_only_for_the_ray_executor():
    """--executor ray is optional: parsing and the local path of pdckd-report / pdckd-bench pareto never
    import ray (pdckd.report.ray_exec imports it inside its functions)."""
    out = _run("""
        import sys
        import pdckd.report.cli, pdckd.report.pareto, pdckd.report.ray_exec, pdckd.cli.bench
        pdckd.report.cli.build_parser().parse_args(["--preset", "quick", "--out", "x", "--executor", "ray"])
        pdckd.report.pareto.build_parser().parse_args(["--executor", "ray"])
        print("ray" in sys.modules)
    """)
    assert out == "False"


def test_mapped_packages_resolve_to_their_folders():
    out = _run("""
        import pdckd, pdckd.export, pdckd.runtime, pdckd.bench, pathlib
        top = pathlib.Path(pdckd.__file__).parent.parent  # the checkout (an editable install)
        for m in (pdckd.export, pdckd.runtime, pdckd.bench):
            print(pathlib.Path(m.__file__).parent.relative_to(top))
    """)
    assert out.split() == ["export", "runtime", "bench"]  # top-level folders beside pdckd/, not inside it


def test_channel_layout():
    from pdckd import schema

    assert len(schema.CHANNELS) == 24 and len(set(schema.CHANNELS)) == 24
    assert schema.CHANNELS[schema.gyro_slice("shank")] == ("shank_gyro_x", "shank_gyro_y", "shank_gyro_z")
    try:
        schema.channel_index("knee_gyro_x")
    except KeyError as e:
        assert "knee_gyro_x" in str(e)
    else:
        raise AssertionError("unknown channel accepted")
