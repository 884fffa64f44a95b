"""Where the gateway's torques go: UDP and local-socket subscribers, and an optional torque log.

The contract every sink keeps: **the tick never waits for it.** A sink that cannot take a message
now loses that message, and the loss is counted under its own reason; nothing is retried, queued
without bound or written half.

* ``UdpSubscribers`` — addresses that subscribed (``--subscribe HOST:PORT`` or a subscribe
  datagram). Sent through the gateway's own datagram transport; above ``PUBLISH_QUEUE_LIMIT``
  bytes waiting in it, messages are dropped (``publish_dropped``).
* ``UnixSubscriber`` — a local datagram socket (``--subscribe unix:/path``) bound by a process on
  the same machine (a controller): one non-blocking ``AF_UNIX``/``SOCK_DGRAM`` send per message,
  the same bytes as over UDP. A full receive queue (the subscriber is slow: ``EAGAIN``) drops the
  message (``publish_dropped``); a path nobody has bound (not started yet, or gone) drops it too
  (``publish_unreachable``) and the next message tries again. Why datagrams and not a stream:
  a message is a whole tick of one wearer; a stream socket would make a slow reader's backlog
  the gateway's problem, a datagram socket makes it a counted drop.
* ``TorqueLog`` — ``--log PATH.jsonl`` or ``--log PATH.csv``: every published result, formatted
  and written by a background thread from a bounded queue (``LOG_QUEUE`` ticks of results; a
  full queue drops the tick's records and counts them, ``log_dropped``). The file is written as
  ``PATH.partial`` and renamed to ``PATH`` at a clean close: a service that died leaves a
  ``.partial`` file, never one that looks complete.

  JSONL, one object per line: ``{"type": "sample", "wearer", "seq", "t", "phase", "torque": [J],
  "status"}`` per estimate and ``{"type": "cycle", "wearer", "seq", "start", "end", "ood",
  "status", "reasons", "torque": [[J] x T]}`` per completed cycle. CSV: ``PATH`` holds the samples
  (``wearer,seq,t,phase,<joint>...,status``) and ``PATH`` with ``.cycles.csv`` for ``.csv`` the
  cycles in long format (``wearer,seq,start,end,ood,status,k,<joint>...``, one row per point k of
  the cycle's T-point phase grid). Floats are written with ``repr`` (float64) or 9 significant
  digits (float32): read back, every value is the bits that were published.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import queue
import socket
import threading
from collections import Counter
from pathlib import Path

import numpy as np

from pdckd.io import PartialFile

from .errors import GatewayConfigError

log = logging.getLogger(__name__)

PUBLISH_QUEUE_LIMIT = 1 << 20  # bytes waiting in the UDP transport: beyond, messages are dropped
LOG_QUEUE = 1024  # ticks of results waiting for the log writer: beyond, a tick's records are dropped
MAX_SUBSCRIBERS = 64  # more subscribe requests are refused (counted): the list cannot grow without bound


class UdpSubscribers:
    """Subscribed UDP addresses, sent to through the gateway's datagram transport."""

    def __init__(self, counts: Counter):
        self.counts = counts
        self.addresses: dict[tuple, int] = {}  # address -> messages dropped
        self.transport = None

    def add(self, addr) -> bool:
        if addr in self.addresses or len(self.addresses) < MAX_SUBSCRIBERS:
            self.addresses.setdefault(addr, 0)
            return True
        return False

    def remove(self, addr) -> None:
        self.addresses.pop(addr, None)

    def __len__(self) -> int:
        return len(self.addresses)

    def send(self, msg: bytes) -> None:
        if self.transport is None:
            return
        for addr in self.addresses:
            if self.transport.get_write_buffer_size() > PUBLISH_QUEUE_LIMIT:
                self.addresses[addr] += 1
                self.counts["publish_dropped"] += 1
                continue
            self.transport.sendto(msg, addr)
            self.counts["published"] += 1


class UnixSubscriber:
    """One local datagram socket path; ``send`` never blocks (module docstring)."""

    def __init__(self, path: str | os.PathLike, counts: Counter):
        if not hasattr(socket, "AF_UNIX"):
            raise GatewayConfigError(f"--subscribe unix:{path}: this platform has no Unix sockets")
        self.path, self.counts = str(path), counts
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)

    def send(self, msg: bytes) -> None:
        try:
            self.sock.sendto(msg, self.path)
            self.counts["published"] += 1
        except BlockingIOError:  # the subscriber's queue is full: it is slow, the tick is not
            self.counts["publish_dropped"] += 1
        except (FileNotFoundError, ConnectionRefusedError):  # nobody bound there (yet, or any more)
            self.counts["publish_unreachable"] += 1
        except OSError as e:  # e.g. EMSGSIZE: counted, never raised into the tick
            self.counts["publish_errors"] += 1
            log.warning("unix subscriber %s: %s", self.path, e)

    def close(self) -> None:
        self.sock.close()


def _f32(v) -> str:
    return f"{float(v):.9g}"  # 9 significant digits round-trip every float32


class TorqueLog:
    """Background writer of published results (module docstring: formats, ``.partial`` until closed).

    Args:
        path: ``*.jsonl`` or ``*.csv``.
        joints: the model's joint names (CSV header, JSONL order).
        counts: the gateway's counters (``logged_ticks``, ``log_dropped``).
    Raises:
        GatewayConfigError: another suffix, or a folder that does not exist.
    """

    def __init__(self, path: str | os.PathLike, joints: tuple[str, ...], counts: Counter):
        self.path = Path(path)
        self.fmt = {".jsonl": "jsonl", ".csv": "csv"}.get(self.path.suffix.lower())
        if self.fmt is None:
            raise GatewayConfigError(f"--log {path}: expected a .jsonl or .csv file")
        if not self.path.parent.is_dir():
            raise GatewayConfigError(f"--log {path}: folder {self.path.parent} does not exist")
        self.joints, self.counts = tuple(joints), counts
        self.cycles_path = self.path.with_suffix(".cycles.csv") if self.fmt == "csv" else None
        self._out = [PartialFile(p, newline="") for p in (self.path, self.cycles_path) if p is not None]
        self._write = self._jsonl if self.fmt == "jsonl" else self._csv
        if self.fmt == "csv":
            self._w = [csv.writer(o.file) for o in self._out]
            self._w[0].writerow(["wearer", "seq", "t", "phase", *self.joints, "status"])
            self._w[1].writerow(["wearer", "seq", "start", "end", "ood", "status", "k", *self.joints])
        self.error: BaseException | None = None
        self._q: queue.Queue = queue.Queue(LOG_QUEUE)
        self._thread = threading.Thread(target=self._run, name="pdckd-torque-log", daemon=True)
        self._thread.start()

    def put(self, items: list) -> None:
        """One tick's ``[(wearer, seq, PushResult)]``; dropped and counted when the writer is behind."""
        if not items:
            return
        try:
            self._q.put_nowait(items)
            self.counts["logged_ticks"] += 1
        except queue.Full:
            self.counts["log_dropped"] += len(items)

    def _run(self) -> None:
        while True:
            items = self._q.get()
            if items is None:
                return
            try:
                for wid, seq, r in items:
                    self._write(wid, seq, r)
            except Exception as e:  # noqa: BLE001  a disk error ends the log, never the service
                self.error = e
                log.error("torque log %s: %s; logging stopped", self.path, e)
                return

    def _jsonl(self, wid, seq, r) -> None:
        f = self._out[0].file
        s = r.samples
        if s is not None:
            st = s.status
            for i in range(s.t.shape[0]):
                f.write(json.dumps({"type": "sample", "wearer": wid, "seq": seq, "t": float(s.t[i]),
                                    "phase": float(s.phase[i]), "torque": [float(v) for v in s.torque[i]],
                                    "status": None if st is None else str(st[i])}) + "\n")
        for c in r.cycles:
            f.write(json.dumps({"type": "cycle", "wearer": wid, "seq": seq, "start": c.start, "end": c.end,
                                "ood": float(c.ood), "status": c.status.label, "reasons": list(c.status.reasons),
                                "torque": np.asarray(c.torque, np.float64).tolist()}) + "\n")

    def _csv(self, wid, seq, r) -> None:
        s = r.samples
        if s is not None:
            st = s.status
            self._w[0].writerows([wid, seq, repr(float(s.t[i])), _f32(s.phase[i]), *map(_f32, s.torque[i]),
                                  "" if st is None else str(st[i])] for i in range(s.t.shape[0]))
        for c in r.cycles:
            self._w[1].writerows([wid, seq, repr(c.start), repr(c.end), _f32(c.ood), c.status.label, k, *map(_f32, row)]
                                 for k, row in enumerate(np.asarray(c.torque)))

    def close(self) -> None:
        """Write what is queued, then rename the ``.partial`` files to their names (a clean close only)."""
        self._q.put(None)
        self._thread.join()
        for o in self._out:
            if self.error is None:
                o.commit()
            else:  # the writer failed: the file is not complete and keeps its .partial name
                o.abandon()
