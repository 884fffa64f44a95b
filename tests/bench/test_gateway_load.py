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


def test_two_reuseport_gateways_split_the_wearers_and_keep_each_with_one(tiny_artifacts):
    """SO_REUSEPORT: two processes on one port; every wearer sends from its own socket, so each is
    served by exactly one process (its seqs arrive in one place: no gaps, no duplicates) and every
    packet is accepted by one of them."""
    import socket

    import pytest

    if not hasattr(socket, "SO_REUSEPORT"):
        pytest.skip("no SO_REUSEPORT on this platform")
    rec = run_load(tiny_artifacts, 8, 2, LoadSettings(seconds=1.5, spread="reuseport", seed=1))
    c = rec["gateway_counts"]
    assert rec["gateway_exit_codes"] == [0, 0] and rec["spread"] == "reuseport"
    assert sum(rec["wearers_per_process"]) == 8  # no wearer seen by both processes
    assert rec["accepted"] == rec["sent"]["packets"] > 0 and c.get("seq_gaps", 0) == 0
    assert rec["messages_received"] == rec["messages_out"] > 0
