"""The learning flights (data collection for Algorithms 3.2 and 3.3), on any plant.

The simulator side flies; what comes out is data arrays only (states at the physics
rate and the inputs the rotors really received), which the learner receives.

1. **Attitude flight** (Algorithm 3.3): each quadrotor airborne, an admissible PD
   behaviour policy plus a sum-of-sinusoids exploration on ``u_τ``, an altitude hold
   on ``u_z`` (whose integrator gives the hover command ``u_h``, *measured*), and an
   attitude reference ``Θ_r`` that is piecewise linear (:mod:`.references`,
   docs/decisions.md D5, E14).
2. **Position flight** (Algorithm 3.2): the learned attitude loop in place, a PD
   behaviour policy plus exploration on ``u_p``, the reference ``[p_r; dp_r]``
   piecewise linear in the same way (it stands in for the converged observer).  The
   applied input is ``u_p = R(Θ) e3 u_z`` (eq. (5)) from the measured attitude and the
   commanded thrust, minus the measured hover command (gravity, E11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsim.assembly import build
from quadsim.assembly.spec import RunSpec
from quadsim.controllers.actuator import decay, mean_fraction
from quadsim.controllers.allocation import allocate, virtual_inputs
from quadsim.controllers.exploration import SumOfSinusoids
from quadsim.controllers.formation import FormationConfig, FormationController
from quadsim.controllers.kinematics import heading_velocity
from quadsim.controllers.observer import DistributedObserver
from quadsim.controllers.policy import PolynomialPolicy
from quadsim.controllers.tracking import angles_near, pd_gain
from quadsim.errors import ScenarioError
from quadsim.learning.references import REFERENCE_BOX_M, PiecewiseLinearReference
from quadsim.scenario import LearnPhase, Scenario
from quadsim.sim.plants.base import Plant, TeamState
from quadsim.sim.rotations import thrust_direction
from quadsim.sim.team import Team

WARMUP_S = 3.0  # behaviour flight before data collection: the altitude hold settles


class LearningError(ScenarioError):
    """Learning cannot produce a trustworthy policy (e.g. poor excitation)."""


@dataclass
class FlightData:
    """Physics-rate data of one learning flight, per quadrotor and IRL interval.

    Attributes
    ----------
    X : (N, K, S+1, 12) augmented states, intervals as separate blocks
    U : (N, K, S, 3) applied inputs, held on each physics step
    sample_time : physics step h [s]
    """

    X: np.ndarray
    U: np.ndarray
    sample_time: float
    velocity: np.ndarray | None = None  # (N, K, S+1, 3) heading-frame velocity (attitude flight)


@dataclass
class ControlSamples:
    """Control-rate samples of a learning flight, for identifying the healthy input map.

    What the flight computer measured at each control step ``k`` and the rotor commands the
    rotors then received (clipped to their range) and held until step ``k + 1``.

    Attributes
    ----------
    v, euler, euler_rate : (N, K+1, 3) measured at the control steps
    commands : (N, K, 4) applied ω², held from step k to k+1
    sample_time : the control period [s]
    """

    v: np.ndarray
    euler: np.ndarray
    euler_rate: np.ndarray
    commands: np.ndarray
    sample_time: float


class _SampleRecorder:
    """Collects :class:`ControlSamples` during a flight (one call per control step)."""

    def __init__(self, sample_time: float):
        self.sample_time = sample_time
        self.v, self.euler, self.rate, self.cmd = [], [], [], []

    def add(self, meas, applied_commands: np.ndarray) -> None:
        self.v.append(meas.v.copy())
        self.euler.append(meas.euler.copy())
        self.rate.append(meas.euler_rate.copy())
        self.cmd.append(applied_commands.copy())

    def finish(self, final_meas) -> ControlSamples:
        v = np.stack([*self.v, final_meas.v], axis=1)
        euler = np.stack([*self.euler, final_meas.euler], axis=1)
        rate = np.stack([*self.rate, final_meas.euler_rate], axis=1)
        return ControlSamples(v, euler, rate, np.stack(self.cmd, axis=1), self.sample_time)


def _phase_timing(scenario: Scenario, phase: LearnPhase, name: str) -> tuple[int, int, int]:
    """(intervals K, physics steps per interval S, attitude steps per interval)."""
    lr = scenario.learning
    h = scenario.physics.timestep
    t_att = 1.0 / scenario.rates.attitude
    checks = {
        f"learning.interval ({lr.interval} s) / physics.timestep": lr.interval / h,
        f"learning.interval ({lr.interval} s) / attitude period": lr.interval / t_att,
        f"learning.{name}.reference_hold / learning.interval": phase.reference_hold / lr.interval,
    }
    if name == "position":  # the reference moves the position loop: it changes on its clock
        checks[f"learning.{name}.reference_hold / position period"] = phase.reference_hold * scenario.rates.position
    for what, ratio in checks.items():
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise LearningError(str(scenario.name), f"learning.{name}", f"{what} = {ratio:g} must be a whole number")
    return int(round(phase.duration / lr.interval)), int(round(lr.interval / h)), int(round(lr.interval / t_att))


def _start_state(scenario: Scenario, spec: RunSpec) -> TeamState:
    """Where the learning flights start: above each quadrotor's own start, at rest and level.

    With contacts on, each quadrotor learns at a station of its own instead
    (:func:`learning_stations`), so that no two learning flights can meet and none reaches
    the floor.  Learning is in tracking-error coordinates by default, which are translation
    invariant, so where a vehicle learns does not change what it learns.
    """
    s0 = build.initial_state(spec)
    if scenario.physics.contacts:
        s0.p = learning_stations(scenario)
    else:
        s0.p = s0.p + np.array([0.0, 0.0, scenario.learning.altitude])
    s0.v[:] = 0.0
    s0.euler[:] = 0.0
    return s0


#: clearance between two learning stations' reference boxes, and between a box and the floor [m]
STATION_CLEARANCE_M = 2.0


def learning_stations(scenario: Scenario) -> np.ndarray:
    """(N, 3) start points of the learning flights when contacts are on.

    In a row along x, ``2·box + clearance`` apart (the position flight's reference stays
    within ``±box`` of its start and the vehicle follows it within centimetres), at a height
    that keeps the whole box ``clearance`` above the floor.
    """
    n = scenario.n_quads
    spacing = 2.0 * REFERENCE_BOX_M + STATION_CLEARANCE_M
    x = (np.arange(n) - (n - 1) / 2.0) * spacing
    z = max(scenario.learning.altitude, REFERENCE_BOX_M + STATION_CLEARANCE_M)
    return np.stack([x, np.zeros(n), np.full(n, z)], axis=1)


def _fly_recording(plant: Plant, n_control: int, steps_per_control: int, record_from: int, control, probe, bar) -> list:
    """Fly ``n_control`` control steps; from control step ``record_from`` on, return
    ``probe(meas)`` at every physics step (and once more at the end)."""
    samples = []
    for k in range(n_control):
        meas = plant.measure()
        commands = control(k, meas)
        for _ in range(steps_per_control):
            if k >= record_from:
                samples.append(probe(meas))
            plant.step(commands, 1)
            meas = plant.measure()
        div = plant.check()
        if div is not None:
            raise LearningError(
                "learning flight",
                f"quadrotor {div.quad + 1}" if div.quad >= 0 else "team",
                f"the behaviour policy lost control at t = {div.time:.3f} s ({div.message}); "
                "lower the exploration amplitude or change learning.*.behaviour_gains",
            )
        bar.update(1)
    samples.append(probe(plant.measure()))
    return samples


def applied_inputs(commands: np.ndarray, bounds: tuple[float, float], G: np.ndarray) -> np.ndarray:
    """``[u_φ, u_θ, u_ψ, u_z]`` (N, 4) the rotors really received: eq. (4) with the mixer ``G`` on the clipped commands.

    A flight computer knows its commands and its actuators' limits; using the
    commanded rather than the applied input would corrupt the data whenever a
    rotor saturates.
    """
    return virtual_inputs(np.clip(commands, *bounds), G)


def _split_intervals(samples: np.ndarray, K: int, S: int) -> np.ndarray:
    """(J+1, N, d) physics samples → (N, K, S+1, d) interval blocks (shared ends)."""
    idx = np.arange(K)[:, None] * S + np.arange(S + 1)[None, :]
    return np.transpose(samples[idx], (2, 0, 1, 3))


def _flight_data(scenario: Scenario, samples: np.ndarray, ref: PiecewiseLinearReference, K: int, S: int) -> FlightData:
    """Physics-rate probes ``[x (3), dx (3), applied input (3)]`` (J+1, N, 9) and the reference
    → interval blocks of ``X = [x; dx; x_r; dx_r]`` and ``U``."""
    blocks = _split_intervals(samples, K, S)  # (N, K, S+1, 9)
    starts = np.arange(K) * scenario.learning.interval
    reference = np.transpose(ref.interval_samples(starts, scenario.physics.timestep, S), (2, 0, 1, 3))
    X = np.concatenate([blocks[..., :6], reference], axis=-1)
    return FlightData(X, blocks[:, :, :-1, 6:9], scenario.physics.timestep)


def attitude_flight(
    scenario: Scenario, spec: RunSpec, team: Team | None, rng: np.random.Generator, bar
) -> tuple[FlightData, np.ndarray, ControlSamples]:
    """Behaviour flight for Algorithm 3.3: its data, the measured hover command (N,) and its control-rate samples.

    ``spec`` is the scenario's run specification, ``team`` the MuJoCo team to fly (None: composed here).
    """
    ph = scenario.learning.attitude
    K, S, per_interval = _phase_timing(scenario, ph, "attitude")
    n, t_att, spc = scenario.n_quads, 1.0 / scenario.rates.attitude, scenario.steps_per_attitude()
    warm = int(round(WARMUP_S / t_att))
    plant = build.build_plant(spec, with_faults=False, learning=True, team=team)
    start = _start_state(scenario, spec)
    plant.reset(start)
    ref = PiecewiseLinearReference(n, ph.duration, ph.reference_hold, ph.reference_amplitude, rng, 0.0, "angle")
    ex = ph.exploration
    explore = SumOfSinusoids((n, 3), ex.n_sinusoids, ex.frequency_range, np.asarray(ex.amplitude, dtype=float), rng)
    kp, kd = ph.behaviour_gains
    kpz, kdz, kiz = scenario.learning.altitude_gains
    z_ref = start.p[:, 2].copy()
    bounds = spec.clip_range
    state = {"u_int": np.zeros(n), "applied": np.zeros((n, 4)), "trim": []}
    recorder = _SampleRecorder(t_att)

    def control(k, meas):
        t = (k - warm) * t_att
        r = ref.at(t) if k >= warm else np.zeros((n, 6))
        u_tau = -kp * (angles_near(meas.euler, r[:, :3]) - r[:, :3]) - kd * (meas.euler_rate - r[:, 3:])
        if k >= warm:
            u_tau = u_tau + explore(t)
        ez = z_ref - meas.p[:, 2]
        state["u_int"] = state["u_int"] + t_att * kiz * ez
        tilt = np.maximum(thrust_direction(meas.euler)[:, 2], 0.5)  # cos φ cos θ, the z part of R(Θ) e3
        u_z = (state["u_int"] + kpz * ez - kdz * meas.v[:, 2]) / tilt
        if k >= warm:
            state["trim"].append(state["u_int"])
        commands = allocate(u_tau, u_z, spec.mixer)
        state["applied"] = applied_inputs(commands, bounds, spec.mixer)
        if k >= warm:
            recorder.add(meas, np.clip(commands, *bounds))
        return commands

    def probe(meas):
        return np.concatenate([meas.euler, meas.euler_rate, state["applied"][:, :3], heading_velocity(meas.v, meas.euler)], axis=1)

    samples = np.asarray(_fly_recording(plant, warm + K * per_interval, spc, warm, control, probe, bar))
    data = _flight_data(scenario, samples[..., :9], ref, K, S)
    data.velocity = _split_intervals(samples[..., 9:12], K, S)
    return data, np.mean(state["trim"], axis=0), recorder.finish(plant.measure())


def position_flight(
    scenario: Scenario,
    spec: RunSpec,
    team: Team | None,
    attitude: PolynomialPolicy,
    hover: np.ndarray,
    rng: np.random.Generator,
    bar,
    lag: float = 0.0,
    attitude_velocity: bool = False,
    integral: bool = False,
) -> tuple[FlightData, ControlSamples]:
    """Behaviour flight for Algorithm 3.2 with the learned attitude loop in place: its data and control-rate samples.

    ``lag``: the rotors' identified lag, which the learned attitude policy reads the delivered input through;
    ``attitude_velocity``: the learned attitude policy reads the heading-frame velocity; ``integral``: the
    position policy is learned with integral action, so the behaviour policy has ``learning.position.behaviour_integral_gain``
    on its own ``∫e`` too.
    """
    ph = scenario.learning.position
    K, S, per_interval = _phase_timing(scenario, ph, "position")
    n, t_att, spc = scenario.n_quads, 1.0 / scenario.rates.attitude, scenario.steps_per_attitude()
    warm = int(round(WARMUP_S / t_att))
    t_warm = warm * t_att
    plant = build.build_plant(spec, with_faults=False, learning=True, team=team)
    start = _start_state(scenario, spec)
    plant.reset(start)
    ref = PiecewiseLinearReference(n, ph.duration, ph.reference_hold, ph.reference_amplitude, rng, start.p, "velocity")
    ex = ph.exploration
    explore = SumOfSinusoids((n, 3), ex.n_sinusoids, ex.frequency_range, np.asarray(ex.amplitude, dtype=float), rng)
    hold_start = np.concatenate([start.p, np.zeros((n, 3))], axis=1)
    kp, kd = ph.behaviour_gains
    behaviour = pd_gain(kp, kd)
    if integral:
        behaviour = np.hstack([behaviour, ph.behaviour_integral_gain * np.eye(3)])
    config = FormationConfig(
        attitude_period=t_att,
        position_every=scenario.attitude_per_position(),
        position_policy=PolynomialPolicy.linear(np.broadcast_to(behaviour, (n,) + behaviour.shape)),
        position_integral=integral,
        attitude_policy=attitude,
        hover_command=hover,
        attitude_reference=scenario.controller.attitude_reference,
        yaw_reference=scenario.controller.yaw_reference,
        reference_override=lambda t: ref.at(t - t_warm) if t >= t_warm - 1e-12 else hold_start,
        position_exploration=lambda t: explore(t - t_warm) if t >= t_warm - 1e-12 else np.zeros((n, 3)),
        actuator_time_constant=lag,
        attitude_velocity=attitude_velocity,
        mixer=spec.mixer,
    )
    observer = DistributedObserver(np.zeros((n, n)), np.ones(n), 1.0, np.zeros((6, 6)), np.zeros((n, 3)))
    controller = FormationController(config, observer)
    leader = np.zeros(6)
    bounds = spec.clip_range
    u_z = {"applied": hover.copy(), "delivered": hover.copy()}
    lag_decay, lag_mean = decay(scenario.physics.timestep, lag), mean_fraction(scenario.physics.timestep, lag)
    recorder = _SampleRecorder(t_att)

    def control(k, meas):
        commands = controller.step(k * t_att, meas, leader)
        u_z["applied"] = applied_inputs(commands, bounds, spec.mixer)[:, 3]
        if k >= warm:
            recorder.add(meas, np.clip(commands, *bounds))
        return commands

    def probe(meas):
        # u_p = R(Θ) e3 u_z, eq. (5), with the collective the lagging rotors deliver over this physics step
        # (its mean: the input held over the step; the command itself with no lag); then it takes its step
        collective = u_z["applied"] + (u_z["delivered"] - u_z["applied"]) * lag_mean if lag > 0 else u_z["applied"]
        applied = thrust_direction(meas.euler) * collective[:, None]
        applied[:, 2] -= hover
        if lag > 0:
            u_z["delivered"] = u_z["applied"] + (u_z["delivered"] - u_z["applied"]) * lag_decay
        return np.concatenate([meas.p, meas.v, applied], axis=1)

    samples = np.asarray(_fly_recording(plant, warm + K * per_interval, spc, warm, control, probe, bar))
    return _flight_data(scenario, samples, ref, K, S), recorder.finish(plant.measure())
