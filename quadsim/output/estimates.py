"""The state estimator's error from a log: its RMS per quadrotor (metrics; the figure is :func:`quadsim.output.figures.estimate_errors`).

A run with the sensor suite (``physics.effects.sensors``) logs the estimate the controller
flew on (``estimate.p``, ``estimate.v``, ``estimate.euler``, ``estimate.euler_rate``) beside
the truth (``p``, ``v``, ``euler``, ``euler_rate``); the error is estimate − truth, the angles'
wrapped to (−π, π].
"""

from __future__ import annotations

import numpy as np

from quadsim.controllers.angles import wrap_angles

#: The estimated states: log key of the truth → (unit, whether an angle).
ESTIMATED = {"p": ("m", False), "v": ("m/s", False), "euler": ("rad", True), "euler_rate": ("rad/s", False)}


def has_estimate(log) -> bool:
    """Whether the log has the estimator's states."""
    return all(f"estimate.{k}" in log for k in ESTIMATED)


def estimate_error(log, key: str) -> np.ndarray:
    """``estimate.<key> − <key>``, (T, N, 3) (angles wrapped)."""
    err = log[f"estimate.{key}"] - log[key]
    return wrap_angles(err) if ESTIMATED[key][1] else err


def estimate_metrics(log) -> dict:
    """``estimator_error_rms``: per state, the RMS over the flight of each quadrotor's error norm; {} without an estimate."""
    if not has_estimate(log) or log["t"].size == 0:
        return {}
    rms = {}
    for key, (unit, _) in ESTIMATED.items():
        err = estimate_error(log, key)
        rms[f"{key}_{unit.replace('/', '_per_')}"] = [float(x) for x in np.sqrt(np.mean(np.sum(err**2, axis=-1), axis=0))]
    return {"estimator_error_rms": rms}
