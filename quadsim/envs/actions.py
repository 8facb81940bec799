"""The learning vehicle's action and observation, in the numbers its flight computer is configured with.

Actions are normalised to ``[-1, 1]``:

* ``rates``: ``a = [a_T, a_p, a_q, a_r]``; the collective command ``u_z = u_h (1 + a_T)`` (``u_h`` the hover
  command summed over the rotors: ``a_T = 0`` hovers, ``±1`` is twice it and nothing), the body-rate
  references ``ω_ref = a_pqr · max_rate``, which a P rate loop (:class:`~quadsim.controllers.rate_loop.RateLoop`)
  turns into the attitude inputs; the allocation (4) with the airframe's mixer gives the rotor commands;
* ``rotors``: each rotor's command ``ω²_r = ω²_h (1 + a_r)`` (``ω²_h`` the hover command per rotor).

Either is clipped to the rotors' range.  The observation of vehicle ``i`` is what its flight computer has,
named in :data:`OBSERVATION_NAMES`: its measured position, velocity, ZYX angles and gyro rates, and its
observer state ς_i of eq. (9) (the estimate of ``[p_0 + δ_i; ṗ_0]``).
"""

from __future__ import annotations

import numpy as np

from quadsim.controllers.allocation import allocate
from quadsim.controllers.rate_loop import RateGains, RateLoop
from quadsim.sim.plugins import ControllerContext

#: the observation's entries, in order: measured p, v [m, m/s, world], Θ [rad], ω [rad/s, body], ς_i
OBSERVATION_NAMES = (
    *(f"p_{a}" for a in "xyz"),
    *(f"v_{a}" for a in "xyz"),
    "roll",
    "pitch",
    "yaw",
    *(f"rate_{a}" for a in "pqr"),
    *(f"zeta_p_{a}" for a in "xyz"),
    *(f"zeta_v_{a}" for a in "xyz"),
)
#: the actions' entries per mode
ACTION_NAMES = {"rates": ("thrust", "rate_p", "rate_q", "rate_r"), "rotors": ("rotor_1", "rotor_2", "rotor_3", "rotor_4")}


def observation(p, v, euler, body_rate, zeta) -> np.ndarray:
    """The observations ``(..., 18)`` of :data:`OBSERVATION_NAMES` from arrays shaped ``(..., 3)`` and ``zeta`` ``(..., 6)``."""
    return np.concatenate([p, v, euler, body_rate, zeta], axis=-1).astype(np.float32)


def rate_gains(context: ControllerContext, bandwidth, period: float) -> RateGains:
    """P gains with the given bandwidth [rad/s] per axis: ``K = ω_b J / (torque per attitude input)``.

    The torque per unit of attitude input is ``k l`` for roll and pitch and ``l_τ`` for yaw (the airframe's
    nominal numbers, ``context.airframe``), so ``u_τ = K e`` gives an angular acceleration ``ω_b e``.
    """
    a = context.airframe
    per_input = np.array([a.thrust_coeff * a.arm, a.thrust_coeff * a.arm, a.drag_torque_coeff])
    kp = np.asarray(bandwidth, dtype=float) * np.asarray(a.inertia, dtype=float) / per_input
    return RateGains(kp=tuple(float(k) for k in kp), period=period)


class ActionMap:
    """Normalised actions ``(M, 4)`` → rotor commands ``(M, 4)`` for ``m`` vehicles (module docstring)."""

    def __init__(self, context: ControllerContext, mode: str, m: int, max_rate, bandwidth):
        self.mode = mode
        self.hover = float(context.hover_command)
        self.low, self.high = context.rotor_range
        self.mixer = np.asarray(context.airframe.mixer, dtype=float)
        self.max_rate = np.asarray(max_rate, dtype=float)
        self.rates = RateLoop(rate_gains(context, bandwidth, context.attitude_period), m)

    def reset(self, rows=None) -> None:
        """Reset the rate loop's state of the rows given (all when None)."""
        self.rates.reset(rows)

    def commands(self, action: np.ndarray, body_rate: np.ndarray) -> np.ndarray:
        """Rotor commands for actions ``(M, 4)`` in ``[-1, 1]`` (clipped there) and the gyro's rates ``(M, 3)``."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if self.mode == "rotors":
            cmd = 0.25 * self.hover * (1.0 + a)
        else:
            u_tau = self.rates.step(a[:, 1:] * self.max_rate, body_rate)
            cmd = allocate(u_tau, self.hover * (1.0 + a[:, 0]), self.mixer)
        return np.clip(cmd, self.low, self.high)
