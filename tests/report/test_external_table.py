"""The report's table "External population" (pdckd.report.external)."""

import numpy as np
import pytest

from pdckd.report.external import external_table


def _run(group, seed, test_r2, ext_r2=None, width=0.02):
    r = {"group": group, "seed": seed, "status": "ok", "test": {"student": {"r2": list(test_r2)}}, "external": None}
    if ext_r2 is not None:
        r["external"] = {"population": {"fingerprint": "syn-external-k", "subjects": 24, "cycles": 3456},
                         "student": {"r2": list(ext_r2), "rmse": [0.1] * 3, "pce": [0.1] * 3,
                                     "peak_error_mean": [0.1] * 3},
                         "r2_ci95": {"student": {"width": [width] * 3}}}
    return r


def test_external_beside_test_and_m3_minus_m0_paired_by_seed():
    runs = {}
    for s in (0, 1, 2):
        runs[f"M0/{s}"] = _run("M0", s, [0.90, 0.94, 0.98], [0.80 + 0.01 * s, 0.90, 0.95])
        runs[f"M3/{s}"] = _run("M3", s, [0.89, 0.94, 0.98], [0.82 + 0.01 * s, 0.91, 0.95])
    runs["old/0"] = _run("fitnets", 0, [0.5, 0.5, 0.5])  # recorded before the population existed
    R = {"runs": runs, "base_hidden": 128}
    out, md = external_table(R)
    assert out["M0"]["hip"]["external_r2"]["mean"] == pytest.approx(0.81, abs=1e-12)
    assert out["M3"]["hip"]["test_r2"]["mean"] == pytest.approx(0.89, abs=1e-12)
    assert out["M0"]["hip"]["external_ci95_width"] == pytest.approx(0.02)
    assert out["fitnets"]["seeds_with_external"] == [] and out["fitnets"]["hip"]["external_r2"].get("n", 0) == 0
    kd = out["kd_gain"]["h128/hip"]["r2"]
    assert kd["n"] == 3 and kd["delta"] == pytest.approx(0.02, abs=1e-12)  # the same +0.02 on every seed
    assert "24 subjects, 3456 cycles" in md and "| fitnets | hip | 1 | 0.5000 | — | — |" in md
