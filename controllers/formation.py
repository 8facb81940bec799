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
from .kernels import as_float64, measured_outputs_into
from .observer import DistributedObserver, FactoredTransition, ObserverIntegrator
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
        self.estimator = EffectivenessEstimator(e.B, e.offset, e.forgetting_time, self.config.attitude_period, residual_std=sigma)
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
                y, weight, v0, as_float64(meas.v), euler0, as_float64(meas.euler), rate0, as_float64(meas.euler_rate),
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
    # Each chain's argument list is built once (constants, and the state buffers the chains update
    # in place); a step sets only the entries that change: numba's per-argument cost is then all
    # that remains of the call's overhead.
    def _prepare_fused(self) -> None:
        """The argument lists of the compiled chains, and the buffers they keep state in."""
        c, n = self.config, self.n
        low, high = c.thrust_range if c.thrust_range is not None else (0.0, np.inf)
        max_tilt = np.pi / 2 - 1e-9 if c.max_tilt is None else c.max_tilt
        # the limit's constants exactly as limit_thrust_vector computes them
        limit_args = (
            c.max_tilt is not None or c.thrust_range is not None,
            float(low * np.cos(max_tilt)), float(high), float(np.tan(max_tilt)), float(high),
        )  # fmt: skip
        self._limits = limit_args[0]
        slew = c.max_tilt_rate is not None
        ref_args = (
            c.attitude_reference == "exact", float(c.yaw_reference), slew,
            float(c.max_tilt_rate * self.position_period) if slew else 0.0,
        )  # fmt: skip
        self.euler_ref = np.ascontiguousarray(self.euler_ref)
        e = c.effectiveness
        position_comp = self._compensation_constants(self.pos_comp, self.position_period)  # its û_next goes first
        # position_chain: outputs 0–5, measurements 6, 7, 9, ς 8, û 17, σ 18, first step 34 (set per step)
        self._pos_args = [
            None, None, None, None, None, None, None, None, None, None,
            c.position_policy._lin, c.position_policy._const, np.ascontiguousarray(c.hover_command, dtype=float),
            np.ascontiguousarray(self._hover_ff, dtype=float), c.gravity == "feedforward",
            *position_comp[:3], *position_comp[4:], *limit_args, *ref_args, True, self.position_period,
        ]  # fmt: skip
        # attitude_chain: outputs 0, 1, measurements 2, 3, Θ_r 4, dΘ_r 5, û 10, 11, σ 12, u_z 20 (set per step)
        self._att_args = [
            None, None, None, None, None, None, c.attitude_policy._lin, c.attitude_policy._const,
            *self._compensation_constants(self.att_comp, c.attitude_period), e is None, None, G_M_INV,
        ]  # fmt: skip
        self._eff_args = None
        if e is None:
            return
        self._prev_v, self._prev_euler, self._prev_rate = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        self._applied_buf = np.empty((n, 4))
        self._exact_level = np.zeros(n, dtype=int)
        est, det = self.estimator, self.detector
        # effectiveness_chain: commands 0, have_previous 7, measurements 8–10, samples 20, t 30, u_τ 35, u_z 36 (per step)
        self._eff_args = [
            None, self._applied_buf, self._outputs, self._weight, self._prev_v, self._prev_euler, self._prev_rate,
            False, None, None, None, c.attitude_period, float(e.gravity), float(e.rate_scale),
            est.rho, est.P, est.resid_var, est._Bw, est._cw, est.sigma, 0,
            est.lam, est.rho_min, est.rho_max, est.p_min, est.p_max, float(e.confidence_sigmas),
            det._flags, det._below_since, det._first, 0.0, det.raise_level, det.clear_level, det.dwell,
            bool(e.reallocate), None, None, G_M_INV, float(e.rotor_range[0]), float(e.rotor_range[1]),
        ]  # fmt: skip

    def _compensation_constants(self, comp: Compensator | None, dt: float) -> tuple:
        """``(kind, r_diag, û, û_next, σ, k_σ, leak, dt, per_channel, clip_max, û_max)`` of a chain;
        ``û``, ``û_next`` and ``σ`` are placeholders that :meth:`_estimate_step` gives each step."""
        if comp is None:
            none_hat = np.zeros((self.n, 1))
            return (NO_COMPENSATION, np.ones(3), none_hat, none_hat, 1.0, 0.0, 0.0, dt, False, -1.0, 0.0)
        k = comp.config
        if k.signed:
            return (SIGNED, comp.r_diag, None, None, 1.0, float(k.k_sigma), float(k.leak), dt, True, -1.0, float(k.u_hat_max))
        clip_max = float(k.u_hat_max) if k.mode == "practical" else -1.0
        return (BOUND, comp.r_diag, None, None, 1.0, float(k.k_sigma), 0.0, dt, bool(k.per_channel), clip_max, 0.0)

    @staticmethod
    def _estimate_step(comp: Compensator, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        """``(û (N, k), û_next (N, k), σ(t))`` for a chain, taking the step as :meth:`.Compensator.step` would:
        ``applied`` becomes the estimate now used, ``u_hat`` the (new) array the chain writes the next one into."""
        u_hat = comp.u_hat
        nxt = np.empty_like(u_hat)
        comp.applied, comp.u_hat = u_hat, nxt
        sigma = 1.0 if comp.config.signed else comp.sigma(t)
        return (u_hat, nxt, sigma) if u_hat.ndim == 2 else (u_hat[:, None], nxt[:, None], sigma)

    def _position_step_fused(self, t: float, meas) -> None:
        """:meth:`_position_step` as one compiled call (:func:`.formation_kernels.position_chain`)."""
        n, a = self.n, self._pos_args
        u_p, u_z, rate, limited = np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n, dtype=bool)
        euler_ref = self.euler_ref.copy()  # the last step's Θ_r in, the new one out
        a[0], a[1], a[2], a[3], a[5] = u_p, u_z, euler_ref, rate, limited
        a[6], a[7], a[8], a[9] = as_float64(meas.p), as_float64(meas.v), as_float64(self.zeta), as_float64(meas.euler)
        if self.pos_comp is None:
            a[4] = a[17]  # nothing is written into it
        else:
            a[17], a[4], a[18] = self._estimate_step(self.pos_comp, t)
        a[34] = self.k == 0
        position_chain(*a)
        if self._limits:
            self.limited = limited
        self.euler_ref, self.euler_ref_rate, self.u_p, self.u_z = euler_ref, rate, u_p, u_z

    def _attitude_step_fused(self, t: float, meas) -> np.ndarray:
        """:meth:`_attitude_step` (and :meth:`_allocate_with_estimate`) as one or two compiled calls."""
        n, a = self.n, self._att_args
        u_tau, commands = np.empty((n, 3)), np.empty((n, 4))
        euler, rate = as_float64(meas.euler), as_float64(meas.euler_rate)
        a[0], a[1], a[2], a[3], a[4], a[5], a[20] = u_tau, commands, euler, rate, self.euler_ref, self.euler_ref_rate, self.u_z
        if self.att_comp is not None:
            a[10], a[11], a[12] = self._estimate_step(self.att_comp, t)
        attitude_chain(*a)
        self.u_tau = u_tau
        b = self._eff_args
        if b is None:
            return commands
        est = self.estimator
        have_previous = self._previous is not None
        if have_previous:
            est.samples += 1
        b[0], b[7], b[8], b[9], b[10], b[20], b[30], b[35], b[36] = (
            commands, have_previous, as_float64(meas.v), euler, rate, est.samples, float(t), u_tau, self.u_z,
        )  # fmt: skip
        attained = effectiveness_chain(*b)
        self._previous = (self._prev_v, self._prev_euler, self._prev_rate)
        self._applied = self._applied_buf
        if attained:
            self.allocation_level = self._exact_level
            return commands
        lo, hi = b[38], b[39]
        v = np.concatenate([u_tau, self.u_z[:, None]], axis=1)
        commands, self.allocation_level, _ = allocate_with_effectiveness(v, est.rho, lo, hi)
        self._applied[:] = np.clip(commands, lo, hi)
        return commands

    # --- the whole step for a compiled loop (quadsim.sim.compiled_loop) ----------------------
    def compiled_plan(self, p: np.ndarray, v: np.ndarray, euler: np.ndarray, euler_rate: np.ndarray, times) -> CompiledPlan | None:
        """The chains' argument tuples for :func:`.formation_kernels.formation_step`, or None where it cannot fly this controller.

        Call right after :meth:`reset`.  ``p, v, euler, euler_rate`` (N, 3) are the buffers a
        compiled loop measures into; ``times`` the times of all the steps it will take (σ(t) of
        the compensators is taken for every step from them, by :meth:`.Compensator.sigmas`, σ(t) of each).
        None for a configuration the chains do not cover (not :attr:`fused`: a policy that is
        not affine, an exploration input, a reference override; or an RK4 observer).
        """
        T = self._integrator._transition
        if not self.fused or self.k != 0 or T is None:
            return None
        c, n = self.config, self.n
        bufs = dict(
            zeta=np.array(self.zeta, dtype=float), u_p=self.u_p.copy(), u_z=self.u_z.copy(), u_tau=np.zeros((n, 3)),
            euler_ref=self.euler_ref.copy(), euler_ref_rate=self.euler_ref_rate.copy(), commands=np.zeros((n, 4)),
            limited=np.zeros(n, dtype=bool),
        )  # fmt: skip
        pos_hat, pos_applied = self._compiled_estimates(self.pos_comp, self._pos_args[17])
        att_hat, att_applied = self._compiled_estimates(self.att_comp, self._att_args[10])
        pos = list(self._pos_args)
        pos[0], pos[1], pos[2], pos[3], pos[4], pos[5] = (
            bufs["u_p"], bufs["u_z"], bufs["euler_ref"], bufs["euler_ref_rate"], pos_hat, bufs["limited"],
        )  # fmt: skip
        pos[6], pos[7], pos[8], pos[9], pos[17], pos[18], pos[34] = p, v, bufs["zeta"], euler, pos_applied, 1.0, False
        att = list(self._att_args)
        att[0], att[1], att[2], att[3], att[4], att[5] = (
            bufs["u_tau"], bufs["commands"], euler, euler_rate, bufs["euler_ref"], bufs["euler_ref_rate"],
        )  # fmt: skip
        att[10], att[11], att[12], att[20] = att_applied, att_hat, 1.0, bufs["u_z"]
        # the log's realloc signals: NaN where the controller has none, as for an absent signal
        level, estimate, detected = np.full(n, np.nan), np.full((n, 4), np.nan), np.full((n, 4), np.nan)
        if self._eff_args is not None:
            eff = list(self._eff_args)
            estimate = self.estimator.rho
        else:  # arguments of the same types, never read (has_eff False): one compiled loop for every controller
            none, empty = np.zeros((0, 3)), np.zeros((0, 4))
            eff = [empty, empty, empty, np.zeros(0), none, none, none, False, None, None, None, 0.0, 0.0, 0.0,
                   empty, np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 4, 4)), empty, empty, 0, 0.0, 0.0, 0.0,
                   0.0, 0.0, 0.0, np.zeros((0, 4), dtype=bool), empty, empty, 0.0, 0.0, 0.0, 0.0, False, None, None,
                   G_M_INV, 0.0, 0.0]  # fmt: skip
        eff[0], eff[7], eff[8], eff[9], eff[10] = bufs["commands"], False, v, euler, euler_rate
        eff[20], eff[30], eff[35], eff[36] = 0, 0.0, bufs["u_tau"], bufs["u_z"]
        dense = factored = None
        dense = factored = None
        # both, the one not used empty: the same argument types for either
        dense, factored = (np.zeros((0, 0)), np.zeros(0)), (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0),
                                                            np.zeros((0, 0)), np.zeros((0, 0)))  # fmt: skip
        if isinstance(T, FactoredTransition):
            factored = (*T.rows, T.leader, T.constant)
        else:
            dense = (T, self._integrator._stacked)
        sigma = [
            np.ones(len(times)) if comp is None or comp.config.signed else comp.sigmas(times)
            for comp in (self.pos_comp, self.att_comp)
        ]  # fmt: skip
        has_eff = self._eff_args is not None
        pos, att, eff = (tuple(_writeable(x) for x in args) for args in (pos, att, eff))
        return CompiledPlan(
            self, pos, att, eff, has_eff, sigma[0], sigma[1], int(c.position_every),
            int(self.estimator.samples if has_eff else 0), isinstance(T, FactoredTransition), dense, factored,
            pos_applied, att_applied, level, estimate, detected, **bufs,
        )  # fmt: skip

    @staticmethod
    def _compiled_estimates(comp: Compensator | None, none_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(û_next, û)`` buffers (N, k) of a compensator for :func:`.formation_kernels.formation_step`."""
        if comp is None:
            return none_hat, none_hat  # nothing is written into it
        columns = comp.u_hat if comp.u_hat.ndim == 2 else comp.u_hat[:, None]
        return np.array(columns, dtype=float), np.array(columns, dtype=float)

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


def _writeable(x):
    """A read-only array (a broadcast view) as a writeable copy (numba types the two apart), anything else as it is."""
    return np.array(x) if isinstance(x, np.ndarray) and not x.flags.writeable else x


@dataclass
class CompiledPlan:
    """A :class:`FormationController` laid out for :func:`.formation_kernels.formation_step`: the chains'
    argument tuples and the buffers they share, which hold the controller's state while a compiled
    loop flies it (:meth:`FormationController.compiled_plan`); :meth:`finish` hands it back.

    The buffers are also what the loop logs per step: ``zeta`` (ς used at the step), ``u_p``,
    ``u_tau``, ``euler_ref``, ``u_hat_position`` and ``u_hat_attitude`` (the estimates the laws
    used, (N, k)), and ``estimate`` (ρ̂), ``detected`` (the flags, as floats) and ``level`` (the
    allocation level), NaN but for ``realloc`` (``has_eff``).  Whatever the controller, the
    arguments have the same types (``eff`` of a controller without one, and the observer form not
    used, are empty stand-ins): numba compiles one loop for them all.
    """

    controller: FormationController
    pos: tuple
    att: tuple
    eff: tuple
    has_eff: bool
    sigma_pos: np.ndarray
    sigma_att: np.ndarray
    position_every: int
    samples0: int
    is_factored: bool
    dense: tuple
    factored: tuple
    u_hat_position: np.ndarray
    u_hat_attitude: np.ndarray
    level: np.ndarray
    estimate: np.ndarray
    detected: np.ndarray
    zeta: np.ndarray
    u_p: np.ndarray
    u_z: np.ndarray
    u_tau: np.ndarray
    euler_ref: np.ndarray
    euler_ref_rate: np.ndarray
    commands: np.ndarray
    limited: np.ndarray

    def fallback_allocation(self) -> None:
        """The fault-aware allocation of the step just taken, where its attainable case did not hold
        (what :meth:`FormationController._attitude_step_fused` does then): ``commands``, ``level``
        and the commands the estimator takes as applied, in place."""
        lo, hi = self.eff[38], self.eff[39]  # the rotor range, as the chain has it
        v = np.concatenate([self.u_tau, self.u_z[:, None]], axis=1)
        commands, level, _ = allocate_with_effectiveness(v, self.controller.estimator.rho, lo, hi)
        self.commands[:] = commands
        self.level[:] = level
        self.eff[1][:] = np.clip(commands, lo, hi)

    def finish(self, steps: int) -> None:
        """Hand the state back to the controller after ``steps`` steps, as if it had taken them itself
        (its ``signals`` those of the last one)."""
        ctl = self.controller
        ctl.k = steps
        ctl.zeta = self.zeta.copy()
        ctl.u_p, ctl.u_z, ctl.u_tau = self.u_p.copy(), self.u_z.copy(), self.u_tau.copy()
        ctl.euler_ref, ctl.euler_ref_rate, ctl.limited = self.euler_ref.copy(), self.euler_ref_rate.copy(), self.limited.copy()
        for comp, used, nxt in ((ctl.pos_comp, self.u_hat_position, self.pos[4]), (ctl.att_comp, self.u_hat_attitude, self.att[11])):
            if comp is not None:
                comp.applied, comp.u_hat = used.reshape(comp.u_hat.shape).copy(), nxt.reshape(comp.u_hat.shape).copy()
        ctl.signals = {
            "zeta": ctl.zeta, "u_p": ctl.u_p, "u_tau": ctl.u_tau, "euler_ref": ctl.euler_ref,
            "u_hat_position": ctl._per_channel(ctl.pos_comp), "u_hat_attitude": ctl._per_channel(ctl.att_comp),
        }  # fmt: skip
        if self.has_eff:
            ctl.estimator.samples = self.samples0 + max(steps - 1, 0)
            ctl._previous = (self.eff[4].copy(), self.eff[5].copy(), self.eff[6].copy()) if steps else None
            ctl._applied = self.eff[1].copy()
            ctl.allocation_level = self.level.astype(int)
            ctl.signals.update(
                effectiveness_estimate=ctl.estimator.rho, fault_detected=ctl.detector.flags, allocation_level=ctl.allocation_level
            )
