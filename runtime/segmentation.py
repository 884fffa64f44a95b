"""Real-time right heel-strike detection on the shank's sagittal gyroscope.

The shank's sagittal angular velocity ``s(t)`` (sensor z axis, positive = distal end swinging
forward) has one large positive peak per stride, at mid-swing. After it the shank decelerates,
``s`` crosses zero just before initial contact, and the first minimum after the crossing marks
the heel strike (Aminian et al. 2002; Salarian et al. 2004). The detector is a causal state
machine fed one sample at a time:

    SEEK   wait for s > threshold (a mid-swing candidate)
    PEAK   track the maximum while s > 0; s <= 0 confirms the swing peak (zero crossing)
    TROUGH track the minimum; it is confirmed as the heel strike when s rises ``rise`` above it,
           or ``trough_window_s`` after the zero crossing (bounds the latency)

Adaptive threshold: ``max(min_swing_peak, peak_fraction * median(last swing peaks))``, so the
smaller positive bumps of stance never start a cycle once a few strides were seen, and a
stale history (no swing peak for ``stale_s``) falls back to the absolute floor. The heel-strike
time is refined below the sample period with a parabola through the minimum and its neighbours.
Detection latency is the rise (or the window) after the minimum: typically 20-60 ms.
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass

SEEK, PEAK, TROUGH = 0, 1, 2


@dataclass(frozen=True)
class DetectorConfig:
    min_swing_peak: float = 1.0  # rad/s: floor of the threshold; walking mid-swing peaks are 3-6 rad/s
    peak_fraction: float = 0.4  # threshold = this x median of recent swing peaks
    history: int = 5  # swing peaks kept for the median
    rise: float = 0.15  # rad/s above the running minimum that confirms it
    trough_window_s: float = 0.25  # give up waiting for the rise this long after the zero crossing
    stale_s: float = 4.0  # forget the peak history after this long without a swing peak
    sign: float = 1.0  # +1 when forward swing reads positive on the sensor axis (pdckd's synthetic data)
    timing: str = "zero_crossing"  # time stamp of a confirmed heel strike: "zero_crossing" or "minimum"

    def __post_init__(self) -> None:
        if not (self.min_swing_peak > 0 and 0 < self.peak_fraction < 1 and self.history >= 1 and self.rise > 0
                and self.trough_window_s > 0 and self.stale_s > 0 and self.sign in (1.0, -1.0)
                and self.timing in ("zero_crossing", "minimum")):
            raise ValueError(f"invalid DetectorConfig {self}")


class HeelStrikeDetector:
    """Feed ``update(t, gyro)`` per sample; it returns the heel-strike time (s) when one is confirmed."""

    def __init__(self, cfg: DetectorConfig = DetectorConfig()):
        self.cfg = cfg
        self._peaks: deque[float] = deque(maxlen=cfg.history)
        self._last_peak_t = float("-inf")
        self._update_threshold()
        self.reset()

    def reset(self) -> None:
        """Forget the stride in progress (after a gap or a fault). The swing-peak history, which only
        sets the threshold, is kept unless stale."""
        self._state = SEEK
        self._pk = 0.0
        self._pk_t = 0.0
        self._cross_t = 0.0
        self._zc_t = 0.0
        self._min = 0.0
        self._min_t = 0.0
        self._before = None  # (t, s) of the sample before the running minimum
        self._after = None  # (t, s) of the sample after it
        self._prev = None  # previous sample (t, s)

    @property
    def threshold(self) -> float:
        return self._thr

    def _update_threshold(self) -> None:  # cached: it changes once per stride, is read every sample
        self._thr = self.cfg.min_swing_peak if not self._peaks else \
            max(self.cfg.min_swing_peak, self.cfg.peak_fraction * statistics.median(self._peaks))

    @property
    def state(self) -> int:
        return self._state

    def _refined(self) -> float:
        """Vertex of the parabola through (before, min, after); the sample time if not bracketed."""
        if self._before is None or self._after is None:
            return self._min_t
        (t0, s0), (t2, s2) = self._before, self._after
        s1, t1 = self._min, self._min_t
        den = s0 - 2.0 * s1 + s2
        if den <= 0.0:
            return t1
        # uniform-spacing vertex offset in units of the half spacing; clipped to the bracket
        off = 0.5 * (s0 - s2) / den
        off = min(0.5, max(-0.5, off))
        return t1 + off * ((t2 - t0) / 2.0)

    def update(self, t: float, g: float) -> float | None:
        s = self.cfg.sign * g
        prev = self._prev
        self._prev = (t, s)
        st = self._state
        if st == SEEK:
            if self._peaks and t - self._last_peak_t > self.cfg.stale_s:
                self._peaks.clear()
                self._update_threshold()
            if s > self._thr:
                self._state, self._pk, self._pk_t = PEAK, s, t
            return None
        if st == PEAK:
            if s > self._pk:
                self._pk, self._pk_t = s, t
            elif s <= 0.0:
                # zero crossing, linearly interpolated between the last positive sample and this one
                if prev is not None and prev[1] > 0.0:
                    self._zc_t = prev[0] + (t - prev[0]) * prev[1] / (prev[1] - s)
                else:
                    self._zc_t = t
                self._peaks.append(self._pk)
                self._last_peak_t = self._pk_t
                self._update_threshold()
                self._state, self._cross_t = TROUGH, t
                self._min, self._min_t, self._before, self._after = s, t, prev, None
            return None
        # TROUGH
        if s < self._min:
            self._min, self._min_t, self._before, self._after = s, t, prev, None
            if t - self._cross_t <= self.cfg.trough_window_s:
                return None
        elif self._after is None:
            self._after = (t, s)
        if s >= self._min + self.cfg.rise or t - self._cross_t > self.cfg.trough_window_s:
            self._state = SEEK
            return self._zc_t if self.cfg.timing == "zero_crossing" else self._refined()
        return None
