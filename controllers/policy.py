"""Policies ``u = W_aᵀ ψ(X)`` on a polynomial basis, one weight matrix per quadrotor.

The learned actors of Algorithms 3.2/3.3 and the model-based LQR gains share this
form (a linear gain is the basis of degree 1, an affine one adds degree 0), so the
closed loop evaluates every policy the same way, for the whole team at once.
"""

from __future__ import annotations

import numpy as np

from .bases import PolynomialBasis
from .jit import compiled


@compiled
def affine_policy(out, X, lin, const):
    """``u_i = X_iᵀ L_i + c_i`` for the team, in place: ``X`` (N, n), ``lin`` (N, n, m), ``const`` (N, m)."""
    n_quads, n = X.shape
    m = const.shape[1]
    if m == 3:  # the position and attitude policies: three sums side by side, each in the same order as below
        for i in range(n_quads):
            a0 = a1 = a2 = 0.0
            for k in range(n):
                x = X[i, k]
                a0 += x * lin[i, k, 0]
                a1 += x * lin[i, k, 1]
                a2 += x * lin[i, k, 2]
            out[i, 0] = a0 + const[i, 0]
            out[i, 1] = a1 + const[i, 1]
            out[i, 2] = a2 + const[i, 2]
        return
    for i in range(n_quads):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += X[i, k] * lin[i, k, j]
            out[i, j] = acc + const[i, j]


class PolynomialPolicy:
    """Team policy: ``u_i = W_iᵀ ψ(T X_i)``.

    Parameters
    ----------
    basis : the actor basis ψ on the learning coordinates ``z = T X``
    weights : (N, nψ, m) one weight matrix per quadrotor
    input_map : ``T`` (n_basis, n) from the controller's state ``X`` to the basis
        coordinates (e.g. the tracking error ``[x − x_r; dx − dx_r]``); identity if None
    """

    def __init__(self, basis: PolynomialBasis, weights: np.ndarray, input_map: np.ndarray | None = None):
        weights = np.asarray(weights, dtype=float)
        if weights.ndim != 3 or weights.shape[1] != basis.n_features:
            raise ValueError(f"weights must be (N, {basis.n_features}, m), got {weights.shape}")
        self.input_map = np.eye(basis.n_states) if input_map is None else np.asarray(input_map, dtype=float)
        if self.input_map.shape[0] != basis.n_states:
            raise ValueError(f"input_map must have {basis.n_states} rows, got {self.input_map.shape}")
        self.basis = basis
        self.weights = weights
        # affine bases (degrees ⊆ {0, 1}) are evaluated as one batched matrix product
        self._affine = set(basis.degrees) <= {0, 1}
        if self._affine:
            lin = basis.linear_indices() if 1 in basis.degrees else []
            self._lin = np.ascontiguousarray(self.input_map.T @ weights[:, lin, :])  # (N, n, m) on X
            c = basis.constant_index()
            self._const = np.ascontiguousarray(weights[:, c, :]) if c is not None else np.zeros((weights.shape[0], weights.shape[2]))

    @classmethod
    def linear(cls, gain: np.ndarray, offset: np.ndarray | None = None) -> "PolynomialPolicy":
        """``u = offset − gain·X`` from gains ``(N, m, n)`` and offsets ``(N, m)``."""
        gain = np.asarray(gain, dtype=float)
        n_quads, m, n = gain.shape
        basis = PolynomialBasis(n, (0, 1))
        weights = np.zeros((n_quads, basis.n_features, m))
        weights[:, basis.linear_indices(), :] = -np.transpose(gain, (0, 2, 1))
        if offset is not None:
            weights[:, basis.constant_index(), :] = offset
        return cls(basis, weights)

    @property
    def affine(self) -> bool:
        """Whether the basis is affine (degrees ⊆ {0, 1}): then ``u_i = X_iᵀ L_i + c_i`` (:meth:`affine_terms`)."""
        return self._affine

    def affine_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """``(L, c)`` of an affine policy, ``(N, n, m)`` on ``X`` and ``(N, m)``: the arrays it is evaluated with."""
        if not self._affine:
            raise ValueError(f"the policy's basis has degrees {self.basis.degrees}: not affine")
        return self._lin, self._const

    @property
    def n_quads(self) -> int:
        return self.weights.shape[0]

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """``(N, m)`` inputs for states ``X`` shaped ``(N, n)``."""
        if self._affine:  # X_iᵀ L_i + c_i, one compiled call for the team
            X = np.ascontiguousarray(X, dtype=float)
            out = np.empty(self._const.shape)
            affine_policy(out, X, self._lin, self._const)
            return out
        return np.einsum("nf,nfm->nm", self.basis(X @ self.input_map.T), self.weights)

    @property
    def n_states(self) -> int:
        """Dimension of the controller's state ``X``."""
        return self.input_map.shape[1]

    def at_zero(self) -> np.ndarray:
        """The policy at ``X = 0``, ``(N, m)`` (the constant part)."""
        return self(np.zeros((self.n_quads, self.n_states)))

    def gains(self) -> np.ndarray:
        """Linear part ``(N, m, n)`` on ``X`` with ``u ≈ const − gain·X``."""
        lin = self.weights[:, self.basis.linear_indices(), :]  # (N, n_basis, m)
        return -np.transpose(self.input_map.T @ lin, (0, 2, 1))
