"""The whole team as a PettingZoo ``ParallelEnv``: every quadrotor an agent (``quad_1`` … ``quad_N``).

One world of :class:`~quadsim.envs.worlds.Worlds` with every vehicle learning.  Agent ``i`` sees what its
flight computer has: its own sensors and observer state (the 18 entries of
:data:`~quadsim.envs.actions.OBSERVATION_NAMES`) and the messages of the neighbours it hears on the graph
(``w_ij > 0``, row i of the adjacency): their observer states ς_j (6 each), in the order of ``j``, zeros
past its own number of neighbours up to the team's largest.  Its action and reward are those of the
single-agent env.  When the safety rule stops the world (any vehicle) every agent is terminated.
"""

from __future__ import annotations

import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from quadsim.envs.actions import OBSERVATION_NAMES
from quadsim.envs.config import EnvConfig, env_spec
from quadsim.envs.formation_env import action_space, observation_space
from quadsim.envs.worlds import Worlds


def neighbours(adjacency: np.ndarray) -> np.ndarray:
    """``(N, D)`` the neighbours each vehicle hears (0-based, ascending), ``-1`` past its own; D the largest degree."""
    heard = [np.flatnonzero(row > 0) for row in np.asarray(adjacency)]
    width = max(1, max(len(h) for h in heard))
    out = np.full((len(heard), width), -1, dtype=np.int64)
    for i, h in enumerate(heard):
        out[i, : len(h)] = h
    return out


class FormationTeamEnv(ParallelEnv):
    """Every vehicle of the formation learns; keyword arguments are :class:`EnvConfig`'s (``learner`` unused)."""

    metadata = {"name": "quadsim_formation_team_v0", "render_modes": []}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **kwargs):
        self.config = config if config is not None else EnvConfig.of(**kwargs)
        _, spec = env_spec(self.config)
        n = spec.n_quads
        self.worlds = Worlds(self.config, 1, learners=tuple(range(1, n + 1)))
        self.possible_agents = [f"quad_{i + 1}" for i in range(n)]
        self.agents: list[str] = []
        self.heard = neighbours(spec.adjacency)
        self._obs_space = observation_space(len(OBSERVATION_NAMES) + 6 * self.heard.shape[1])
        self._act_space = action_space()
        self._rng: np.random.Generator | None = None
        self.render_mode = render_mode

    def observation_space(self, agent: str):
        return self._obs_space

    def action_space(self, agent: str):
        return self._act_space

    def _observations(self) -> dict[str, np.ndarray]:
        own = self.worlds.observations()[0]  # (N, 18)
        zeta = self.worlds.zeta()[0]
        msgs = np.where(self.heard[..., None] >= 0, zeta[np.maximum(self.heard, 0)], 0.0).reshape(len(own), -1)
        obs = np.concatenate([own, np.nan_to_num(msgs).astype(np.float32)], axis=1)
        return {a: obs[i] for i, a in enumerate(self.possible_agents) if a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._rng is None:
            self._rng, _ = seeding.np_random(seed)
        self.worlds.reset_world(0, self._rng, options)
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        a = np.zeros((1, len(self.possible_agents), 4))
        for i, agent in enumerate(self.possible_agents):
            if agent in actions:
                a[0, i] = actions[agent]
        _, reward, terminated, truncated, info = self.worlds.step(a)
        obs = self._observations()
        agents = self.agents
        rewards = {ag: float(reward[0, i]) for i, ag in enumerate(self.possible_agents) if ag in agents}
        terms = {ag: bool(terminated[0]) for ag in agents}
        truncs = {ag: bool(truncated[0]) for ag in agents}
        infos = {ag: {"slot_error": float(info["slot_error"][0, i]), "stop_kind": info["stop_kind"][0]} for i, ag in enumerate(agents)}
        if terminated[0] or truncated[0]:
            self.agents = []
        return obs, rewards, terms, truncs, infos
