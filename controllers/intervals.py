"""The data of off-policy IRL: the per-interval integrals of equations (16) and (24).

:func:`integrate_intervals` turns sampled states and applied inputs into the quantities the
identity of :mod:`.irl` is linear in (critic features at both ends, the discount, the state
cost, ``I_pp = ∫ e^{−α(τ−t)} ψ ψᵀ`` and ``I_pu = ∫ e^{−α(τ−t)} ψ uᵀ``), held in an
:class:`IntervalData`; :func:`.irl.solve_off_policy_irl` solves for the weights.  Model-free:
data arrays in, integrals out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .bases import PolynomialBasis

__all__ = ["IntervalData", "integrate_intervals"]


@dataclass
class IntervalData:
    """Per-interval quantities of the off-policy IRL identity (equations (16), (24)).

    ``K`` intervals ``[t_k, t_k + dt_k]``; every integral carries the discount
    weight ``e^{-alpha (tau - t_k)}`` of its own interval.

    Attributes
    ----------
    critic_start : ndarray, shape (K, n_phi)
        Critic features ``phi(X(t_k))``.
    critic_end : ndarray, shape (K, n_phi)
        Critic features ``phi(X(t_k + dt_k))``.
    discount : ndarray, shape (K,)
        ``e^{-alpha dt_k}``.
    state_cost : ndarray, shape (K,)
        ``int e^{-alpha(tau - t_k)} X^T Q_X X dtau``.
    psi_psi : ndarray, shape (K, n_psi, n_psi)
        ``int e^{-alpha(tau - t_k)} psi(X) psi(X)^T dtau``.
    psi_u : ndarray, shape (K, n_psi, m)
        ``int e^{-alpha(tau - t_k)} psi(X) u^T dtau`` with ``u`` the applied input.
    alpha : float
        Discount rate ``alpha >= 0`` the integrals were taken with.
    """

    critic_start: np.ndarray
    critic_end: np.ndarray
    discount: np.ndarray
    state_cost: np.ndarray
    psi_psi: np.ndarray
    psi_u: np.ndarray
    alpha: float

    def __post_init__(self) -> None:
        for name in ("critic_start", "critic_end", "discount", "state_cost", "psi_psi", "psi_u"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        self.alpha = float(self.alpha)
        if self.critic_start.ndim != 2 or self.psi_psi.ndim != 3 or self.psi_u.ndim != 3:
            raise ValueError("IntervalData needs critic_start (K, n_phi), psi_psi (K, n_psi, n_psi) and psi_u (K, n_psi, m)")
        K, n_phi = self.critic_start.shape
        n_psi, m = self.psi_psi.shape[2], self.psi_u.shape[2]
        expected = {
            "critic_end": (K, n_phi),
            "discount": (K,),
            "state_cost": (K,),
            "psi_psi": (K, n_psi, n_psi),
            "psi_u": (K, n_psi, m),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"IntervalData.{name} has shape {getattr(self, name).shape}, expected {shape} (K intervals, n_phi, n_psi, m)"
                )
        if self.alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha}")

    @property
    def n_intervals(self) -> int:
        """Number of intervals ``K``."""
        return self.critic_start.shape[0]

    @property
    def n_critic(self) -> int:
        """Number of critic features ``n_phi``."""
        return self.critic_start.shape[1]

    @property
    def n_actor(self) -> int:
        """Number of actor features ``n_psi``."""
        return self.psi_psi.shape[1]

    @property
    def n_inputs(self) -> int:
        """Input dimension ``m``."""
        return self.psi_u.shape[2]

    def select(self, index: Any) -> "IntervalData":
        """The intervals ``index`` (an index array or a boolean mask) as their own data set."""
        return IntervalData(
            critic_start=self.critic_start[index],
            critic_end=self.critic_end[index],
            discount=self.discount[index],
            state_cost=self.state_cost[index],
            psi_psi=self.psi_psi[index],
            psi_u=self.psi_u[index],
            alpha=self.alpha,
        )

    @classmethod
    def concatenate(cls, *parts: "IntervalData") -> "IntervalData":
        """Stack the intervals of several data sets with the same bases and discount.

        Parameters
        ----------
        *parts : IntervalData
            At least one data set; all must share ``alpha``, ``n_phi``, ``n_psi``, ``m``.

        Returns
        -------
        IntervalData
            The intervals of all parts, in order.
        """
        if not parts:
            raise ValueError("concatenate needs at least one IntervalData")
        first = parts[0]
        for part in parts[1:]:
            if not np.isclose(part.alpha, first.alpha, rtol=1e-12, atol=0.0):
                raise ValueError(f"cannot concatenate data with alpha {first.alpha} and {part.alpha}")
            if (part.n_critic, part.n_actor, part.n_inputs) != (first.n_critic, first.n_actor, first.n_inputs):
                raise ValueError("cannot concatenate data with different bases or inputs")
        stacked = {
            name: np.concatenate([getattr(p, name) for p in parts])
            for name in ("critic_start", "critic_end", "discount", "state_cost", "psi_psi", "psi_u")
        }
        return cls(alpha=first.alpha, **stacked)


def _validate_samples(
    X: np.ndarray,
    U: np.ndarray,
    sample_time: float,
    alpha: float,
    state_weight: np.ndarray,
    critic_basis: PolynomialBasis,
    actor_basis: PolynomialBasis,
) -> None:
    """Raise ValueError unless the arguments of :func:`integrate_intervals` fit together."""
    if X.ndim != 3 or X.shape[1] < 2:
        raise ValueError(f"X must have shape (K, S+1, n) with S >= 1, got {X.shape}")
    K, S1, n = X.shape
    if U.ndim != 3 or U.shape[:2] != (K, S1 - 1):
        raise ValueError(f"U must have shape (K, S, m) = ({K}, {S1 - 1}, m) to match X {X.shape}, got {U.shape}")
    if critic_basis.n_states != n or actor_basis.n_states != n:
        raise ValueError(f"bases are for {critic_basis.n_states} (critic) and {actor_basis.n_states} (actor) states, X has {n}")
    if state_weight.shape != (n, n):
        raise ValueError(f"state_weight must have shape ({n}, {n}), got {state_weight.shape}")
    if not np.allclose(state_weight, state_weight.T, rtol=1e-12, atol=1e-14):
        raise ValueError("state_weight must be symmetric")
    if not sample_time > 0:
        raise ValueError(f"sample_time must be > 0, got {sample_time}")
    if not alpha >= 0:
        raise ValueError(f"alpha must be >= 0, got {alpha}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
        raise ValueError("X and U must be finite")


def integrate_intervals(
    X: Any, U: Any, sample_time: float, alpha: float, state_weight: Any, critic_basis: PolynomialBasis, actor_basis: PolynomialBasis
) -> IntervalData:
    """Build the integrals of equations (16)/(24) from sampled data.

    Parameters
    ----------
    X : array_like, shape (K, S+1, n)
        ``K`` independent intervals, each sampled at ``S+1`` instants ``t_k + s h``
        (``h = sample_time``), so every interval lasts ``dt = S h``.  Intervals are
        separate blocks: the state may jump between one interval's end and the
        next one's start.
    U : array_like, shape (K, S, m)
        Applied (behaviour) input; ``U[k, s]`` is held on ``[t_s, t_{s+1})``.
    sample_time : float
        Sample spacing ``h > 0``.
    alpha : float
        Discount rate ``alpha >= 0``.
    state_weight : array_like, shape (n, n)
        Symmetric PSD ``Q_X`` of the state cost ``X^T Q_X X`` (for a tracking
        problem the caller builds it from the error, e.g. ``C^T Q C`` for
        ``e = C X``).
    critic_basis, actor_basis : PolynomialBasis
        Bases ``phi`` and ``psi``.

    Returns
    -------
    IntervalData

    Notes
    -----
    Trapezoid rule on the state-dependent integrands, discount weight included:
    ``int f ~ h (f_0/2 + f_1 + ... + f_{S-1} + f_S/2)``.  For ``I_pu`` the held input
    multiplies the average of ``e^{-alpha(tau-t)} psi`` at the two ends of its step.
    The quadrature error is ``O(h^2)`` (docs/paper-notes.md §6): integrate at the
    physics rate.
    """
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    state_weight = np.asarray(state_weight, dtype=float)
    _validate_samples(X, U, sample_time, alpha, state_weight, critic_basis, actor_basis)
    steps = X.shape[1] - 1
    weight = np.exp(-alpha * sample_time * np.arange(steps + 1))  # (S+1,)
    trapezoid = sample_time * weight
    trapezoid[[0, -1]] *= 0.5
    psi = actor_basis(X)  # (K, S+1, n_psi)
    weighted_psi = weight[:, None] * psi
    step_mean_psi = 0.5 * (weighted_psi[:, :-1] + weighted_psi[:, 1:])  # (K, S, n_psi)
    cost = np.einsum("ksi,ij,ksj->ks", X, state_weight, X)
    return IntervalData(
        critic_start=critic_basis(X[:, 0]),
        critic_end=critic_basis(X[:, -1]),
        discount=np.full(X.shape[0], weight[-1]),
        state_cost=cost @ trapezoid,
        psi_psi=np.einsum("s,ksi,ksj->kij", trapezoid, psi, psi, optimize=True),
        psi_u=sample_time * np.einsum("ksi,ksj->kij", step_mean_psi, U, optimize=True),
        alpha=alpha,
    )
