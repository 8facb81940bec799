"""A plug-in controller: a PD position loop, the exact attitude reference, a PD attitude loop,
and the paper's allocation (4).  About sixty lines, to copy and change.

Fly it with ``controller.name: "examples.pd_controller:PDFormation"`` (from the repository's
root, where ``examples`` is importable) and ``controller.params`` for its gains, e.g.::

    quadsim run paper_triangle --set controller.name=examples.pd_controller:PDFormation \\
        --set 'controller.params={kp: 3.0, kd: 3.0}'

It uses the distributed observer (9) of ``quadsim.controllers`` for the reference, as any
team controller must: only the pinned quadrotors may look at the leader's state.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from quadsim.controllers.allocation import allocate
from quadsim.controllers.attitude_reference import exact_attitude_reference, limit_thrust_vector
from quadsim.controllers.observer import DistributedObserver, ObserverIntegrator


class PDFormation:
    """PD position and attitude loops around the observer's reference, allocation (4)."""

    class Params(BaseModel):
        """``controller.params``, checked when the scenario is loaded (a bad value is exit 2, naming it)."""

        model_config = ConfigDict(extra="forbid")
        kp: float = Field(3.0, gt=0, description="position gain [1/s²]")
        kd: float = Field(3.0, gt=0, description="velocity gain [1/s]")
        att_kp: float = Field(2.0, gt=0, description="attitude gain [input units per rad]")
        att_kd: float = Field(0.3, gt=0, description="attitude-rate gain [input units per rad/s]")
        max_tilt_deg: float = Field(35.0, gt=0, lt=90, description="tilt limit [deg]")

    def __init__(self, context):
        p = self.Params.model_validate(context.params)
        self.kp, self.kd, self.att_kp, self.att_kd = p.kp, p.kd, p.att_kp, p.att_kd
        self.max_tilt = np.deg2rad(p.max_tilt_deg)
        self.n, self.dt, self.hover = context.n_quads, context.attitude_period, context.hover_command
        self.g = context.airframe.gravity  # the position gains act on accelerations: u_p = hover (a + g e3) / g
        self.rotor_range = context.rotor_range
        self.mixer = context.airframe.mixer  # eq. (4) for this airframe's layout ("+" or X)
        observer = DistributedObserver(
            context.adjacency, context.pin_gains, context.observer_gain, context.leader_dynamics, context.offsets
        )
        self.integrator = ObserverIntegrator(observer, self.dt)
        self.reset()

    def reset(self) -> None:
        self.zeta = np.zeros((self.n, 6))  # observer states ς_i = estimate of [p_0 + δ_i; dp_0]
        self.signals: dict[str, np.ndarray] = {}

    def step(self, t: float, meas, leader_state: np.ndarray) -> np.ndarray:
        ref_p, ref_v = self.zeta[:, :3], self.zeta[:, 3:]
        accel = self.kp * (ref_p - meas.p) + self.kd * (ref_v - meas.v)  # desired acceleration [m/s²]
        u_p = self.hover / self.g * (accel + np.array([0.0, 0.0, self.g]))
        u_p, _ = limit_thrust_vector(u_p, self.max_tilt, 0.0, 4.0 * self.rotor_range[1])
        u_z, phi_r, theta_r = exact_attitude_reference(u_p, meas.euler[:, 2])
        euler_ref = np.stack([phi_r, theta_r, np.zeros(self.n)], axis=1)
        u_tau = self.att_kp * (euler_ref - meas.euler) - self.att_kd * meas.euler_rate
        self.signals = {"zeta": self.zeta, "u_p": u_p, "u_tau": u_tau, "euler_ref": euler_ref}
        self.zeta = self.integrator.step(self.zeta, leader_state)  # only pinned quadrotors use it (eq. (9))
        return allocate(u_tau, u_z, self.mixer)
