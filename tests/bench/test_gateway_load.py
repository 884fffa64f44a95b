"""The loopback soak: the load generator against a real gateway process, with every kind of fault,
stopped by SIGTERM (a few seconds, default suite). The capacity sweep itself is a measurement
(docs/results/2026-12-20_gateway_service.md), not a test."""

from __future__ import annotations

from pdckd.bench.gateway_load import LoadSettings, run_load


def test_soak_with_faults_counts_every_refusal_and_shuts_down_cleanly(tiny_artifacts):
    cfg = LoadSettings(seconds=2.5, loss=0.03, dup=0.03, reorder=0.03, garbage=0.03, seed=3)
    rec = run_load(tiny_artifacts, 6, 1, cfg)
    c, r = rec["gateway_counts"], rec["refusals"]
    assert rec["gateway_exit_codes"] == [0]  # SIGTERM: last tick, stats written, exit 0
    assert c.get("internal_error", 0) == 0 and c.get("tick_errors", 0) == 0
    assert rec["packets_in"] == rec["sent"]["packets"] + rec["sent"]["duplicated"] + rec["sent"]["garbage"]  # loopback
    assert r["duplicate"] >= rec["sent"]["duplicated"] > 0
    assert r["truncated"] + r["malformed"] == rec["sent"]["garbage"] > 0
    assert c["seq_gaps"] > 0 and c["lost_packets"] >= rec["sent"]["lost_on_purpose"] - rec["sent"]["reordered"]
    assert rec["messages_received"] == rec["messages_out"] > 0  # every torque message arrived
    assert rec["latency_ms"]["n"] > 0 and rec["latency_ms"]["p50"] > 0
