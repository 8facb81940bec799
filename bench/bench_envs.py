"""Env steps per second of quadsim.envs (docs/rl.md): 100 Hz env steps over 500 Hz physics.

One env (``FormationHoverEnv``) and ``--envs`` worlds in one vector env (``FormationHoverVectorEnv``), each
flying the paper's triangle (one learning vehicle, two on ``nominal`` with the model's policies), with
hover actions (zeros) and autoreset; the best of ``--repeats`` timings after a warm-up.  crazyflow's figures
(issue 28, measured on this machine's kind: ``ReachPosEnv``, 632 steps/s with 1 env, 25,100 with 64) are
printed beside ours; it is not installed here (it needs JAX).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import machine

CRAZYFLOW = {1: 632, 64: 25_100}


def rate(env, n_envs: int, steps: int, repeats: int) -> float:
    """Env steps per second (steps × envs over the wall time), best of ``repeats``."""
    action = np.zeros((n_envs, 4), np.float32) if n_envs > 1 else np.zeros(4, np.float32)
    env.reset(seed=0)
    for _ in range(50):  # warm-up: the kernels' first calls
        out = env.step(action)
        if n_envs == 1 and (out[2] or out[3]):
            env.reset()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            out = env.step(action)
            if n_envs == 1 and (out[2] or out[3]):
                env.reset()
        best = min(best, time.perf_counter() - start)
    return steps * n_envs / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from quadsim.envs.formation_env import FormationHoverEnv
    from quadsim.envs.vector_env import FormationHoverVectorEnv

    print(machine())
    print(f"{'envs':>5} {'env-steps/s':>12} {'crazyflow':>10} {'ratio':>6}")
    for n in (1, args.envs):
        env = FormationHoverEnv() if n == 1 else FormationHoverVectorEnv(num_envs=n)
        steps = args.steps if n == 1 else max(1, args.steps // 10)
        r = rate(env, n, steps, args.repeats)
        ref = CRAZYFLOW.get(n)
        print(f"{n:>5} {r:>12,.0f} {ref or '-':>10} {'' if ref is None else f'{r / ref:.1f}x':>6}")


if __name__ == "__main__":
    main()
