"""The single-agent Gymnasium env: one learning vehicle in a formation, the others on a built-in controller.

One world of :class:`~quadsim.envs.worlds.Worlds`.  Spaces: the observation ``Box(18,)`` of
:data:`~quadsim.envs.actions.OBSERVATION_NAMES` (float32, unbounded), the action ``Box(4,)`` in
``[-1, 1]`` (:mod:`quadsim.envs.actions`).  ``reset(seed=…, options={"faults": [...]})`` sets the
episode's faults (``{quad, rotor, effectiveness, time}``, 1-based, s; ``[]`` none) instead of drawing them.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from quadsim.envs.actions import ACTION_NAMES, OBSERVATION_NAMES
from quadsim.envs.config import EnvConfig
from quadsim.envs.worlds import Worlds


def observation_space(size: int = len(OBSERVATION_NAMES)) -> spaces.Box:
    """The unbounded float32 observation box."""
    return spaces.Box(-np.inf, np.inf, (size,), np.float32)


def action_space() -> spaces.Box:
    """The normalised action box ``[-1, 1]⁴``."""
    return spaces.Box(-1.0, 1.0, (4,), np.float32)


def world_info(worlds: Worlds, k: int, info: dict | None = None) -> dict:
    """What a world's step tells beyond the reward: its terms, the slot error, its faults, how it stopped."""
    out = {"faults": [{"quad": q + 1, "rotor": r + 1, "effectiveness": e, "time": s * worlds.dt} for q, r, e, s in worlds.faults[k]]}
    if info is not None:
        out["reward_terms"] = {name: float(v[k, 0]) for name, v in info["reward_terms"].items()}
        out["slot_error"] = float(info["slot_error"][k, 0])
        out["stop_kind"] = info["stop_kind"][k]
    return out


class FormationHoverEnv(gym.Env):
    """Hold a slot of the formation, through a rotor fault (docs/rl.md); keyword arguments are :class:`EnvConfig`'s."""

    metadata = {"render_modes": [], "render_fps": 100}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **kwargs):
        self.config = config if config is not None else EnvConfig.of(**kwargs)
        self.worlds = Worlds(self.config, 1)
        self.observation_space = observation_space()
        self.action_space = action_space()
        self.observation_names = OBSERVATION_NAMES
        self.action_names = ACTION_NAMES[self.config.action_mode]
        self.metadata = {**self.metadata, "render_fps": self.config.control_rate}
        self.render_mode = render_mode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.worlds.reset_world(0, self.np_random, options)
        return self.worlds.observations()[0, 0], world_info(self.worlds, 0)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.worlds.step(np.asarray(action)[None, None])
        return obs[0, 0], float(reward[0, 0]), bool(terminated[0]), bool(truncated[0]), world_info(self.worlds, 0, info)
