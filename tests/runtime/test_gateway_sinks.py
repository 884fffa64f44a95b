"""The gateway's other ends: local-socket subscribers, the torque log, calibration over the wire.

Each sink gets the bytes the UDP subscribers get (compared bit for bit), a sink that cannot keep up
costs counted messages and never a tick, the log is a ``.partial`` file until a clean close and
holds every published value exactly; a calibrate message applies the same rotation as
``StreamingEstimator.calibrate`` on the same samples, and a likely segment swap is refused.
"""

from __future__ import annotations

import csv
import json
import socket
import threading
from dataclasses import replace

import numpy as np
import pytest

from pdckd.data.synthetic import SynthConfig, sample_subject, simulate_trial
from pdckd.paths import SHIPPED_MODELS
from pdckd.runtime import Calibration, StreamingEstimator, TorqueEstimator
from pdckd.runtime import gateway as gwm
from pdckd.runtime import packet as pk
from pdckd.runtime import publish
from pdckd.runtime.errors import GatewayConfigError
from pdckd.schema import ACTIVITIES

pytestmark = pytest.mark.skipif(not hasattr(socket, "AF_UNIX"), reason="needs Unix sockets")


class _Transport:
    def __init__(self):
        self.sent = []

    def sendto(self, data, addr):
        self.sent.append((data, addr))

    def get_write_buffer_size(self):
        return 0


@pytest.fixture(scope="module")
def est(tiny_artifacts) -> TorqueEstimator:
    return TorqueEstimator(tiny_artifacts, threads=1)


@pytest.fixture(scope="module")
def stream(toy_stream):
    t, x, _ = toy_stream(8.0, seed=2)
    return t, x


def _imu(stream, w, i, n=10):
    t, x = stream
    return pk.encode_imu(w, i, x[i * n:(i + 1) * n], t0=float(t[i * n]))


def _gateway(est, **kw):
    g = gwm.Gateway(est, wearers=range(4), **kw)
    g.transport = _Transport()
    g.subscribers[("127.0.0.1", 9)] = 0
    return g


def _feed(g, stream, wearers=(0, 1), n_pk=60, after_tick=lambda: None):
    for i in range(n_pk):
        for w in wearers:
            g.datagram_received(_imu(stream, w, i), ("127.0.0.1", 5))
        g.tick()
        after_tick()


def test_unix_subscriber_gets_the_udp_bytes_and_a_missing_one_is_counted(est, stream, tmp_path):
    path = str(tmp_path / "ctl.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(path)
    rx.setblocking(False)
    g = _gateway(est, unix_subscribers=[path, str(tmp_path / "nobody.sock")])
    got = []

    def drain():  # a subscriber that keeps up (a datagram socket queues only ~10 messages)
        while True:
            try:
                got.append(rx.recv(1 << 16))
            except BlockingIOError:
                return
    _feed(g, stream, n_pk=20, after_tick=drain)
    udp = [d for d, a in g.transport.sent if pk.parse_header(d)[0] == pk.KIND_TORQUE]
    assert got == udp and len(got) == 2 * 20  # one message per wearer per tick, the same bytes
    assert g.counts["publish_unreachable"] == len(got)  # the unbound path: each message counted, none raised
    g.close()
    rx.close()


def test_a_unix_subscriber_that_never_reads_costs_messages_not_ticks(est, stream, tmp_path):
    path = str(tmp_path / "slow.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # the kernel's minimum: full after a few messages
    rx.bind(path)
    g = _gateway(est, unix_subscribers=[path])
    _feed(g, stream, n_pk=60)
    assert g.counts["ticks"] == 60 and g.counts["publish_dropped"] > 0
    assert g.counts["published"] + g.counts["publish_dropped"] == 2 * (2 * 60)  # UDP and unix, every message
    g.close()
    rx.close()


def _decode_published(g, est):
    return [pk.decode_torque(d, est.seq_len) for d, _ in g.transport.sent if pk.parse_header(d)[0] == pk.KIND_TORQUE]


def test_jsonl_log_is_partial_until_closed_and_holds_every_published_value(est, stream, tmp_path):
    path = tmp_path / "torques.jsonl"
    g = _gateway(est, log_path=path)
    _feed(g, stream, n_pk=100)
    assert not path.exists() and (tmp_path / "torques.jsonl.partial").exists()
    g.close()
    assert path.exists() and not (tmp_path / "torques.jsonl.partial").exists()
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    msgs = _decode_published(g, est)
    for w in (0, 1):
        mine = [m for m in msgs if m.wearer == w]
        samples = [r for r in rows if r["type"] == "sample" and r["wearer"] == w]
        assert np.array_equal(np.array([r["t"] for r in samples]), np.concatenate([m.t for m in mine]))
        assert np.array_equal(np.array([r["torque"] for r in samples], np.float32),
                              np.concatenate([m.torque for m in mine]))  # exact: float32 -> JSON -> float32
        cycles = [r for r in rows if r["type"] == "cycle" and r["wearer"] == w]
        ref = [c for m in mine for c in m.cycles]
        assert len(cycles) == len(ref) >= 2
        assert all(np.array_equal(np.array(r["torque"], np.float32), c[3]) and r["start"] == c[0]
                   for r, c in zip(cycles, ref))


def test_csv_log_writes_samples_and_cycles_in_long_format(est, stream, tmp_path):
    path = tmp_path / "torques.csv"
    g = _gateway(est, log_path=path)
    _feed(g, stream, wearers=(2,), n_pk=100)
    g.close()
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    with open(tmp_path / "torques.cycles.csv", newline="") as f:
        crow = list(csv.DictReader(f))
    msgs = _decode_published(g, est)
    tq = np.concatenate([m.torque for m in msgs])
    got = np.array([[float(r[j]) for j in est.joints] for r in rows], np.float32)
    assert np.array_equal(got, tq) and {r["wearer"] for r in rows} == {"2"}
    cyc = [c for m in msgs for c in m.cycles]
    assert len(crow) == len(cyc) * est.seq_len and len(cyc) >= 2
    first = np.array([[float(r[j]) for j in est.joints] for r in crow[:est.seq_len]], np.float32)
    assert np.array_equal(first, cyc[0][3]) and [int(r["k"]) for r in crow[:3]] == [0, 1, 2]


def test_a_log_writer_that_falls_behind_drops_counted_ticks(est, stream, tmp_path, monkeypatch):
    gate = threading.Event()
    run = publish.TorqueLog._run
    monkeypatch.setattr(publish, "LOG_QUEUE", 2)
    monkeypatch.setattr(publish.TorqueLog, "_run", lambda self: (gate.wait(), run(self)))
    g = _gateway(est, log_path=tmp_path / "t.jsonl")
    _feed(g, stream, wearers=(0,), n_pk=6)  # the writer is stalled: 2 ticks queue, 4 are dropped
    assert g.counts["logged_ticks"] == 2 and g.counts["log_dropped"] == 4
    gate.set()
    g.close()
    assert len((tmp_path / "t.jsonl").read_text().splitlines()) == sum(
        m.t.shape[0] + len(m.cycles) for m in _decode_published(g, est)[:2])


def test_log_options_are_checked(est, tmp_path):
    with pytest.raises(GatewayConfigError, match=r"\.jsonl or \.csv"):
        publish.TorqueLog(tmp_path / "t.txt", est.joints, {})
    with pytest.raises(GatewayConfigError, match="does not exist"):
        publish.TorqueLog(tmp_path / "no" / "t.csv", est.joints, {})
    assert gwm.parse_subscriber("unix:/tmp/x.sock") == ("unix", "/tmp/x.sock")
    assert gwm.parse_subscriber("127.0.0.1:9751") == ("udp", ("127.0.0.1", 9751))


def _replies(g):
    return [pk.decode_json(d, pk.KIND_CALIBRATION)[1] for d, _ in g.transport.sent
            if pk.parse_header(d)[0] == pk.KIND_CALIBRATION]


def test_calibrate_message_applies_a_stored_calibration_and_refuses_bad_ones(est, stream):
    g = _gateway(est)
    a = ("127.0.0.1", 7)
    cal = Calibration.identity()
    g.datagram_received(pk.encode_json(pk.KIND_CALIBRATE, {"calibration": cal.to_json()}, 1), a)
    g.datagram_received(pk.encode_json(pk.KIND_CALIBRATE, {"calibration": {"format": "other"}}, 2), a)
    g.datagram_received(pk.HEADER.pack(pk.MAGIC, pk.VERSION, pk.KIND_CALIBRATE, 0, 2, 0, 0, 0, 0.0) + b"{no", a)
    g.datagram_received(pk.encode_json(pk.KIND_CALIBRATE, {"record_s": 1.0, "standing_s": 2.0}, 2), a)
    g.datagram_received(pk.encode_json(pk.KIND_CALIBRATE, {"calibration": cal.to_json()}, 9), a)  # not served
    r = _replies(g)
    assert [(x["wearer"], x["state"], x["reason"]) for x in r] == [
        (1, "applied", None), (2, "refused", "calibration"), (2, "refused", "malformed"),
        (2, "refused", "malformed"), (9, "refused", "unknown_wearer")]
    assert r[0]["angles_deg"] == {"pelvis": 0.0, "thigh": 0.0, "shank": 0.0, "foot": 0.0}
    got = g.multi.streams[1].calibration  # rebuilt from the message's JSON
    assert got.to_json() == cal.to_json() and g.multi.streams[2].calibration is None
    assert g.counts["calibrate_requests"] == 5 and g.counts["calibrated"] == 1 and g.counts["internal_error"] == 0


def _trial(subject=3):
    cfg = replace(SynthConfig(n_subjects=6, cycles_per_trial=6), misalign_max_deg=45.0)
    return simulate_trial(cfg, sample_subject(cfg, subject), ACTIVITIES.index("level_walk"))


def _record(g, st, x, standing_s, record_s, w=0):
    a = ("127.0.0.1", 7)
    g.datagram_received(pk.encode_json(pk.KIND_CALIBRATE, {"record_s": record_s, "standing_s": standing_s}, w), a)
    n = 0
    for i in range(int(record_s * 200) // 10 + 5):
        g.datagram_received(pk.encode_imu(w, i, x[i * 10:(i + 1) * 10], t0=float(st.t[i * 10])), a)
        g.tick()
        n = (i + 1) * 10
        if g.wearers[w].recording is None:
            return n
    return n


def test_recorded_calibration_equals_the_in_process_fit(est):
    """The gateway records raw samples from the packets and fits on exactly them: the rotations are
    the ones StreamingEstimator.calibrate returns on the same arrays, bit for bit."""
    st, tr, hs = _trial()
    g = _gateway(est)
    record_s = float(hs[0] + 6.0 - st.t[0])
    n = _record(g, st, st.imu, tr.walk_start - 0.1, record_s)
    r = _replies(g)
    assert [x["state"] for x in r] == ["recording", "applied"], r
    ref = StreamingEstimator(est).calibrate(st.t[:n], st.imu[:n], standing_s=tr.walk_start - 0.1)
    got = g.multi.streams[0].calibration
    assert all(np.array_equal(got.rotations[s], ref.rotations[s]) for s in ref.rotations)
    assert max(got.angles_deg().values()) > 5.0  # the 45-degree mounting was found, not the identity
    assert g.counts["calibrated"] == 1


@pytest.mark.skipif(not (SHIPPED_MODELS / "manifest.json").is_file(), reason="needs the shipped models")
def test_a_recorded_segment_swap_is_refused_not_fitted():
    from pdckd.bench.faultgen import _swap

    st, tr, hs = _trial()
    g = _gateway(TorqueEstimator(SHIPPED_MODELS, threads=1))
    xs = _swap(st.imu[None], "thigh", "shank")[0]
    _record(g, st, xs, tr.walk_start - 0.1, float(hs[0] + 6.0 - st.t[0]))
    r = _replies(g)
    assert [(x["state"], x["reason"]) for x in r] == [("recording", None), ("refused", "segment_swap")]
    assert "thigh and shank IMUs look swapped" in r[1]["error"]
    assert g.multi.streams[0].calibration is None and g.counts["calibrated"] == 0
