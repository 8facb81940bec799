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

from .allocation import G_M_INV, allocate
from .attitude_reference import exact_attitude_reference, limit_thrust_vector, paper_attitude_reference
from .effectiveness import EffectivenessEstimator, FaultDetector
from .fault_allocation import allocate_with_effectiveness
from .formation_kernels import BOUND, NO_COMPENSATION, SIGNED, attitude_chain, effectiveness_chain, position_chain
from .ftc import Compensator, CompensatorConfig
from .kernels import measured_outputs_into
from .observer import DistributedObserver, ObserverIntegrator
from .policy import PolynomialPolicy
from .tracking import angles_near


@dataclass
class EffectivenessConfig:
    """Rotor effectiveness from flight data and the allocation that uses it (controllers ``realloc``).

    Attributes
    ----------
    B : (N, 4, 4) healthy input map ``y = B ω² + offset``, ``y = [f, ω̇_x, ω̇_y, ω̇_z]`` (from data)
    offset : (N, 4)
    residual_std : (N, 4) output noise the estimator weighs the outputs by
    rotor_range : (low, high) the actuators' command range (ω²), the flight computer's own limits
    forgetting_time : memory of the recursive least squares [s]
    gravity : g [m/s²] of the accelerometer reference
    threshold, dwell, release_ratio : the fault detector's (:class:`~.effectiveness.FaultDetector`)
    reallocate : invert the estimated map (True) or only estimate and detect (False, allocation (4))
    confidence_sigmas : the detector sees ``ρ̂ + this · standard error``, an upper confidence bound
    rate_scale : body rate [rad/s] at which a sample's weight halves: the map ``B`` leaves out the
        gyroscopic term ``ω × I ω``, which grows as ``|ω|²`` (weight ``1 / (1 + |ω|²/rate_scale²)``)
    """

    B: np.ndarray
    offset: np.ndarray
    residual_std: np.ndarray
    rotor_range: tuple[float, float]
    forgetting_time: float = 0.1
    gravity: float = 9.81
    threshold: float = 0.15
    dwell: float = 0.05
    release_ratio: float = 0.5
    reallocate: bool = True
    rate_scale: float = 10.0
    confidence_sigmas: float = 2.0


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
        state ς (the reference is then the learning episode's own, docs/paper-notes.md §6)
    position_exploration : for learning flights: ``t -> (N, 3)`` added to ``u_p``
        (the behaviour input of Algorithm 3.2)
    effectiveness : rotor effectiveness estimation, fault detection and fault-aware allocation
        (None: allocation (4) with ``G_m``)
    max_tilt : largest tilt of the thrust axis the position loop may ask for [rad] (None: no limit)
    max_tilt_rate : largest rate of change of the roll and pitch references [rad/s] (None: no limit)
    thrust_range : ``(low, high)`` collective the position loop may ask for (None: no limit)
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
    effectiveness: EffectivenessConfig | None = None
    max_tilt: float | None = None
    max_tilt_rate: float | None = None
    thrust_range: tuple[float, float] | None = None


class FormationController:
    """``reset()`` then ``step(t, measurement, leader_state) -> rotor commands (N, 4)``.

    ``measurement`` has attributes ``p, v, euler, euler_rate``, each ``(N, 3)``.
    After each step, ``self.signals`` holds the internals a log records.

    ``fused``: run each loop as one compiled chain (:mod:`.formation_kernels`) where the
    configuration allows it — affine policies, no exploration input, no reference override —
    and the numpy reference path otherwise (``fused=False``: always the reference path).
    Both give the same commands to round-off (``tests/test_formation_kernels.py``).
    """

    def __init__(self, config: FormationConfig, observer: DistributedObserver, fused: bool = True):
        if config.gravity not in ("feedforward", "literal"):
            raise ValueError(f"gravity must be 'feedforward' or 'literal', got {config.gravity!r}")
        if config.attitude_reference not in ("exact", "paper"):
            raise ValueError(f"attitude_reference must be 'exact' or 'paper', got {config.attitude_reference!r}")
        self.config = config
        self.observer = observer
        self.n = observer.n
        self.position_period = config.attitude_period * config.position_every
        self._integrator = ObserverIntegrator(observer, config.attitude_period)
        self.fused = bool(
            fused
            and getattr(config.position_policy, "_affine", False)
            and getattr(config.attitude_policy, "_affine", False)
            and config.position_exploration is None
            and config.reference_override is None
        )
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
        self.limited = np.zeros(n, dtype=bool)
        self._reset_effectiveness()
        if self.fused:
            self._prepare_fused()

    def _reset_effectiveness(self) -> None:
        e = self.config.effectiveness
        self.estimator = self.detector = None
        self._previous = None  # (v, Θ, dΘ) of the last attitude step
        self._applied = None  # the commands the rotors received since then (clipped to their range)
        self.allocation_level = np.zeros(self.n)
        if e is None:
            return
        # the map was fitted at a noise level; a floor of 1 % of each output's hover scale keeps
        # a near-perfect fit (noiseless simulation) from being trusted beyond the model's fidelity
        hover_scale = np.abs(e.B).sum(axis=2) * np.mean(self.config.hover_command) / 4.0
        sigma = np.maximum(np.asarray(e.residual_std, dtype=float), 0.01 * hover_scale)
        self.estimator = EffectivenessEstimator(
            e.B, e.offset, e.forgetting_time, self.config.attitude_period, residual_std=sigma
        )
        self.detector = FaultDetector(self.n, e.threshold, e.dwell, e.release_ratio)
        self._outputs, self._weight = np.empty((self.n, 4)), np.empty(self.n)

    def _gravity_feedforward(self) -> np.ndarray:
        ff = self.config.position_policy.at_zero()
        ff[:, 2] += self.config.hover_command
        return ff

    # --- position subsystem ----------------------------------------------------------
    def _position_step(self, t: float, meas) -> None:
        if self.fused:
            return self._position_step_fused(t, meas)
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
        if c.max_tilt is not None or c.thrust_range is not None:
            low, high = c.thrust_range if c.thrust_range is not None else (0.0, np.inf)
            u_p, self.limited = limit_thrust_vector(u_p, np.pi / 2 - 1e-9 if c.max_tilt is None else c.max_tilt, low, high)
            if self.pos_comp is not None:
                self.pos_comp.hold(self.limited)
        if c.attitude_reference == "exact":
            u_z, phi_r, theta_r = exact_attitude_reference(u_p, meas.euler[:, 2])
        else:
            u_z, phi_r, theta_r = paper_attitude_reference(u_p, meas.euler)
        new_ref = np.stack([phi_r, theta_r, np.full(self.n, c.yaw_reference)], axis=1)
        if c.max_tilt_rate is not None:  # a flight stack slews its attitude reference, it does not jump it
            # along the straight line in (φ_r, θ_r): the set of tilts within a limit is convex there
            # (log cos φ + log cos θ is concave), so a slewed reference never leaves it
            d = new_ref[:, :2] - self.euler_ref[:, :2]
            length = np.sqrt(np.einsum("ni,ni->n", d, d))
            step = c.max_tilt_rate * self.position_period
            new_ref[:, :2] = self.euler_ref[:, :2] + d * np.minimum(1.0, step / np.maximum(length, 1e-300))[:, None]
        first = self.k == 0
        self.euler_ref_rate = np.zeros_like(new_ref) if first else (new_ref - self.euler_ref) / self.position_period
        self.euler_ref = new_ref
        self.u_p, self.u_z = u_p, u_z

    # --- attitude subsystem ----------------------------------------------------------
    def _attitude_step(self, t: float, meas) -> np.ndarray:
        if self.fused:
            return self._attitude_step_fused(t, meas)
        c = self.config
        euler = angles_near(meas.euler, self.euler_ref)
        X_att = np.concatenate([euler, meas.euler_rate, self.euler_ref, self.euler_ref_rate], axis=1)
        u_star = c.attitude_policy(X_att)
        u_tau = u_star if self.att_comp is None else self.att_comp.step(t, u_star, c.attitude_period)
        self.u_tau = u_tau
        if c.effectiveness is None:
            return allocate(u_tau, self.u_z)
        return self._allocate_with_estimate(t, meas, u_tau)

    def _allocate_with_estimate(self, t: float, meas, u_tau: np.ndarray) -> np.ndarray:
        """Update ρ̂ from the last interval, detect, and invert ``G_m diag(ρ̂)`` within the rotor range."""
        e = self.config.effectiveness
        if self._previous is not None:
            v0, euler0, rate0 = self._previous
            # y of eq. (y = B diag(ρ) ω² + c) and the weight 1/(1 + |ω|²/rate_scale²), one compiled call
            y, weight = self._outputs, self._weight
            measured_outputs_into(
                y, weight, v0, _f(meas.v), euler0, _f(meas.euler), rate0, _f(meas.euler_rate),
                self.config.attitude_period, e.gravity, e.rate_scale,
            )  # fmt: skip
            rho = self.estimator.update(y, self._applied, weight)
            # flag on an upper confidence bound: a dip the data do not yet support raises nothing
            self.detector.update(t, rho + e.confidence_sigmas * self.estimator.confidence)
        self._previous = (np.array(meas.v, dtype=float), np.array(meas.euler, dtype=float), np.array(meas.euler_rate, dtype=float))
        lo, hi = e.rotor_range
        if e.reallocate:
            v = np.concatenate([u_tau, self.u_z[:, None]], axis=1)
            commands, self.allocation_level, _ = allocate_with_effectiveness(v, self.estimator.rho, lo, hi)
        else:
            commands = allocate(u_tau, self.u_z)
        self._applied = np.clip(commands, lo, hi)
        return commands

    # --- the same two loops as compiled chains (.formation_kernels) ----------------------
    def _prepare_fused(self) -> None:
        """Constant arguments of the compiled chains and the buffers they keep state in."""
        c, n = self.config, self.n
        low, high = c.thrust_range if c.thrust_range is not None else (0.0, np.inf)
        max_tilt = np.pi / 2 - 1e-9 if c.max_tilt is None else c.max_tilt
        # the limit's constants exactly as limit_thrust_vector computes them
        self._limit_args = (
            c.max_tilt is not None or c.thrust_range is not None,
            float(low * np.cos(max_tilt)), float(high), float(np.tan(max_tilt)), float(high),
        )  # fmt: skip
        slew = c.max_tilt_rate is not None
        self._ref_args = (
            c.attitude_reference == "exact", float(c.yaw_reference), slew,
            float(c.max_tilt_rate * self.position_period) if slew else 0.0,
        )  # fmt: skip
        self._hover = np.ascontiguousarray(c.hover_command, dtype=float)
        self._hover_ff_c = np.ascontiguousarray(self._hover_ff, dtype=float)
        self._none_hat, self._none_r = np.zeros((n, 1)), np.ones(3)
        self.euler_ref = np.ascontiguousarray(self.euler_ref)
        e = c.effectiveness
        if e is not None:
            self._prev_v, self._prev_euler, self._prev_rate = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
            self._applied_buf = np.empty((n, 4))
            self._exact_level = np.zeros(n, dtype=int)
            est, det = self.estimator, self.detector
            self._est_args = (est.lam, est.rho_min, est.rho_max, est.p_min, est.p_max)
            self._det_args = (det.raise_level, det.clear_level, det.dwell)

    def _compensation_args(self, comp: Compensator | None, t: float, dt: float):
        """``(kind, r_diag, û (N, k), û_next (N, k), σ(t), k_σ, leak, dt, per_channel, clip_max, û_max)`` and ``û_next``.

        ``comp`` takes the step as :meth:`.Compensator.step` would: ``applied`` is the estimate now used,
        ``u_hat`` the (new) array the chain writes the next estimate into.
        """
        if comp is None:
            return (NO_COMPENSATION, self._none_r, self._none_hat, self._none_hat, 1.0, 0.0, 0.0, dt, False, -1.0, 0.0)
        k = comp.config
        u_hat = comp.u_hat
        nxt = np.empty_like(u_hat)
        comp.applied, comp.u_hat = u_hat, nxt
        cols, cols_next = (u_hat, nxt) if u_hat.ndim == 2 else (u_hat[:, None], nxt[:, None])
        if k.signed:
            return (SIGNED, comp.r_diag, cols, cols_next, 1.0, float(k.k_sigma), float(k.leak), dt, True, -1.0, float(k.u_hat_max))
        clip_max = float(k.u_hat_max) if k.mode == "practical" else -1.0
        return (BOUND, comp.r_diag, cols, cols_next, comp.sigma(t), float(k.k_sigma), 0.0, dt, bool(k.per_channel), clip_max, 0.0)

    def _position_step_fused(self, t: float, meas) -> None:
        """:meth:`_position_step` as one compiled call (:func:`.formation_kernels.position_chain`)."""
        c, n = self.config, self.n
        kind, r_diag, u_hat, u_hat_next, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max = self._compensation_args(
            self.pos_comp, t, self.position_period
        )
        u_p, u_z, rate, limited = np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n, dtype=bool)
        euler_ref = self.euler_ref.copy()  # the last step's Θ_r in, the new one out
        position_chain(
            u_p, u_z, euler_ref, rate, u_hat_next, limited,
            _f(meas.p), _f(meas.v), _f(self.zeta), _f(meas.euler),
            c.position_policy._lin, c.position_policy._const, self._hover, self._hover_ff_c, c.gravity == "feedforward",
            kind, r_diag, u_hat, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max,
            *self._limit_args, *self._ref_args, self.k == 0, self.position_period,
        )  # fmt: skip
        if self._limit_args[0]:
            self.limited = limited
        self.euler_ref, self.euler_ref_rate, self.u_p, self.u_z = euler_ref, rate, u_p, u_z

    def _attitude_step_fused(self, t: float, meas) -> np.ndarray:
        """:meth:`_attitude_step` (and :meth:`_allocate_with_estimate`) as one or two compiled calls."""
        c, n = self.config, self.n
        kind, r_diag, u_hat, u_hat_next, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max = self._compensation_args(
            self.att_comp, t, c.attitude_period
        )
        u_tau, commands = np.empty((n, 3)), np.empty((n, 4))
        euler, rate = _f(meas.euler), _f(meas.euler_rate)
        e = c.effectiveness
        attitude_chain(
            u_tau, commands, euler, rate, self.euler_ref, self.euler_ref_rate,
            c.attitude_policy._lin, c.attitude_policy._const,
            kind, r_diag, u_hat, u_hat_next, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max,
            e is None, self.u_z, G_M_INV,
        )  # fmt: skip
        self.u_tau = u_tau
        if e is None:
            return commands
        est, det = self.estimator, self.detector
        have_previous = self._previous is not None
        if have_previous:
            est.samples += 1
        lo, hi = float(e.rotor_range[0]), float(e.rotor_range[1])
        attained = effectiveness_chain(
            commands, self._applied_buf, self._outputs, self._weight, self._prev_v, self._prev_euler, self._prev_rate,
            have_previous, _f(meas.v), euler, rate, c.attitude_period, float(e.gravity), float(e.rate_scale),
            est.rho, est.P, est.resid_var, est._Bw, est._cw, est.sigma, est.samples, *self._est_args,
            float(e.confidence_sigmas), det._flags, det._below_since, det._first, float(t), *self._det_args,
            bool(e.reallocate), u_tau, self.u_z, G_M_INV, lo, hi,
        )  # fmt: skip
        self._previous = (self._prev_v, self._prev_euler, self._prev_rate)
        self._applied = self._applied_buf
        if attained:
            self.allocation_level = self._exact_level
            return commands
        v = np.concatenate([u_tau, self.u_z[:, None]], axis=1)
        commands, self.allocation_level, _ = allocate_with_effectiveness(v, est.rho, lo, hi)
        self._applied[:] = np.clip(commands, lo, hi)
        return commands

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
        if self.estimator is not None:
            self.signals["effectiveness_estimate"] = self.estimator.rho
            self.signals["fault_detected"] = self.detector.flags
            self.signals["allocation_level"] = self.allocation_level
        if self.config.reference_override is None:
            self.zeta = self._integrator.step(self.zeta, leader_state)
        self.k += 1
        return commands


def _f(a) -> np.ndarray:
    """``a`` as a float64 array for the compiled chains (any strides: they index, they do not copy)."""
    return a if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, dtype=float)
