"""Wall time of learning every policy of the paper scenario, on each plant (no cache).

Prints data lengths, iteration counts and the split between flying and least squares.
Usage: ``python bench/bench_learn.py [--plants mujoco,paper]``.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from bench_sim import machine  # noqa: E402

from quadsim.learning.learn import learn  # noqa: E402
from quadsim.scenario import load_scenario  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--plants", default="mujoco,paper")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print(
        f"{'plant':<7} {'total':>7} {'att. flight':>11} {'pos. flight':>11} {'LS':>6}  "
        "data (intervals × samples)        iterations (att/pos)  worst rel. error (att/pos)"
    )
    for plant in args.plants.split(","):
        scenario = load_scenario("scenarios/paper_triangle.yaml", [f"plant={plant}"])
        _, report, _ = learn(scenario)
        t = report["timing_s"]
        d = report["data"]
        att, pos = d["attitude"], d["position"]
        data = f"att {att['intervals']}×{att['samples_per_interval']}, pos {pos['intervals']}×{pos['samples_per_interval']}"
        its = "/".join(f"{q['attitude']['iterations']},{q['position']['iterations']}" for q in report["quads"])
        worst = (
            max(q["attitude"]["relative_error"] for q in report["quads"]),
            max(q["position"]["relative_error"] for q in report["quads"]),
        )
        print(
            f"{plant:<7} {t['total']:>6.1f}s {t['attitude_flight']:>10.1f}s {t['position_flight']:>10.1f}s {t['least_squares']:>5.2f}s"
            f"  {data:<32} {its:<21} {worst[0]:.4f} / {worst[1]:.4f}"
        )


if __name__ == "__main__":
    main()
