r"""Time-optimal jerk-limited rest-to-rest motion (the "S-curve"), in one coordinate.

Move a distance p > 0 from rest to rest with |v| <= v_max, acceleration in [-a_dec, a_acc]
and |jerk| <= j_max. The optimal profile has seven phases with jerks
(+j, 0, -j, 0, -j, 0, +j): an acceleration phase to a peak velocity v, an optional cruise at v,
and a deceleration phase. A phase that changes the velocity by v with acceleration limit A
and jerk limit J takes

.. math::

    T(v) = v/A + A/J \quad (v \ge A^2/J), \qquad T(v) = 2\sqrt{v/J} \quad (v < A^2/J)

and, its velocity being point-symmetric about its midpoint, covers d(v) = v T(v) / 2. The
time is p / v + (T_acc(v) + T_dec(v)) / 2, which decreases with v, so the optimum takes the
largest v <= v_max with d_acc(v) + d_dec(v) <= p (a cruise fills the remaining distance).
That distance is increasing in v; the peak is found by safeguarded Newton iteration to
machine precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .piecewise import JerkSegments


def phase_time(v: float, a_lim: float, j_lim: float) -> tuple[float, float]:
    """(t_jerk, t_hold) of the fastest change of velocity by v >= 0 from and to zero
    acceleration: jerk +J for t_jerk, hold the acceleration for t_hold, jerk -J for t_jerk."""
    if v >= a_lim * a_lim / j_lim:
        return a_lim / j_lim, v / a_lim - a_lim / j_lim
    return math.sqrt(v / j_lim), 0.0


def _phase_duration(v, a_lim, j_lim):
    tj, th = phase_time(v, a_lim, j_lim)
    return 2.0 * tj + th


def _phase_duration_dv(v, a_lim, j_lim):
    if v >= a_lim * a_lim / j_lim:
        return 1.0 / a_lim
    return 1.0 / math.sqrt(v * j_lim) if v > 0 else math.inf


def _total_distance(v, a_acc, a_dec, j):
    return 0.5 * v * (_phase_duration(v, a_acc, j) + _phase_duration(v, a_dec, j))


def peak_velocity(distance: float, v_max: float, a_acc: float, a_dec: float, j_max: float) -> float:
    """Largest peak velocity v <= v_max whose acceleration and deceleration phases fit in
    ``distance``."""
    if _total_distance(v_max, a_acc, a_dec, j_max) <= distance:
        return v_max
    if a_acc == a_dec:
        # symmetric limits: d(v) = v T(v), solved in closed form
        a, j = a_acc, j_max
        v = (0.5 * distance * math.sqrt(j)) ** (2.0 / 3.0)  # triangular acceleration
        if v >= a * a / j:  # trapezoidal: v^2/a + v a/j = p
            b = a / j
            v = 0.5 * a * (math.sqrt(b * b + 4.0 * distance / a) - b)
        for _ in range(4):  # step below any rounding overshoot
            if _total_distance(v, a, a, j) <= distance:
                return min(v, v_max)
            v = math.nextafter(v, 0.0)
    lo, hi = 0.0, v_max
    v = 0.5 * v_max
    for _ in range(100):
        f = _total_distance(v, a_acc, a_dec, j_max) - distance
        if f > 0:
            hi = v
        else:
            lo = v
        if f == 0.0 or hi - lo <= 4e-16 * hi:
            break
        df = 0.5 * (_phase_duration(v, a_acc, j_max) + _phase_duration(v, a_dec, j_max)) + 0.5 * v * (
            _phase_duration_dv(v, a_acc, j_max) + _phase_duration_dv(v, a_dec, j_max)
        )
        v_new = v - f / df if math.isfinite(df) and df > 0 else 0.5 * (lo + hi)
        if not (lo < v_new < hi):
            v_new = 0.5 * (lo + hi)
        if v_new == v:
            break
        v = v_new
    # never overshoot the distance: take the feasible side of the bracket if needed
    if _total_distance(v, a_acc, a_dec, j_max) > distance:
        v = lo
    return v


@dataclass(frozen=True)
class RestToRest:
    """A time-optimal rest-to-rest profile: seven phase durations and their jerks."""

    distance: float
    peak_velocity: float
    durations: tuple
    jerks: tuple

    @property
    def duration(self) -> float:
        return float(sum(self.durations))

    def signal(self, x0: float = 0.0) -> JerkSegments:
        return JerkSegments.from_jerks(self.durations, self.jerks, x0=x0)


def rest_to_rest(distance: float, v_max: float, a_acc: float, a_dec: float, j_max: float) -> RestToRest:
    """The time-optimal profile for ``distance`` >= 0 (see the module docstring).

    Args:
        distance: p [m or rad].
        v_max: velocity limit; a_acc, a_dec: acceleration and deceleration limits (> 0);
        j_max: jerk limit.
    """
    for name, val in (("v_max", v_max), ("a_acc", a_acc), ("a_dec", a_dec), ("j_max", j_max)):
        if not (val > 0 and math.isfinite(val)):
            raise ValueError(f"{name} must be positive and finite, got {val!r}")
    if not (distance >= 0 and math.isfinite(distance)):
        raise ValueError(f"distance must be non-negative and finite, got {distance!r}")
    if distance == 0:
        return RestToRest(0.0, 0.0, (0.0,) * 7, (0.0,) * 7)
    v = peak_velocity(distance, v_max, a_acc, a_dec, j_max)
    tja, tha = phase_time(v, a_acc, j_max)
    tjd, thd = phase_time(v, a_dec, j_max)
    d_phases = _total_distance(v, a_acc, a_dec, j_max)
    cruise = max(0.0, (distance - d_phases) / v)
    j = j_max
    return RestToRest(
        distance,
        v,
        (tja, tha, tja, cruise, tjd, thd, tjd),
        (j, 0.0, -j, 0.0, -j, 0.0, j),
    )


def accel_phase_segments(v: float, a_lim: float, j_lim: float) -> tuple[np.ndarray, np.ndarray]:
    """(durations, jerks) of the fastest acceleration from rest to velocity v."""
    tj, th = phase_time(v, a_lim, j_lim)
    return np.array([tj, th, tj]), np.array([j_lim, 0.0, -j_lim])


def symmetric_rest_to_rest_batch(distance, v_max: float, a_max, j_max: float):
    """Vectorised :func:`rest_to_rest` for equal acceleration and deceleration limits.

    ``distance`` and ``a_max`` are arrays (broadcast together); returns (durations, jerks), each
    of shape (N, 7), in the phase order of :class:`RestToRest`. With a_acc = a_dec the distance
    of the two phases is v T(v), solved in closed form: v = (p sqrt(J) / 2)^(2/3) while the
    acceleration is triangular, v = A/2 (sqrt((A/J)^2 + 4 p / A) - A/J) once it is trapezoidal.
    """
    p, a = np.broadcast_arrays(np.asarray(distance, dtype=float), np.asarray(a_max, dtype=float))
    j = j_max
    v = (0.5 * p * np.sqrt(j)) ** (2.0 / 3.0)
    b = a / j
    v = np.where(v >= a * b, 0.5 * a * (np.sqrt(b * b + 4.0 * p / a) - b), v)
    v = np.minimum(v, v_max)
    trap = v >= a * b
    with np.errstate(invalid="ignore", divide="ignore"):
        tj = np.where(trap, b, np.sqrt(v / j))
        th = np.where(trap, v / a - b, 0.0)
        cruise = np.where(v > 0, np.maximum(0.0, (p - v * (2 * tj + th)) / v), 0.0)
    durations = np.stack([tj, th, tj, cruise, tj, th, tj], axis=-1)
    jerks = np.broadcast_to(np.array([j, 0.0, -j, 0.0, -j, 0.0, j]), durations.shape).copy()
    return durations, jerks
