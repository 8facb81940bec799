"""Distributed observer of the leader, eq. (9), vectorised over the team.

Each quadrotor *i* estimates ``ς_i = [p̂_ri; dp̂_ri]`` (the leader's state plus its own
offset ``δ̄_i``) from its neighbours' estimates and, if pinned, the leader's state:

    dς_i/dt = A_p0 ς_i + γ_i [ Σ_j w_ij (ς_j − ς_i + δ̄_ij) + ρ_i (x_p0 + δ̄_i − ς_i) ]

With ``δ̄_ij = δ̄_i − δ̄_j`` the error ``x̃_i = ς_i − δ̄_i − x_p0`` obeys
``dx̃/dt = (I_N ⊗ A_p0 − Γ(L + P) ⊗ I_6) x̃`` (docs/paper-notes.md §5).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg import expm
from scipy.sparse import csr_array

from .kernels import as_float64, observer_dense_step, observer_factored_step

#: Entries of ``e^{−Γ(L+P)T}`` below this fraction of its largest are dropped (:class:`FactoredTransition`):
#: over one period a node hears its neighbours at graph distance d with weight ~(γT)^d/d!, so on a
#: sparse graph most entries are far below float64 resolution of any product they enter.
SPARSE_TOLERANCE = 1e-18


class DistributedObserver:
    """Observer (9) for N quadrotors: its right-hand side and error dynamics (see :class:`ObserverIntegrator`).

    Parameters
    ----------
    adjacency : (N, N) weights ``w_ij`` (i listens to j)
    pin_gains : (N,) ``ρ_i``
    gain : scalar or (N,) ``γ_i``
    leader_dynamics : (6, 6) ``A_p0``
    offsets : (N, 3) ``δ_i``; the pair offsets ``δ_ij = δ_i − δ_j`` follow
    """

    def __init__(self, adjacency, pin_gains, gain, leader_dynamics, offsets):
        self.W = np.asarray(adjacency, dtype=float)
        self.pins = np.asarray(pin_gains, dtype=float)
        self.n = self.W.shape[0]
        self.gamma = np.broadcast_to(np.asarray(gain, dtype=float), (self.n,)).copy()
        self.A0 = np.asarray(leader_dynamics, dtype=float)
        offsets = np.asarray(offsets, dtype=float)
        self.delta_bar = np.concatenate([offsets, np.zeros_like(offsets)], axis=1)  # (N, 6)
        self.degree = self.W.sum(axis=1)
        # Σ_j w_ij δ̄_ij = d_i δ̄_i − Σ_j w_ij δ̄_j: constant, computed once
        self._pair_term = self.degree[:, None] * self.delta_bar - self.W @ self.delta_bar

    def derivative(self, zeta: np.ndarray, leader_state: np.ndarray) -> np.ndarray:
        """Right-hand side of (9) for all quadrotors, ``(N, 6)``."""
        coupling = self.W @ zeta - self.degree[:, None] * zeta + self._pair_term
        pinning = self.pins[:, None] * (leader_state[None, :] + self.delta_bar - zeta)
        return zeta @ self.A0.T + self.gamma[:, None] * (coupling + pinning)

    def error_matrix(self) -> np.ndarray:
        """``I_N ⊗ A_p0 − Γ(L + P) ⊗ I_6``: the estimation-error dynamics (6N × 6N)."""
        L = np.diag(self.degree) - self.W
        return np.kron(np.eye(self.n), self.A0) - np.kron(self.gamma[:, None] * (L + np.diag(self.pins)), np.eye(6))

    def stable_substeps(self, period: float) -> int:
        """RK4 substeps per ``period`` so that |λ| h ≤ 0.5 for every error eigenvalue."""
        lam = np.abs(np.linalg.eigvals(self.error_matrix())).max()
        return max(1, int(np.ceil(lam * period / 0.5)))


class ObserverIntegrator:
    """Steps a :class:`DistributedObserver` over a fixed period.

    ``method="exact"``: (9) together with the leader is a linear time-invariant system
    in ``[ς_1 … ς_N; x_p0; 1]``, so one period is one matrix product with its matrix
    exponential (exact to round-off).  On a sparse team, where most entries of
    ``e^{−Γ(L+P)T}`` fall below :data:`SPARSE_TOLERANCE` of its largest, that product is
    applied in factors (:class:`FactoredTransition`); otherwise as the dense ``(6N+7)²``
    matrix.  ``method="rk4"``: RK4 substeps with ``|λ| h ≤ 0.5``.  ``"auto"`` is exact,
    except on a dense team of more than 300, where it is RK4.
    """

    def __init__(self, observer: DistributedObserver, period: float, method: str = "auto"):
        if method not in ("exact", "rk4", "auto"):
            raise ValueError(f"observer method must be 'exact', 'rk4' or 'auto', got {method!r}")
        self.observer, self.period = observer, period
        self._transition = FactoredTransition.of(observer, period) if method != "rk4" else None
        if method == "auto":
            method = "exact" if self._transition is not None or observer.n <= 300 else "rk4"
        self.method = method
        if method == "exact":
            if self._transition is None:
                self._transition = self._dense_transition()
                self._stacked = np.ones(6 * observer.n + 7)  # [ς; x_p0; 1], filled each step
        else:
            self.substeps = observer.stable_substeps(period)
            self.h = period / self.substeps
            self._half = expm(observer.A0 * self.h / 2).T
            self._full = expm(observer.A0 * self.h).T

    @property
    def transition(self) -> "np.ndarray | FactoredTransition | None":
        """One period's transition: the dense ``(6N, 6N+7)`` rows, a :class:`FactoredTransition`, or None for RK4."""
        return self._transition

    def _dense_transition(self) -> np.ndarray:
        """The first 6N rows of the exponential of the whole ``(6N+7)²`` system."""
        ob, n = self.observer, self.observer.n
        size = 6 * n + 7
        M = np.zeros((size, size))
        M[: 6 * n, : 6 * n] = ob.error_matrix()  # ς-to-ς block of (9) is the error matrix
        M[: 6 * n, 6 * n : 6 * n + 6] = np.kron((ob.gamma * ob.pins)[:, None], np.eye(6))
        const = ob.gamma[:, None] * (ob._pair_term + ob.pins[:, None] * ob.delta_bar)
        M[: 6 * n, -1] = const.ravel()
        M[6 * n : 6 * n + 6, 6 * n : 6 * n + 6] = ob.A0
        return expm(M * self.period)[: 6 * n]

    def step(self, zeta: np.ndarray, leader_state: np.ndarray) -> np.ndarray:
        """Advance ``ς`` (N, 6) by one period from a leader state at the period's start."""
        if self.method == "exact":  # one compiled call; a new array: a logged ς is never overwritten
            T = self._transition
            if isinstance(T, np.ndarray):
                return observer_dense_step(T, self._stacked, as_float64(zeta), as_float64(leader_state))
            indptr, indices, data = T.rows
            return observer_factored_step(indptr, indices, data, T.leader, T.constant, as_float64(zeta), as_float64(leader_state))
        f, h = self.observer.derivative, self.h
        x0 = np.asarray(leader_state, dtype=float)
        for _ in range(self.substeps):
            xm, x1 = x0 @ self._half, x0 @ self._full
            k1 = f(zeta, x0)
            k2 = f(zeta + 0.5 * h * k1, xm)
            k3 = f(zeta + 0.5 * h * k2, xm)
            k4 = f(zeta + h * k3, x1)
            zeta = zeta + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            x0 = x1
        return zeta


@dataclass(frozen=True)
class FactoredTransition:
    """One observer period of a large sparse team, in factors (:meth:`of`)::

        ς(t + T) = E_N (ς(t) − 1 x_p0ᵀ) E_6ᵀ + 1 (E_6 x_p0)ᵀ + H        (rows ς_i)

    ``s = ς − 1 ⊗ x_p0`` obeys ``ds/dt = M s + g`` (``M`` the error matrix, ``g`` the offsets'
    constant): the pinning and leader terms cancel because ``L 1 = 0``.  The two terms of
    ``M = I_N ⊗ A_p0 − Γ(L + P) ⊗ I_6`` commute, so ``e^{MT} = E_N ⊗ E_6`` with
    ``E_N = e^{−Γ(L+P)T}`` (N × N, sparse: entries below :data:`SPARSE_TOLERANCE` of its largest
    dropped) and ``E_6 = e^{A_p0 T}``; ``H = ∫_0^T e^{−Γ(L+P)τ} G e^{A_p0ᵀ τ} dτ`` (``G`` the
    rows of ``g``) is the upper-right block of one ``(N + 6)²`` exponential (Van Loan's), times
    ``E_6ᵀ``.  Equal to the dense ``(6N + 7)²`` exponential's product to round-off, at a
    fraction of its cost to build and to apply.
    """

    team: csr_array  # E_N
    leader: np.ndarray  # E_6, (6, 6)
    constant: np.ndarray  # H, (N, 6)

    @cached_property
    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``E_N``'s compressed rows ``(indptr, indices, data)``, the indices as int64: the kernel
        reads them a third faster than scipy's int32 (N = 300 here: 33 against 48 µs a period)."""
        E = self.team
        return E.indptr.astype(np.int64), E.indices.astype(np.int64), E.data

    @classmethod
    def of(cls, observer: DistributedObserver, period: float) -> FactoredTransition | None:
        """The factors, or None where they would not save three quarters of the dense product's work.

        Per period the factors cost about 6 multiply-adds per kept entry of ``E_N`` and 48 per
        quadrotor, the dense product 6N (6N + 7): small teams keep the dense form.
        """
        ob, n = observer, observer.n
        K = ob.gamma[:, None] * (np.diag(ob.degree) - ob.W + np.diag(ob.pins))  # Γ(L + P)
        G = ob.gamma[:, None] * (ob._pair_term + ob.pins[:, None] * ob.delta_bar)  # g, row i = g_i
        V = np.zeros((n + 6, n + 6))
        V[:n, :n], V[:n, n:], V[n:, n:] = -K, G, -ob.A0.T
        F = expm(V * period)
        E_N = F[:n, :n].copy()
        small = np.abs(E_N) < SPARSE_TOLERANCE * np.abs(E_N).max()
        if 6 * np.count_nonzero(~small) + 48 * n > 0.25 * 6 * n * (6 * n + 7):
            return None
        E_N[small] = 0.0
        E6 = expm(ob.A0 * period)
        return cls(csr_array(E_N), np.ascontiguousarray(E6), np.ascontiguousarray(F[:n, n:] @ E6.T))
