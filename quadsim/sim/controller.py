"""The contract between the closed loop and a controller (a flight computer for the whole team).

The loop (:func:`quadsim.sim.loop.fly_loop`) drives any object with this shape; the
built-in one is :class:`quadsim.controllers.formation.FormationController`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

#: Signals the loop logs from every controller's ``signals`` after each step (docs/outputs.md).
LOGGED_SIGNALS = ("zeta", "u_p", "u_tau", "euler_ref", "u_hat_position", "u_hat_attitude")
#: Signals logged when a controller has them (NaN in the log otherwise).
OPTIONAL_SIGNALS = ("effectiveness_estimate", "fault_detected", "allocation_level")


class Measurement(Protocol):
    """What a flight computer measures, each ``(N, 3)``: ``p`` [m], ``v`` [m/s] (world frame), ``euler`` (ZYX Θ) [rad],
    ``euler_rate`` [rad/s], and ``body_rate`` (the gyro's ω, body frame [rad/s]; docs/controllers.md)."""

    p: np.ndarray
    v: np.ndarray
    euler: np.ndarray
    euler_rate: np.ndarray


@runtime_checkable
class Controller(Protocol):
    """A team controller the loop can fly.

    ``reset()`` is called once before the first step.  ``step(t, meas, leader_state)``
    is called once per attitude period with the time [s], the team's
    :class:`Measurement` and the leader's state ``x_p0 = [p_0; dp_0]`` (6,), which only
    the pinned quadrotors may use (the controller's own observer (9) spreads it); it
    returns rotor commands ``ω²`` shaped ``(N, 4)``.  After each step ``signals`` maps
    the names of :data:`LOGGED_SIGNALS` to arrays (``zeta`` (N, 6) the observer state
    used at that step; the others (N, 3) or broadcastable to it), and optionally those of
    :data:`OPTIONAL_SIGNALS`; any other name is logged as ``plugin.<name>``
    (:mod:`quadsim.sim.extra_signals`).  The loop also calls ``step`` at the final sample, whose
    commands are logged but not applied.  A ``step`` that raises, or returns commands that are not
    finite or not ``(N, 4)``, ends the run there (``stop_kind`` "controller_error").
    """

    signals: dict[str, np.ndarray]

    def reset(self) -> None: ...

    def step(self, t: float, meas: Measurement, leader_state: np.ndarray) -> np.ndarray: ...
