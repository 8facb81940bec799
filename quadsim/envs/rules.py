"""The worlds' safety rule and reward, over ``(K, N)`` vehicles at once.

:func:`unsafe` is the rule of :mod:`quadsim.sim.safety` (docs/decisions.md D9b) on the current sample of
every world: below the floor, tilted beyond the limit for more than the hold, too far from the slot, too
fast; a world ends when any of its vehicles breaks it (its ``stop_kind`` that of the first, in team order).
:func:`rewards` is the reward of :class:`~quadsim.envs.config.RewardWeights`.
"""

from __future__ import annotations

import numpy as np

from quadsim.envs.config import RewardWeights
from quadsim.sim.safety import BELOW_FLOOR, KIND, SAFE, TILTED, TOO_FAR, TOO_FAST, SafetyLimits


def unsafe(limits: SafetyLimits, p, v, euler, slot_error, held) -> np.ndarray:
    """The rule's code per vehicle ``(K, N)`` (:data:`~quadsim.sim.safety.SAFE` where safe); ``held`` ``(K, N)`` counts in place.

    ``p``, ``v``, ``euler``, ``slot_error`` ``(K, N, 3)``: the true state and ``p − p_0 − δ_i``.
    """
    floor, cos_tilt, hold, err2, speed2 = limits.packed()
    code = np.full(held.shape, SAFE, dtype=np.int64)
    tilted = np.cos(euler[..., 0]) * np.cos(euler[..., 1]) < cos_tilt
    held[:] = np.where(tilted, held + 1, 0)
    too_fast = np.einsum("knj,knj->kn", v, v) > speed2
    code[too_fast] = TOO_FAST
    code[np.einsum("knj,knj->kn", slot_error, slot_error) > err2] = TOO_FAR
    code[held > hold] = TILTED
    code[p[..., 2] < floor] = BELOW_FLOOR
    return code


def stop_kinds(code: np.ndarray) -> list[str | None]:
    """Each world's ``stop_kind`` from :func:`unsafe`'s codes: that of its first unsafe vehicle, None if none."""
    first = np.argmax(code != SAFE, axis=1)
    picked = code[np.arange(code.shape[0]), first]
    return [None if c == SAFE else KIND[int(c)] for c in picked]


def tilt(euler: np.ndarray) -> np.ndarray:
    """``1 − cos φ cos θ`` (0 level, 1 on its side)."""
    return 1.0 - np.cos(euler[..., 0]) * np.cos(euler[..., 1])


def rewards(weights: RewardWeights, slot_error, euler, action, previous_action, terminated) -> tuple[np.ndarray, dict]:
    """The reward ``(K, L)`` of the learning vehicles and its terms (each ``(K, L)``, signed as they add up).

    ``slot_error``, ``euler`` ``(K, L, 3)``; ``action``, ``previous_action`` ``(K, L, 4)``; ``terminated`` ``(K,)``.
    """
    w = weights
    terms = {
        "alive": np.full(slot_error.shape[:2], w.alive),
        "slot": -w.slot * np.sqrt(np.einsum("klj,klj->kl", slot_error, slot_error)),
        "tilt": -w.tilt * tilt(euler),
        "action_rate": -w.action_rate * np.einsum("klj,klj->kl", action - previous_action, action - previous_action),
        "crash": -w.crash * np.broadcast_to(terminated[:, None], slot_error.shape[:2]).astype(float),
    }
    total = terms["alive"] + terms["slot"] + terms["tilt"] + terms["action_rate"] + terms["crash"]
    return total, terms
