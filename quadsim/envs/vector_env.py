"""The vectorised env: K worlds of :class:`~quadsim.envs.worlds.Worlds` stepped together, one process.

A ``gymnasium.vector.VectorEnv`` with same-step autoreset: a world that terminates or truncates is
reset within the step that ended it, from its own generator; that step returns the new episode's first
observation and puts the last one in ``info["final_obs"]`` (``info["_final_obs"]`` marks which).
``reset(seed=s)`` seeds world ``k`` with ``s + k``, as K single envs reset with those seeds, so world ``k``
flies bit for bit what :class:`~quadsim.envs.formation_env.FormationHoverEnv` flies from seed ``s + k``.
"""

from __future__ import annotations

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from quadsim.envs.actions import ACTION_NAMES, OBSERVATION_NAMES
from quadsim.envs.config import EnvConfig
from quadsim.envs.formation_env import action_space, observation_space
from quadsim.envs.worlds import Worlds


class FormationHoverVectorEnv(VectorEnv):
    """``num_envs`` worlds of :class:`~quadsim.envs.formation_env.FormationHoverEnv`; keyword arguments are :class:`EnvConfig`'s."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, config: EnvConfig | None = None, render_mode: str | None = None, **kwargs):
        self.config = config if config is not None else EnvConfig.of(**kwargs)
        self.worlds = Worlds(self.config, num_envs)
        self.num_envs = int(num_envs)
        self.single_observation_space = observation_space()
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_names = OBSERVATION_NAMES
        self.action_names = ACTION_NAMES[self.config.action_mode]
        self.render_mode = render_mode

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + k for k in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs")
        for k, s in enumerate(seeds):
            rng, _ = seeding.np_random(s)
            self.worlds.reset_world(k, rng, options)
        return self.worlds.observations()[:, 0], {}

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.worlds.step(np.asarray(actions).reshape(self.num_envs, 1, 4))
        obs = obs[:, 0]
        done = terminated | truncated
        out = {"slot_error": info["slot_error"][:, 0], "_slot_error": np.ones(self.num_envs, dtype=bool)}
        if done.any():
            final = np.empty(self.num_envs, dtype=object)
            kinds = np.empty(self.num_envs, dtype=object)
            for k in np.flatnonzero(done):
                final[k] = obs[k].copy()
                kinds[k] = info["stop_kind"][k]
                self.worlds.reset_world(int(k), self.worlds.rngs[k])
            obs = self.worlds.observations()[:, 0]
            out.update(final_obs=final, _final_obs=done, stop_kind=kinds, _stop_kind=done)
        return obs, reward[:, 0], terminated, truncated, out
