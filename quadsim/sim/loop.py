"""The closed loop: measure → controller → rotor commands → plant, at explicit rates.

The loop produces a log (a dict of arrays, documented in
:data:`quadsim.sim.log.LOG_FIELDS`) and nothing else: metrics, figures and videos read the log afterwards.  A run stops early,
and the result says when, which quadrotor and why (:class:`~quadsim.sim.plants.base.Divergence`,
its ``kind`` the run's ``stop_kind``), where

* the plant's state is no longer trustworthy (``diverged``, D9 of docs/decisions.md): the log
  ends at the last sample before the failing step;
* a sample breaks the safety rule (``crashed``, ``flipped``, ``lost``; :mod:`quadsim.sim.safety`):
  the log ends at that sample;
* the controller fails at a step (``controller_error``: it raises, returns a command that is not
  finite or not (N, 4), or a signal that does not fit): the log ends at that sample, its
  measurement logged and its commands as returned (NaN where there were none).

A plug-in's signals beyond the known ones (:data:`~quadsim.sim.controller.LOGGED_SIGNALS`,
:data:`~quadsim.sim.controller.OPTIONAL_SIGNALS`) go to the log as ``plugin.<name>``, shaped
``(T, …)`` (:class:`~quadsim.sim.extra_signals.ExtraSignals`); the plant's sensed signals
(:meth:`~quadsim.sim.plants.base.Plant.sensed_signals`: the sensor suite's estimate, ``estimate.*``)
go under their own names, beside the truth the log records.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsim.controllers.jit import Stopwatch
from quadsim.progress import Progress
from quadsim.sim.compiled_loop import compiled_loop
from quadsim.sim.controller import Controller
from quadsim.sim.extra_signals import ExtraSignals
from quadsim.sim.leader import Leader
from quadsim.sim.log import derive_references
from quadsim.sim.plants.base import Divergence, Plant, TeamState
from quadsim.sim.plugins import ControllerError, checked_commands, failure_of
from quadsim.sim.recorder import LogRecorder
from quadsim.sim.safety import SafetyLimits, SafetyRule


@dataclass
class RunResult:
    """A finished (or stopped) run: its log, how it ended, and how long it took."""

    log: dict[str, np.ndarray]
    divergence: Divergence | None
    wall_time: float
    loop: str = "python"  # "compiled" where quadsim.sim.compiled_loop flew it

    @property
    def diverged(self) -> bool:
        """Whether the run stopped early, for any reason (its :attr:`stop_kind`)."""
        return self.divergence is not None

    @property
    def stop_kind(self) -> str | None:
        """How the run stopped early (:data:`~quadsim.sim.plants.base.STOP_KINDS`), None for a run that flew to the end."""
        return None if self.divergence is None else self.divergence.kind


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
    safety: SafetyLimits | None = None,
) -> RunResult:
    """Fly ``duration`` seconds; one controller step and one log sample per attitude period.

    Parameters
    ----------
    plant : a reset-able :class:`~quadsim.sim.plants.base.Plant`
    controller : any :class:`~quadsim.sim.controller.Controller`
    leader : the virtual leader (the pinned quadrotors' information)
    initial_state : state of the team at t = 0
    offsets : (N, 3) δ_i, for the true reference in the log
    compiled : fly the loop as compiled code where it can (:mod:`quadsim.sim.compiled_loop`: the
        MuJoCo plant without physics effects and the formation controller's compiled chains), the
        same steps with the same log to the bit; False: always the Python loop
    safety : the bounds of the safety rule (:mod:`quadsim.sim.safety`), None for none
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
    rule = None if safety is None else SafetyRule(safety, offsets, recorder)
    extra = ExtraSignals(n_steps + 1)
    sensed = ExtraSignals(n_steps + 1, prefix="", known=frozenset())  # the plant's estimate beside the truth
    clock = Stopwatch()  # the loop's time, less the kernels' compilation on their first calls
    fast = compiled_loop(plant, controller, times) if compiled else None
    if fast is not None:
        leaders = np.ascontiguousarray(leader_states, dtype=float)
        k, divergence = fast.run(recorder, times, leaders, steps_per_attitude, bar, controller_name, rule)
    else:
        k, divergence = _python_loop(
            plant, controller, recorder, times.tolist(), leader_states, steps_per_attitude, bar, controller_name, rule, extra, sensed
        )
    bar.update(k - bar.n)
    bar.close()
    wall = clock()
    # the state after a failing step is not trustworthy: the log of a diverged run ends before it
    samples = k + 1
    log = {key: np.ascontiguousarray(arr[:samples]) for key, arr in recorder.log.items()}  # each field its own array
    derive_references(log, delta_bar)
    log.update(extra.arrays(samples))
    log.update(sensed.arrays(samples))
    return RunResult(log=log, divergence=divergence, wall_time=wall, loop="python" if fast is None else "compiled")


#: Steps between two readings of the safety rule, as the compiled loop's stretches (it reads the rows
#: written since the last reading, so a stop lands on the first unsafe sample whatever the cadence).
RULE_EVERY = 200


def _python_loop(plant, controller, recorder, times, leader_states, steps_per_attitude, bar, controller_name, rule, extra, sensed_log):
    """The loop for any plant and controller; returns ``(last step logged, divergence or None)``."""
    n = plant.n_quads
    n_steps = len(times) - 1
    divergence = None
    checked = 0  # the first log row the safety rule has not read
    for k in range(n_steps + 1):
        meas = plant.measure()
        x0 = leader_states[k]
        # the last sample too gets its own commands (what the controller would apply next), so
        # no row of the log repeats another's controls
        t = times[k]
        sensed = plant.sense()
        estimate = plant.sensed_signals()
        if estimate is not None:
            sensed_log.record(k, estimate)
        recorded = False
        try:
            output = controller.step(t, sensed, x0)
            commands = checked_commands(controller_name, output, n, t, finite=False)
            signals = getattr(controller, "signals", None) or {}
            finite = recorder.record(k, t, meas, commands, signals, x0, plant.effectiveness)
            recorded = True
            if not finite:
                checked_commands(controller_name, output, n, t)  # a NaN or infinite command: raises, naming the quadrotor
            extra.record(k, signals)
        except Exception as exc:  # noqa: BLE001 - the controller's failure ends the run, its log kept
            if not recorded:
                recorder.record_measurement(k, t, meas, x0, plant.effectiveness)
            quad = exc.quad if isinstance(exc, ControllerError) else -1
            divergence = Divergence(t, quad, failure_of(controller_name, exc, t), kind="controller_error")
            break
        if k == n_steps:
            break
        plant.step(commands, steps_per_attitude)
        divergence = plant.check()
        if divergence is not None:
            break
        if (k + 1) % RULE_EVERY == 0:
            bar.update(RULE_EVERY)
            if rule is not None:
                unsafe, checked = rule.check_rows(checked, k), k + 1
                if unsafe is not None:
                    return unsafe
    if rule is not None:  # the rows since the last reading: an unsafe sample before the stop comes first
        unsafe = rule.check_rows(checked, k)
        if unsafe is not None:
            return unsafe
    return k, divergence
