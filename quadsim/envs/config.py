"""What an environment is built from: the scenario and its overrides, the action, the faults, the reward.

:func:`env_spec` turns an :class:`EnvConfig` into the frozen run specification the worlds fly
(:func:`~quadsim.assembly.spec.run_spec`): the scenario, with the env's rates (one env step per
attitude period of the built-in controller, over ``physics_rate`` physics steps), its episode length
as the duration, no scheduled faults (the env draws its own per episode, :class:`FaultRange`) and no
contacts (the worlds share one MuJoCo model; the safety rule's floor still counts).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from quadsim.assembly.spec import RunSpec, run_spec
from quadsim.errors import ScenarioError
from quadsim.scenario import Scenario, load_scenario

#: the action modes (:mod:`quadsim.envs.actions`)
ACTION_MODES = ("rates", "rotors")
#: where a world starts: each vehicle in its slot (with noise), or at the scenario's initial state
START_MODES = ("slot", "scenario")


@dataclass(frozen=True)
class FaultRange:
    """The loss-of-effectiveness faults an episode draws (one per episode, with ``probability``).

    Attributes
    ----------
    probability : chance that an episode has a fault
    quads : the 1-based quadrotors it may strike (None: the learning ones)
    rotors : the 1-based rotors it may strike
    level : (low, high) of the effectiveness ρ it leaves, drawn uniformly
    time : (low, high) of its time [s], drawn uniformly and rounded to the env step
    """

    probability: float = 1.0
    quads: tuple[int, ...] | None = None
    rotors: tuple[int, ...] = (1, 2, 3, 4)
    level: tuple[float, float] = (0.5, 1.0)
    time: tuple[float, float] = (1.0, 4.0)


@dataclass(frozen=True)
class RewardWeights:
    """The terms of the reward of one learning vehicle per step (:func:`quadsim.envs.worlds.rewards`).

    ``r = alive − slot ‖p − p_0 − δ_i‖ − tilt (1 − cos φ cos θ) − action_rate ‖a_t − a_{t−1}‖² − crash [terminated]``,
    with the true position, the true leader and the offsets δ_i of the scenario.
    """

    alive: float = 1.0
    slot: float = 1.0
    tilt: float = 0.5
    action_rate: float = 0.05
    crash: float = 100.0


@dataclass(frozen=True)
class EnvConfig:
    """An environment's settings.

    Attributes
    ----------
    scenario : a scenario file or a shipped scenario's name (MuJoCo plant, no fidelity effects)
    overrides : ``key.path=value`` overrides of the scenario, as ``--set`` takes them (before the env's own)
    controller : the built-in controller the other vehicles fly (``controller.name``)
    policy : its ``controller.policy``: ``model`` (LQR on the known model, nothing learned) or ``learned`` (cached)
    learner : the 1-based quadrotor that learns (the single-agent envs)
    control_rate : env steps per second [Hz] (the built-in controller's attitude rate too)
    physics_rate : physics steps per second [Hz]
    position_rate : the built-in controller's position-loop rate [Hz]
    episode_s : the episode's length [s] (truncation)
    action_mode : ``rates`` (collective thrust and body rates through a rate loop) or ``rotors``
    max_rate : (3,) the body rates an action of ±1 asks for [rad/s]
    rate_bandwidth : (3,) the rate loop's bandwidth [rad/s] (its gains, :func:`quadsim.envs.actions.rate_gains`)
    faults : the faults drawn per episode
    reward : the reward's weights
    start : ``slot`` (every vehicle in its slot, with ``start_noise``) or ``scenario``
    start_noise : standard deviations of the start's position [m], velocity [m/s] and angles [rad]
    """

    scenario: str = "paper_triangle"
    overrides: tuple[str, ...] = ()
    controller: str = "nominal"
    policy: str = "model"
    learner: int = 1
    control_rate: float = 100.0
    physics_rate: float = 500.0
    position_rate: float = 50.0
    episode_s: float = 5.0
    action_mode: str = "rates"
    max_rate: tuple[float, float, float] = (4.0, 4.0, 2.0)
    rate_bandwidth: tuple[float, float, float] = (25.0, 25.0, 10.0)
    faults: FaultRange = field(default_factory=FaultRange)
    reward: RewardWeights = field(default_factory=RewardWeights)
    start: str = "slot"
    start_noise: tuple[float, float, float] = (0.1, 0.1, 0.05)

    @classmethod
    def of(cls, **kwargs) -> "EnvConfig":
        """A config from keyword arguments; ``faults`` and ``reward`` may be dicts of their fields."""
        for name, kind in (("faults", FaultRange), ("reward", RewardWeights)):
            if isinstance(kwargs.get(name), dict):
                kwargs[name] = kind(**kwargs[name])
        if "overrides" in kwargs:
            kwargs["overrides"] = tuple(kwargs["overrides"])
        return replace(cls(), **kwargs)


def env_scenario(config: EnvConfig) -> Scenario:
    """The scenario the worlds fly: the config's, overridden with the env's rates, length and controller."""
    if config.action_mode not in ACTION_MODES:
        raise ScenarioError("env", "action_mode", f"{config.action_mode!r} is not one of {ACTION_MODES}")
    if config.start not in START_MODES:
        raise ScenarioError("env", "start", f"{config.start!r} is not one of {START_MODES}")
    ratio = config.physics_rate / config.control_rate
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError("env", "physics_rate", f"{config.physics_rate:g} Hz is not a whole multiple of {config.control_rate:g} Hz")
    own = [
        f"physics.timestep={1.0 / config.physics_rate!r}",
        f"rates.attitude={config.control_rate!r}",
        f"rates.position={config.position_rate!r}",
        f"duration={config.episode_s!r}",
        f"controller.name={config.controller}",
        f"controller.policy={config.policy}",
        "physics.contacts=false",
        "faults=[]",
    ]
    return load_scenario(config.scenario, [*config.overrides, *own])


def env_spec(config: EnvConfig) -> tuple[Scenario, RunSpec]:
    """The scenario and its run specification, checked for what the worlds can fly."""
    scenario = env_scenario(config)
    spec = run_spec(scenario)
    if spec.plant != "mujoco":
        raise ScenarioError(spec.name, "plant", "the envs fly the MuJoCo plant only")
    if spec.effects.any():
        raise ScenarioError(spec.name, "physics.effects", "the envs fly without fidelity effects (lag, drag, wind, noise)")
    if spec.network is not None:
        raise ScenarioError(spec.name, "network", "the envs fly an ideal network")
    if not 1 <= config.learner <= spec.n_quads:
        raise ScenarioError(spec.name, "learner", f"quadrotor {config.learner} is not in a team of {spec.n_quads}")
    return scenario, spec
