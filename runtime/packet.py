"""The gateway's UDP wire format, version 1: IMU packets in, torque messages out (stdlib + numpy).

Every datagram starts with the same 28-byte little-endian header (``struct`` format ``<4sBBHIIHHd``):

    offset size field     meaning
    0      4    magic     b"PDCK"
    4      1    version   1 (a receiver refuses other versions: reason "malformed")
    5      1    kind      1 IMU samples, 2 subscribe, 3 unsubscribe, 4 stats request, 5 calibrate,
                          16 torque, 17 stats, 18 calibration reply
    6      2    width     IMU: channels per sample C (must equal the manifest's, 24); torque: joints J
    8      4    wearer    uint32 wearer id
    12     4    seq       uint32 sequence number, +1 per IMU packet of a wearer (wraps modulo 2**32);
                          torque: the seq of the newest IMU packet the message accounts for
    16     2    n         IMU: samples in the packet (1..1024); torque: per-sample estimates m
    18     2    flags     IMU: bit 0 TIMES (per-sample timestamps follow); torque: cycles k
    20     8    t0        float64 s: sensor timestamp of the packet's first sample (torque: of the
                          gateway's tick, time.monotonic(), informational)

IMU packet (kind 1) body, right after the header, nothing after it:

    [TIMES only] n x float64   absolute sensor timestamps of the samples, s
    n x C x float32            samples, sample-major, in the manifest's channel order and units
                               (m/s^2, rad/s); without TIMES the i-th sample is at
                               ``t0 + i * (1 / sample_rate_hz)`` (float64, numpy, as ``decode_imu``)

so its length is exactly ``28 + 8 n [TIMES] + 4 n C`` bytes: shorter is "truncated", longer or any
other header fault "malformed", a C other than the manifest's "wrong_channels".

Torque message (kind 16), gateway -> subscriber, one per wearer per tick that consumed packets:

    m x (float64 t, float32 phase, J x float32 torque N*m/kg)     per-sample estimates
    k x (float64 start, float64 end, float32 ood, T x J float32)  completed cycles (T = seq_len)

Control (kinds 2, 3, 4): header only (wearer, seq, n, t0 ignored). Subscribe registers the
sender's address for torque messages (all wearers); stats request gets one kind-17 reply, the
header followed by UTF-8 JSON (the gateway's counters).

Calibrate (kind 5, sender -> gateway): the header's ``wearer`` and a UTF-8 JSON object as body,
either ``{"calibration": <Calibration.to_json()>}`` (apply a stored calibration now) or
``{"record_s": S, "standing_s": s}`` (the wearer stands still for s seconds, then walks: the gateway
records the next S seconds of that wearer's raw samples, fits ``StreamingEstimator.calibrate``
on them and applies it). The gateway answers the sender with kind 18: the header (``wearer``)
and a UTF-8 JSON object ``{"wearer", "state": "applied" | "recording" | "refused", "reason"
(refused: "malformed", "unknown_wearer", "calibration", "segment_swap", "busy", "shed"), "error" (text),
"angles_deg" (applied: per segment)}``. A recording wearer is estimated uncalibrated until the
fit; after it the wearer's stream restarts (a ``calibrated`` count, no torque glued across the
change of rotation).

Why binary and versioned: a 10-sample packet is 28 + 960 bytes (JSON would be ~4x that and need
parsing per value); the magic and version let a gateway refuse a sender of another generation by
name instead of reading garbage as samples. Why float32: the model computes in float32 and a
sensor's resolution is far coarser; decoding is a zero-copy ``np.frombuffer``.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

from .errors import PacketError

MAGIC = b"PDCK"
VERSION = 1
HEADER = struct.Struct("<4sBBHIIHHd")
HEADER_SIZE = HEADER.size  # 28
KIND_IMU, KIND_SUBSCRIBE, KIND_UNSUBSCRIBE, KIND_STATS_REQUEST, KIND_CALIBRATE = 1, 2, 3, 4, 5
KIND_TORQUE, KIND_STATS, KIND_CALIBRATION = 16, 17, 18
MAX_JSON = 60_000  # bytes of a JSON body (a calibration is ~1 kB): fits one datagram
FLAG_TIMES = 1
MAX_SAMPLES = 1024  # per packet: 5 s at 200 Hz; more is a sender bug, not a radio packet
SEQ_MOD = 1 << 32

_F32, _F64 = np.dtype("<f4"), np.dtype("<f8")


@dataclass(frozen=True)
class ImuPacket:
    wearer: int
    seq: int
    t: np.ndarray  # (n,) float64 s
    x: np.ndarray  # (n, C) float32, read-only view of the datagram


def encode_imu(wearer: int, seq: int, x: np.ndarray, *, t0: float | None = None, t: np.ndarray | None = None) -> bytes:
    """An IMU packet: samples x (n, C) with either per-sample timestamps ``t`` (n,) (TIMES) or the
    first sample's timestamp ``t0`` (uniform at the sample rate)."""
    x = np.ascontiguousarray(x, _F32)
    n, c = x.shape
    if not 1 <= n <= MAX_SAMPLES:
        raise PacketError(f"encode_imu: {n} samples; expected 1..{MAX_SAMPLES}")
    if t is not None:
        tt = np.ascontiguousarray(t, _F64)
        if tt.shape != (n,):
            raise PacketError(f"encode_imu: timestamps shape {tt.shape}; expected ({n},)")
        return HEADER.pack(MAGIC, VERSION, KIND_IMU, c, wearer, seq % SEQ_MOD, n, FLAG_TIMES, float(tt[0])) + \
            tt.tobytes() + x.tobytes()
    if t0 is None:
        raise PacketError("encode_imu: give t0 (uniform timestamps) or t (per sample)")
    return HEADER.pack(MAGIC, VERSION, KIND_IMU, c, wearer, seq % SEQ_MOD, n, 0, float(t0)) + x.tobytes()


def encode_control(kind: int, wearer: int = 0) -> bytes:
    return HEADER.pack(MAGIC, VERSION, kind, 0, wearer, 0, 0, 0, 0.0)


def parse_header(data: bytes) -> tuple:
    """(kind, width, wearer, seq, n, flags, t0). Raises PacketError("truncated"/"malformed")."""
    if len(data) < HEADER_SIZE:
        raise PacketError(f"{len(data)} bytes, shorter than the {HEADER_SIZE}-byte header", reason="truncated")
    magic, ver, kind, width, wearer, seq, n, flags, t0 = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError(f"magic {magic!r}; expected {MAGIC!r}", reason="malformed")
    if ver != VERSION:
        raise PacketError(f"version {ver}; this gateway speaks version {VERSION}", reason="malformed")
    return kind, width, wearer, seq, n, flags, t0


def decode_imu(data: bytes, channels: int, rate_hz: float, header: tuple | None = None) -> ImuPacket:
    """An IMU packet's arrays. Raises PacketError with ``reason`` "truncated", "malformed" or
    "wrong_channels" (and the wearer id where the header was readable)."""
    kind, width, wearer, seq, n, flags, t0 = header or parse_header(data)
    if kind != KIND_IMU:
        raise PacketError(f"kind {kind}; expected {KIND_IMU} (IMU samples)", reason="malformed", wearer=wearer)
    if not 1 <= n <= MAX_SAMPLES or flags & ~FLAG_TIMES:
        raise PacketError(f"n={n} flags={flags:#x}; expected 1..{MAX_SAMPLES} samples and flags 0 or {FLAG_TIMES}",
                          reason="malformed", wearer=wearer)
    if width != channels:
        raise PacketError(f"{width} channels per sample; the model takes {channels}", reason="wrong_channels",
                          wearer=wearer)
    times = bool(flags & FLAG_TIMES)
    size = HEADER_SIZE + (8 * n if times else 0) + 4 * n * width
    if len(data) != size:
        raise PacketError(f"{len(data)} bytes; n={n} x {width} channels{' + timestamps' if times else ''} needs {size}",
                          reason="truncated" if len(data) < size else "malformed", wearer=wearer)
    off = HEADER_SIZE
    if times:
        t = np.frombuffer(data, _F64, n, off).astype(np.float64)  # native float64 copy
        off += 8 * n
    else:
        t = t0 + np.arange(n) * (1.0 / rate_hz)  # (n,) float64
    x = np.frombuffer(data, _F32, n * width, off).reshape(n, width)
    if x.dtype != np.float32:  # a big-endian host: native copy
        x = x.astype(np.float32)
    return ImuPacket(wearer, seq, t, x)


def encode_torque(wearer: int, seq: int, t_tick: float, t: np.ndarray, phase: np.ndarray, torque: np.ndarray,
                  cycles: list) -> bytes:
    """A torque message: per-sample t (m,), phase (m,), torque (m, J); cycles [(start, end, ood, torque (T, J))]."""
    m, j = torque.shape
    rec = np.empty(m, np.dtype([("t", _F64), ("phase", _F32), ("torque", _F32, (j,))]))
    rec["t"], rec["phase"], rec["torque"] = t, phase, torque
    parts = [HEADER.pack(MAGIC, VERSION, KIND_TORQUE, j, wearer, seq % SEQ_MOD, m, len(cycles), t_tick), rec.tobytes()]
    for start, end, ood, tq in cycles:
        parts.append(struct.pack("<ddf", start, end, ood))
        parts.append(np.ascontiguousarray(tq, _F32).tobytes())
    return b"".join(parts)


@dataclass(frozen=True)
class TorqueMessage:
    wearer: int
    seq: int
    t_tick: float
    t: np.ndarray  # (m,) float64
    phase: np.ndarray  # (m,) float32
    torque: np.ndarray  # (m, J) float32
    cycles: list  # [(start, end, ood, torque (T, J) float32)]


def decode_torque(data: bytes, seq_len: int) -> TorqueMessage:
    kind, j, wearer, seq, m, k, t_tick = parse_header(data)
    if kind != KIND_TORQUE:
        raise PacketError(f"kind {kind}; expected {KIND_TORQUE} (torque)", reason="malformed")
    dt = np.dtype([("t", _F64), ("phase", _F32), ("torque", _F32, (j,))])
    rec = np.frombuffer(data, dt, m, HEADER_SIZE)
    off = HEADER_SIZE + dt.itemsize * m
    cycles = []
    for _ in range(k):
        start, end, ood = struct.unpack_from("<ddf", data, off)
        off += 20
        cycles.append((start, end, ood, np.frombuffer(data, _F32, seq_len * j, off).reshape(seq_len, j)))
        off += 4 * seq_len * j
    if off != len(data):
        raise PacketError(f"torque message: {len(data)} bytes, expected {off}", reason="malformed")
    return TorqueMessage(wearer, seq, t_tick, rec["t"].astype(np.float64), rec["phase"].astype(np.float32),
                         rec["torque"].astype(np.float32), cycles)


def encode_json(kind: int, body: dict, wearer: int = 0) -> bytes:
    """A header (``kind``, ``wearer``) followed by ``body`` as UTF-8 JSON (stats, calibrate, calibration)."""
    return HEADER.pack(MAGIC, VERSION, kind, 0, wearer, 0, 0, 0, 0.0) + json.dumps(body).encode()


def decode_json(data: bytes, kind: int) -> tuple[int, dict]:
    """(wearer, body) of a JSON-bodied message of ``kind``. Raises PacketError ("malformed", "truncated")."""
    k, _, wearer, *_ = parse_header(data)
    if k != kind:
        raise PacketError(f"kind {k}; expected {kind}", reason="malformed", wearer=wearer)
    if len(data) - HEADER_SIZE > MAX_JSON:
        raise PacketError(f"JSON body of {len(data) - HEADER_SIZE} bytes; at most {MAX_JSON}", reason="malformed",
                          wearer=wearer)
    try:
        body = json.loads(data[HEADER_SIZE:].decode())
    except (UnicodeDecodeError, ValueError) as e:
        raise PacketError(f"body is not UTF-8 JSON ({e})", reason="malformed", wearer=wearer) from None
    if not isinstance(body, dict):
        raise PacketError(f"JSON body is a {type(body).__name__}; expected an object", reason="malformed", wearer=wearer)
    return wearer, body


def encode_stats(stats: dict) -> bytes:
    return encode_json(KIND_STATS, stats)


def decode_stats(data: bytes) -> dict:
    return decode_json(data, KIND_STATS)[1]
