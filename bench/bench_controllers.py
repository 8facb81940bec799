"""Per-controller speed of the paper scenario against a bare ``mj_step`` of the same model, one process.

For each controller (``ftc``, ``ftc_practical``, ``realloc``, ``model_based``, ``nominal``) and
plant (MuJoCo, the paper's model), the 20 s paper scenario with its faults is flown with the
compiled chains (``fused``: on MuJoCo the whole loop compiled, ``quadsim.sim.compiled_loop``;
``chains``: the same chains called from the Python loop) and with the numpy reference path
(``reference``); the real-time
factor is simulated seconds per wall second of the loop (a run that diverges counts the
seconds it flew).  The bare loop is ``mj_step`` alone on the scenario's composed team
(:func:`quadsim.sim.team.build_team`) at hover commands, timed in turns with each row's fused
runs, so the ratio bare/fused is what the closed loop costs on top of the physics on this machine.
Best of ``--repeats`` (the machine may be shared and noisy).

Usage: ``python bench/bench_controllers.py [--repeats 3] [--duration 20]``.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from common import bare_step_rate_of, machine  # noqa: E402

from quadsim.assembly import build  # noqa: E402
from quadsim.assembly.spec import rotor_forces, run_spec  # noqa: E402
from quadsim.run import fly, resolve_policies  # noqa: E402
from quadsim.scenario import load_scenario  # noqa: E402
from quadsim.sim.team import build_team  # noqa: E402

CONTROLLERS = ("ftc", "ftc_practical", "realloc", "model_based", "nominal")


def bare_rate(scenario, seconds: float, repeats: int) -> float:
    """Simulated seconds per wall second of ``mj_step`` alone on the scenario's team at hover commands."""
    ph = scenario.physics
    team = build_team(
        scenario.airframe_path, scenario.n_quads, ph.timestep, ph.contacts, ph.integrator, actuators=not rotor_forces(scenario)
    )
    return bare_step_rate_of(team, seconds, repeats)


def closed_rate(scenario, policies, fused: bool, repeats: int, compiled: bool = True) -> tuple[float, bool]:
    """Best real-time factor of ``repeats`` runs, and whether the run diverged."""
    best, diverged = 0.0, False
    for _ in range(repeats):
        controller = build.build_controller(run_spec(scenario), policies)
        controller.fused = fused and controller.fused
        result = fly(scenario, policies=policies, controller=controller, compiled=compiled)
        flown = float(result.log["t"][-1])
        best, diverged = max(best, flown / result.wall_time), result.diverged
    return best, diverged


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    args = ap.parse_args()
    print(f"machine: {machine()}")
    base = load_scenario("scenarios/paper_triangle.yaml", [f"duration={args.duration}"])
    hz = 1 / base.physics.timestep
    print(f"bare: mj_step alone on the paper team (N={base.n_quads}, {hz:.0f} Hz), timed in turns with each fused row")
    cols = f"{'reference':>10} {'chains':>8} {'fused':>8} {'speed-up':>9} {'bare':>8} {'bare/fused':>11}"
    print(f"{'plant':<7} {'controller':<14} {cols}  note")
    for plant in ("mujoco", "paper"):
        for name in args.controllers.split(","):
            sc = load_scenario("scenarios/paper_triangle.yaml", [f"plant={plant}", f"controller.name={name}", f"duration={args.duration}"])
            policies = resolve_policies(sc)
            fly(sc.model_copy(update={"duration": 0.1}), policies=policies)  # compile / load the kernels
            ref, _ = closed_rate(sc, policies, False, args.repeats)
            fused = chains = bare = 0.0
            for _ in range(args.repeats):  # in turns: a load that comes and goes falls on all alike
                rate, diverged = closed_rate(sc, policies, True, 1)
                fused, bare = max(fused, rate), max(bare, bare_rate(base, 3.0, 1))
                if plant == "mujoco":
                    chains = max(chains, closed_rate(sc, policies, True, 1, compiled=False)[0])
            note = "diverges after the faults (rate over the seconds flown)" if diverged else ""
            print(
                f"{plant:<7} {name:<14} {ref:>9.1f}x {(f'{chains:.1f}x' if chains else '—'):>8} "
                f"{fused:>7.1f}x {fused / ref:>8.2f}x {bare:>7.1f}x {bare / fused:>10.2f}   {note}",
                flush=True,
            )


if __name__ == "__main__":
    main()
