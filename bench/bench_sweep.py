"""Sweep throughput: points per second on a warm Dask cluster of 1 worker and of 2 workers.

The same small sweep each time: 8 points of a 4 s paper-scenario run on the MuJoCo plant
with the model's policies (nothing is learned), one fault on quadrotor 1, rotor 1 at
t = 1 s, its effectiveness swept.  Each cluster is started and its workers have imported
the simulator before the clock starts, so the figure is the steady rate of flying points
(start-up is printed apart).  The target is a ratio ≥ 1.8 on 2 cores.  A control flies
the same point in 1 and 2 plain processes (no Dask): on a machine that other work keeps
busy, that ratio is what any parallel sweep can reach, and the two ratios should agree.

Usage: ``python bench/bench_sweep.py [--points 8] [--duration 4] [--repeats 1] [--no-control]``.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")
# the workers re-import this script, and absl (through bench_sim) gives them a root log handler: no Dask INFO lines
os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")

from bench_sim import machine  # noqa: E402

from quadsim.experiments.sweep import run_sweep  # noqa: E402

PAPER = str(Path(__file__).resolve().parent.parent / "scenarios" / "paper_triangle.yaml")


def small_sweep(points: int, duration: float) -> dict:
    levels = [round(1.0 - 0.9 * k / max(points - 1, 1), 4) for k in range(points)]
    return {
        "name": "bench",
        "base": PAPER,
        "set": [
            "controller.policy=model",
            "controller.name=ftc",
            f"duration={duration}",
            "faults=[{quad: 1, rotor: 1, effectiveness: 1.0, time: 1.0}]",
        ],
        "axes": [{"path": "faults.1.effectiveness", "values": levels}],
    }


def _warm() -> None:
    import quadsim.run  # noqa: F401


def rate(workers: int, sweep: dict, repeats: int) -> tuple[float, float, float]:
    """(best points per second over the repeats, cluster start-up [s], mean wall time of a point [s]) on a warm
    cluster of ``workers``; a point's wall time that grows with the workers means they share a core with other work."""
    from dask.distributed import Client, LocalCluster

    start = time.perf_counter()
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
        env={"MUJOCO_GL": os.environ["MUJOCO_GL"]},
    )
    client = Client(cluster)
    client.run(_warm)
    startup = time.perf_counter() - start
    best, per_point = 0.0, math.inf
    try:
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as out:
                s = run_sweep(sweep, out, scheduler=cluster.scheduler_address, progress=False)
                assert s["done"] == s["points"] == s["run_now"], s["summary"]
                best = max(best, s["points_per_second"])
                per_point = min(per_point, sum(r["wall_time_s"] for r in s["rows"]) / len(s["rows"]))
    finally:
        client.close()
        cluster.close()
    return best, startup, per_point


def _fly_control(overrides: list[str], flights: int) -> float:
    """In a plain process: one warm-up flight, then ``flights`` flights; their wall time [s]."""
    from quadsim.run import fly
    from quadsim.scenario import load_scenario

    scenario = load_scenario(PAPER, overrides)
    fly(scenario)
    start = time.perf_counter()
    for _ in range(flights):
        fly(scenario)
    return time.perf_counter() - start


def control(processes: int, sweep: dict, flights: int) -> float:
    """Points per second of ``processes`` plain processes (no Dask) flying the same point: what the machine gives."""
    from concurrent.futures import ProcessPoolExecutor

    overrides = sweep["set"] + ["faults.1.effectiveness=0.5"]
    with ProcessPoolExecutor(processes) as pool:
        walls = list(pool.map(_fly_control, [overrides] * processes, [flights] * processes))
    return processes * flights / max(walls)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per point")
    ap.add_argument("--repeats", type=int, default=1, help="sweeps per cluster; the best rate counts")
    ap.add_argument(
        "--no-control",
        dest="control",
        action="store_false",
        help="skip the control: the same flights in 1 and 2 plain processes, the machine's own scaling",
    )
    args = ap.parse_args()
    sweep = small_sweep(args.points, args.duration)
    print(f"machine: {machine()}; load average {os.getloadavg()[0]:.2f}")
    print(f"sweep: {args.points} points of {args.duration:g} s (paper scenario, MuJoCo, controller.policy=model)")
    rates = {}
    for workers in (1, 2):
        rates[workers], startup, per_point = rate(workers, sweep, args.repeats)
        print(
            f"{workers} worker{'s' * (workers > 1)}: {rates[workers]:.3f} points/s, {per_point:.2f} s per point on a worker"
            f"  (cluster start-up {startup:.1f} s, not counted)"
        )
    if args.control:
        plain = {k: control(k, sweep, max(2, args.points // 2)) for k in (1, 2)}
        print(
            f"control, the same flights in plain processes (no Dask): 1 process {plain[1]:.3f} points/s, "
            f"2 processes {plain[2]:.3f} points/s, ratio {plain[2] / plain[1]:.2f}x (what this machine gives now)"
        )
    ratio = rates[2] / rates[1]
    print(f"ratio 2 workers / 1 worker: {ratio:.2f}x  (target >= 1.8x on 2 idle cores); load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
