"""pdckd.io, the one atomic writer: complete content or the previous file, never a mix or a stray temp."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pdckd import io


def _no_temps(d):
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


def test_text_bytes_json_round_trip(tmp_path):
    p = io.atomic_write_text(tmp_path / "a" / "b.txt", "héllo\r\nx")  # parents created, no newline translation
    assert p.read_bytes() == "héllo\r\nx".encode()
    assert io.atomic_write_bytes(tmp_path / "c.bin", b"\x00\x01").read_bytes() == b"\x00\x01"
    doc = {"a": np.arange(3, dtype=np.float32), "s": np.float64(0.5), "n": np.int64(7)}
    text = io.atomic_write_json(tmp_path / "d.json", doc).read_text()
    assert json.loads(text) == {"a": [0.0, 1.0, 2.0], "s": 0.5, "n": 7}
    assert text.endswith("}\n") and text.count("\n") > 3  # indent 2 and a final newline


def test_failed_write_keeps_previous_content_and_leaves_no_temp(tmp_path):
    p = io.atomic_write_text(tmp_path / "f.txt", "old")

    def half(f):
        f.write(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        io.atomic_write(p, half)
    assert p.read_text() == "old"
    assert _no_temps(tmp_path) == []


def test_unserialisable_json_writes_nothing(tmp_path):
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        io.atomic_write_json(tmp_path / "x.json", {"a": object()})
    assert list(tmp_path.iterdir()) == []


def test_npz_torch_figure_copy(tmp_path):
    torch = pytest.importorskip("torch")
    plt = pytest.importorskip("matplotlib.pyplot")
    a = np.random.default_rng(0).normal(size=(4, 3)).astype(np.float32)
    with np.load(io.atomic_savez(tmp_path / "a.npz", x=a)) as z:
        np.testing.assert_array_equal(z["x"], a)  # bit-exact: a file format, not a computation
    t = {"w": torch.arange(5.0)}
    back = torch.load(io.atomic_torch_save(t, tmp_path / "t.pt"), weights_only=True)
    assert torch.equal(back["w"], t["w"])
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    png = io.atomic_savefig(fig, tmp_path / "f.png", dpi=50)
    plt.close(fig)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert io.atomic_copy(png, tmp_path / "g.png").read_bytes() == png.read_bytes()
    assert _no_temps(tmp_path) == []


def test_imports_the_standard_library_only():
    code = ("import sys, pdckd.io; heavy = {'numpy', 'torch', 'scipy', 'onnx', 'onnxruntime', 'matplotlib'};"
            "print(sorted(heavy & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_written_files_get_opens_mode_not_mkstemps(tmp_path):
    """mkstemp makes 0600; a manifest a gateway's service account cannot read is a broken export."""
    import os

    umask = os.umask(0o022)
    os.umask(umask)
    new = io.atomic_write_text(tmp_path / "new.json", "{}")
    assert new.stat().st_mode & 0o777 == 0o666 & ~umask
    kept = tmp_path / "kept.json"
    kept.write_text("old")
    kept.chmod(0o640)
    io.atomic_write_text(kept, "new")
    assert kept.stat().st_mode & 0o777 == 0o640 and kept.read_text() == "new"


def test_figures_are_png_whatever_the_name(tmp_path):
    plt = pytest.importorskip("matplotlib.pyplot")
    fig, ax = plt.subplots()
    out = io.atomic_savefig(fig, tmp_path / "bench.plot", dpi=30)  # a name matplotlib has no format for
    plt.close(fig)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
