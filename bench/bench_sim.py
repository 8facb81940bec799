"""Closed-loop speed: real-time factor and ratio to a bare ``mj_step`` loop, N = 3 and N = 30.

Prints a table; record the latest figures in the README with the machine they came from.
Usage: ``python bench/bench_sim.py [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from common import bare_step_rate_of, closed_loop_rate, machine  # noqa: E402

from quadsim.assembly.spec import rotor_forces  # noqa: E402
from quadsim.scenario import load_scenario, parse_scenario  # noqa: E402
from quadsim.sim.team import build_team  # noqa: E402


def ring_scenario(n: int, duration: float) -> dict:
    """N quadrotors on a circle, each listening to the previous one, quadrotor 1 pinned."""
    angles = 2 * np.pi * np.arange(n) / n
    radius = max(3.0, 0.6 * n / np.pi)
    offsets = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(n)], axis=1)
    adjacency = np.zeros((n, n))
    adjacency[np.arange(n), (np.arange(n) - 1) % n] = 1.0
    return {
        "name": f"ring{n}",
        "duration": duration,
        "team": {"initial_positions": (offsets + [0, 0, 0.5]).tolist()},
        "observer": {"initial_state": "own_offset"},
        "leader": {"initial_state": [0, 0, 0, 1.0, 0.5, 0.2]},
        "graph": {"adjacency": adjacency.tolist(), "pin_gains": [1.0] + [0.0] * (n - 1)},
        "formation": {"offsets": offsets.tolist()},
        "controller": {"name": "model_based"},
    }


def bare_step_rate(n: int, timestep: float, seconds: float, forces: bool = False, moving: bool = False) -> float:
    """Simulated seconds per wall second of ``mj_step`` alone on N paper airframes, hover commands
    (:func:`common.bare_step_rate_of`); ``forces``: the team compiled without rotor actuators;
    ``moving``: the bodies in motion, not at rest."""
    team = build_team("models/paper_quad/paper_quad.xml", n, timestep, actuators=not forces)
    return bare_step_rate_of(team, seconds, moving=moving)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {machine()}")
    rows = []
    # no faults: the paper faults make some controllers diverge, and a short run times nothing
    paper = load_scenario("scenarios/paper_triangle.yaml", ["controller.policy=model", "faults=[]"])
    cases = [
        (
            "paper_triangle N=3, model_based",
            paper.model_copy(update={"controller": paper.controller.model_copy(update={"name": "model_based"})}),
        ),
        ("paper_triangle N=3, ftc", paper),
        ("ring N=30, model_based", parse_scenario(ring_scenario(30, 10.0), "ring30")),
    ]
    for label, sc in cases:
        rtf = closed_loop_rate(sc, args.repeats)
        bare = bare_step_rate(sc.n_quads, sc.physics.timestep, 10.0, forces=rotor_forces(sc))
        rows.append((label, sc.physics.timestep, rtf, bare, bare / rtf))
    paper_plant = load_scenario(
        "scenarios/paper_triangle.yaml", ["controller.policy=model", "plant=paper", "controller.name=model_based", "faults=[]"]
    )
    plant_rate = closed_loop_rate(paper_plant, 1)
    rows.append(("paper plant N=3, model_based", paper_plant.physics.timestep, plant_rate, float("nan"), float("nan")))
    print(f"{'case':<34} {'physics':>8} {'closed loop':>12} {'bare mj_step':>13} {'bare/closed':>11}")
    for label, dt, rtf, bare, ratio in rows:
        print(f"{label:<34} {1 / dt:>6.0f}Hz {rtf:>10.1f}x {bare:>12.0f}x {ratio:>11.1f}")


if __name__ == "__main__":
    main()
