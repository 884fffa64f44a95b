"""The shipped student (models/student.pt) exports and verifies within the 60 s target (issue 4)."""

import json
import subprocess
import sys
import time

import pytest

from pdckd.export.errors import ParityError
from pdckd.paths import SHIPPED_MODELS

SHIPPED = SHIPPED_MODELS / "student.pt"


def test_parity_error_lists_every_mismatch():
    e = ParityError(["a: too far", "b: too far"])
    assert e.mismatches == ["a: too far", "b: too far"] and "2 verification check(s)" in str(e)
    assert isinstance(e, ValueError)
    with pytest.raises(ValueError):
        ParityError([])


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED.is_file(), reason="models/student.pt not shipped yet")
def test_shipped_student_exports_in_60_s(tmp_path):
    out = tmp_path / "onnx"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pdckd.export.cli", str(SHIPPED), "--out", str(out), "--json"],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    assert r.returncode == 0, r.stdout + r.stderr
    man = json.loads((out / "manifest.json").read_text())
    assert man["parity"]["passed"] and man["parity"]["int8"]["weight_compression"] >= 3.0
    assert wall <= 60.0, f"pdckd-export took {wall:.1f} s"
