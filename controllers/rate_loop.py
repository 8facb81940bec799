"""A body-rate loop: PI on the gyro's rates, the inner loop of a collective-thrust-and-rates command.

Model-free (as every module here): the gains come from the caller, in the allocation's attitude-input
units per rad/s, so that ``u_τ = K_p (ω_ref − ω) + K_i ∫ (ω_ref − ω) dt`` goes straight into the
allocation (4) beside the collective input ``u_z``.  Shaped ``(M, 3)`` over the vehicles it flies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RateGains:
    """The gains of :class:`RateLoop`.

    Attributes
    ----------
    kp : (3,) proportional gains on ``[p, q, r]`` [input units per rad/s]
    ki : (3,) integral gains [input units per rad]; zeros for a P loop
    period : the loop's period [s] (the integral's step)
    integral_limit : bound on each integrated rate error [rad] (anti-windup)
    """

    kp: tuple[float, float, float]
    ki: tuple[float, float, float] = (0.0, 0.0, 0.0)
    period: float = 0.01
    integral_limit: float = 0.5


class RateLoop:
    """``u_τ = K_p e + K_i ∫ e dt`` with ``e = ω_ref − ω``, for ``m`` vehicles at once.

    The integral of each row is its own state: :meth:`reset` zeroes the rows given (all by default).
    """

    def __init__(self, gains: RateGains, m: int):
        self.kp = np.asarray(gains.kp, dtype=float)
        self.ki = np.asarray(gains.ki, dtype=float)
        self.period = float(gains.period)
        self.limit = float(gains.integral_limit)
        self.integral = np.zeros((int(m), 3))

    def reset(self, rows=None) -> None:
        """Zero the integral of the rows given (an index or mask over the ``m`` vehicles; all when None)."""
        if rows is None:
            self.integral[:] = 0.0
        else:
            self.integral[rows] = 0.0

    def step(self, rate_ref: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """The attitude inputs ``(m, 3)`` for body-rate references and measured body rates ``(m, 3)`` [rad/s]."""
        error = rate_ref - rate
        if self.ki.any():
            self.integral = np.clip(self.integral + error * self.period, -self.limit, self.limit)
            return self.kp * error + self.ki * self.integral
        return self.kp * error
