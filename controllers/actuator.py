"""The rotors' first-order lag, identified from flight data: what the rotors deliver, not what was commanded.

A rotor reaches a new command with a first-order lag, ``dy/dt = (u − y) / T`` (ESC and motor,
docs/validation.md).  A flight computer without rotor-speed telemetry knows only its commands
``u``; with ``T`` it knows the delivered input ``y`` too.  ``T`` is identified from the learning
flights' data (the commands and the measured angular accelerations), never read from a model.

For a command held over ``[t_k, t_k + dt]`` the exact solution is

    y(t_k + s) = u_k + (y_k − u_k) e^{−s/T}

and its mean over the period is ``u_k + (y_k − u_k) (T / dt) (1 − e^{−dt/T})``
(:func:`delivered_inputs`).  Model-free: arrays in, arrays out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize_scalar

__all__ = ["LagFit", "decay", "mean_fraction", "delivered_inputs", "identify_time_constant", "NO_LAG_S", "NO_LAG_PERIODS"]

#: below this many control periods a fitted lag is indistinguishable from none (the actuator then has no state)
NO_LAG_PERIODS = 0.5
#: the lag of an ideal actuator: the delivered input is the command
NO_LAG_S = 0.0


def decay(period: float, time_constant: float) -> float:
    """``e^{−period/T}``, the part of the last delivered input left after one period (0 with no lag)."""
    return float(np.exp(-period / time_constant)) if time_constant > 0 else 0.0


def mean_fraction(period: float, time_constant: float) -> float:
    """``(T / dt) (1 − e^{−dt/T})``: the weight of ``y_k − u_k`` in the period's mean delivered input."""
    return float(time_constant / period * -np.expm1(-period / time_constant)) if time_constant > 0 else 0.0


def delivered_inputs(commands: np.ndarray, period: float, time_constant: float, initial: np.ndarray | None = None):
    """The delivered input of held commands through the lag: at each period's start and its mean.

    Parameters
    ----------
    commands : (..., K, m) commands, each held for one period
    period : the hold period ``dt`` [s]
    time_constant : ``T`` [s]; 0 means no lag (the delivered input is the command)
    initial : (..., m) delivered input at the first period's start (default: the first command)

    Returns
    -------
    start : (..., K + 1, m) delivered input at each period boundary
    mean : (..., K, m) its mean over each period (what an integral of the response sees)
    """
    u = np.asarray(commands, dtype=float)
    a, f = decay(period, time_constant), mean_fraction(period, time_constant)
    start = np.empty(u.shape[:-2] + (u.shape[-2] + 1, u.shape[-1]))
    start[..., 0, :] = u[..., 0, :] if initial is None else initial
    for k in range(u.shape[-2]):
        start[..., k + 1, :] = u[..., k, :] + (start[..., k, :] - u[..., k, :]) * a
    mean = u + (start[..., :-1, :] - u) * f
    return start, mean


class LagFit(NamedTuple):
    """Outcome of :func:`identify_time_constant`.

    Attributes
    ----------
    time_constant : identified ``T`` [s] (0: no lag found)
    residual : unexplained share of the response's variance at ``T``
    residual_without_lag : the same with the command taken as delivered (``T = 0``)
    """

    time_constant: float
    residual: float
    residual_without_lag: float


def _unexplained(commands: np.ndarray, response: np.ndarray, period: float, time_constant: float, others: np.ndarray) -> float:
    """Unexplained variance share of ``response ≈ mean delivered input · W + others · V + c`` (least squares per vehicle)."""
    _, mean = delivered_inputs(commands, period, time_constant)
    total = 0.0
    for i in range(commands.shape[0]):
        A = np.hstack([mean[i], others[i], np.ones((mean.shape[1], 1))])
        W, *_ = np.linalg.lstsq(A, response[i], rcond=None)
        r = response[i] - A @ W
        spread = np.sum((response[i] - response[i].mean(axis=0)) ** 2, axis=0)
        total += float(np.mean(np.sum(r**2, axis=0) / np.where(spread > 0, spread, 1.0)))
    return total / commands.shape[0]


def identify_time_constant(commands, response, period: float, max_time_constant: float = 0.5, others=None) -> LagFit:
    """The first-order lag ``T`` that best explains a response by the held commands.

    The response (e.g. the body's angular accelerations, from finite differences of measured
    rates over each period) is fitted, per vehicle, as an affine function of the period's mean
    delivered input (:func:`delivered_inputs`); ``T`` minimises the unexplained share of its
    variance (bounded scalar search).  A ``T`` below half a period is reported as 0: the data
    cannot tell it from none.

    Parameters
    ----------
    commands : (N, K, m) commands held over each period
    response : (N, K, p) the response over each period
    period : hold period [s]
    max_time_constant : upper end of the search [s]
    others : (N, K, q) other measured signals the response may depend on linearly (rates, airspeed):
        fitted beside the input, so that what they explain is not mistaken for the lag (default none)
    """
    u = np.asarray(commands, dtype=float)
    y = np.asarray(response, dtype=float)
    if u.ndim != 3 or y.ndim != 3 or u.shape[:2] != y.shape[:2]:
        raise ValueError(f"commands (N, K, m) and response (N, K, p) must share N and K, got {u.shape} and {y.shape}")
    others = np.zeros(u.shape[:2] + (0,)) if others is None else np.asarray(others, dtype=float)
    without = _unexplained(u, y, period, 0.0, others)
    # search log T: the lag's effect is roughly logarithmic in T
    lo, hi = np.log(0.1 * period), np.log(max_time_constant)
    best = minimize_scalar(
        lambda s: _unexplained(u, y, period, float(np.exp(s)), others), bounds=(lo, hi), method="bounded", options={"xatol": 1e-3}
    )
    T = float(np.exp(best.x))
    residual = float(best.fun)
    if T < NO_LAG_PERIODS * period or not residual < without:
        return LagFit(NO_LAG_S, without, without)
    return LagFit(T, residual, without)
