"""First-order lag of the rotor commands: what the rotors deliver trails what was asked.

A brushless motor with its propeller and ESC follows a speed command with a lag that is
well described, about an operating point, by one time constant τ.  Linearised about a
rotor speed ω₀, a first-order lag of ω with time constant τ is a first-order lag of ω²
with the same τ (δ(ω²) = 2ω₀ δω), so the model here lags the commands ω² directly::

    dx/dt = (u − x) / τ

With the command ``u`` held over a step ``h`` (zero-order hold, which is how the plants
apply commands) the update is exact, not an Euler approximation::

    x ← u + (x − u) · exp(−h / τ)

A step reaches 1 − e⁻¹ = 63.2 % of its size after one time constant.
"""

from __future__ import annotations

import numpy as np


class MotorLag:
    """First-order lag of the rotor commands ω² of a team, state ``(N, 4)``.

    Parameters
    ----------
    tau : float or array_like
        Time constant τ [s], scalar or broadcastable to ``(N, 4)`` (one per rotor). Must be > 0.
    dt : float
        Default step h [s] of :meth:`step`.
    n_quads : int
        N, the number of quadrotors.
    n_rotors : int, optional
        Rotors per quadrotor (4).

    Notes
    -----
    Deterministic: it draws no random numbers.  Call :meth:`reset` before the first
    :meth:`step` (a fresh object starts at zero, rotors stopped).
    """

    def __init__(self, tau, dt: float, n_quads: int, n_rotors: int = 4):
        self.shape = (int(n_quads), int(n_rotors))
        self.tau = np.broadcast_to(np.asarray(tau, dtype=float), self.shape).copy()
        if not np.all(self.tau > 0):
            raise ValueError(f"time constants must be positive, got {tau}")
        if not dt > 0:
            raise ValueError(f"step must be positive, got {dt}")
        self.dt = float(dt)
        self._decay = np.exp(-self.dt / self.tau)
        self._mean_fraction = -np.expm1(-self.dt / self.tau) * self.tau / self.dt
        self.state = np.zeros(self.shape)

    def reset(self, initial) -> np.ndarray:
        """Start at ``initial`` (scalar, ``(4,)`` or ``(N, 4)``), e.g. the hover command; returns the state."""
        self.state = np.broadcast_to(np.asarray(initial, dtype=float), self.shape).copy()
        return self.state.copy()

    def step(self, command, dt: float | None = None) -> np.ndarray:
        """Advance by one step with ``command`` ``(N, 4)`` held; returns the delivered ω² ``(N, 4)``.

        Parameters
        ----------
        command : array_like
            Commanded ω², broadcastable to ``(N, 4)``.
        dt : float, optional
            This step's length [s]; the constructor's ``dt`` if omitted.
        """
        u = np.broadcast_to(np.asarray(command, dtype=float), self.shape)
        decay = self._decay if dt is None else np.exp(-float(dt) / self.tau)
        self.state = u + (self.state - u) * decay
        return self.state.copy()

    def step_mean(self, command) -> np.ndarray:
        """Advance by one step with ``command`` held; returns the delivered ω² *averaged over the step*,
        ``u + (x − u) (τ/h)(1 − e^{−h/τ})``: what a force held over the step must be for the impulse the
        rotors really deliver (the end-of-step value of :meth:`step` runs ahead of it by about half a step)."""
        u = np.broadcast_to(np.asarray(command, dtype=float), self.shape)
        mean = u + (self.state - u) * self._mean_fraction
        self.state = u + (self.state - u) * self._decay
        return mean
