"""Calibration over the wire (packet.py kinds 5 and 18): the gateway's half of ``calibrate`` messages.

A sender asks for one wearer either to apply a stored calibration now (``{"calibration": ...}``,
``Calibration.to_json``) or to record the next ``record_s`` seconds of the wearer's raw samples
(quiet standing for ``standing_s`` first, then walking) and fit ``StreamingEstimator.calibrate``
on them. Every request gets one kind-18 reply at once (``applied``, ``recording`` or ``refused``
with a reason), and a recording gets a second one when it is fitted. The fit refuses a likely
segment swap (``SegmentSwapError``, reason ``segment_swap``) instead of fitting a rotation to it;
a refused calibration leaves the wearer's previous one (or none) in place. After a calibration is
applied the wearer's stream restarts, so no cycle or per-sample torque straddles two rotations.

Why the fit runs inside the tick that completes the recording: it is needed once per wearer
session (tens of ms), and running it elsewhere would need the wearer's stream locked against
the tick; the tick-time statistics show it.
"""

from __future__ import annotations

import numpy as np

from . import packet as pk
from .calibration import Calibration, CalibrationError
from .errors import PacketError, PdckdRuntimeError
from .faults import SegmentSwapError

MAX_RECORD_S = 120.0  # longest calibration recording (s): 24,000 samples held per recording wearer


def _angles(cal: Calibration) -> dict:
    return {k: round(v, 3) for k, v in cal.angles_deg().items()}


class CalibrationMessages:
    """Mixin of :class:`pdckd.runtime.gateway.Gateway` (uses its ``wearers``, ``allowed``, ``multi``,
    ``counts``, ``transport`` and ``_admit``). Counters: ``calibrate_requests``, ``calibrate_<state>``
    per reply sent, ``calibrated`` per calibration applied."""

    def _reply(self, addr, wid: int, state: str, reason: str | None = None, error: str | None = None,
               angles: dict | None = None) -> None:
        self.counts[f"calibrate_{state}"] += 1
        if self.transport is not None and addr is not None:
            body = {"wearer": wid, "state": state, "reason": reason, "error": error, "angles_deg": angles}
            self.transport.sendto(pk.encode_json(pk.KIND_CALIBRATION, body, wid), addr)

    def _calibrate_request(self, data: bytes, wid: int, addr) -> None:
        self.counts["calibrate_requests"] += 1
        try:
            _, req = pk.decode_json(data, pk.KIND_CALIBRATE)
            w = self.wearers.get(wid)
            if w is None and self.allowed is not None and wid not in self.allowed:
                return self._reply(addr, wid, "refused", "unknown_wearer", f"wearer {wid} is not served here")
            w = w or self._admit(wid)
            if w.recording is not None:
                return self._reply(addr, wid, "refused", "busy", "a calibration is already being recorded")
            if "calibration" in req:
                cal = Calibration.from_json(req["calibration"], where=f"wearer {wid}: calibrate message")
                return self._apply_calibration(wid, cal, addr)
            rec, std = float(req.get("record_s", "nan")), float(req.get("standing_s", 1.0))
            if not (0 < std < rec <= MAX_RECORD_S):
                raise PacketError(f"record_s {rec} / standing_s {std}; expected 0 < standing_s < record_s <= "
                                  f"{MAX_RECORD_S:g}, or a 'calibration' object", reason="malformed", wearer=wid)
        except PacketError as e:
            return self._reply(addr, wid, "refused", "malformed", str(e))
        except (CalibrationError, TypeError, ValueError) as e:
            return self._reply(addr, wid, "refused", "calibration" if isinstance(e, CalibrationError) else "malformed",
                               str(e))
        w.recording = {"record_s": rec, "standing_s": std, "addr": addr, "t": [], "x": []}
        self._reply(addr, wid, "recording")

    def _apply_calibration(self, wid: int, cal: Calibration, addr) -> None:
        self.multi.streams[wid].calibrate(calibration=cal)
        self.multi.reset(wid)  # no torque across the change of rotation
        self.counts["calibrated"] += 1
        self._reply(addr, wid, "applied", angles=_angles(cal))

    def _record(self, wid: int, w, t: np.ndarray, x: np.ndarray) -> None:
        """Add a tick's raw block to the wearer's recording; fit and apply once it spans record_s."""
        rec = w.recording
        rec["t"].append(t)
        rec["x"].append(x)  # a view of the datagram (it keeps the bytes alive); concatenated once, at the fit
        if rec["t"][-1][-1] - rec["t"][0][0] < rec["record_s"]:
            return
        w.recording = None
        try:
            cal = self.multi.streams[wid].calibrate(np.concatenate(rec["t"]), np.concatenate(rec["x"]),
                                                    standing_s=rec["standing_s"])
        except SegmentSwapError as e:
            return self._reply(rec["addr"], wid, "refused", "segment_swap", str(e))
        except PdckdRuntimeError as e:  # CalibrationError, or timestamps that are not increasing
            return self._reply(rec["addr"], wid, "refused", "calibration", str(e))
        self.multi.reset(wid)
        self.counts["calibrated"] += 1
        self._reply(rec["addr"], wid, "applied", angles=_angles(cal))
