"""Large teams at crazyflow's rates: quadsim's closed loop, a bare ``mj_step`` and crazyflow, N = 3 … 300, in one run.

A ring formation (``bench_sim.ring_scenario``), controller ``model_based`` on the model's
policies, no faults; physics 500 Hz, attitude 500 Hz, position 100 Hz (crazyflow's defaults).
Per N it prints:

- the closed loop's real-time factor, rotors as ``physics.actuation: auto`` chooses (forces
  in the free joints' ``qfrc_applied`` from ``FORCES_FROM_N`` up) and as site actuators, the loop
  compiled whole (``quadsim.sim.compiled_loop``, what a run flies here); and the same with the
  Python loop around the compiled kernels (``compiled=False``; the same log to the bit);
- a bare ``mj_step`` loop on the same team compiled for physics alone: N free airframes, the
  hover force written into ``qfrc_applied`` from numpy before every step, as the plant writes
  the rotor forces (the floor of this design on one core), the bodies at rest and, as the
  formation flies, in motion (``common.bare_step_rate_of``'s ``moving``: MuJoCo's step costs
  more for moving bodies); ``closed/bare`` is the closed loop's share of each;
- the time ``build_team`` takes (and, with ``--old-builder``, dm_control attaching every copy);
- crazyflow 0.4 (JAX on the CPU, after JIT warm-up) flying the same N in formation with its own
  Mellinger state controller at the same rates, timed in a subprocess in its own virtualenv:
  per 100 Hz period one state command and ``sim.step(5)`` (its intended use), and, for
  reference, one Python call per physics step as quadsim's loop makes at these rates; the best
  of ``--repeats`` flights, as for quadsim;

then the exponent of the cost per simulated second against N (log-log least squares).
``--crossover`` also prints the plant-only cost per physics step of both rotor paths for small N
(how ``FORCES_FROM_N`` was chosen).

Usage: ``python bench/bench_teams.py [--n 3 30 100 300] [--repeats 3] [--rounds 1] [--with-crazyflow |
--crazyflow-python PATH] [--old-builder] [--crossover]``.  ``--rounds R`` measures it all R times
and adds, per N, the median and range of each ratio: on a noisy machine one run is one draw.
``--with-crazyflow`` creates ``.cache/crazyflow-venv`` (git-ignored) with
``pip install crazyflow==0.4.0`` unless it is there already.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from bench_sim import bare_step_rate, ring_scenario  # noqa: E402
from common import closed_loop_rate, machine  # noqa: E402

from quadsim.assembly.spec import FORCES_FROM_N, rotor_forces  # noqa: E402
from quadsim.scenario import parse_scenario  # noqa: E402
from quadsim.sim.plants.base import TeamState  # noqa: E402
from quadsim.sim.plants.mujoco_plant import MujocoPlant  # noqa: E402
from quadsim.sim.team import build_team, compose_team_mjcf  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
AIRFRAME = REPO / "models" / "paper_quad" / "paper_quad.xml"
PHYSICS_HZ, ATTITUDE_HZ, POSITION_HZ = 500, 500, 100
CRAZYFLOW = "crazyflow==0.4.0"
CRAZYFLOW_VENV = REPO / ".cache" / "crazyflow-venv"

#: the crazyflow side, run by crazyflow's own Python: argv[1] is JSON {n, freq, state_freq, attitude_freq, durations, repeats};
#: its rate is the best of ``repeats`` timed flights, as quadsim's is
DRIVER = r"""
import json, sys, time
import numpy as np
import jax
from importlib.metadata import version
from crazyflow.sim import Sim

a = json.loads(sys.argv[1])
spc = a["freq"] // a["state_freq"]
lead = np.array([1.0, 0.5, 0.2])  # the leader's velocity in bench_sim's ring [m/s]
results = {}
for n, duration in zip(a["n"], a["durations"]):
    t0 = time.perf_counter()
    sim = Sim(n_worlds=1, n_drones=n, control="state", freq=a["freq"], state_freq=a["state_freq"],
              attitude_freq=a["attitude_freq"], device="cpu")
    build = time.perf_counter() - t0
    sim.reset()
    # the formation: every drone's start (crazyflow's grid) 0.5 m up, moving with the leader;
    # state command [pos, vel, acc, quat xyzw, body rates]
    slot = np.asarray(sim.data.states.pos)[0] + [0.0, 0.0, 0.5]
    cmd = np.zeros((1, n, 16))
    cmd[..., 12] = 1.0
    cmd[0, :, 3:6] = lead

    def fly(periods, k0, per_step):
        for k in range(k0, k0 + periods):
            cmd[0, :, :3] = slot + lead * k / a["state_freq"]
            sim.state_control(cmd)
            if per_step:
                for _ in range(spc):
                    sim.step(1)
                    jax.block_until_ready(sim.data)
            else:
                sim.step(spc)
                jax.block_until_ready(sim.data)

    t0 = time.perf_counter()
    fly(2, 0, False)
    fly(1, 2, True)  # both step(spc) and step(1) compiled
    jit = time.perf_counter() - t0
    periods = int(round(duration * a["state_freq"]))
    rtf, k = 0.0, 3
    for _ in range(a["repeats"]):
        t0 = time.perf_counter()
        fly(periods, k, False)
        rtf = max(rtf, duration / (time.perf_counter() - t0))
        k += periods
    error = float(np.abs(np.asarray(sim.data.states.pos)[0] - cmd[0, :, :3]).max())
    short = max(1, periods // 5)
    t0 = time.perf_counter()
    fly(short, k, True)
    rtf_step = short / a["state_freq"] / (time.perf_counter() - t0)
    results[n] = {"rtf": rtf, "rtf_per_step": rtf_step, "build_s": build, "jit_s": jit, "tracking_error_m": error}
    print(json.dumps({n: results[n]}), file=sys.stderr, flush=True)
print(json.dumps({"crazyflow": version("crazyflow"), "jax": jax.__version__, "results": results}))
"""


def team_scenario(n: int, duration: float, actuation: str = "auto"):
    """``bench_sim``'s ring of N at crazyflow's rates, the model's policies (no learning)."""
    data = ring_scenario(n, duration)
    data["controller"] = {"name": "model_based", "policy": "model"}
    data["physics"] = {"timestep": 1.0 / PHYSICS_HZ, "actuation": actuation}
    data["rates"] = {"attitude": float(ATTITUDE_HZ), "position": float(POSITION_HZ)}
    return parse_scenario(data, f"ring{n}")


def duration_for(n: int) -> float:
    """Simulated seconds per timing: a few wall seconds at the speeds measured here."""
    return 10.0 if n <= 30 else 4.0 if n <= 100 else 2.0


def build_time(n: int, actuators: bool, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        build_team(AIRFRAME, n, 1.0 / PHYSICS_HZ, actuators=actuators)
        best = min(best, time.perf_counter() - start)
    return best


def old_build_time(n: int) -> float:
    """dm_control attaching all N copies and MuJoCo compiling the result: the builder before replication."""
    start = time.perf_counter()
    root = compose_team_mjcf(AIRFRAME, n, 1.0 / PHYSICS_HZ)
    mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    return time.perf_counter() - start


def crazyflow_python(args) -> str | None:
    """The Python that has crazyflow: the one given, or ``.cache/crazyflow-venv`` (created on request)."""
    if args.crazyflow_python:
        return args.crazyflow_python
    if not args.with_crazyflow:
        return None
    python = CRAZYFLOW_VENV / "bin" / "python"
    if not python.exists() or subprocess.run([str(python), "-c", "import crazyflow"], capture_output=True).returncode != 0:
        print(f"creating {CRAZYFLOW_VENV} with {CRAZYFLOW} (a few minutes) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(CRAZYFLOW_VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", CRAZYFLOW], check=True)
    return str(python)


def run_crazyflow(python: str, ns: list[int], repeats: int) -> dict:
    """Crazyflow's speeds per N (best of ``repeats`` flights), from :data:`DRIVER` in a subprocess."""
    request = {"n": ns, "durations": [duration_for(n) for n in ns], "freq": PHYSICS_HZ, "state_freq": POSITION_HZ, "repeats": repeats}
    request["attitude_freq"] = ATTITUDE_HZ
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    done = subprocess.run([python, "-c", DRIVER, json.dumps(request)], capture_output=True, text=True, env=env, timeout=3600)
    if done.returncode != 0:
        raise SystemExit(f"crazyflow driver failed:\n{done.stderr[-3000:]}")
    out = json.loads(done.stdout.strip().splitlines()[-1])
    out["results"] = {int(k): v for k, v in out["results"].items()}
    return out


def exponent(ns, rates) -> float:
    """Slope of log(cost per simulated second) against log N, least squares."""
    ns, rates = np.asarray(ns, float), np.asarray(rates, float)
    ok = np.isfinite(rates)
    return float(np.polyfit(np.log(ns[ok]), np.log(1.0 / rates[ok]), 1)[0]) if ok.sum() >= 2 else float("nan")


def plant_step_costs(n: int, timestep: float, steps_per_call: int, repeats: int = 7) -> tuple[float, float]:
    """Seconds per physics step of ``MujocoPlant.step`` alone (hover commands), site actuators and rotor forces.

    The two are timed in turns and the best of ``repeats`` counts, so a load on the machine
    that comes and goes falls on both alike.
    """
    plants = [MujocoPlant(build_team(AIRFRAME, n, timestep, actuators=a)) for a in (True, False)]
    z = np.zeros((n, 3))
    for plant in plants:
        plant.reset(TeamState(np.c_[np.arange(n), z[:, :2]], z, z, z))
    cmd = np.full((n, 4), 9.81 / 4)
    calls = max(100, 3000 // (n * steps_per_call))
    best = [np.inf, np.inf]
    for _ in range(repeats):
        for i, plant in enumerate(plants):
            start = time.perf_counter()
            for _ in range(calls):
                plant.step(cmd, steps_per_call)
            best[i] = min(best[i], (time.perf_counter() - start) / (calls * steps_per_call))
    return best[0], best[1]


def crossover() -> None:
    print("\nrotor paths, plant alone (µs per physics step; site actuators / forces in qfrc_applied):")
    for timestep, per_call in ((0.001, 5), (0.002, 1)):
        print(f"  physics {1 / timestep:.0f} Hz, {per_call} physics step(s) per control step")
        for n in (1, 2, 3, 4, 5, 6, 8, 10, 16, 30):
            a, f = plant_step_costs(n, timestep, per_call)
            print(f"    N = {n:3d}: {a * 1e6:7.1f} / {f * 1e6:7.1f}   actuators/forces = {a / f:4.2f}")


def fmt(x: float, spec: str = ".1f", suffix: str = "x") -> str:
    """``x`` as ``spec`` (two decimals below 1 for the default), "—" for NaN."""
    if not np.isfinite(x):
        return "—"
    return f"{x:{'.2f' if spec == '.1f' and abs(x) < 1 else spec}}{suffix}"


def measure_round(ns: list[int], args, python: str | None, cf_out: dict | None) -> list[tuple]:
    """One pass over the team sizes: per N, crazyflow (best of ``--repeats``), then quadsim's
    closed loop and bare step in turns (best of each), so a load on this shared machine that comes
    and goes falls on all three alike.  One row per N."""
    rows = []
    for n in ns:
        if python:
            one = run_crazyflow(python, [n], args.repeats)
            cf_out.update({k: v for k, v in one.items() if k != "results"})
            cf_out["results"][n] = one["results"][n]
        dur = duration_for(n)
        auto = team_scenario(n, dur)
        rtf_auto = rtf_py = bare = moving = 0.0
        for _ in range(args.repeats):
            rtf_auto = max(rtf_auto, closed_loop_rate(auto, 1))
            rtf_py = max(rtf_py, closed_loop_rate(auto, 1, compiled=False))
            bare = max(bare, bare_step_rate(n, 1.0 / PHYSICS_HZ, min(dur, 4.0), forces=True))
            moving = max(moving, bare_step_rate(n, 1.0 / PHYSICS_HZ, min(dur, 4.0), forces=True, moving=True))
        rtf_act = rtf_auto if not rotor_forces(auto) else closed_loop_rate(team_scenario(n, dur, "actuators"), 1)
        build = build_time(n, actuators=not rotor_forces(auto))
        old = old_build_time(n) if args.old_builder and n <= 100 else float("nan")
        c = cf_out["results"][n] if cf_out else {}
        rows.append((n, rtf_auto, rtf_act, bare, build, old, c.get("rtf", np.nan), c.get("rtf_per_step", np.nan), c, rtf_py, moving))
        print(f"  N = {n}: done", file=sys.stderr, flush=True)
    return rows


def print_round(rows: list[tuple], ns: list[int], cf_out: dict | None) -> None:
    """The table of one round, crazyflow's details, and the fitted exponents."""
    head = (
        f"{'N':>4} {'closed loop':>12} {'(actuators)':>12} {'(Python loop)':>14} {'bare mj_step':>13} {'closed/bare':>12} "
        f"{'(in motion)':>12} {'closed/bare':>12} "
        f"{'build':>8} "
        f"{'(dm_control)':>13} {'crazyflow':>10} {'(per step)':>11} {'quadsim/crazyflow':>18}"
    )
    print(head)
    for n, auto, act, bare, build, old, cf_rtf, cf_step, _, py, moving in rows:
        print(
            f"{n:>4} {fmt(auto):>12} {fmt(act):>12} {fmt(py):>14} {fmt(bare):>13} {fmt(auto / bare, '.2f', ''):>12} "
            f"{fmt(moving):>12} {fmt(auto / moving, '.2f', ''):>12} "
            f"{fmt(build, '.2f', ' s'):>8} "
            f"{fmt(old, '.1f', ' s'):>13} {fmt(cf_rtf):>10} {fmt(cf_step, '.2f'):>11} {fmt(auto / cf_rtf, '.2f', ''):>18}"
        )
    print("(× real time; closed loop: compiled whole, (Python loop): the same steps from Python; bare mj_step: bodies at rest, "
          "(in motion): moving and turning; build: build_team, best of 3; "
          "crazyflow: one state command and sim.step(5) per 100 Hz period, (per step): one sim.step(1) call per physics step)")  # fmt: skip
    if cf_out:
        errs = ", ".join(f"N={n}: {r['tracking_error_m']:.2f} m" for n, r in cf_out["results"].items())
        jits = ", ".join(f"N={n}: {r['build_s'] + r['jit_s']:.0f} s" for n, r in cf_out["results"].items())
        print(f"crazyflow {cf_out['crazyflow']}, jax {cf_out['jax']}; formation tracking error at the end: {errs}; build + JIT: {jits}")
    series = {
        "closed loop (auto)": [r[1] for r in rows],
        "closed loop (actuators)": [r[2] for r in rows],
        "Python loop": [r[9] for r in rows],
        "bare mj_step": [r[3] for r in rows],
        "bare, in motion": [r[10] for r in rows],
        "crazyflow": [r[6] for r in rows],
    }
    fits = ", ".join(f"{name} {exponent(ns, rates):.2f}" for name, rates in series.items())
    print(f"exponent of the cost per simulated second vs N, N = {ns[0]}..{ns[-1]} (log-log least squares): {fits}")


def print_spread(rounds: list[list[tuple]]) -> None:
    """Per N, the median and range over the rounds of closed / bare and of quadsim / crazyflow."""
    print(f"over {len(rounds)} rounds (median, min–max):")
    for i, n in enumerate(r[0] for r in rounds[0]):
        closed = np.array([rows[i][1] for rows in rounds])
        bare = np.array([rows[i][3] for rows in rounds])
        moving = np.array([rows[i][10] for rows in rounds])
        cf = np.array([rows[i][6] for rows in rounds])
        py = np.array([rows[i][9] for rows in rounds])
        parts = []
        ratios = (
            ("closed/bare", closed / bare), ("closed/bare in motion", closed / moving), ("quadsim/crazyflow", closed / cf),
            ("compiled/Python loop", closed / py),
        )  # fmt: skip
        for label, x in ratios:
            if np.isfinite(x).all():
                parts.append(f"{label} {np.median(x):.2f} ({x.min():.2f}–{x.max():.2f})")
        print(f"  N = {n:>3}: " + ", ".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[3, 30, 100, 300], help="team sizes")
    ap.add_argument(
        "--repeats", type=int, default=3, help="runs per N of crazyflow, and of quadsim's closed loop and bare step in turns (best counts)"
    )
    ap.add_argument("--rounds", type=int, default=1, help="passes over the team sizes; more than one adds each ratio's median and range")
    cf = ap.add_mutually_exclusive_group()
    cf.add_argument("--with-crazyflow", action="store_true", help=f"time crazyflow too, in {CRAZYFLOW_VENV} (created if missing)")
    cf.add_argument("--crazyflow-python", help="time crazyflow too, with this Python (one that has crazyflow 0.4)")
    ap.add_argument("--old-builder", action="store_true", help="time dm_control attaching every copy too (N <= 100)")
    ap.add_argument("--crossover", action="store_true", help="print the plant-only cost of both rotor paths for small N")
    args = ap.parse_args()
    if args.rounds < 1 or args.repeats < 1:
        ap.error("--rounds and --repeats must be at least 1")
    ns = sorted(args.n)
    print(f"machine: {machine()}")
    print(
        f"ring of N, model_based, no faults; physics {PHYSICS_HZ} Hz, attitude {ATTITUDE_HZ} Hz, position {POSITION_HZ} Hz; "
        f"physics.actuation auto = forces from N = {FORCES_FROM_N}"
    )
    python = crazyflow_python(args)
    rounds = []
    for r in range(args.rounds):
        if args.rounds > 1:
            print(f"round {r + 1} of {args.rounds}")
        cf_out = {"results": {}} if python else None
        rounds.append(measure_round(ns, args, python, cf_out))
        print_round(rounds[-1], ns, cf_out)
    if args.rounds > 1:
        print_spread(rounds)
    if args.crossover:
        crossover()


if __name__ == "__main__":
    main()
