"""Gait templates per activity: joint angles, cadence, ground reaction force and centre of pressure.

Each activity (``pdckd.schema.ACTIVITIES``) is described by key points read off published mean
curves — Winter (1991, normal cadence) for level walking, McIntosh et al. (2006) and Lay et al.
(2006) for ramps, Riener et al. (2002), Protopapadaki et al. (2007) and Bovi et al. (2011) for
stairs — and turned into smooth templates:

* joint angles (hip flexion, knee flexion, ankle dorsiflexion, degrees) and pelvis tilt, obliquity
  and rotation are periodic over the gait cycle: a periodic cubic spline through the key points is
  projected on the first ``N_HARMONICS`` Fourier harmonics, so a template and its phase derivatives
  are exact and C∞;
* the vertical and anterior-posterior GRF (body weights) live on the stance phase only: key points
  (in % of stance) are projected on a sine series ``Σ c_k sin(kπ s)``, which is 0 at heel strike
  (s = 0) and toe-off (s = 1);
* the CoP runs along the sole from heel to toe, ``x(s) = x0 + (x1 − x0)(s + Σ b_k sin(kπ s))`` in
  fractions of foot length from the heel.

The GRF templates are shapes: :mod:`pdckd.data.synthetic` rescales them per subject so that the
stride's vertical impulse of both legs equals body weight × stride time and the horizontal impulse
is zero (steady periodic locomotion on any terrain).

Phase: ``chi`` in radians, 0 at right heel strike, 2π at the next one. A ``Jet`` carries a
quantity and its first two time derivatives through the chain rule.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from pdckd.errors import DataError
from pdckd.schema import ACTIVITIES

N_HARMONICS = 8  # joint-angle templates: enough for the knee's swing peak, smooth beyond
N_STANCE_TERMS = 14  # GRF sine series on the stance phase
N_COP_TERMS = 6
_DENSE = 1000


# --------------------------------------------------------------------------- jets
@dataclass(frozen=True)
class Jet:
    """A signal and its first two time derivatives, arrays of equal shape."""

    v: np.ndarray
    d: np.ndarray
    dd: np.ndarray

    @staticmethod
    def const(x, shape) -> "Jet":
        v = np.broadcast_to(np.asarray(x, dtype=np.float64), shape).copy()
        z = np.zeros_like(v)
        return Jet(v, z, z.copy())

    def __add__(self, o):
        if isinstance(o, Jet):
            return Jet(self.v + o.v, self.d + o.d, self.dd + o.dd)
        return Jet(self.v + o, self.d, self.dd)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.d, -self.dd)

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if isinstance(o, Jet):
            return Jet(self.v * o.v, self.d * o.v + self.v * o.d, self.dd * o.v + 2 * self.d * o.d + self.v * o.dd)
        return Jet(self.v * o, self.d * o, self.dd * o)

    __rmul__ = __mul__

    def compose(self, f: np.ndarray, f1: np.ndarray, f2: np.ndarray) -> "Jet":
        """g(self) given g, g', g'' evaluated at self.v (chain rule)."""
        return Jet(f, f1 * self.d, f2 * self.d ** 2 + f1 * self.dd)

    def sin(self) -> "Jet":
        s, c = np.sin(self.v), np.cos(self.v)
        return self.compose(s, c, -s)

    def cos(self) -> "Jet":
        s, c = np.sin(self.v), np.cos(self.v)
        return self.compose(c, -s, -c)


def smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep S(u) = 6u⁵ − 15u⁴ + 10u³ clamped to [0, 1], with S' and S'' (C2 at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return (u ** 3 * (10 - 15 * u + 6 * u ** 2), 30 * u ** 2 * (1 - u) ** 2, 60 * u * (1 - u) * (1 - 2 * u))


# --------------------------------------------------------------------------- templates
@dataclass(frozen=True)
class FourierSeries:
    """f(χ) = a0 + Σ_k a_k cos kχ + b_k sin kχ, χ in radians (period 2π)."""

    a0: float
    a: np.ndarray  # (K,)
    b: np.ndarray  # (K,)

    def eval(self, chi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = np.arange(1, len(self.a) + 1)
        kc = np.multiply.outer(chi, k)
        c, s = np.cos(kc), np.sin(kc)
        f = self.a0 + c @ self.a + s @ self.b
        f1 = s @ (-k * self.a) + c @ (k * self.b)
        f2 = -(c @ (k ** 2 * self.a) + s @ (k ** 2 * self.b))
        return f, f1, f2

    def of(self, chi: Jet) -> Jet:
        return chi.compose(*self.eval(chi.v))

    def of_basis(self, basis: "PhaseBasis") -> Jet:
        """Same as ``of(basis.chi)`` from precomputed cos kχ, sin kχ (one trig evaluation per trial)."""
        n = len(self.a)
        k = np.arange(1, n + 1)
        c, s = basis.c[:, :n], basis.s[:, :n]
        f = self.a0 + c @ self.a + s @ self.b
        f1 = s @ (-k * self.a) + c @ (k * self.b)
        f2 = -(c @ (k ** 2 * self.a) + s @ (k ** 2 * self.b))
        return basis.chi.compose(f, f1, f2)

    def __call__(self, pct) -> np.ndarray:
        """Value at a percentage of the cycle (for reading templates, not for simulation)."""
        return self.eval(2 * np.pi * np.asarray(pct, dtype=np.float64) / 100.0)[0]


@dataclass(frozen=True)
class PhaseBasis:
    """cos kχ and sin kχ, k = 1..n, for a phase jet χ."""

    chi: Jet
    c: np.ndarray  # (M, n)
    s: np.ndarray  # (M, n)

    @classmethod
    def of(cls, chi: Jet, n: int = N_HARMONICS) -> "PhaseBasis":
        kc = np.multiply.outer(chi.v, np.arange(1, n + 1))
        return cls(chi, np.cos(kc), np.sin(kc))

    def half_cycle_later(self) -> "PhaseBasis":
        """The basis of χ + π (the other leg): cos k(χ+π) = (−1)^k cos kχ."""
        sign = (-1.0) ** np.arange(1, self.c.shape[1] + 1)
        return PhaseBasis(self.chi + np.pi, self.c * sign, self.s * sign)



def fit_periodic(keypoints: tuple[tuple[float, float], ...], n_harm: int = N_HARMONICS) -> FourierSeries:
    """Periodic cubic spline through (percent of cycle, value) key points, projected on n_harm harmonics."""
    p = np.array([k[0] for k in keypoints], dtype=np.float64)
    v = np.array([k[1] for k in keypoints], dtype=np.float64)
    if p[0] != 0 or not (np.diff(p) > 0).all() or p[-1] >= 100:
        raise DataError("key points must start at 0 % and increase strictly below 100 %")
    spline = CubicSpline(np.append(p, 100.0), np.append(v, v[0]), bc_type="periodic")
    x = np.arange(_DENSE) * 100.0 / _DENSE
    c = np.fft.rfft(spline(x)) / _DENSE
    return FourierSeries(float(c[0].real), 2 * c[1:n_harm + 1].real, -2 * c[1:n_harm + 1].imag)


@dataclass(frozen=True)
class StanceSeries:
    """f(s) = Σ_k c_k sin(kπ s) on the stance phase s ∈ [0, 1], zero outside."""

    c: np.ndarray  # (K,)

    def eval(self, s: np.ndarray) -> np.ndarray:
        k = np.arange(1, len(self.c) + 1)
        inside = (s >= 0) & (s <= 1)
        return np.where(inside, np.sin(np.pi * np.multiply.outer(np.clip(s, 0, 1), k)) @ self.c, 0.0)

    def eval_basis(self, basis: np.ndarray) -> np.ndarray:
        """f from a precomputed ``stance_basis`` (M, ≥K)."""
        return basis[:, : len(self.c)] @ self.c

    def integral(self) -> float:
        """∫_0^1 f(s) ds."""
        k = np.arange(1, len(self.c) + 1)
        return float(np.sum(self.c * (1 - np.cos(k * np.pi)) / (k * np.pi)))

    def scaled(self, factor: float) -> "StanceSeries":
        return StanceSeries(self.c * factor)

    def __add__(self, o: "StanceSeries") -> "StanceSeries":
        return StanceSeries(self.c + o.c)

    def __call__(self, pct_stance) -> np.ndarray:
        return self.eval(np.asarray(pct_stance, dtype=np.float64) / 100.0)


def stance_basis(s: np.ndarray, n: int = N_STANCE_TERMS) -> np.ndarray:
    """(M, n) sin(kπ s) inside the stance phase (0 <= s <= 1), 0 outside."""
    inside = (s >= 0) & (s <= 1)
    return np.sin(np.pi * np.multiply.outer(np.clip(s, 0, 1), np.arange(1, n + 1))) * inside[:, None]


def _dense_pchip(keypoints) -> tuple[np.ndarray, np.ndarray]:
    p = np.array([k[0] for k in keypoints], dtype=np.float64) / 100.0
    v = np.array([k[1] for k in keypoints], dtype=np.float64)
    s = (np.arange(_DENSE) + 0.5) / _DENSE
    return s, PchipInterpolator(p, v)(s)


def _sine_project(s: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    """Least-squares coefficients of Σ_k c_k sin(kπ s) on the midpoint grid s (orthogonal there: DST-II)."""
    basis = np.sin(np.pi * np.multiply.outer(s, np.arange(1, n + 1)))
    return 2.0 * (basis.T @ y) / s.size


def fit_stance(keypoints, n: int = N_STANCE_TERMS) -> StanceSeries:
    """Least-squares sine series through (percent of stance, value) key points (PCHIP in between)."""
    if keypoints[0][0] != 0 or keypoints[-1][0] != 100 or keypoints[0][1] != 0 or keypoints[-1][1] != 0:
        raise DataError("stance key points must run from (0, 0) to (100, 0)")
    s, y = _dense_pchip(keypoints)
    return StanceSeries(_sine_project(s, y, n))


@dataclass(frozen=True)
class CopProfile:
    """CoP along the sole, fraction of foot length from the heel: x0 + (x1 − x0)(s + Σ b_k sin kπs).

    Usually heel to toe (walking, ramps, stair ascent); in stair descent it lands on the forefoot and
    moves back while the heel is lowered, so it need not be monotone."""

    x0: float
    x1: float
    b: np.ndarray

    def eval(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value and first two derivatives with respect to the stance fraction s (clamped to [0, 1])."""
        inside = (s >= 0) & (s <= 1)
        s = np.clip(s, 0.0, 1.0)
        k = np.arange(1, len(self.b) + 1)
        ks = np.pi * np.multiply.outer(s, k)
        span = self.x1 - self.x0
        f = self.x0 + span * (s + np.sin(ks) @ self.b)
        f1 = np.where(inside, span * (1 + np.cos(ks) @ (np.pi * k * self.b)), 0.0)
        f2 = np.where(inside, -span * (np.sin(ks) @ ((np.pi * k) ** 2 * self.b)), 0.0)
        return f, f1, f2

    def __call__(self, pct_stance) -> np.ndarray:
        return self.eval(np.asarray(pct_stance, dtype=np.float64) / 100.0)[0]


def fit_cop(keypoints, n: int = N_COP_TERMS) -> CopProfile:
    s, y = _dense_pchip(keypoints)
    x0, x1 = keypoints[0][1], keypoints[-1][1]
    b = _sine_project(s, (y - x0) / (x1 - x0) - s, n)
    prof = CopProfile(float(x0), float(x1), b)
    x = prof.eval(s)[0]
    if x.min() < 0.0 or x.max() > 1.0:
        raise DataError("CoP template leaves the sole (fraction of foot length outside [0, 1])")
    return prof


# --------------------------------------------------------------------------- activities
@dataclass(frozen=True)
class ActivityPattern:
    name: str
    stride_time: float  # s, population mean
    stance: float  # toe-off, fraction of the cycle
    hip: FourierSeries  # degrees, flexion +
    knee: FourierSeries  # degrees, flexion +
    ankle: FourierSeries  # degrees, dorsiflexion +
    pelvis_tilt: FourierSeries  # degrees about +Z (posterior tilt +), relative to standing
    pelvis_obliquity: FourierSeries  # degrees about +X (right side up +)
    pelvis_rotation: FourierSeries  # degrees about +Y (right side backward +)
    grf_vertical: StanceSeries  # body weights (shape; rescaled per subject for the impulse)
    grf_ap: StanceSeries  # body weights, + anterior (propulsive)
    cop: CopProfile  # fraction of foot length from the heel

    def joints(self) -> tuple[FourierSeries, FourierSeries, FourierSeries]:
        return self.hip, self.knee, self.ankle


#: quiet-standing posture (hip, knee, ankle, degrees) and CoP (fraction of foot length from the heel)
STANDING_ANGLES_DEG = (2.0, 3.0, 1.0)
STANDING_COP = 0.42

# Key points: (percent of cycle, degrees) for angles, (percent of stance, body weights) for GRF,
# (percent of stance, fraction of foot length from heel) for the CoP.
_KEYPOINTS: dict[str, dict] = {
    "level_walk": dict(
        stride_time=1.10, stance=0.62,
        hip=((0, 18.9), (5, 18.8), (12, 20.2), (20, 12.4), (30, 2.9), (40, -8.3), (46, -10.7), (52, -11.9),
             (57, -9.5), (62, -3.2), (68, 9.3), (75, 17.4), (82, 21), (88, 21.9), (94, 20.2)),
        knee=((0, 4.9), (5, 9.5), (12, 19.7), (20, 12.5), (30, 6.3), (40, 2.5), (46, 9.2), (52, 16.4), (57, 25.6),
              (62, 38.5), (67, 55.3), (72, 65), (77, 56.9), (83, 41.7), (90, 21.5), (96, 5.5)),
        # foot angle to the ground during stance (flat from loading response to heel off), degrees;
        # the ankle in stance follows from it, ankle = foot - (thigh - knee)
        foot=((0, 13), (3, 8), (6, 3), (9, 0.5), (12, 0), (25, 0), (36, 0), (40, -4.1), (44, -7.7), (48, -16.1),
              (52, -22.5), (56, -32.9), (60, -48)),
        ankle_swing=((66, -20), (72, -8.2), (80, -3.7), (88, 0.3), (95, -0.1)),
        grf_v=((0, 0), (3, 0.35), (7, 0.75), (12, 0.99), (18, 1.10), (22.6, 1.13), (30, 1.03), (38, 0.80),
               (48.4, 0.66), (58, 0.78), (68, 1.00), (77.4, 1.15), (84, 1.06), (90, 0.76), (95, 0.38), (100, 0)),
        grf_ap=((0, 0), (3, -0.018), (8, -0.075), (15, -0.134), (22, -0.125), (35, -0.062), (46, -0.049),
                (55, 0.002), (65, 0.057), (75, 0.105), (82, 0.157), (90, 0.184), (96, 0.094), (100, 0)),
        cop=((0, 0.06), (10, 0.22), (20, 0.3), (40, 0.45), (60, 0.6), (77, 0.8), (90, 0.84), (100, 0.86)),
        pelvis_tilt=2.0, pelvis_tilt_mean=-3.2, pelvis_obliquity=4.0, pelvis_rotation=4.0,
    ),
    "ramp_ascent": dict(  # ~10 deg incline: the stance foot lies flat on the ramp (foot angle +10)
        stride_time=1.15, stance=0.63,
        hip=((0, 29.4), (8, 33.9), (15, 31.4), (25, 18.4), (35, 3.3), (45, -5.8), (52, -7.7), (58, -5), (64, 5.1),
             (72, 23.3), (80, 31.9), (88, 28.8), (94, 25.5)),
        # v9: terminal stance with the knee flexed (~20 deg at 40-48 %, v8 8.8-11.7) and the heel rising
        # earlier (sole 8 deg off the ramp at 38 %, 15 at 44 %; v8 flat to 44 %), together. v8's nearly
        # straight knee over a forefoot CoP put the force's line ~6 cm ahead of the knee at 44 %: a knee
        # flexor of -0.80 N m/kg median above 10 deg (published -0.30 +- 0.15), 34.7 % of ramp-ascent cycles
        # outside the envelope. The knee alone fixes it but, with the foot flat, costs a degree of ankle
        # dorsiflexion per degree (45-50 deg at 18-20 deg); the earlier heel rise keeps the template's ankle
        # near v8's (max 39.5 deg at 18 deg, v8 38.3). The 18 deg trials still pay after the solve: stance
        # dorsiflexion peak 42.2 deg median (v8 37.4; p99 45.7). Probe, cost and choice:
        # docs/results/2026-12-21_physiological_v9.md
        knee=((0, 20.4), (6, 33.5), (12, 39.6), (20, 33.5), (30, 19.6), (40, 19.8), (48, 22.7), (54, 25.4),
              (60, 32.6), (65, 42.5), (72, 62), (78, 62.3), (84, 46.2), (90, 23.4), (96, 12.7)),
        foot=((0, 15.1), (4, 13.6), (8, 8.6), (12, 9.3), (25, 15.4), (38, 1.6), (44, -5.2), (48, -8.8), (52, -11.8),
              (56, -14.5), (60, -24.4)),
        ankle_swing=((68, -12.3), (74, -2.6), (82, 4.3), (90, 6.3), (96, 2.7)),
        grf_v=((0, 0), (3, 0.35), (8, 0.8), (14, 1.02), (22, 1.08), (30, 0.98), (40, 0.84), (50, 0.8), (60, 0.88),
               (70, 1.04), (78, 1.14), (85, 1.08), (91, 0.8), (96, 0.4), (100, 0)),
        grf_ap=((0, 0), (4, -0.046), (10, -0.057), (18, -0.062), (28, -0.042), (40, 0.016), (55, 0.124),
                (70, 0.216), (80, 0.259), (90, 0.275), (96, 0.154), (100, 0)),
        cop=((0, 0.1), (10, 0.25), (20, 0.33), (40, 0.47), (60, 0.6), (77, 0.76), (90, 0.82), (100, 0.85)),
        pelvis_tilt=2.0, pelvis_tilt_mean=-0.4, pelvis_obliquity=4.0, pelvis_rotation=4.0,
    ),
    "ramp_descent": dict(  # ~10 deg decline (foot angle -10 when flat on the ramp)
        stride_time=1.08, stance=0.62,
        hip=((0, 8.2), (8, 10.2), (15, 12.9), (25, 12.2), (35, 4.7), (45, -3.9), (52, -5.5), (58, -0.6), (64, 9.5),
             (72, 21.2), (80, 24.7), (88, 17.6), (94, 10)),
        knee=((0, 8.3), (6, 13.1), (14, 22.7), (22, 29.2), (32, 30.1), (42, 27.3), (50, 28.9), (56, 37.5),
              (62, 53.1), (68, 65.1), (74, 68.7), (80, 61), (86, 41.5), (92, 17.2), (97, 7.6)),
        foot=((0, 4.9), (3, 2), (6, -4.8), (9, -9.4), (12, -11.8), (25, -11), (38, -6.7), (44, -8), (50, -13),
              (55, -22.6), (59, -34.2)),
        ankle_swing=((66, -9.8), (72, -11.2), (80, -1), (88, 0.1), (95, -0.8)),
        grf_v=((0, 0), (3, 0.4), (7, 0.9), (12, 1.2), (18, 1.25), (25, 1.08), (35, 0.82), (48, 0.72), (60, 0.8),
               (70, 0.92), (78, 0.98), (85, 0.9), (91, 0.7), (96, 0.35), (100, 0)),
        grf_ap=((0, 0), (3, -0.058), (8, -0.115), (15, -0.155), (24, -0.162), (36, -0.155), (48, -0.116),
                (60, -0.046), (72, 0.041), (82, 0.106), (90, 0.137), (96, 0.088), (100, 0)),
        cop=((0, 0.06), (10, 0.2), (20, 0.3), (40, 0.44), (60, 0.56), (77, 0.7), (90, 0.78), (100, 0.83)),
        pelvis_tilt=2.0, pelvis_tilt_mean=-1.0, pelvis_obliquity=4.0, pelvis_rotation=4.0,
    ),
    "stair_ascent": dict(  # forefoot/midfoot placement on the tread, trunk leaning forward
        stride_time=1.25, stance=0.63,
        hip=((0, 59.2), (8, 50.1), (15, 46), (25, 39.3), (35, 25.6), (45, 9.5), (55, 5), (62, 15.4), (68, 33.8),
             (75, 50.8), (82, 61.7), (88, 64.6), (94, 62.3)),
        # v5: late-stance knee 23-26 deg (stance minimum ~15-20 deg in Riener 2002 and Protopapadaki 2007).
        # v4's 1 deg at 50 % made a straight leg whose forefoot CoP sat ~9 cm ahead of the knee: a
        # knee flexor of -1.0 N m/kg (published -0.25) in 92 % of cycles. The late propulsive force
        # (0.30 -> 0.19 BW at 92 % of stance) acts 0.5 m below the knee and added to it.
        knee=((0, 63.6), (6, 57.5), (12, 54.7), (20, 52.1), (30, 40.4), (40, 29), (50, 23), (57, 26), (63, 35),
              (70, 64.9), (76, 83.3), (82, 88.8), (88, 80.4), (94, 68.2)),
        foot=((0, -6.9), (4, -5.7), (8, 1.2), (25, 2.1), (45, -9.1), (50, -19.6), (55, -21.5), (60, -27.3)),
        ankle_swing=((68, -8.6), (75, 3.9), (82, 13.6), (90, 5.2), (96, 9.6)),
        grf_v=((0, 0), (3, 0.3), (8, 0.75), (15, 1.0), (22, 1.1), (30, 1.05), (40, 0.9), (50, 0.85), (60, 0.92),
               (70, 1.05), (78, 1.12), (85, 1.0), (91, 0.7), (96, 0.35), (100, 0)),
        grf_ap=((0, 0), (5, -0.044), (12, -0.03), (25, -0.079), (40, -0.047), (55, 0.061), (70, 0.13),
                (82, 0.16), (92, 0.19), (100, 0)),
        # v5: the CoP starts at the midfoot (0.25 of foot length, v4 0.42): with the flexed late-stance knee
        # above, the early knee extensor fell to 0.68 N m/kg (Bovi 2011: 1.16); a CoP further behind the knee
        # in weight acceptance gives it back (0.88)
        cop=((0, 0.25), (10, 0.31), (30, 0.45), (50, 0.58), (70, 0.66), (85, 0.75), (100, 0.82)),
        pelvis_tilt=1.5, pelvis_tilt_mean=-9.6, pelvis_obliquity=3.0, pelvis_rotation=3.0,
    ),
    "stair_descent": dict(  # forefoot landing, heel lowered, body lowered on a flexing knee
        stride_time=1.10, stance=0.62,
        hip=((0, 11.4), (10, 9.9), (20, 12.3), (30, 14.6), (40, 19), (46, 21.9), (52, 24.6), (58, 29.8), (64, 37),
             (72, 40.4), (80, 36.6), (88, 25.6), (94, 16.3)),
        # v5: 9-12 deg at the forefoot landing (v4 5-6): a straight knee under the 1.4 BW landing force
        # gave a knee flexor of -0.7 N m/kg (published -0.2) in early stance
        knee=((0, 9), (6, 12), (14, 20), (24, 28), (34, 38.7), (44, 57.8), (52, 71.3), (58, 83.8),
              (64, 96.8), (70, 93.9), (76, 82.5), (84, 57.6), (92, 24.9), (97, 11.1)),
        foot=((0, -19.1), (4, -22.3), (8, -17), (12, -3.5), (16, 1.4), (30, 5.7), (36, 1.9), (40, -4.3),
              (46, -10.8), (52, -18.8), (58, -29.3)),
        ankle_swing=((66, 3.9), (72, -16.6), (80, -24.7), (88, -24.8), (95, -21.4)),
        grf_v=((0, 0), (3, 0.5), (7, 1.1), (12, 1.4), (17, 1.35), (25, 1.05), (35, 0.8), (48, 0.72), (60, 0.8),
               (72, 0.92), (80, 0.95), (87, 0.85), (93, 0.6), (97, 0.3), (100, 0)),
        grf_ap=((0, 0), (4, -0.153), (10, -0.193), (20, -0.029), (35, 0.075), (50, 0.088), (65, 0.088),
                (80, 0.124), (92, 0.107), (100, 0)),
        cop=((0, 0.68), (10, 0.58), (20, 0.52), (40, 0.52), (60, 0.58), (80, 0.68), (100, 0.78)),
        pelvis_tilt=1.5, pelvis_tilt_mean=3.1, pelvis_obliquity=3.0, pelvis_rotation=3.0,
    ),
}


def _pelvis(tilt_amp: float, obl_amp: float, rot_amp: float, tilt_mean: float = 0.0):
    """Pelvis angles: tilt (mean + an oscillation twice per stride), obliquity and rotation once per
    stride (right side up in right single support, right side forward at right heel strike)."""
    tilt = FourierSeries(tilt_mean, np.array([0.0, tilt_amp]), np.zeros(2))
    obl = FourierSeries(0.0, np.zeros(1), np.array([obl_amp]))
    rot_ = FourierSeries(0.0, np.array([-rot_amp]), np.zeros(1))
    return tilt, obl, rot_


def _ankle_keypoints(k: dict, hip: FourierSeries, knee: FourierSeries, tilt: FourierSeries):
    """Ankle key points: from the stance foot angle (foot = tilt + hip - knee + ankle) and the swing ones."""
    pts = [(p, f - float(tilt(p) + hip(p) - knee(p))) for p, f in k["foot"]]
    return tuple(sorted(pts + list(k["ankle_swing"])))


def build_pattern(name: str, k: dict) -> ActivityPattern:
    """Fit the templates of one activity from its key points (see ``_KEYPOINTS``)."""
    tilt, obl, rot_ = _pelvis(k["pelvis_tilt"], k["pelvis_obliquity"], k["pelvis_rotation"], k["pelvis_tilt_mean"])
    hip, knee = fit_periodic(k["hip"]), fit_periodic(k["knee"])
    return ActivityPattern(
        name=name, stride_time=k["stride_time"], stance=k["stance"],
        hip=hip, knee=knee, ankle=fit_periodic(_ankle_keypoints(k, hip, knee, tilt)),
        pelvis_tilt=tilt, pelvis_obliquity=obl, pelvis_rotation=rot_,
        grf_vertical=fit_stance(k["grf_v"]), grf_ap=fit_stance(k["grf_ap"]), cop=fit_cop(k["cop"]),
    )


@lru_cache(maxsize=None)
def pattern(activity: str) -> ActivityPattern:
    """The template of one activity (fitted once, cached)."""
    if activity not in _KEYPOINTS:
        raise DataError(f"unknown activity {activity!r}; expected one of {ACTIVITIES}")
    return build_pattern(activity, _KEYPOINTS[activity])


def _treadmill_keypoints(level: dict) -> dict:
    """Treadmill walking: the level-walk pattern at the belt's imposed speed — a little faster cadence,
    slightly smaller hip and knee excursions, a longer stance, a smaller braking force (Riley et al. 2007)."""
    k = dict(level)
    k["stride_time"], k["stance"] = 1.06, 0.63
    k["hip"] = tuple((p, 0.95 * v + 0.8) for p, v in level["hip"])
    k["knee"] = tuple((p, 0.96 * v) for p, v in level["knee"])
    k["grf_ap"] = tuple((p, 0.85 * v if v < 0 else v) for p, v in level["grf_ap"])
    return k


_KEYPOINTS["treadmill"] = _treadmill_keypoints(_KEYPOINTS["level_walk"])
