"""The closed loop: measure → controller → rotor commands → plant, at explicit rates.

The loop produces a log (a dict of arrays, documented in
:data:`quadsim.output.log.LOG_FIELDS`) and nothing else: metrics, figures and videos read the log afterwards.  A run that
diverges stops at the attitude step where the plant reports it; the log then ends
there and the result says when and which quadrotor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from quadsim.progress import Progress
from quadsim.sim.compiled_loop import compiled_loop
from quadsim.sim.controller import Controller
from quadsim.sim.leader import Leader
from quadsim.sim.log import derive_references
from quadsim.sim.plants.base import Divergence, Plant, TeamState
from quadsim.sim.plugins import checked_commands
from quadsim.sim.recorder import LogRecorder


@dataclass
class RunResult:
    """A finished (or stopped) run: its log, how it ended, and how long it took."""

    log: dict[str, np.ndarray]
    divergence: Divergence | None
    wall_time: float
    loop: str = "python"  # "compiled" where quadsim.sim.compiled_loop flew it

    @property
    def diverged(self) -> bool:
        return self.divergence is not None


def fly_loop(
    plant: Plant,
    controller: Controller,
    leader: Leader,
    initial_state: TeamState,
    offsets: np.ndarray,
    duration: float,
    attitude_period: float,
    steps_per_attitude: int,
    progress: bool = False,
    desc: str = "simulating",
    controller_name: str = "controller",
    compiled: bool = True,
) -> RunResult:
    """Fly ``duration`` seconds; one controller step and one log sample per attitude period.

    Parameters
    ----------
    plant : a reset-able :class:`~quadsim.plants.base.Plant`
    controller : any :class:`~quadsim.sim.controller.Controller`
    leader : the virtual leader (the pinned quadrotors' information)
    initial_state : state of the team at t = 0
    offsets : (N, 3) δ_i, for the true reference in the log
    compiled : fly the loop as compiled code where it can (:mod:`quadsim.sim.compiled_loop`: the
        MuJoCo plant without physics effects and the formation controller's compiled chains), the
        same steps with the same log to the bit; False: always the Python loop
    """
    n_steps = int(round(duration / attitude_period))
    n = initial_state.n_quads
    recorder = LogRecorder(n_steps + 1, n)
    times = np.arange(n_steps + 1) * attitude_period
    leader_states = leader.states(times, attitude_period)
    delta_bar = np.concatenate([offsets, np.zeros_like(offsets)], axis=1)
    plant.reset(initial_state)
    controller.reset()
    bar = Progress(n_steps, desc, "step", enabled=progress)
    start = time.perf_counter()
    fast = compiled_loop(plant, controller, times) if compiled else None
    if fast is not None:
        leaders = np.ascontiguousarray(leader_states, dtype=float)
        k, divergence = fast.run(recorder, times, leaders, steps_per_attitude, bar, controller_name)
    else:
        k, divergence = _python_loop(plant, controller, recorder, times.tolist(), leader_states, steps_per_attitude, bar, controller_name)
    bar.update(k - bar.n)
    bar.close()
    wall = time.perf_counter() - start
    # the state after a failing step is not trustworthy: the log of a diverged run ends before it
    samples = k + 1
    log = {key: np.ascontiguousarray(arr[:samples]) for key, arr in recorder.log.items()}  # each field its own array
    derive_references(log, delta_bar)
    return RunResult(log=log, divergence=divergence, wall_time=wall, loop="python" if fast is None else "compiled")


def _python_loop(plant, controller, recorder, times, leader_states, steps_per_attitude, bar, controller_name):
    """The loop for any plant and controller; returns ``(last step logged, divergence or None)``."""
    n = plant.n_quads
    n_steps = len(times) - 1
    divergence = None
    for k in range(n_steps + 1):
        meas = plant.measure()
        x0 = leader_states[k]
        # the last sample too gets its own commands (what the controller would apply next), so
        # no row of the log repeats another's controls
        t = times[k]
        output = controller.step(t, plant.sense(), x0)
        commands = checked_commands(controller_name, output, n, t, finite=False)
        if not recorder.record(k, t, meas, commands, getattr(controller, "signals", {}), x0, plant.effectiveness):
            checked_commands(controller_name, output, n, t)  # a NaN or infinite command: raises, naming the quadrotor
        if k == n_steps:
            break
        plant.step(commands, steps_per_attitude)
        divergence = plant.check()
        if divergence is not None:
            break
        if (k + 1) % 200 == 0:
            bar.update(200)
    return k, divergence
