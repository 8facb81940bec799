"""A hand-written policy in the envs' action space (docs/rl.md): a PD on the slot error, a P on the angles.

``hover_pd(obs) -> action`` takes one vehicle's observation (``quadsim.envs.actions.OBSERVATION_NAMES``:
p, v, Θ, ω, ς) and returns ``[thrust, rate_p, rate_q, rate_r]`` in ``[-1, 1]`` for ``action_mode: rates``
with the default ``max_rate``.  It flies as a plug-in controller through the adapter::

    quadsim run paper_triangle --set controller.name=quadsim.envs.policy_controller:PolicyController \\
        --set 'controller.params={policy: "examples.hover_policy:hover_pd"}'
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.81
MAX_RATE = np.array([4.0, 4.0, 2.0])  # rad/s, the env's default max_rate


def hover_pd(obs, kp: float = 1.5, kd: float = 2.0, k_angle: float = 6.0, max_tilt: float = 0.5) -> np.ndarray:
    """The action for one observation: desired acceleration → tilt and thrust → body rates."""
    obs = np.asarray(obs, dtype=float)
    p, v, euler, zeta_p, zeta_v = obs[0:3], obs[3:6], obs[6:9], obs[12:15], obs[15:18]
    acc = kp * (zeta_p - p) + kd * (zeta_v - v)
    pitch_ref = np.clip(acc[0] / GRAVITY, -max_tilt, max_tilt)  # R e3 ≈ [θ, −φ, 1] at yaw 0
    roll_ref = np.clip(-acc[1] / GRAVITY, -max_tilt, max_tilt)
    thrust = (1.0 + acc[2] / GRAVITY) / (np.cos(euler[0]) * np.cos(euler[1])) - 1.0
    rates = k_angle * (np.array([roll_ref, pitch_ref, 0.0]) - euler)
    return np.clip(np.concatenate([[thrust], rates / MAX_RATE]), -1.0, 1.0)
