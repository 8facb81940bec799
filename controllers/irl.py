"""Model-free off-policy integral reinforcement learning (IRL).

This is the learner of the paper's Algorithm 3.2 (position, equation (16)) and
Algorithm 3.3 (attitude, equation (24)), written for any state ``X in R^n`` and
input ``u in R^m``.  It sees only data arrays — sampled states, the inputs that
were applied, the cost weights — and never a model of the plant.

Critic and actor are linear in their weights, ``V(X) = W_c^T phi(X)`` and
``u(X) = W_a^T psi(X)`` with ``W_a`` shaped ``(n_psi, m)``.  The data come from a
behaviour input ``u`` (docs/decisions.md E5): at iteration ``n`` the exploration
term of (16)/(24) is ``u - u^n(X)``, recomputed from the same data for each new
target policy ``u^n``.  For every interval ``[t, t + dt]`` the identity

    e^{-alpha dt} V^n(X(t+dt)) - V^n(X(t))
        + 2 int_t^{t+dt} e^{-alpha(tau-t)} (u^{n+1})^T R (u - u^n) dtau
        = - int_t^{t+dt} e^{-alpha(tau-t)} (X^T Q_X X + (u^n)^T R u^n) dtau

holds exactly for any control-affine dynamics ``dX/dt = f(X) + g(X) u`` (neither
``f`` nor ``g`` is needed) when ``V^n`` is the value of ``u^n`` and
``u^{n+1} = -1/2 R^{-1} g^T dV^n/dX`` its improvement: along the data,
``d/dtau [e^{-alpha(tau-t)} V^n] = e^{-alpha(tau-t)} (-alpha V^n + dV^n/dX (f + g u^n)
+ dV^n/dX g (u - u^n))``, where the first two terms sum to
``-(X^T Q_X X + (u^n)^T R u^n)`` (Bellman equation of ``u^n``) and the last is
``-2 (u^{n+1})^T R (u - u^n)``; integrate over the interval.  With
``I_pp = int e^{-alpha(tau-t)} psi psi^T`` and ``I_pu = int e^{-alpha(tau-t)} psi u^T``
it is linear in the unknowns ``(W_c, W_a^{n+1})``:

* ``(u^{n+1})^T R (u - u^n) = psi^T W_a^{n+1} R (u - W_a^{nT} psi)
  = <W_a^{n+1}, psi u^T R - psi psi^T W_a^n R>_F``, so the actor term is
  ``2 <W_a^{n+1}, (I_pu - I_pp W_a^n) R>_F``;
* ``(u^n)^T R u^n = psi^T W_a^n R W_a^{nT} psi``, so its integral is
  ``<I_pp, W_a^n R W_a^{nT}>_F = tr(W_a^{nT} I_pp W_a^n R)``.

Stacking one such equation per interval gives a least-squares problem per
policy iteration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .bases import PolynomialBasis
from .intervals import IntervalData, integrate_intervals

__all__ = [
    "ExcitationError",
    "IRLResult",
    "IntervalData",
    "actor_gain",
    "actor_offset",
    "integrate_intervals",
    "solve_off_policy_irl",
    "bellman_residual",
    "critic_quadratic_form",
]


@dataclass
class IRLResult:
    """Outcome of :func:`solve_off_policy_irl`.

    Attributes
    ----------
    critic_weights : list of ndarray, shape (n_phi,)
        ``W_c`` of ``V^n``, one per iteration.
    actor_weights : list of ndarray, shape (n_psi, m)
        ``W_a^0`` (the initial policy) followed by ``W_a^{n+1}`` of each iteration.
    converged : bool
        Whether the policy change fell below the tolerance.
    iterations : int
        Number of least-squares solves.
    report : dict
        JSON-able diagnostics: ``iterations``, ``n_unknowns``, ``n_equations``,
        ``rank``, ``condition_number`` (column-equilibrated LS matrix, last
        iteration), ``residual_rms`` and ``policy_change`` (per iteration),
        ``converged``.
    """

    critic_weights: list = field(default_factory=list)
    actor_weights: list = field(default_factory=list)
    converged: bool = False
    iterations: int = 0
    report: dict = field(default_factory=dict)


class ExcitationError(ValueError):
    """The data do not determine the critic and actor weights.

    Attributes
    ----------
    rank : int
        Numerical rank of the least-squares matrix.
    n_unknowns : int
        Number of unknowns ``n_phi + n_psi m``.
    condition_number : float
        Condition number of the column-equilibrated matrix (inf if singular).
    """

    def __init__(self, rank: int, n_unknowns: int, condition_number: float, n_equations: int, max_condition: float) -> None:
        self.rank = int(rank)
        self.n_unknowns = int(n_unknowns)
        self.condition_number = float(condition_number)
        super().__init__(
            f"off-policy IRL data are not exciting enough: rank {self.rank} of "
            f"{self.n_unknowns} unknowns, condition number {self.condition_number:.3g} "
            f"(limit {max_condition:.3g}), from {n_equations} intervals. Collect more "
            f"intervals (at least {self.n_unknowns}, preferably several times more), use a "
            f"richer exploration signal (a sum of many sinusoids with random frequencies on "
            f"every input), and excite the reference part of the state (vary the "
            f"reference's motion during learning)."
        )


# Every column of the LS matrix is a difference (``gamma phi_end - phi_start``,
# ``(I_pu - I_pp W^n) R``).  Its "cancellation" is its norm over the norm of the
# terms it is the difference of.  At this level it is rounding noise (double
# precision, a few thousand terms at most), e.g. data without exploration: such a
# column is zeroed, so that equilibration does not blow the noise up into a
# spuriously well-conditioned column.
_CANCELLATION_RTOL = 1e-12


def _policy_iteration_system(data: IntervalData, R: np.ndarray, W_actor: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares system of iteration ``n`` (one row per interval).

    Unknowns are ``[W_c, vec(W_a^{n+1})]`` with ``vec`` in row-major order.
    Returns the matrix, the right-hand side and the cancellation of each column.
    """
    critic_rows = data.discount[:, None] * data.critic_end - data.critic_start
    critic_terms = data.discount[:, None] * np.abs(data.critic_end) + np.abs(data.critic_start)
    exploration = (data.psi_u - data.psi_psi @ W_actor) @ R  # (I_pu - I_pp W^n) R
    exploration_terms = (np.abs(data.psi_u) + np.abs(data.psi_psi) @ np.abs(W_actor)) @ np.abs(R)
    K = data.n_intervals
    A = np.hstack([critic_rows, 2.0 * exploration.reshape(K, -1)])
    term_norms = np.linalg.norm(np.hstack([critic_terms, 2.0 * exploration_terms.reshape(K, -1)]), axis=0)
    cancellation = np.divide(np.linalg.norm(A, axis=0), term_norms, out=np.zeros(A.shape[1]), where=term_norms > 0)
    policy_cost = np.einsum("kij,ij->k", data.psi_psi, W_actor @ R @ W_actor.T)
    return A, -(data.state_cost + policy_cost), cancellation


def _equilibrated_lstsq(A: np.ndarray, b: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, int, float]:
    """Solve ``min |A x - b|`` after scaling every column of ``A`` to unit norm.

    Columns flagged in ``noise`` are zeroed first.  Returns the solution, the
    numerical rank (singular values above ``max(K, N) eps s_max``, numpy's
    default) and the condition number of the scaled matrix (inf when singular).
    """
    A = np.where(noise, 0.0, A)
    norms = np.linalg.norm(A, axis=0)
    norms[noise] = 1.0
    scaled, _, rank, singular = np.linalg.lstsq(A / norms, b, rcond=None)
    condition = singular[0] / singular[-1] if singular[-1] > 0 else np.inf
    return scaled / norms, int(rank), float(condition)


def _validate_problem(data: IntervalData, R: np.ndarray, W_actor: np.ndarray) -> None:
    """Raise ValueError unless ``R`` and the initial actor fit the data."""
    m = data.n_inputs
    if R.shape != (m, m):
        raise ValueError(f"R must have shape ({m}, {m}), got {R.shape}")
    if not np.allclose(R, R.T, rtol=1e-12, atol=1e-14) or np.any(np.linalg.eigvalsh(R) <= 0):
        raise ValueError("R must be symmetric positive definite")
    if W_actor.shape != (data.n_actor, m):
        raise ValueError(f"initial_actor must have shape ({data.n_actor}, {m}), got {W_actor.shape}")


def solve_off_policy_irl(
    data: IntervalData, R: Any, initial_actor: Any, tol: float = 1e-8, max_iter: int = 30, max_condition: float = 1e10
) -> IRLResult:
    """Off-policy policy iteration, equations (16)/(24) with decision E5 of docs/decisions.md.

    At iteration ``n`` the critic ``W_c`` of ``V^n`` and the improved actor
    ``W_a^{n+1}`` are solved together by least squares over all intervals from the
    identity in the module docstring; the exploration term ``u - u^n(X)`` is
    recomputed from the same data for each ``W_a^n``.  Each column is scaled to
    unit norm before ``numpy.linalg.lstsq``; a column that cancelled to rounding
    noise (e.g. no exploration at all) is zeroed first, so that it shows as a
    rank loss instead of being equilibrated into noise.

    Parameters
    ----------
    data : IntervalData
        Interval integrals, e.g. from :func:`integrate_intervals`.
    R : array_like, shape (m, m)
        Symmetric positive definite input weight.
    initial_actor : array_like, shape (n_psi, m)
        ``W_a^0`` of an admissible (stabilising in the discounted sense) policy.
    tol : float
        Stop when ``max|W_a^{n+1} - W_a^n| < tol * max(1, max|W_a^{n+1}|)``.
    max_iter : int
        Maximum number of iterations.
    max_condition : float
        Largest acceptable condition number of the column-equilibrated matrix.

    Returns
    -------
    IRLResult
        ``converged`` is False when ``max_iter`` was reached first.

    Raises
    ------
    ExcitationError
        At any iteration, if the matrix has rank below the number of unknowns
        or a condition number above ``max_condition``.
    """
    R = np.asarray(R, dtype=float)
    W_actor = np.array(initial_actor, dtype=float)
    _validate_problem(data, R, W_actor)
    if max_iter < 1 or not tol > 0:
        raise ValueError(f"need max_iter >= 1 and tol > 0, got {max_iter} and {tol}")
    n_unknowns = data.n_critic + W_actor.size
    result = IRLResult(actor_weights=[W_actor])
    residuals, changes = [], []
    for _ in range(max_iter):
        A, b, cancellation = _policy_iteration_system(data, R, W_actor)
        theta, rank, condition = _equilibrated_lstsq(A, b, cancellation <= _CANCELLATION_RTOL)
        if rank < n_unknowns or condition > max_condition:
            raise ExcitationError(rank, n_unknowns, condition, data.n_intervals, max_condition)
        residuals.append(float(np.sqrt(np.mean((A @ theta - b) ** 2))))
        W_next = theta[data.n_critic :].reshape(W_actor.shape)
        changes.append(float(np.max(np.abs(W_next - W_actor))))
        result.critic_weights.append(theta[: data.n_critic])
        result.actor_weights.append(W_next)
        W_actor = W_next
        if changes[-1] < tol * max(1.0, float(np.max(np.abs(W_next)))):
            result.converged = True
            break
    result.iterations = len(changes)
    result.report = {
        "iterations": result.iterations,
        "n_unknowns": n_unknowns,
        "n_equations": data.n_intervals,
        "rank": rank,
        "condition_number": condition,
        "residual_rms": residuals,
        "policy_change": changes,
        "converged": result.converged,
    }
    return result


def _check_actor(actor_basis: PolynomialBasis, W_a: Any) -> np.ndarray:
    """``W_a`` as a float array, checked against the basis."""
    W_a = np.asarray(W_a, dtype=float)
    if W_a.ndim != 2 or W_a.shape[0] != actor_basis.n_features:
        raise ValueError(f"W_a must have shape ({actor_basis.n_features}, m), got {W_a.shape}")
    return W_a


def actor_gain(actor_basis: PolynomialBasis, W_a: Any) -> np.ndarray:
    """Linear part of the actor as a feedback gain, ``u ~ -gain X``.

    Parameters
    ----------
    actor_basis : PolynomialBasis
        Basis ``psi``; must contain degree 1.
    W_a : array_like, shape (n_psi, m)
        Actor weights.

    Returns
    -------
    ndarray, shape (m, n)
        ``-(W_a[degree-1 rows])^T``.
    """
    W_a = _check_actor(actor_basis, W_a)
    return -W_a[actor_basis.linear_indices()].T


def actor_offset(actor_basis: PolynomialBasis, W_a: Any) -> np.ndarray:
    """Constant part of the actor, ``u = offset - gain X + ...``.

    Returns
    -------
    ndarray, shape (m,)
        The weights of the degree-0 feature, zeros when the basis has none.
    """
    W_a = _check_actor(actor_basis, W_a)
    index = actor_basis.constant_index()
    return np.zeros(W_a.shape[1]) if index is None else W_a[index].copy()


def bellman_residual(data: IntervalData, R: Any, W_critic: Any, W_actor: Any) -> float:
    """Relative residual of the converged policy's Bellman identity on ``data``.

    With ``u^n = u^{n+1}`` (the fixed point of policy iteration), every interval must satisfy
    the identity of the module docstring; the residual ``A θ − b`` is taken on intervals the
    weights were *not* fitted to (held back), relative to the size of the right-hand side:
    ``rms(A θ − b) / rms(b)``.  Quadrature alone leaves ``O(h²)``; a policy fitted to data that
    do not obey one fixed control-affine law (collisions, a corrupted flight) leaves much more.
    """
    R = np.asarray(R, dtype=float)
    W_actor = np.asarray(W_actor, dtype=float)
    A, b, _ = _policy_iteration_system(data, R, W_actor)
    theta = np.concatenate([np.asarray(W_critic, dtype=float), W_actor.ravel()])
    scale = float(np.sqrt(np.mean(b * b)))
    return float(np.sqrt(np.mean((A @ theta - b) ** 2)) / scale) if scale > 0 else float("inf")


def critic_quadratic_form(critic_basis: PolynomialBasis, W_critic: Any) -> np.ndarray:
    """The symmetric ``P`` of the critic's degree-2 part, ``V(X) ∋ Xᵀ P X``, shape ``(n, n)``.

    A learned value that is a Lyapunov function of the learned closed loop has ``P ≻ 0``:
    it grows in every direction away from the reference and the policy drives it down.
    """
    W = np.asarray(W_critic, dtype=float)
    n = critic_basis.n_states
    P = np.zeros((n, n))
    for w, exponent in zip(W, critic_basis.exponents):
        if exponent.sum() != 2:
            continue
        idx = np.flatnonzero(exponent)
        if idx.size == 1:
            P[idx[0], idx[0]] += w
        else:
            P[idx[0], idx[1]] += 0.5 * w
            P[idx[1], idx[0]] += 0.5 * w
    return P
