"""The gateway example: python -m pdckd.runtime.replay replays a CSV stream at a chosen pace."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np
import pytest

from pdckd.runtime.replay import main, write_csv
from pdckd.schema import CHANNELS


@pytest.fixture(scope="module")
def csv_path(tmp_path_factory, toy_stream):
    t, x, _ = toy_stream(6.0, seed=2)
    x[500:510, 4] = np.nan
    return write_csv(tmp_path_factory.mktemp("replay") / "stream.csv", t, x, CHANNELS)


def test_replay_cli_prints_cycles_at_the_requested_pace(csv_path, tiny_artifacts):
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "pdckd.runtime.replay", str(csv_path), "--model", str(tiny_artifacts),
                          "--speed", "20", "--chunk", "10", "--mass", "70"], capture_output=True, text=True, timeout=60)
    wall = time.perf_counter() - t0
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    cyc = [ln for ln in lines if ln.startswith("cycle")]
    assert len(cyc) >= 2
    assert re.match(r"cycle +\d+ +[\d.]+- +[\d.]+ s \([\d.]+ s\)  peak N\*m: hip [-+][\d.]+  knee [-+][\d.]+  "
                    r"ankle [-+][\d.]+  ood [\d.]+(  \(beyond the training cycles' max: extrapolated\))?  "
                    r"status (ok|unchecked|suspect \([a-z_:, ]+\))$", cyc[0]), cyc[0]
    assert any(ln.startswith("event non_finite") for ln in lines)
    assert lines[-1].startswith("done: 1200 samples")
    # 6 s of stream at 20x real time: at least 0.3 s of pacing (plus interpreter start)
    assert wall >= 0.3


def test_replay_fast_and_csv_errors(csv_path, tmp_path, capsys, tiny_artifacts):
    assert main([str(csv_path), "--model", str(tiny_artifacts), "--speed", "0"]) == 0
    assert "done: 1200 samples" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("t," + ",".join(CHANNELS[:-1]) + "\n0," + ",".join(["0"] * 23) + "\n")
    assert main([str(bad), "--model", str(tiny_artifacts), "--speed", "0"]) == 2
    assert "missing columns ['foot_gyro_z']" in capsys.readouterr().err
    bad.write_text("t," + ",".join(CHANNELS) + ",battery\n0," + ",".join(["0"] * 25) + "\n0.005,x" + ",0" * 24 + "\n")
    assert main([str(bad), "--model", str(tiny_artifacts), "--speed", "0"]) == 2
    cap = capsys.readouterr()
    assert "ignoring columns not used by the model: battery" in cap.out
    assert "bad.csv:3" in cap.err and "could not convert" in cap.err
    assert main([str(tmp_path / "none.csv"), "--model", str(tiny_artifacts)]) == 2


def test_write_demo_and_replay_it(tmp_path, capsys, tiny_artifacts):
    p = tmp_path / "demo.csv"
    assert main(["--write-demo", str(p), "--seconds", "8"]) == 0
    header = p.read_text().splitlines()[0].split(",")
    assert header == ["t", *CHANNELS]
    assert len(p.read_text().splitlines()) == 1 + 1600
    capsys.readouterr()
    assert main([str(p), "--model", str(tiny_artifacts), "--speed", "0"]) == 0
    out = capsys.readouterr().out
    assert out.count("\ncycle") + out.startswith("cycle") >= 3 and "done: 1600 samples" in out


def test_physics_based_stream_comes_from_the_data_layer(tmp_path, capsys, tiny_artifacts):
    """``pdckd-data stream`` writes a synthetic stream the replay reads; the runtime's old flag says where it went."""
    from pdckd.cli.data import main as data_main

    p = tmp_path / "syn.csv"
    assert data_main(["stream", str(p), "--seconds", "6"]) == 0
    lines = p.read_text().splitlines()
    assert lines[0].split(",") == ["t", *CHANNELS] and len(lines) == 1 + 1200
    capsys.readouterr()
    assert main([str(p), "--model", str(tiny_artifacts), "--speed", "0"]) == 0
    assert "done: 1200 samples" in capsys.readouterr().out
    assert main(["--write-demo", str(tmp_path / "x.csv"), "--synthetic"]) == 2
    assert "pdckd-data stream" in capsys.readouterr().err and not (tmp_path / "x.csv").exists()
