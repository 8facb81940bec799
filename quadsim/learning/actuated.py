"""The actuator in what is learned: the identified rotor lag, the delivered input as a state, and per-axis learning.

The rotors deliver a command through a first-order lag (``quadsim.controllers.actuator``).  A
learner that takes the command as delivered fits data that obey no control-affine law: on the
F450 with its 50 ms lag, a third of the attitude flight's angular acceleration is not explained
by the command of the same period (docs/learning.md).  Here:

* :func:`identify_lag` finds the lag ``T`` from the attitude flight's control-rate data (the
  commands and the measured rates), model-free;
* :func:`delivered_samples` turns the held inputs of the physics-rate data into the delivered
  input ``τ_d`` at every sample, which :func:`actuated_states` appends to the attitude state:
  ``X_Θ = [Θ; dΘ; Θ_r; dΘ_r; τ_d]`` with ``dτ_d/dt = (u − τ_d)/T``, so the lag is inside what is
  learned (the oracle: the Riccati solution of the double integrator with the lag,
  :func:`quadsim.learning.oracle.oracle_gain`);
* :func:`solve_per_axis` runs the off-policy IRL of (24) once per axis, on that axis's own error,
  rate (and delivered input), and assembles the team's policy and value: 9 unknowns per axis
  instead of 72 for the coupled problem, so the weak yaw axis is not swamped by the others.
"""

from __future__ import annotations

import itertools
from typing import Any, Callable, NamedTuple

import numpy as np

from quadsim.controllers.actuator import LagFit, delivered_inputs, identify_time_constant
from quadsim.controllers.allocation import virtual_inputs
from quadsim.controllers.bases import PolynomialBasis
from quadsim.controllers.irl import actor_gain, actor_offset, critic_quadratic_form, integrate_intervals
from quadsim.controllers.kinematics import heading_velocity
from quadsim.controllers.tracking import error_coordinates

__all__ = [
    "identify_lag", "delivered_samples", "actuated_states", "actuated_map", "with_reference_rate", "with_velocity",
    "with_integral", "learning_map", "error_integral_samples", "axis_indices", "solve_per_axis", "solve_coupled",
    "embed_actor", "weights_of_form",
]  # fmt: skip


def identify_lag(samples, mixer: np.ndarray) -> LagFit:
    """The rotors' lag from a flight's control-rate samples (:class:`~quadsim.learning.flights.ControlSamples`:
    held rotor commands, measured velocity, attitude and Euler rates) and the airframe's mixer ``G`` of (4).

    The response is the angular acceleration over each period; the rates and the heading-frame
    velocity at the period's start are fitted beside the input (drag damps the yaw rate and makes a
    moment of the airspeed), so that what they explain is not taken for the lag.
    """
    period = samples.sample_time
    u_tau = virtual_inputs(samples.commands, mixer)[..., :3]
    response = np.diff(samples.euler_rate, axis=1) / period
    others = np.concatenate([samples.euler_rate[:, :-1], heading_velocity(samples.v[:, :-1], samples.euler[:, :-1])], axis=-1)
    return identify_time_constant(u_tau, response, period, others=others)


def delivered_samples(U: np.ndarray, sample_time: float, time_constant: float) -> np.ndarray:
    """``τ_d`` (N, K, S+1, m) at the samples of interval blocks, from inputs ``U`` (N, K, S, m) held per sample.

    The blocks are consecutive in time (an interval's last sample is the next one's first), so the
    lag runs through them without a break; it starts at the first input.
    """
    n, K, S, m = U.shape
    start, _ = delivered_inputs(U.reshape(n, K * S, m), sample_time, time_constant)
    idx = np.arange(K)[:, None] * S + np.arange(S + 1)[None, :]
    return start[:, idx]


def actuated_states(X: np.ndarray, delivered: np.ndarray) -> np.ndarray:
    """``[X; τ_d]`` along the last axis."""
    return np.concatenate([X, delivered], axis=-1)


def actuated_map(T: np.ndarray | None, n_states: int) -> np.ndarray:
    """The learning coordinates of ``[X; τ_d]``: ``blkdiag(T, I_3)`` (``T`` None: the identity on X)."""
    T = np.eye(n_states) if T is None else T
    out = np.zeros((T.shape[0] + 3, T.shape[1] + 3))
    out[: T.shape[0], : T.shape[1]] = T
    out[T.shape[0] :, T.shape[1] :] = np.eye(3)
    return out


def with_reference_rate(T: np.ndarray, n_states: int) -> np.ndarray:
    """Learning coordinates ``[T X; dx_r]``: the reference rate appended (``X = [x; dx; x_r; dx_r; …]``, columns 9:12).

    The tracking error alone is a state only where the plant is translation invariant in the rate:
    a damping (the rotors' drag on the yaw rate, the body's on the velocity) acts on ``dx = ė + dx_r``,
    so ``ë`` depends on ``dx_r`` too.  :func:`solve_per_axis` keeps it for an axis only where the
    held-back data need it.
    """
    rate = np.zeros((3, n_states))
    rate[:, 9:12] = np.eye(3)
    return np.vstack([T, rate])


def with_integral(T: np.ndarray) -> np.ndarray:
    """``[T 0; 0 I_3]``: the tracking error's integral ``∫e`` appended to the controller's state and to the coordinates."""
    return with_velocity(T)


def error_integral_samples(X: np.ndarray, sample_time: float) -> np.ndarray:
    """``∫e`` (N, K, S+1, 3) at the samples of interval blocks of ``X = [x; dx; x_r; dx_r]`` (N, K, S+1, 12),
    by the trapezoidal rule over the whole flight (the blocks are consecutive, sharing their ends), from 0."""
    n, K, S1, _ = X.shape
    S = S1 - 1
    e = X[..., 0:3] - X[..., 6:9]
    flat = np.concatenate([e[:, :, :S].reshape(n, K * S, 3), e[:, -1:, S]], axis=1)  # (N, K S + 1, 3)
    integral = np.concatenate([np.zeros((n, 1, 3)), np.cumsum(0.5 * sample_time * (flat[:, 1:] + flat[:, :-1]), axis=1)], axis=1)
    idx = np.arange(K)[:, None] * S + np.arange(S + 1)[None, :]
    return integral[:, idx]


def learning_map(
    coordinates: str, n_states: int, actuated: bool, reference_rate: bool, velocity: bool = False, integral: bool = False
) -> np.ndarray | None:
    """``T`` of the learning coordinates on the controller's state ``[X; τ_d; v_h]`` (``X`` of
    ``n_states``; ``τ_d`` with ``actuated``, the heading-frame velocity ``v_h`` with ``velocity``):
    the tracking error (``coordinates == "error"``) or the full state (None), then ``τ_d``, then the
    reference rate with ``reference_rate`` (per-axis learning), then ``v_h``."""
    T = error_coordinates() if coordinates == "error" else None
    if actuated:
        T = actuated_map(T, n_states)
    if integral:
        T = with_integral(T if T is not None else np.eye(n_states))
    if reference_rate and T is not None:
        T = with_reference_rate(T, T.shape[1])
    if velocity:
        T = with_velocity(T if T is not None else np.eye(n_states + 3 * actuated))
    return T


def with_velocity(T: np.ndarray) -> np.ndarray:
    """``[T 0; 0 I_3]``: the heading-frame velocity appended to the controller's state and to the coordinates."""
    out = np.zeros((T.shape[0] + 3, T.shape[1] + 3))
    out[: T.shape[0], : T.shape[1]] = T
    out[T.shape[0] :, T.shape[1] :] = np.eye(3)
    return out


def axis_indices(n_coordinates: int, axis: int) -> np.ndarray:
    """Positions of one axis in learning coordinates made of blocks of three (``[e; ė; τ_d]``, ``[x; dx; x_r; dx_r]``)."""
    return np.arange(axis, n_coordinates, 3)


def weights_of_form(basis: PolynomialBasis, P: np.ndarray) -> np.ndarray:
    """Critic weights ``W`` of a purely quadratic basis with ``φ(z)ᵀ W = zᵀ P z`` (exact for monomials)."""
    n = basis.n_states
    W = np.zeros(basis.n_features)
    for f, exponent in enumerate(basis.exponents):
        idx = np.flatnonzero(exponent)
        if exponent.sum() != 2:
            continue
        W[f] = P[idx[0], idx[0]] if idx.size == 1 else 2.0 * P[idx[0], idx[1]]
    assert P.shape == (n, n)
    return W


class Fit(NamedTuple):
    """One structure fitted by :func:`fit_structure`: its coordinates ``idx``, bases, solver result and checks."""

    idx: np.ndarray
    actor: PolynomialBasis
    critic: PolynomialBasis
    result: Any
    checks: dict[str, Any]


def fit_structure(Z, U, sample_time, alpha, Q, R, K0, idx, critic_degrees, actor_degrees, solve, checks, exogenous) -> Fit:
    """Off-policy IRL on the coordinates ``idx`` of ``Z`` with the inputs ``U`` (K, S, m): the bases of the
    given degrees, the behaviour gain ``K0`` (m, n) as the initial actor, and the self-checks (with the
    ``exogenous`` local coordinates left out of the value check)."""
    critic = PolynomialBasis(idx.size, critic_degrees)
    actor = PolynomialBasis(idx.size, actor_degrees)
    intervals = integrate_intervals(Z[..., idx], U, sample_time, alpha, Q[np.ix_(idx, idx)], critic, actor)
    W0 = np.zeros((actor.n_features, U.shape[-1]))
    W0[actor.linear_indices()] = -K0[:, idx].T
    result = solve(intervals, R, W0)
    return Fit(idx, actor, critic, result, checks(intervals, R, W0, result, critic, exogenous))


def solve_per_axis(
    Z: np.ndarray,
    U: np.ndarray,
    sample_time: float,
    alpha: float,
    Q: np.ndarray,
    R: np.ndarray,
    K0: np.ndarray,
    solve: Callable[..., Any],
    checks: Callable[..., dict[str, Any]],
    optional: int = 0,
    accept: Callable[[dict[str, Any]], bool] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Off-policy IRL of one quadrotor, one axis at a time; the team policy and value assembled.

    Parameters
    ----------
    Z : (K, S+1, n) learning coordinates, blocks of three (:func:`axis_indices`)
    U : (K, S, 3) applied inputs
    Q, R, K0 : (n, n), (3, 3) diagonal, (3, n) the cost and the behaviour gain in learning coordinates
    solve : ``solve(intervals, R, W0) -> IRLResult`` (:func:`~quadsim.controllers.irl.solve_off_policy_irl` with the scenario's limits)
    checks : ``checks(intervals, R, W0, result, critic, exogenous) -> dict`` (the learner's self-checks;
        ``exogenous`` the local indices of the reference rate, which the value check leaves out)
    optional : the last this many coordinates of each axis (the reference rate, :func:`with_reference_rate`;
        the heading-frame velocity) are states only where the held-back data need them: the axis is
        fitted without them, then with each and with both (fewest first), each first linear-quadratic
        and then affine (a constant drift); the structure kept is :func:`simplest_adequate`'s: the
        smallest the data accept that a larger one does not clearly beat
    accept : whether a fit's checks pass (default: its held-back residual is within its limit)

    Returns
    -------
    actor_weights : (1 + n, 3) of the affine basis on ``n`` states (degrees 0 and 1; the constant is 0
        for an axis fitted without drift)
    critic_weights : of the quadratic basis on ``n`` states (an affine axis's linear part is not kept:
        the value check and the report read the quadratic form)
    report : the solver's report merged over the axes (worst case of each figure), with each axis's own
    """
    n = Z.shape[-1]
    passes = accept or (lambda c: c["holdout_residual"] <= c["max_holdout_residual"])
    actor, critic = PolynomialBasis(n, [0, 1]), PolynomialBasis(n, [2])
    W = np.zeros((actor.n_features, 3))
    P = np.zeros((n, n))
    axes = []
    for a in range(3):
        full = axis_indices(n, a)
        base, extra = full[: full.size - optional], full[full.size - optional :]
        reference_slot = extra[0] if optional else -1  # the reference rate comes first among the optional ones
        subsets = sorted((c for r in range(optional + 1) for c in itertools.combinations(extra, r)), key=len)
        fits = []
        structures = [(np.concatenate([base, np.array(c, dtype=int)]), affine) for affine in (False, True) for c in subsets]
        for idx, affine in structures:
            # affine: a constant drift (a steady wind's drag, a bias) makes the value gain a linear part
            # and the policy a constant one
            exogenous = [k for k, j in enumerate(idx) if j == reference_slot]  # the reference rate: no input moves it
            fits.append(
                fit_structure(
                    Z,
                    U[..., a : a + 1],
                    sample_time,
                    alpha,
                    Q,
                    R[a : a + 1, a : a + 1],
                    K0[a : a + 1],
                    idx,
                    [1, 2] if affine else [2],
                    [0, 1] if affine else [1],
                    solve,
                    checks,
                    exogenous,
                )  # fmt: skip
            )
        kept = simplest_adequate([f.checks for f in fits], passes)
        fit, affine = fits[kept], structures[kept][1]
        tried = [
            {"states": int(f.idx.size), "affine": s[1], "passes": bool(passes(f.checks)), **f.checks} for f, s in zip(fits, structures)
        ]
        idx, res = fit.idx, fit.result
        W[actor.linear_indices()[idx], a] = -actor_gain(fit.actor, res.actor_weights[-1])[0]
        W[actor.constant_index(), a] = actor_offset(fit.actor, res.actor_weights[-1])[0]
        P[np.ix_(idx, idx)] = critic_quadratic_form(fit.critic, res.critic_weights[-1])
        optional_states = [int(np.flatnonzero(extra == j)[0]) for j in idx if j in extra]
        axes.append(dict(res.report, checks=fit.checks, optional_states=optional_states, affine=affine, tried=tried))
    report = _merged(axes)
    return W, weights_of_form(critic, P), report


#: a larger structure is preferred only where it at least divides the held-back residual by this
SIMPLER_UNLESS = 2.0


def simplest_adequate(checks: list[dict[str, Any]], passes: Callable[[dict[str, Any]], bool]) -> int:
    """Index of the structure to keep among fits ordered from the smallest: the first that passes its
    self-checks with a held-back residual within :data:`SIMPLER_UNLESS` of the best passing one (a state
    the data need halves it at least: drag's reference rate did, 0.03 → 0.005); with none passing, the
    one with the smallest held-back residual."""
    good = [k for k, c in enumerate(checks) if passes(c)]
    if not good:
        return min(range(len(checks)), key=lambda k: checks[k]["holdout_residual"])
    best = min(checks[k]["holdout_residual"] for k in good)
    return next(k for k in good if checks[k]["holdout_residual"] <= SIMPLER_UNLESS * best)


def _merged(axes: list[dict[str, Any]]) -> dict[str, Any]:
    """One quadrotor's report from its three axes': all converged, the worst of every figure."""
    checks = [a["checks"] for a in axes]
    # the value check of the axis whose value is least positive for its own scale
    worst = min(checks, key=lambda c: c["value_min_eigenvalue"] / max(abs(c["value_max_eigenvalue"]), 1e-300))
    return {
        "iterations": max(a["iterations"] for a in axes),
        "converged": all(a["converged"] for a in axes),
        "rank": sum(a["rank"] for a in axes),
        "n_unknowns": sum(a["n_unknowns"] for a in axes),
        "n_equations": axes[0]["n_equations"],
        "condition_number": max(a["condition_number"] for a in axes),
        "residual_rms": [max(a["residual_rms"][-1] for a in axes)],
        "per_axis": [
            {k: a[k] for k in ("iterations", "converged", "condition_number", "optional_states", "affine", "tried")}
            | {"checks": a["checks"]}
            for a in axes
        ],
        "checks": {
            "converged": all(c["converged"] for c in checks),
            "holdout_residual": max(c["holdout_residual"] for c in checks),
            "max_holdout_residual": checks[0]["max_holdout_residual"],
            "value_min_eigenvalue": worst["value_min_eigenvalue"],
            "value_max_eigenvalue": worst["value_max_eigenvalue"],
        },
    }


def embed_actor(full: PolynomialBasis, part: PolynomialBasis, idx: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Actor weights of a fit on the states ``idx`` in the basis on all states (degrees 0 and 1 only)."""
    if not set(part.degrees) <= {0, 1} or set(part.degrees) != set(full.degrees):
        raise ValueError(f"only affine actors embed, got degrees {part.degrees} into {full.degrees}")
    out = np.zeros((full.n_features, W.shape[1]))
    out[full.linear_indices()[idx]] = W[part.linear_indices()]
    if part.constant_index() is not None:
        out[full.constant_index()] = W[part.constant_index()]
    return out


def solve_coupled(
    Z: np.ndarray,
    U: np.ndarray,
    sample_time: float,
    alpha: float,
    Q: np.ndarray,
    R: np.ndarray,
    K0: np.ndarray,
    critic: PolynomialBasis,
    actor: PolynomialBasis,
    solve: Callable[..., Any],
    checks: Callable[..., dict[str, Any]],
    accept: Callable[[dict[str, Any]], bool],
    optional: int = 0,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Off-policy IRL of one quadrotor's coupled subsystem, with its last ``optional`` coordinates (the
    reference rate) only where the data need them: fitted without them and with them, the structure kept
    by :func:`simplest_adequate`.

    Returns the actor and critic weights in the bases on all ``n`` coordinates (the critic's quadratic part
    only, for a fit without the optional ones) and the solver's report with its ``checks``.
    """
    n = Z.shape[-1]
    fits = []
    for idx in [np.arange(n - optional), np.arange(n)] if optional else [np.arange(n)]:
        exogenous = list(range(n - optional, n)) if idx.size == n else []  # the reference rate: no input moves it
        fits.append(fit_structure(Z, U, sample_time, alpha, Q, R, K0, idx, critic.degrees, actor.degrees, solve, checks, exogenous))
    fit = fits[simplest_adequate([f.checks for f in fits], accept)]
    idx, a_p, c_p, res, chk = fit
    tried = [{"states": int(f.idx.size), "passes": bool(accept(f.checks)), **f.checks} for f in fits]
    if idx.size == n:
        return (
            res.actor_weights[-1],
            res.critic_weights[-1],
            dict(res.report, checks=chk, optional_states=list(range(optional)), tried=tried),
        )
    P = np.zeros((n, n))
    P[np.ix_(idx, idx)] = critic_quadratic_form(c_p, res.critic_weights[-1])
    W_a = embed_actor(actor, a_p, idx, res.actor_weights[-1])
    return W_a, weights_of_form(critic, P), dict(res.report, checks=chk, optional_states=[], tried=tried)
