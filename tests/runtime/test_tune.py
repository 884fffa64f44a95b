"""python -m pdckd.runtime.tune: the measurement behind the session defaults runs on any model file."""

from __future__ import annotations

import json

from pdckd.runtime.tune import main


def test_tune_measures_every_setting_for_cycle_and_step_models(tmp_path, capsys, tiny_artifacts):
    for variant in ("fp32", "step", "steps"):
        out = tmp_path / f"{variant}.json"
        assert main([str(tiny_artifacts), "--variant", variant, "--repeats", "3", "--json", str(out)]) == 0
        rows = json.loads(out.read_text())
        assert [r["setting"] for r in rows] == ["default", "intra_op_threads=2", "allow_spinning=1",
                                                "graph_optimization=basic", "graph_optimization=disable",
                                                "execution_mode=parallel"]
        assert rows[0]["intra_op_threads"] == 1 and rows[1]["intra_op_threads"] == 2 and rows[0]["allow_spinning"] is False
        assert all(0 < r["ms_min"] <= r["ms_median"] and r["cpu_ms_per_call"] >= 0 for r in rows)
    assert "median ms" in capsys.readouterr().out
