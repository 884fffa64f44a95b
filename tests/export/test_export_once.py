"""run_export's order of work: the output directory is checked first, the checkpoint read once and
hashed as loaded, the data resolved from the checkpoint when none are given."""

import hashlib
import json

import pytest

from pdckd.core import checkpoint as C
from pdckd.export.errors import OutputDirError
from pdckd.export.parity import Budget
from pdckd.export.pipeline import ExportConfig, run_export

FAST = ExportConfig(latency_runs=3, latency_warmup=1, plot=False, quantize="none", default_variant="fp32",
                    reference_cycles=1, budget=Budget(int8_min_compression=1.0))


@pytest.fixture
def counted_loads(monkeypatch):
    """Every torch.load that pdckd.core.checkpoint makes, counted."""
    calls = []
    real = C.torch.load

    def load(*a, **k):
        calls.append(a[0])
        return real(*a, **k)

    monkeypatch.setattr(C.torch, "load", load)
    return calls


def test_checkpoint_read_once_and_hashed_as_loaded(tiny_checkpoint, tmp_path, counted_loads):
    res = run_export(tiny_checkpoint.ckpt, tmp_path / "out", None, cfg=FAST)  # None: the data the checkpoint names
    assert len(counted_loads) == 1  # metadata and weights from one read
    src = res.manifest["source_checkpoint"]
    assert src["sha256"] == hashlib.sha256(tiny_checkpoint.ckpt.read_bytes()).hexdigest()
    assert res.manifest["data"]["source"] == "npz" and res.manifest["data"]["path"] == str(tiny_checkpoint.data)
    assert json.loads((res.out / "manifest.json").read_text())["source_checkpoint"] == src


def test_unusable_output_directory_is_refused_before_anything_is_loaded(tiny_checkpoint, tmp_path, counted_loads):
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text("{}")  # a previous export
    with pytest.raises(OutputDirError, match=r"output directory .*already holds a previous export .*force=True"):
        run_export(tiny_checkpoint.ckpt, out, None, cfg=FAST)
    assert counted_loads == [] and (out / "manifest.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging directory left behind
