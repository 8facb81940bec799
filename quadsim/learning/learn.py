"""Learning both policies from flight data (Algorithms 3.2 and 3.3): IRL per quadrotor and subsystem.

:mod:`.flights` collects the data; ``quadsim.controllers.irl`` (model-free: data
arrays in, weights out) solves (16)/(24) on the physics-rate samples (docs/learning.md).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsim.assembly.build import build_run_team
from quadsim.assembly.policy_set import InputMap, PolicySet
from quadsim.assembly.spec import run_spec
from quadsim.controllers.actuator import delivered_inputs
from quadsim.controllers.bases import PolynomialBasis
from quadsim.controllers.effectiveness import STANDARD_GRAVITY, identify_input_map, measured_outputs
from quadsim.controllers.irl import (
    ExcitationError,
    actor_gain,
    integrate_intervals,
    solve_off_policy_irl,
)
from quadsim.controllers.policy import PolynomialPolicy
from quadsim.controllers.tracking import error_state_weight, pd_gain, tracking_state_weight
from quadsim.learning.actuated import (
    actuated_map,
    actuated_states,
    delivered_samples,
    error_integral_samples,
    identify_lag,
    solve_coupled,
    solve_per_axis,
    with_integral,
    with_reference_rate,
    with_velocity,
)
from quadsim.learning.flights import WARMUP_S, ControlSamples, FlightData, LearningError, attitude_flight, position_flight
from quadsim.learning.key import learning_key
from quadsim.learning.policy_npz import coordinate_map
from quadsim.learning.report import learning_report
from quadsim.learning.verification import failed_checks, raise_if_failed, self_checks
from quadsim.progress import Progress
from quadsim.scenario import LearnPhase, Scenario
from quadsim.sim.blas_threads import one_blas_thread


@dataclass
class SubsystemResult:
    """One subsystem's learned policy for the whole team."""

    actor_basis: PolynomialBasis
    critic_basis: PolynomialBasis
    actor_weights: np.ndarray  # (N, nψ, 3)
    critic_weights: np.ndarray  # (N, nφ)
    input_map: np.ndarray | None  # learning coordinates z = T X (None: z = X)
    reports: list[dict]
    velocity: bool = False  # the policy reads the heading-frame velocity last
    reference_rate: bool = False  # the learning coordinates end with the reference rate (with_reference_rate)
    integral: bool = False  # the state ends with ∫e (integral action, with_integral)

    def policy(self) -> PolynomialPolicy:
        return PolynomialPolicy(self.actor_basis, self.actor_weights, self.input_map)


def learn_subsystem(scenario: Scenario, name: str, data: FlightData, lag: float = 0.0) -> SubsystemResult:
    """Off-policy IRL (16)/(24) for every quadrotor of one subsystem.

    With ``lag > 0`` (the rotors' identified lag) the attitude state gains the delivered input ``τ_d``
    (:mod:`.actuated`), weighed zero by the cost, and both subsystems drop the start of their data.  ``learning.<name>.structure``
    ``per_axis`` learns each axis on its own (:func:`.actuated.solve_per_axis`).
    """
    phase: LearnPhase = getattr(scenario.learning, name)
    sub = getattr(scenario.controller, name)
    per_axis = phase.structure == "per_axis"
    T = coordinate_map(phase.coordinates)
    behaviour = pd_gain(*phase.behaviour_gains)
    if T is None:
        X_all, Q_X, K0 = data.X, tracking_state_weight(np.diag(sub.Q)), behaviour
    else:
        X_all, Q_X, K0 = data.X @ T.T, error_state_weight(np.diag(sub.Q)), behaviour[:, :6]
    U = data.U
    if lag > 0 and name == "attitude":
        X_all = actuated_states(X_all, delivered_samples(U, data.sample_time, lag))
        T = actuated_map(T, data.X.shape[-1])
        Q_X = np.pad(Q_X, ((0, 3), (0, 3)))
        K0 = np.pad(K0, ((0, 0), (0, 3)))
    if lag > 0:
        # the delivered input (τ_d, the position flight's collective) starts at the first recorded input, not
        # the unrecorded one before it: drop the intervals until that start-up error has decayed by e^{-SETTLE_LAGS}
        skip = int(np.ceil(SETTLE_LAGS * lag / scenario.learning.interval))
        X_all, U = X_all[:, skip:], U[:, skip:]
    integral = name == "position" and sub.Q_integral is not None  # integral action: ∫e in the state
    if integral:
        skipped = data.X.shape[1] - X_all.shape[1]
        X_all = np.concatenate([X_all, error_integral_samples(data.X, data.sample_time)[:, skipped:]], axis=-1)
        T = with_integral(T if T is not None else np.eye(data.X.shape[-1]))
        Q_X = np.pad(Q_X, ((0, 3), (0, 3)))
        Q_X[-3:, -3:] = np.diag(sub.Q_integral)
        K0 = np.hstack([K0, phase.behaviour_integral_gain * np.eye(3)])  # the behaviour policy's own k_i
    reference_rate = (per_axis or phase.reference_rate) and T is not None  # error coordinates: the rate may be needed (with_reference_rate)
    if reference_rate:
        skipped = data.X.shape[1] - X_all.shape[1]
        X_all = np.concatenate([X_all, data.X[:, skipped:, :, 9:12]], axis=-1)
        T = with_reference_rate(T, T.shape[1])
        Q_X = np.pad(Q_X, ((0, 3), (0, 3)))
        K0 = np.pad(K0, ((0, 0), (0, 3)))
    velocity = reference_rate and data.velocity is not None  # the airspeed the rotors' drag makes a moment of
    if velocity:
        X_all = np.concatenate([X_all, data.velocity[:, skipped:]], axis=-1)
        T = with_velocity(T)
        Q_X = np.pad(Q_X, ((0, 3), (0, 3)))
        K0 = np.pad(K0, ((0, 0), (0, 3)))
    n_states = X_all.shape[-1]
    critic = PolynomialBasis(n_states, phase.critic_degrees)
    actor = PolynomialBasis(n_states, [0, 1] if per_axis else phase.actor_degrees)  # per axis: affine (solve_per_axis)
    R = np.diag(sub.R)
    W0 = np.zeros((actor.n_features, 3))
    W0[actor.linear_indices()] = -K0.T
    lr = scenario.learning
    actors, critics, reports = [], [], []
    for i in range(data.X.shape[0]):
        where = f"learning.{name} (quadrotor {i + 1}, {name} subsystem)"

        def solve(intervals, R_, W0_):
            try:
                return solve_off_policy_irl(intervals, R_, W0_, lr.tolerance, lr.max_iterations, lr.max_condition)
            except ExcitationError as exc:
                raise LearningError(scenario.name, where, str(exc)) from None

        def checks(iv, R_, W0_, res, basis, exo=()):
            return self_checks(iv, R_, W0_, res, basis, lr, exo)

        def accept(c):
            return not failed_checks(c)

        if per_axis:
            W_a, W_c, report = solve_per_axis(
                X_all[i], U[i], data.sample_time, sub.alpha, Q_X, R, K0, solve, checks,
                optional=int(reference_rate) + int(velocity), accept=accept,
            )  # fmt: skip
            gain = actor_gain(actor, W_a)
        elif reference_rate:
            W_a, W_c, report = solve_coupled(
                X_all[i], U[i], data.sample_time, sub.alpha, Q_X, R, K0, critic, actor, solve, checks, accept, optional=3
            )
            gain = actor_gain(actor, W_a)
        else:
            intervals = integrate_intervals(X_all[i], U[i], data.sample_time, sub.alpha, Q_X, critic, actor)
            res = solve(intervals, R, W0)
            W_a, W_c = res.actor_weights[-1], res.critic_weights[-1]
            gain = actor_gain(actor, W_a)
            report = dict(res.report, checks=self_checks(intervals, R, W0, res, critic, lr))
        actors.append(W_a)
        critics.append(W_c)
        reports.append(dict(report, gain=gain if T is None else gain @ T))
    return SubsystemResult(actor, critic, np.array(actors), np.array(critics), T, reports, velocity, reference_rate, integral)


#: lags of start-up before the delivered input's reconstruction is trusted (its error is then e^-10 of the first)
SETTLE_LAGS = 10.0


def learn_input_map(scenario: Scenario, flights: list[ControlSamples], lag: float = 0.0) -> InputMap:
    """The healthy input map ``y = B ω² + c`` of every quadrotor, identified from the learning flights.

    ``y = [f, ω̇_x, ω̇_y, ω̇_z]`` (specific force along the thrust axis, body angular
    accelerations) from finite differences of the control-rate measurements, against the
    rotor commands the rotors received (with the identified ``lag``, their mean delivered value over each
    period, :func:`quadsim.controllers.actuator.delivered_inputs`); least squares per quadrotor over both flights
    (``quadsim.controllers.effectiveness.identify_input_map``, model-free).
    """
    Y, U = [], []
    for s in flights:
        Y.append(
            measured_outputs(
                s.v[:, :-1],
                s.v[:, 1:],
                s.euler[:, :-1],
                s.euler[:, 1:],
                s.euler_rate[:, :-1],
                s.euler_rate[:, 1:],
                s.sample_time,
                STANDARD_GRAVITY,
            )
        )
        U.append(s.commands if lag <= 0 else delivered_inputs(s.commands, s.sample_time, lag)[1])
    try:
        fit = identify_input_map(np.concatenate(Y, axis=1), np.concatenate(U, axis=1))
    except ValueError as exc:
        raise LearningError(scenario.name, "learning (input map)", f"{exc}; raise the exploration amplitudes") from None
    return InputMap(fit.B, fit.offset, fit.residual_std, fit.condition)


@one_blas_thread
def learn(scenario: Scenario, progress: bool = False) -> tuple[PolicySet, dict[str, Any], dict[str, np.ndarray]]:
    """Learn both policies on the scenario's plant: (policies, report, arrays for policy.npz)."""
    spec = run_spec(scenario)
    team = build_run_team(spec) if spec.plant == "mujoco" else None  # one compiled team for both flights
    rng = np.random.default_rng(scenario.seed)
    lr = scenario.learning
    t_att = 1.0 / scenario.rates.attitude
    total = sum(int(round((WARMUP_S + ph.duration) / t_att)) for ph in (lr.attitude, lr.position))
    started = time.perf_counter()
    with Progress(total, f"learning [{scenario.plant}]", "step", enabled=progress) as bar:
        att_data, hover, att_samples = attitude_flight(scenario, spec, team, rng, bar)
        t_fly_att = time.perf_counter() - started
        lag_fit = None
        if lr.actuator == "identify":
            lag_fit = identify_lag(att_samples, spec.mixer)
        lag = 0.0 if lag_fit is None else lag_fit.time_constant
        attitude = learn_subsystem(scenario, "attitude", att_data, lag)
        raise_if_failed(scenario, {"attitude": attitude})
        attitude_policy = attitude.policy()
        t_mid = time.perf_counter()
        pos_data, pos_samples = position_flight(
            scenario,
            spec,
            team,
            attitude_policy,
            hover,
            rng,
            bar,
            lag,
            attitude.velocity,
            scenario.controller.position.Q_integral is not None,
        )
        t_fly_pos = time.perf_counter() - t_mid
        position = learn_subsystem(scenario, "position", pos_data, lag)
        raise_if_failed(scenario, {"attitude": attitude, "position": position})
        input_map = learn_input_map(scenario, [att_samples, pos_samples], lag)
    wall = time.perf_counter() - started
    policies = PolicySet(
        position=position.policy(),
        attitude=attitude_policy,
        hover_command=hover,
        source="learned",
        input_map=input_map,
        actuator_time_constant=lag,
        attitude_velocity=attitude.velocity,
        position_integral=position.integral,
    )
    report = learning_report(
        scenario, {"position": position, "attitude": attitude}, {"position": pos_data, "attitude": att_data}, hover, input_map, lag_fit
    )
    # what the learned position loop really feeds forward at zero error: u_h + v*(0)_z
    feedforward = hover + policies.position.at_zero()[:, 2]
    for q, ff in zip(report["quads"], feedforward):
        q["hover_feedforward"] = float(ff)
    report["timing_s"] = {
        "total": wall,
        "attitude_flight": t_fly_att,
        "position_flight": t_fly_pos,
        "least_squares": wall - t_fly_att - t_fly_pos,
    }
    arrays = {
        "position_actor_weights": position.actor_weights,
        "position_critic_weights": position.critic_weights,
        "attitude_actor_weights": attitude.actor_weights,
        "attitude_critic_weights": attitude.critic_weights,
        "hover_command": hover,
        **input_map.arrays(),
        "meta": np.array(
            json.dumps(
                {
                    "scenario": scenario.name,
                    "plant": scenario.plant,
                    "key": learning_key(scenario),
                    "position_actor_basis": position.actor_basis.describe(),
                    "position_critic_basis": position.critic_basis.describe(),
                    "attitude_actor_basis": attitude.actor_basis.describe(),
                    "attitude_critic_basis": attitude.critic_basis.describe(),
                    "position_coordinates": scenario.learning.position.coordinates,
                    "attitude_coordinates": scenario.learning.attitude.coordinates,
                    "actuator_time_constant": lag,
                    "attitude_velocity": attitude.velocity,
                    "position_reference_rate": position.reference_rate,
                    "position_integral": position.integral,
                    "attitude_reference_rate": attitude.reference_rate,
                    "position_structure": scenario.learning.position.structure,
                    "attitude_structure": scenario.learning.attitude.structure,
                    "learned_on": scenario.resolved(),
                }
            )
        ),
    }
    return policies, report, arrays
