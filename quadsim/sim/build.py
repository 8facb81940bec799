"""Scenario → the objects of one run: plant, controller, leader, initial state, faults."""

from __future__ import annotations

import numpy as np

from quadsim.controllers.formation import EffectivenessConfig, FormationConfig, FormationController
from quadsim.controllers.ftc import CompensatorConfig
from quadsim.controllers.observer import DistributedObserver
from quadsim.learning.policies import STANDARD_GRAVITY, PolicySet
from quadsim.scenario import Scenario, ScenarioError
from quadsim.sim.airframe import Airframe
from quadsim.sim.blas_threads import one_blas_thread
from quadsim.sim.faults import Fault, FaultSchedule
from quadsim.sim.leader import Leader
from quadsim.sim.plants.base import Plant, TeamState


def fault_schedule(scenario: Scenario) -> FaultSchedule:
    """The scenario's faults, 0-based internally."""
    faults = [Fault(f.quad - 1, f.rotor - 1, f.effectiveness, f.time) for f in scenario.faults]
    return FaultSchedule(scenario.n_quads, faults)


def initial_state(scenario: Scenario) -> TeamState:
    n = scenario.n_quads
    tm = scenario.team
    zeros = np.zeros((n, 3))
    return TeamState(
        p=np.asarray(tm.initial_positions, dtype=float),
        v=zeros.copy() if tm.initial_velocities is None else np.asarray(tm.initial_velocities, dtype=float),
        euler=zeros.copy() if tm.initial_euler is None else np.asarray(tm.initial_euler, dtype=float),
        euler_rate=zeros.copy(),
    )


def build_leader(scenario: Scenario) -> Leader:
    return Leader(scenario.leader.matrix(), scenario.leader.initial_state)


def build_plant(scenario: Scenario, with_faults: bool = True, plant: str | None = None, learning: bool = False) -> Plant:
    """The scenario's plant (``mujoco`` or ``paper``) with its fault schedule and fidelity effects.

    ``learning=True`` is the plant of the learning flights: the deterministic effects (motor
    lag, saturation, drag, a constant wind) stay, the random ones (gusts, sensor noise and
    delay) are off — learning is a calibration flown in calm air (decision D14).
    """
    faults = fault_schedule(scenario) if with_faults else FaultSchedule.none(scenario.n_quads)
    kind = plant or scenario.plant
    ph = scenario.physics
    if kind == "mujoco":
        from quadsim.sim.plants.mujoco_plant import MujocoPlant
        from quadsim.sim.team import build_team

        forces = rotor_forces(scenario)
        team = build_team(scenario.airframe_path, scenario.n_quads, ph.timestep, ph.contacts, ph.integrator, actuators=not forces)
        effects = ph.effects
        if learning:
            effects = effects.model_copy(update={"wind": effects.wind.model_copy(update={"gusts": False}), "noise": type(effects.noise)()})
        return MujocoPlant(team, faults, effects, np.random.default_rng([scenario.seed, 1]))
    if kind == "paper":
        from quadsim.sim.plants.paper_plant import PaperPlant

        airframe = Airframe.from_mjcf(scenario.airframe_path)
        return PaperPlant(scenario.n_quads, airframe, ph.timestep, faults, attitude_model=ph.paper_attitude_model)
    raise ValueError(f"unknown plant {kind!r}")


#: from this team size up, ``physics.actuation: auto`` applies the rotors as forces (docs/benchmarks.md, large teams)
FORCES_FROM_N = 4


def rotor_forces(scenario: Scenario) -> bool:
    """Whether the MuJoCo plant applies the rotors as generalised forces (``physics.actuation``).

    ``auto`` does from :data:`FORCES_FROM_N` quadrotors up, where that is faster than the site
    actuators, unless the integrator is RK4 (its stages would need the forces re-evaluated).
    """
    ph = scenario.physics
    if ph.actuation == "forces" and ph.integrator == "RK4":
        raise ScenarioError(scenario.name, "physics.actuation", "forces need the Euler or an implicit integrator, not RK4")
    if ph.actuation == "auto":
        return scenario.n_quads >= FORCES_FROM_N and ph.integrator != "RK4"
    return ph.actuation == "forces"


def build_observer(scenario: Scenario) -> DistributedObserver:
    return DistributedObserver(
        scenario.graph.adjacency,
        scenario.graph.pin_gains,
        scenario.observer.gain,
        scenario.leader.matrix(),
        scenario.offsets(),
    )


def compensation_configs(scenario: Scenario) -> tuple[CompensatorConfig | None, CompensatorConfig | None]:
    """Position and attitude compensator settings for the scenario's controller name."""
    name = scenario.controller.name
    if name in ("nominal", "model_based", "realloc"):
        return None, None
    c = scenario.controller.compensation
    if name == "ftc":
        return (
            CompensatorConfig(c.k_sigma_position, c.u_hat0_position, c.sigma_rate),
            CompensatorConfig(c.k_sigma_attitude, c.u_hat0_attitude, c.sigma_rate),
        )
    p = c.practical
    signed = p.estimator == "signed"

    def practical(k_sigma: float, u_hat0: float, u_hat_max: float) -> CompensatorConfig:
        return CompensatorConfig(
            k_sigma,
            0.0 if signed else u_hat0,
            c.sigma_rate,
            "practical",
            p.sigma_floor,
            u_hat_max,
            per_channel=p.per_channel or signed,
            signed=signed,
            leak=p.leak,
        )

    return (
        practical(p.k_sigma_position, c.u_hat0_position, p.u_hat_max_position),
        practical(p.k_sigma_attitude, c.u_hat0_attitude, p.u_hat_max_attitude),
    )


@one_blas_thread
def build_controller(scenario: Scenario, policies: PolicySet) -> FormationController:
    """The formation controller named by ``controller.name`` around the given policies."""
    c = scenario.controller
    pos_comp, att_comp = compensation_configs(scenario)
    config = FormationConfig(
        attitude_period=1.0 / scenario.rates.attitude,
        position_every=scenario.attitude_per_position(),
        position_policy=policies.position,
        attitude_policy=policies.attitude,
        hover_command=policies.hover_command,
        r_position=np.asarray(c.position.R, dtype=float),
        r_attitude=np.asarray(c.attitude.R, dtype=float),
        position_compensation=pos_comp,
        attitude_compensation=att_comp,
        gravity=c.gravity,
        attitude_reference=c.attitude_reference,
        yaw_reference=c.yaw_reference,
        observer_initial=observer_initial(scenario),
        effectiveness=effectiveness_config(scenario, policies),
        max_tilt=None if c.limits.max_tilt_deg is None else float(np.deg2rad(c.limits.max_tilt_deg)),
        max_tilt_rate=None if c.limits.max_tilt_rate_deg is None else float(np.deg2rad(c.limits.max_tilt_rate_deg)),
        thrust_range=thrust_range(scenario),
    )
    return FormationController(config, build_observer(scenario))


def thrust_range(scenario: Scenario) -> tuple[float, float] | None:
    """The collective range the position loop may ask for: the scenario's, else 4× the rotors' range."""
    limits = scenario.controller.limits
    if limits.thrust_range is not None:
        return float(limits.thrust_range[0]), float(limits.thrust_range[1])
    bounds = Airframe.from_mjcf(scenario.airframe_path).rotor_range
    return None if bounds is None else (4.0 * float(bounds[0]), 4.0 * float(bounds[1]))


#: controllers that estimate each rotor's effectiveness and re-allocate
REALLOCATING = ("realloc", "ftc_realloc")


def effectiveness_config(scenario: Scenario, policies: PolicySet) -> EffectivenessConfig | None:
    """The estimator and allocation settings of a re-allocating controller (None for the others).

    The input map comes with the policies (learned from the same flights, or the model's for
    ``controller.policy: model``); the rotor range is the actuators' own limit.
    """
    if scenario.controller.name not in REALLOCATING:
        return None
    if policies.input_map is None:
        raise ScenarioError(
            scenario.name,
            "controller.policy_path",
            f"{policies.source} has no input map (written before re-allocation existed): relearn it with `quadsim learn`",
        )
    e = scenario.controller.effectiveness
    bounds = Airframe.from_mjcf(scenario.airframe_path).rotor_range or (0.0, np.inf)
    m = policies.input_map
    return EffectivenessConfig(
        B=m.B,
        offset=m.offset,
        residual_std=m.residual_std,
        rotor_range=(float(bounds[0]), float(bounds[1])),
        forgetting_time=e.forgetting_time,
        gravity=STANDARD_GRAVITY,
        threshold=e.threshold,
        dwell=e.dwell,
        release_ratio=e.release_ratio,
    )


def observer_initial(scenario: Scenario) -> np.ndarray:
    """ς(0) (N, 6) as the scenario asks: zeros, or each quadrotor's own offset δ̄_i."""
    zeta0 = np.zeros((scenario.n_quads, 6))
    if scenario.observer.initial_state == "own_offset":
        zeta0[:, :3] = scenario.offsets()
    return zeta0
