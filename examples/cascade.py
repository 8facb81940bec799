"""A PX4-style cascade controller as a plug-in: the baseline a practitioner would fly (docs/cascade.md).

Per quadrotor, around the reference ``ς_i`` of the distributed observer (9)::

    position P ─► velocity PI (anti-windup) ─► thrust vector, tilt-limited ─► exact attitude reference (E13)
    ─► attitude P on the Euler errors ─► body-rate PID on the gyro ─► mixer from the airframe's allocation

Every gain is in physical units (1/s, 1/s², rad/s), so the loops are the same on any airframe;
the airframe's nominal mass, inertia and allocation matrix (``context.airframe``, a flight
stack's airframe file) turn accelerations into thrust and torques and those into rotor commands.
The mixer inverts ``context.airframe.allocation``, not the paper's G_M, so any four-rotor
layout the airframe describes flies.  It learns nothing and is told nothing of the faults: the
integrators of the velocity and rate loops absorb what a weak rotor takes away.

Fly it with ``controller.name: "examples.cascade:Cascade"``; the defaults are the gains tuned for
each shipped airframe (``profile: auto`` picks them by the airframe's name), and any gain given in
``controller.params`` overrides its profile's value::

    quadsim run realistic_triangle --set controller.name=examples.cascade:Cascade \\
        --set 'controller.params={kp_rate: 14.0}'
"""

from __future__ import annotations

from typing import Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from quadsim.controllers.angles import wrap_angles
from quadsim.controllers.attitude_reference import exact_attitude_reference, limit_thrust_vector
from quadsim.controllers.kinematics import euler_rate_matrix, thrust_axis
from quadsim.controllers.observer import DistributedObserver, ObserverIntegrator

#: The gains of each shipped airframe (the search of docs/cascade.md), by MJCF model name.  ``generic``
#: is for an airframe of your own: the F450's, whose motor lag makes them the cautious set.
PROFILES: dict[str, dict[str, float]] = {
    "f450": dict(
        kp_pos=3.5, kp_vel=7.0, ki_vel=5.0, vel_i_limit=3.0, kp_att=8.0, kp_rate=25.0, ki_rate=12.0, kd_rate=0.0, max_rate=3.5,
    ),
    "paper_quad": dict(
        kp_pos=4.0, kp_vel=8.0, ki_vel=6.0, vel_i_limit=3.0, kp_att=25.0, kp_rate=200.0, ki_rate=2000.0, kd_rate=0.0, max_rate=6.0,
    ),
}  # fmt: skip
PROFILES["generic"] = dict(PROFILES["f450"])

GAINS = tuple(PROFILES["f450"])


def mixer_matrix(allocation: np.ndarray) -> np.ndarray:
    """The mixer: ``allocation⁻¹``, commands = M · ``[τ_x, τ_y, τ_z, T]`` (N m, N → command units).

    ``allocation`` (4, 4) maps the four rotor commands to the body torques and the thrust
    (``AirframeParameters.allocation``; for the shipped "+" layout ``diag(k l, k l, l_τ, k) · G_M``, eq. (4)).

    Raises
    ------
    ValueError
        When the layout cannot make every torque and the thrust (a singular allocation).
    """
    allocation = np.asarray(allocation, dtype=float)
    if allocation.shape != (4, 4) or np.linalg.cond(allocation) > 1e12:
        raise ValueError("the airframe's allocation matrix is not an invertible (4, 4): this mixer needs four rotors")
    return np.linalg.inv(allocation)


def mix(mixer: np.ndarray, torque: np.ndarray, thrust: np.ndarray, low: float, high: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotor commands for body torques (N, 3) [N m] and thrusts (N,) [N], within ``[low, high]``; and where they saturated.

    Yaw goes first when a rotor would leave its range, as in PX4's mixer: the yaw torque is
    scaled down (to none at worst) until roll, pitch and thrust fit, then the commands are clipped.
    """
    base = (torque[:, :2] @ mixer[:, :2].T) + thrust[:, None] * mixer[:, 3]  # (N, 4) roll, pitch and thrust
    yaw = torque[:, 2:3] * mixer[:, 2]  # (N, 4)
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(yaw > 0, (high - base) / yaw, np.where(yaw < 0, (low - base) / yaw, np.inf))
    scale = np.clip(np.min(room, axis=1), 0.0, 1.0)[:, None]
    raw = base + scale * yaw
    commands = np.clip(raw, low, high)
    return commands, (scale[:, 0] < 1.0) | np.any(commands != raw, axis=1)


class Cascade:
    """Position P → velocity PI → tilt-limited thrust vector → attitude P → body-rate PID → airframe mixer, for the team."""

    class Params(BaseModel):
        """``controller.params``, checked when the scenario is loaded; a gain left out is its profile's."""

        model_config = ConfigDict(extra="forbid")
        profile: Literal["auto", "f450", "paper_quad", "generic"] = Field(
            "auto", description="the gain set: auto = by the airframe's model name (generic for another airframe)"
        )
        kp_pos: Optional[float] = Field(None, gt=0, description="position P: velocity per position error [1/s]")
        kp_vel: Optional[float] = Field(None, gt=0, description="velocity P: acceleration per velocity error [1/s]")
        ki_vel: Optional[float] = Field(None, ge=0, description="velocity I [1/s²]")
        vel_i_limit: Optional[float] = Field(
            None, ge=0, description="velocity integrator's horizontal bound [m/s²] (vertical: the thrust range)"
        )
        kp_att: Optional[float] = Field(None, gt=0, description="attitude P: Euler rate per angle error [1/s]")
        kp_rate: Optional[float] = Field(None, gt=0, description="rate P: angular acceleration per rate error [1/s]")
        ki_rate: Optional[float] = Field(None, ge=0, description="rate I [1/s²]")
        kd_rate: Optional[float] = Field(None, ge=0, description="rate D on the measured rate (filtered) [—]")
        max_rate: Optional[float] = Field(None, gt=0, description="body-rate setpoint bound [rad/s]")
        max_speed: float = Field(5.0, gt=0, description="velocity setpoint bound, about the reference's [m/s]")
        max_tilt_deg: float = Field(35.0, gt=0, lt=90, description="tilt limit of the thrust vector [deg]")
        d_cutoff_hz: float = Field(30.0, gt=0, description="low-pass of the rate derivative [Hz]")
        yaw_reference: float = Field(0.0, description="ψ_r [rad]")

    def __init__(self, context):
        p = self.Params.model_validate(context.params)
        air = context.airframe
        if air is None:
            raise ValueError("examples.cascade needs context.airframe (mass, inertia, allocation)")
        gains = dict(PROFILES[air.name if air.name in PROFILES else "generic"] if p.profile == "auto" else PROFILES[p.profile])
        gains.update({k: getattr(p, k) for k in GAINS if getattr(p, k) is not None})
        self.gains, self.params = gains, p
        self.n, self.dt, self.every = context.n_quads, context.attitude_period, max(int(context.position_every), 1)
        self.mass, self.g, self.k = air.mass, air.gravity, air.thrust_coeff
        self.inertia = np.asarray(air.inertia, dtype=float)
        self.mixer = mixer_matrix(air.allocation)
        self.low, self.high = (float(x) for x in air.rotor_range)
        self.max_tilt = np.deg2rad(p.max_tilt_deg)
        self.d_alpha = 1.0 - np.exp(-2.0 * np.pi * p.d_cutoff_hz * self.dt)  # first-order low-pass of the derivative
        # the velocity integrator's bounds [m/s²]: ±vel_i_limit horizontally; vertically the thrust range, so that it
        # can take over what a weak rotor no longer gives (from no thrust, −g, to the full range)
        z_high = 4.0 * self.high * self.k / self.mass - self.g
        self.vel_i_low = np.array([-gains["vel_i_limit"], -gains["vel_i_limit"], -self.g])
        self.vel_i_high = np.array([gains["vel_i_limit"], gains["vel_i_limit"], z_high])
        # the rate integrator's bound [rad/s²]: per axis, the largest torque the rotors' range can make, over J
        alloc = np.asarray(air.allocation, dtype=float)[:3]
        self.rate_i_limit = np.maximum(alloc * self.high, alloc * self.low).sum(axis=1) / self.inertia
        self.leader_dynamics = np.asarray(context.leader_dynamics, dtype=float)
        observer = DistributedObserver(
            context.adjacency, context.pin_gains, context.observer_gain, context.leader_dynamics, context.offsets
        )
        self.integrator = ObserverIntegrator(observer, self.dt)
        self.zeta0 = np.zeros((self.n, 6))
        if context.observer_initial_state == "own_offset":
            self.zeta0[:, :3] = context.offsets
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.zeta = self.zeta0.copy()  # observer states ς_i = estimate of [p_0 + δ_i; dp_0]
        self.vel_int = np.zeros((n, 3))  # velocity integrator [m/s²]
        self.rate_int = np.zeros((n, 3))  # rate integrator [rad/s²]
        self.rate_prev = None
        self.rate_d = np.zeros((n, 3))  # filtered derivative of the measured rate [rad/s²]
        self.u_p = np.tile([0.0, 0.0, self.mass * self.g / self.k], (n, 1))
        self.euler_ref = np.zeros((n, 3))
        self.tilt_limited = np.zeros(n, dtype=bool)
        self.saturated = np.zeros(n, dtype=bool)
        self.count = 0
        self.signals: dict[str, np.ndarray] = {}

    def _outer(self, meas) -> None:
        """Position P and velocity PI → the tilt-limited thrust vector and the attitude reference, at the position rate.

        Roll and pitch references tilt the thrust axis onto the thrust vector at the measured
        heading (E13), so a yaw error never tilts the thrust the wrong way (tilt before heading).
        """
        g, dt = self.gains, self.dt * self.every
        ref_p, ref_v = self.zeta[:, :3], self.zeta[:, 3:]
        ref_a = (self.zeta @ self.leader_dynamics.T)[:, 3:]  # the observer's reference acceleration A_p0 ς
        v_sp = ref_v + np.clip(g["kp_pos"] * (ref_p - meas.p), -self.params.max_speed, self.params.max_speed)
        v_err = v_sp - meas.v
        accel = ref_a + g["kp_vel"] * v_err + self.vel_int + np.array([0.0, 0.0, self.g])
        u_p = self.mass * accel / self.k  # the thrust vector R e3 T in command units (T = k Σ commands)
        u_p, limited = limit_thrust_vector(u_p, self.max_tilt, 4.0 * self.low, 4.0 * self.high)
        # anti-windup: integrate only where neither the thrust vector nor the mixer is limited, within the bound
        hold = (limited | self.saturated)[:, None]
        grown = np.clip(self.vel_int + g["ki_vel"] * v_err * dt, self.vel_i_low, self.vel_i_high)
        self.vel_int = np.where(hold, self.vel_int, grown)
        _, phi_r, theta_r = exact_attitude_reference(u_p, meas.euler[:, 2])  # the tilt at the measured heading
        self.u_p, self.tilt_limited = u_p, limited
        self.euler_ref = np.stack([phi_r, theta_r, np.full(self.n, self.params.yaw_reference)], axis=1)

    def step(self, t: float, meas, leader_state: np.ndarray) -> np.ndarray:
        g = self.gains
        if self.count % self.every == 0:
            self._outer(meas)
        self.count += 1
        # attitude P on the Euler errors → Euler-rate setpoint → body rates ω = W(Θ) dΘ
        err = self.euler_ref - meas.euler
        err[:, 2] = wrap_angles(err[:, 2])
        rate_sp = np.einsum("nij,nj->ni", euler_rate_matrix(meas.euler), g["kp_att"] * err)
        rate_sp = np.clip(rate_sp, -g["max_rate"], g["max_rate"])
        # body-rate PID on the gyro, derivative on the measurement, then torques J α + ω × J ω
        rate = np.asarray(meas.body_rate, dtype=float)
        if self.rate_prev is not None:
            self.rate_d += self.d_alpha * ((rate - self.rate_prev) / self.dt - self.rate_d)
        self.rate_prev = rate.copy()
        rate_err = rate_sp - rate
        alpha = g["kp_rate"] * rate_err + self.rate_int - g["kd_rate"] * self.rate_d
        torque = self.inertia * alpha + np.cross(rate, self.inertia * rate)
        # thrust: the thrust vector along the body z axis, R e3 · u_p (less of it while the attitude still lags)
        axis = thrust_axis(meas.euler)
        thrust = self.k * np.maximum(np.einsum("ni,ni->n", self.u_p, axis), 0.0)
        commands, self.saturated = mix(self.mixer, torque, thrust, self.low, self.high)
        self.rate_int = np.clip(self.rate_int + g["ki_rate"] * rate_err * self.dt, -self.rate_i_limit, self.rate_i_limit)
        self.signals = {
            "zeta": self.zeta, "u_p": self.u_p, "u_tau": torque, "euler_ref": self.euler_ref,  # u_tau: body torques [N m]
            "rate_sp": rate_sp, "rate_int": self.rate_int, "vel_int": self.vel_int,
        }  # fmt: skip
        self.zeta = self.integrator.step(self.zeta, leader_state)  # only pinned quadrotors use it (eq. (9))
        return commands
