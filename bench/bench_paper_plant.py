"""The paper plant's speed: µs per RK4 step on the numpy and numba backends, and the paper scenario's closed loop on it.

Plant alone: N quadrotors flying off hover, commands held for 5 steps per call as the loop
holds them (1 kHz physics, 200 Hz attitude loop), both attitude models, both backends timed
in this one run, best of ``--repeats``; plus ``measure()`` and ``check()`` per call.
Closed loop: 20 s of ``paper_triangle`` with ``plant=paper`` and the paper's faults at 4 s,
per controller, on the numba plant (and once on the numpy plant unless ``--no-numpy-loop``).
A run that diverges (``model_based`` has no fault compensation) is timed up to where it stopped.

Usage: ``python bench/bench_paper_plant.py [--repeats 3] [--quads 3 7 30] [--no-numpy-loop]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("QUADSIM_CACHE_DIR", str(REPO / ".cache" / "policies"))  # the learned policies the tests share
sys.path.insert(0, str(REPO / "tests"))  # the numpy plant is the tests' oracle (tests/oracles/paper_plant.py)

import numpy as np  # noqa: E402
from common import machine  # noqa: E402
from oracles.paper_plant import paper_plant  # noqa: E402

from quadsim.assembly import build  # noqa: E402
from quadsim.run import fly  # noqa: E402
from quadsim.scenario import load_scenario  # noqa: E402
from quadsim.sim.airframe import Airframe  # noqa: E402
from quadsim.sim.plants.base import TeamState  # noqa: E402
from quadsim.sim.plants.paper_plant import PaperPlant  # noqa: E402

AIRFRAME = Airframe.from_mjcf(REPO / "models" / "paper_quad" / "paper_quad.xml")
HOLD = 5  # physics steps per attitude step: 1 kHz / 200 Hz
CONTROLLERS = ("model_based", "ftc", "ftc_practical", "realloc")


def flying_plant(n: int, model: str, backend: str) -> tuple[PaperPlant, TeamState, np.ndarray]:
    """A plant with N quadrotors, a start tilted and turning, and rotor commands a little off hover."""
    rng = np.random.default_rng(0)
    plant = paper_plant(n, AIRFRAME, 1e-3, attitude_model=model, backend=backend)
    start = TeamState(*(rng.uniform(-0.2, 0.2, (n, 3)) for _ in range(4)))
    commands = AIRFRAME.hover_command / 4 * (1.0 + rng.uniform(-1e-3, 1e-3, (n, 4)))
    return plant, start, commands


def per_call(fn, calls: int, repeats: int, before=lambda: None) -> float:
    """Best wall time of one call of ``fn`` [s] over ``repeats`` batches of ``calls``, ``before()`` each batch."""
    best = np.inf
    for _ in range(repeats):
        before()
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def plant_figures(n: int, model: str, backend: str, repeats: int) -> dict[str, float]:
    """µs per RK4 step (in holds of 5), per measure(), per check(), and one attitude step's plant cost.

    Each batch starts from the same state and flies 0.5 s open loop (40 holds on numpy,
    100 on numba, 5 batches each repeat), so the team never tumbles into check()'s slow path.
    """
    plant, start, commands = flying_plant(n, model, backend)
    plant.reset(start)
    plant.step(commands, HOLD)  # the numba kernels compile (or load from the cache) here
    calls = 40 if backend == "numpy" else 100
    batches = repeats if backend == "numpy" else 5 * repeats
    step = per_call(lambda: plant.step(commands, HOLD), calls, batches, before=lambda: plant.reset(start)) / HOLD
    assert plant.check() is None
    measure = per_call(plant.measure, calls, batches)
    check = per_call(plant.check, calls, batches)
    # the loop calls measure() and sense() (= measure) once each, step(commands, 5) and check()
    attitude = HOLD * step + 2 * measure + check
    return {"step": step * 1e6, "measure": measure * 1e6, "check": check * 1e6, "attitude": attitude * 1e6}


def first_step_seconds() -> float:
    """Wall time of the first numba step in this process: compilation, or loading numba's disk cache."""
    plant, state, commands = flying_plant(2, "exact", "numba")
    plant.reset(state)
    start = time.perf_counter()
    plant.step(commands, 1)
    plant.check()
    return time.perf_counter() - start


def numpy_plants(original):
    """``build.build_plant`` with the paper plant on the numpy backend."""

    def build_plant(*args, **kwargs):
        plant = original(*args, **kwargs)
        if isinstance(plant, PaperPlant):
            plant = paper_plant(plant.n_quads, plant.airframe, plant.timestep, plant.faults, plant.attitude_model, backend="numpy")
        return plant

    return build_plant


def closed_loop(controller: str, repeats: int, backend: str = "numba") -> tuple[float, float, bool, dict]:
    """(× real time, simulated seconds, diverged, log) of the best of ``repeats`` runs of the paper scenario on the paper plant."""
    scenario = load_scenario(REPO / "scenarios" / "paper_triangle.yaml", ["plant=paper", f"controller.name={controller}", "duration=20"])
    original = build.build_plant
    if backend == "numpy":
        build.build_plant = numpy_plants(original)
    try:
        best, simulated, diverged = np.inf, 0.0, False
        for _ in range(repeats):
            result = fly(scenario)
            simulated = float(result.log["t"][-1])
            diverged = result.diverged
            best = min(best, result.wall_time)
    finally:
        build.build_plant = original
    return simulated / best, simulated, diverged, result.log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quads", type=int, nargs="+", default=[3])
    ap.add_argument("--no-numpy-loop", action="store_true", help="skip the closed loop on the numpy plant (slow)")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print(f"first numba step in this process (compile or cache load): {first_step_seconds():.2f} s\n")

    print("plant alone, RK4 at 1 kHz, commands held 5 steps per call")
    head = f"{'N':>3} {'model':<9} {'numpy µs/step':>14} {'numba µs/step':>14} {'ratio':>6}"
    print(f"{head} {'measure µs':>11} {'check µs':>9} {'per att. step µs':>17} {'plant × real time':>18}")
    for n in args.quads:
        for model in ("constant", "exact"):
            ref = plant_figures(n, model, "numpy", args.repeats)
            fast = plant_figures(n, model, "numba", args.repeats)
            rtf = HOLD * 1e3 / fast["attitude"]  # 5 ms simulated per attitude step
            print(
                f"{n:>3} {model:<9} {ref['step']:>14.1f} {fast['step']:>14.2f} {ref['step'] / fast['step']:>5.0f}x"
                f" {fast['measure']:>11.1f} {fast['check']:>9.1f} {fast['attitude']:>17.1f} {rtf:>17.0f}x"
            )
    print("  (measure, check, per attitude step = 5 steps + 2 measure + 1 check: numba backend)\n")

    print("closed loop: paper_triangle, plant=paper (constant J), faults at 4 s, 20 s, best of", args.repeats)
    print(f"{'controller':<14} {'numba plant':>12} {'numpy plant':>12} {'simulated':>10} {'max |Δ state| numba − numpy':>28}")
    for controller in CONTROLLERS:
        rtf, simulated, diverged, log = closed_loop(controller, args.repeats)
        ref, gap = float("nan"), float("nan")
        if not args.no_numpy_loop:
            ref, ref_simulated, _, ref_log = closed_loop(controller, 1, backend="numpy")
            if ref_simulated == simulated:
                gap = max(float(np.abs(log[k] - ref_log[k]).max()) for k in ("p", "v", "euler", "euler_rate"))
        note = " (diverged)" if diverged else ""
        print(f"{controller:<14} {rtf:>11.1f}x {ref:>11.1f}x {simulated:>9.2f}s {gap:>28.1e}{note}")


if __name__ == "__main__":
    main()
