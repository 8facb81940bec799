"""The hierarchical formation controller of one team (Section 3), vectorised over N.

Per quadrotor, like a flight computer that sees only its measurements, its
neighbours' observer states and (if pinned) the leader:

observer (9) → position policy u*_p → compensation (14)/(15) → attitude references (17)
→ attitude policy u*_τ → compensation (22)/(23) → allocation (4) → rotor commands ω̄².

The position loop runs every ``position_every``-th attitude step.  Gravity (E11): the
position policy outputs the deviation ``v*`` from the hover command; ``u*_p = u_h e3 + v*``.
With ``gravity="feedforward"`` the part of ``u*_p`` at zero state (the hover thrust) is
fed forward and only the rest is compensated; with ``gravity="literal"`` the whole
``u*_p`` goes through (14), as the paper writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from controllers.allocation import allocate
from controllers.attitude_reference import exact_attitude_reference, paper_attitude_reference
from controllers.ftc import Compensator, CompensatorConfig
from controllers.observer import DistributedObserver, ObserverIntegrator
from controllers.policy import PolynomialPolicy
from controllers.tracking import angles_near


@dataclass
class FormationConfig:
    """Everything the controller is built from (no plant model in here).

    Attributes
    ----------
    attitude_period : attitude-loop period [s]
    position_every : attitude steps per position step
    position_policy : v*(X_p), X_p = [p; ṗ; p̂_r; dp̂_r] (12) → (3), deviation from hover
    attitude_policy : u*_τ(X_Θ), X_Θ = [Θ; dΘ; Θ_r; dΘ_r] (12) → (3)
    hover_command : (N,) u_h, the Σω² of hover (measured from data, or from the model)
    r_position, r_attitude : (3,) diagonals of R_p, R_Θ
    position_compensation, attitude_compensation : None for no compensation
    gravity : "feedforward" | "literal"
    attitude_reference : "exact" | "paper"
    yaw_reference : ψ_r [rad]
    observer_initial : (N, 6) ς(0); zeros if None
    reference_override : for learning flights: ``t -> (N, 6)`` replaces the observer
        state ς (the reference is then the learning episode's own, PAPER.md §6)
    position_exploration : for learning flights: ``t -> (N, 3)`` added to ``u_p``
        (the behaviour input of Algorithm 3.2)
    """

    attitude_period: float
    position_every: int
    position_policy: PolynomialPolicy
    attitude_policy: PolynomialPolicy
    hover_command: np.ndarray
    r_position: np.ndarray = field(default_factory=lambda: np.ones(3))
    r_attitude: np.ndarray = field(default_factory=lambda: np.ones(3))
    position_compensation: CompensatorConfig | None = None
    attitude_compensation: CompensatorConfig | None = None
    gravity: str = "feedforward"
    attitude_reference: str = "exact"
    yaw_reference: float = 0.0
    observer_initial: np.ndarray | None = None
    reference_override: Callable[[float], np.ndarray] | None = None
    position_exploration: Callable[[float], np.ndarray] | None = None


class FormationController:
    """``reset()`` then ``step(t, measurement, leader_state) -> rotor commands (N, 4)``.

    ``measurement`` has attributes ``p, v, euler, euler_rate``, each ``(N, 3)``.
    After each step, ``self.signals`` holds the internals a log records.
    """

    def __init__(self, config: FormationConfig, observer: DistributedObserver):
        if config.gravity not in ("feedforward", "literal"):
            raise ValueError(f"gravity must be 'feedforward' or 'literal', got {config.gravity!r}")
        if config.attitude_reference not in ("exact", "paper"):
            raise ValueError(f"attitude_reference must be 'exact' or 'paper', got {config.attitude_reference!r}")
        self.config = config
        self.observer = observer
        self.n = observer.n
        self.position_period = config.attitude_period * config.position_every
        self._integrator = ObserverIntegrator(observer, config.attitude_period)
        self.reset()

    def reset(self, zeta0: np.ndarray | None = None) -> None:
        """Zero the observers (or set ``ζ(0)``), the estimators and the reference memory."""
        c, n = self.config, self.n
        if zeta0 is None:
            zeta0 = c.observer_initial if c.observer_initial is not None else np.zeros((n, 6))
        self.zeta = np.array(zeta0, dtype=float)
        self.k = 0
        self.pos_comp = Compensator(n, c.r_position, c.position_compensation) if c.position_compensation else None
        self.att_comp = Compensator(n, c.r_attitude, c.attitude_compensation) if c.attitude_compensation else None
        self.euler_ref = np.zeros((n, 3))
        self.euler_ref[:, 2] = c.yaw_reference
        self.euler_ref_rate = np.zeros((n, 3))
        self.u_z = np.asarray(c.hover_command, dtype=float).copy()
        self.u_p = np.zeros((n, 3))
        self.u_p[:, 2] = self.u_z
        self._hover_ff = self._gravity_feedforward()
        self.signals: dict[str, np.ndarray] = {}
        self._no_estimate = np.zeros((n, 1))

    def _gravity_feedforward(self) -> np.ndarray:
        ff = self.config.position_policy.at_zero()
        ff[:, 2] += self.config.hover_command
        return ff

    # --- position subsystem ----------------------------------------------------------
    def _position_step(self, t: float, meas) -> None:
        c = self.config
        X_p = np.concatenate([meas.p, meas.v, self.zeta], axis=1)
        u_star = c.position_policy(X_p)
        u_star[:, 2] += c.hover_command
        if self.pos_comp is None:
            u_p = u_star
        elif c.gravity == "feedforward":
            u_p = self._hover_ff + self.pos_comp.step(t, u_star - self._hover_ff, self.position_period)
        else:
            u_p = self.pos_comp.step(t, u_star, self.position_period)
        if c.position_exploration is not None:
            u_p = u_p + c.position_exploration(t)
        if c.attitude_reference == "exact":
            u_z, phi_r, theta_r = exact_attitude_reference(u_p, meas.euler[:, 2])
        else:
            u_z, phi_r, theta_r = paper_attitude_reference(u_p, meas.euler)
        new_ref = np.stack([phi_r, theta_r, np.full(self.n, c.yaw_reference)], axis=1)
        first = self.k == 0
        self.euler_ref_rate = np.zeros_like(new_ref) if first else (new_ref - self.euler_ref) / self.position_period
        self.euler_ref = new_ref
        self.u_p, self.u_z = u_p, u_z

    # --- attitude subsystem ----------------------------------------------------------
    def _attitude_step(self, t: float, meas) -> np.ndarray:
        c = self.config
        euler = angles_near(meas.euler, self.euler_ref)
        X_att = np.concatenate([euler, meas.euler_rate, self.euler_ref, self.euler_ref_rate], axis=1)
        u_star = c.attitude_policy(X_att)
        u_tau = u_star if self.att_comp is None else self.att_comp.step(t, u_star, c.attitude_period)
        self.u_tau = u_tau
        return allocate(u_tau, self.u_z)

    def _per_channel(self, comp: Compensator | None) -> np.ndarray:
        """Estimator state per input channel, (N, 3) — or (N, 1) for the paper's single û,
        which broadcasts to every channel."""
        if comp is None:
            return self._no_estimate
        return comp.applied if comp.applied.ndim == 2 else comp.applied[:, None]

    def step(self, t: float, meas, leader_state: np.ndarray) -> np.ndarray:
        """Rotor commands ``ω̄²`` (N, 4) at time ``t`` from measurements and the leader's state."""
        if self.config.reference_override is not None:
            self.zeta = self.config.reference_override(t)
        if self.k % self.config.position_every == 0:
            self._position_step(t, meas)
        commands = self._attitude_step(t, meas)
        self.signals = {
            "zeta": self.zeta,
            "u_p": self.u_p,
            "u_tau": self.u_tau,
            "euler_ref": self.euler_ref,
            "u_hat_position": self._per_channel(self.pos_comp),
            "u_hat_attitude": self._per_channel(self.att_comp),  # the û each law used at t
        }
        if self.config.reference_override is None:
            self.zeta = self._integrator.step(self.zeta, leader_state)
        self.k += 1
        return commands
