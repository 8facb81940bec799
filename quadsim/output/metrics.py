"""Metrics of a run, computed from its log (never from the simulation's internals).

Formation errors are against the *true* reference ``p_0 + δ_i``, not the observer's
estimate.  Per-quadrotor lists follow the team order (quadrotor 1 first).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim.output.detection import detection_metrics
from quadsim.scenario import Scenario
from quadsim.sim.feasibility import fault_feasibility
from quadsim.sim.loop import RunResult


def formation_error(log: dict[str, np.ndarray]) -> np.ndarray:
    """``‖p_i − p_0 − δ_i‖`` over time, ``(T, N)``."""
    return np.linalg.norm(log["p"] - log["p_ref"], axis=2)


def _sample_before(t: np.ndarray, time: float) -> int | None:
    """Index of the last sample strictly before ``time`` (None if there is none)."""
    k = int(np.searchsorted(t, time - 1e-9)) - 1
    return k if k >= 0 else None


def _sample_at(t: np.ndarray, time: float) -> int | None:
    """Index of the sample nearest to ``time`` if the log reaches it."""
    if t.size == 0 or time > t[-1] + 1e-9:
        return None
    return int(np.argmin(np.abs(t - time)))


def _per_quad(values: np.ndarray | None) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def compute_metrics(scenario: Scenario, result: RunResult) -> dict[str, Any]:
    """The ``metrics.json`` of a run (fields documented in the README, "Outputs")."""
    log = result.log
    t = log["t"]
    err = formation_error(log)
    div = result.divergence
    t_end = float(t[-1]) if t.size else 0.0
    fault_times = sorted({f.time for f in scenario.faults})
    t_s = fault_times[0] if fault_times else None

    at_fault = rms_post = max_post = None
    if t_s is not None:
        k = _sample_before(t, t_s)
        at_fault = err[k] if k is not None else None
        window = t >= t_s + 2.0 - 1e-9
        if window.any() and div is None:  # a diverged run has no post-fault RMS: it did not finish
            rms_post = np.sqrt(np.mean(err[window] ** 2, axis=0))
        window = t >= t_s - 1e-9
        if window.any():
            max_post = err[window].max(axis=0)
    k4 = _sample_at(t, 4.0)
    obs = np.linalg.norm(log["observer_error"][-1], axis=1) if t.size else None
    return {
        "scenario": scenario.name,
        "plant": scenario.plant,
        "controller": scenario.controller.name,
        "policy": _policy_source(scenario),
        "n_quads": scenario.n_quads,
        "duration_s": float(scenario.duration),
        "simulated_s": t_end,
        "diverged": div is not None,
        "diverged_at_s": None if div is None else float(div.time),
        "diverged_quad": None if div is None or div.quad < 0 else int(div.quad) + 1,
        "divergence_reason": None if div is None else div.message,
        "stop_kind": "diverged" if div is not None else None,
        "fault_time_s": t_s,
        "formation_error_at_fault_m": _per_quad(at_fault),
        "rms_error_post_fault_m": _per_quad(rms_post),
        "max_error_post_fault_m": _per_quad(max_post),
        "formation_error_at_4s_m": _per_quad(err[k4] if k4 is not None else None),
        "formation_error_final_m": _per_quad(err[-1] if t.size else None),
        "observer_error_final": _per_quad(obs),
        "rotor_command_clipped_fraction": _per_quad(clipped_fraction(scenario, log)),
        "rotor_command_clipped_span_s": clipped_span(scenario, log),
        "max_rotor_command": float(np.nanmax(log["rotor_cmd"])) if t.size else None,
        "min_rotor_command": float(np.nanmin(log["rotor_cmd"])) if t.size else None,
        "fault_feasibility": fault_feasibility(scenario),
        "fault_detection": detection_metrics(scenario, log),
        "wall_time_s": float(result.wall_time),
        "real_time_factor": float(t_end / result.wall_time) if result.wall_time > 0 else None,
        "loop": getattr(result, "loop", "python"),
    }


def _policy_source(scenario: Scenario) -> str:
    from quadsim.sim.plugins import is_plugin

    name = scenario.controller.name
    if is_plugin(name):
        return "plug-in"
    return "model" if name == "model_based" else scenario.controller.policy


def clipped_fraction(scenario: Scenario, log: dict[str, np.ndarray]) -> np.ndarray | None:
    """Per quad, the fraction of samples where a rotor command lay outside the rotors' range.

    The plants clip such commands (a rotor cannot push, nor spin past its limit):
    a run that leans on clipping says so here (docs/paper-notes.md §4).
    """
    from quadsim.sim.airframe import Airframe

    if log["t"].size == 0:
        return None
    bounds = Airframe.from_mjcf(scenario.airframe_path).rotor_range
    if bounds is None:
        return np.zeros(scenario.n_quads)
    cmd = log["rotor_cmd"]
    outside = ((cmd < bounds[0]) | (cmd > bounds[1])).any(axis=2)
    return outside.mean(axis=0)


def clipped_span(scenario: Scenario, log: dict[str, np.ndarray]) -> list[list[float] | None] | None:
    """Per quad, ``[first, last]`` time [s] a rotor command lay outside the rotors' range (None: never)."""
    from quadsim.sim.airframe import Airframe

    if log["t"].size == 0:
        return None
    bounds = Airframe.from_mjcf(scenario.airframe_path).rotor_range
    if bounds is None:
        return [None] * scenario.n_quads
    cmd = log["rotor_cmd"]
    outside = ((cmd < bounds[0]) | (cmd > bounds[1])).any(axis=2)
    t = log["t"]
    return [[float(t[k[0]]), float(t[k[-1]])] if k.size else None for k in (np.flatnonzero(outside[:, i]) for i in range(cmd.shape[1]))]


def control_effort(log: dict[str, np.ndarray]) -> list[float]:
    """``∫ ‖ω̄²‖ dt`` per quadrotor (rectangle rule on the held commands)."""
    t = log["t"]
    dt = np.diff(t)
    norms = np.linalg.norm(log["rotor_cmd"][:-1], axis=2)
    return [float(v) for v in (norms * dt[:, None]).sum(axis=0)]


def chattering(log: dict[str, np.ndarray], since: float) -> list[float]:
    """Total variation of the rotor commands per second after ``since``, per quadrotor."""
    t = log["t"]
    sel = t >= since - 1e-9
    if sel.sum() < 2:
        return [float("nan")] * log["rotor_cmd"].shape[1]
    cmd = log["rotor_cmd"][sel]
    tv = np.abs(np.diff(cmd, axis=0)).sum(axis=(0, 2))
    span = float(t[sel][-1] - t[sel][0])
    return [float(v) for v in tv / span]
