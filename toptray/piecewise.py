"""Piecewise-cubic scalar signals with piecewise-constant third derivative (jerk).

A signal is a sequence of segments k = 0..n-1 on [t_k, t_{k+1}]; on each,
x(t) = x_k + v_k tau + a_k tau^2 / 2 + j_k tau^3 / 6 with tau = t - t_k. Building one from
the jerks integrates the chain exactly, so position, velocity and acceleration are
continuous by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JerkSegments:
    """A scalar signal given by its initial state and per-segment (duration, jerk).

    Attributes:
        breaks: segment boundaries t_0 = 0 < ... < t_n [s].
        jerk: jerk j_k on each segment (n,).
        x, v, a: value, first and second derivative at each break (n + 1,).
    """

    breaks: np.ndarray
    jerk: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray

    @classmethod
    def from_jerks(cls, durations, jerks, x0: float = 0.0, v0: float = 0.0, a0: float = 0.0) -> "JerkSegments":
        """Integrate jerks j_k held for durations d_k (zero durations are dropped)."""
        d = np.asarray(durations, dtype=float)
        j = np.asarray(jerks, dtype=float)
        if d.shape != j.shape:
            raise ValueError("durations and jerks differ in length")
        if np.any(d < 0) or not np.all(np.isfinite(d)) or not np.all(np.isfinite(j)):
            raise ValueError("durations must be finite and non-negative, jerks finite")
        keep = d > 0
        d, j = d[keep], j[keep]
        # exact polynomial steps, accumulated with cumulative sums
        da = j * d
        a = a0 + np.concatenate([[0.0], np.cumsum(da)])
        dv = d * (a[:-1] + 0.5 * da)
        v = v0 + np.concatenate([[0.0], np.cumsum(dv)])
        dx = d * (v[:-1] + d * (0.5 * a[:-1] + da / 6.0))
        x = x0 + np.concatenate([[0.0], np.cumsum(dx)])
        breaks = np.concatenate([[0.0], np.cumsum(d)])
        return cls(breaks, j, x, v, a)

    @classmethod
    def constant(cls, value: float, duration: float) -> "JerkSegments":
        return cls.from_jerks([duration], [0.0], x0=value)

    @property
    def duration(self) -> float:
        return float(self.breaks[-1])

    def evaluate(self, t, order: int = 0) -> np.ndarray:
        """Value (order 0) or derivative of order 1..3 at times t (clamped to [0, duration])."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        if self.jerk.size == 0:
            return np.full(t.shape, self.x[0] if order == 0 else 0.0)
        k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, self.jerk.size - 1)
        tau = t - self.breaks[k]
        x, v, a, j = self.x[k], self.v[k], self.a[k], self.jerk[k]
        if order == 0:
            return x + tau * (v + tau * (a / 2.0 + tau * j / 6.0))
        if order == 1:
            return v + tau * (a + tau * j / 2.0)
        if order == 2:
            return a + tau * j
        if order == 3:
            return j + 0.0 * tau
        raise ValueError("order must be 0..3")

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """(durations, jerks) that rebuild this signal from its initial state."""
        return np.diff(self.breaks), self.jerk.copy()
