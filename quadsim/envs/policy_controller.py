"""A trained policy as a plug-in controller: ``controller.name: "quadsim.envs.policy_controller:PolicyController"``.

``controller.params={policy: "module:attribute"}`` names the policy: a callable ``obs (18,) → action (4,)``
(``batched: true``: ``obs (N, 18) → actions (N, 4)`` in one call), or any object with a Stable-Baselines3
``predict(obs, deterministic=True) → (actions, state)`` (called once on the team's ``(N, 18)``).  Every
vehicle of the team flies it with the observation and action of the envs (:mod:`quadsim.envs.actions`):
its measurement and its own observer (9) state ς_i, updated from its neighbours' as the built-in controllers
do; the action through the same rate loop or rotor map.  The policy is asked once per attitude period; to
fly it at the rate it was trained at, set ``rates.attitude`` to the env's ``control_rate``.  It flies
wherever a controller name does: ``run``, ``compare``, ``envelope``, ``validate``, ``sweep``.
"""

from __future__ import annotations

import importlib
import os
import sys

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from quadsim.controllers.kinematics import body_rates
from quadsim.controllers.observer import DistributedObserver, ObserverIntegrator
from quadsim.envs.actions import ActionMap, observation
from quadsim.envs.config import ACTION_MODES, EnvConfig
from quadsim.errors import ScenarioError
from quadsim.sim.plugins import PLUGIN_PATTERN, ControllerContext

_DEFAULT = EnvConfig()


def load_policy(name: str):
    """The object ``module:attribute`` names (the working folder importable, as for plug-ins)."""
    if not PLUGIN_PATTERN.match(name):
        raise ScenarioError("controller.params", "policy", f"{name!r} is not 'module:attribute'")
    module_name, attr = name.split(":")
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - the user's module
        raise ScenarioError("controller.params", "policy", f"cannot import {module_name!r}: {exc}") from None
    if not hasattr(module, attr):
        raise ScenarioError("controller.params", "policy", f"module {module_name!r} has no {attr!r}")
    policy = getattr(module, attr)
    if not (callable(policy) or callable(getattr(policy, "predict", None))):
        raise ScenarioError("controller.params", "policy", f"{name} is neither callable nor has predict()")
    return policy


class PolicyController:
    """Every vehicle flies one policy of the envs' observation → action (module docstring)."""

    class Params(BaseModel):
        """``controller.params``."""

        model_config = ConfigDict(extra="forbid")
        policy: str = Field(description="'module:attribute': a callable obs → action, or an object with predict()")
        batched: bool = Field(False, description="call the callable once on (N, 18) instead of once per vehicle")
        deterministic: bool = Field(True, description="predict(..., deterministic=…) of a Stable-Baselines3 model")
        action_mode: str = Field(_DEFAULT.action_mode, description=f"one of {ACTION_MODES}, as the env trained with")
        max_rate: tuple[float, float, float] = Field(_DEFAULT.max_rate, description="body rates of an action ±1 [rad/s]")
        rate_bandwidth: tuple[float, float, float] = Field(_DEFAULT.rate_bandwidth, description="the rate loop's bandwidth [rad/s]")

    def __init__(self, context: ControllerContext):
        p = self.Params.model_validate(context.params)
        if p.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode {p.action_mode!r} is not one of {ACTION_MODES}")
        self.params = p
        self.policy = load_policy(p.policy)
        self.n = context.n_quads
        observer = DistributedObserver(
            context.adjacency, context.pin_gains, context.observer_gain, context.leader_dynamics, context.offsets
        )
        self.integrator = ObserverIntegrator(observer, context.attitude_period)
        self.zeta0 = np.zeros((self.n, 6))
        if context.observer_initial_state == "own_offset":
            self.zeta0[:, :3] = context.offsets
        self.actions = ActionMap(context, p.action_mode, self.n, p.max_rate, p.rate_bandwidth)
        self.reset()

    def reset(self) -> None:
        self.zeta = self.zeta0.copy()
        self.actions.reset()
        self.signals: dict[str, np.ndarray] = {}

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The policy's actions ``(N, 4)`` for the team's observations ``(N, 18)``."""
        policy, p = self.policy, self.params
        if callable(getattr(policy, "predict", None)):
            actions, _ = policy.predict(obs, deterministic=p.deterministic)
        elif p.batched:
            actions = policy(obs)
        else:
            actions = [policy(o) for o in obs]
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.n, 4):
            raise ValueError(f"the policy returned actions shaped {actions.shape}, expected ({self.n}, 4)")
        return actions

    def step(self, t: float, meas, leader_state: np.ndarray) -> np.ndarray:
        rate = body_rates(meas.euler, meas.euler_rate)
        obs = observation(meas.p, meas.v, meas.euler, rate, self.zeta)
        commands = self.actions.commands(self.act(obs), rate)
        self.signals = {"zeta": self.zeta}
        self.zeta = self.integrator.step(self.zeta, leader_state)
        return commands
