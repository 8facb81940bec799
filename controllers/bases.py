"""Polynomial feature bases for the critic and the actor of the IRL learner.

The critic ``V(X) = W_c^T phi(X)`` and the actor ``u(X) = W_a^T psi(X)`` of the
paper's Algorithms 3.2 and 3.3 (equations (16) and (24)) are linear in their
weights over a fixed basis.  Here both bases are sets of monomials of the state.
"""

from __future__ import annotations

from itertools import combinations_with_replacement
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["PolynomialBasis"]


class PolynomialBasis:
    """All monomials of an ``n``-dimensional state whose total degree is in a set.

    Parameters
    ----------
    n_states : int
        Dimension ``n`` of the state ``X``.
    degrees : sequence of int
        Total degrees to include, each ``>= 0``; duplicates are ignored.  For
        example ``(2,)`` is a quadratic critic, ``(0, 1, 2)`` an affine-quadratic
        critic, ``(1,)`` a linear actor and ``(0, 1)`` an affine actor.

    Attributes
    ----------
    n_states : int
        Dimension of the state.
    degrees : tuple of int
        The included degrees, sorted ascending.
    n_features : int
        Number of monomials, ``sum_d C(n + d - 1, d)``.
    exponents : ndarray of int, shape (n_features, n_states)
        Row ``k`` holds the power of each state component in feature ``k``.

    Notes
    -----
    Features are ordered by degree ascending, then lexicographically in the
    state indices: degree 1 is ``x_0, ..., x_{n-1}``; degree 2 is ``x_i x_j`` for
    ``i <= j`` in row-major order (``x_0^2, x_0 x_1, ..., x_1^2, ...``).
    """

    def __init__(self, n_states: int, degrees: Sequence[int]) -> None:
        if int(n_states) != n_states or n_states < 1:
            raise ValueError(f"n_states must be a positive integer, got {n_states!r}")
        degrees = tuple(degrees)
        if not degrees:
            raise ValueError("degrees must contain at least one degree")
        if any(int(d) != d or d < 0 for d in degrees):
            raise ValueError(f"degrees must be non-negative integers, got {degrees!r}")
        self.n_states = int(n_states)
        self.degrees = tuple(sorted({int(d) for d in degrees}))
        # One (n_features_d, d) array of state indices per degree: a monomial of
        # degree d is the product of the d state components it lists.
        self._index_tuples = [self._index_tuples_of_degree(self.n_states, d) for d in self.degrees]
        self.exponents = np.concatenate(
            [np.stack([np.bincount(row, minlength=self.n_states) for row in idx]) for idx in self._index_tuples]
        ).astype(int)
        self.n_features = int(self.exponents.shape[0])

    @staticmethod
    def _index_tuples_of_degree(n_states: int, degree: int) -> np.ndarray:
        """State indices ``i_1 <= ... <= i_d`` of every monomial of one degree, shape (count, d)."""
        combos = list(combinations_with_replacement(range(n_states), degree))
        return np.array(combos, dtype=np.intp).reshape(len(combos), degree)

    def __call__(self, X: Any) -> np.ndarray:
        """Evaluate the features.

        Parameters
        ----------
        X : array_like, shape (..., n_states)
            States, with any leading batch dimensions.

        Returns
        -------
        ndarray, shape (..., n_features)
            The monomials of each state, in the documented order.
        """
        X = np.asarray(X, dtype=float)
        if X.ndim == 0 or X.shape[-1] != self.n_states:
            raise ValueError(f"expected states with last dimension {self.n_states}, got shape {X.shape}")
        return np.concatenate([self._monomials(X, idx) for idx in self._index_tuples], axis=-1)

    @staticmethod
    def _monomials(X: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Products ``prod_c X[..., idx[:, c]]`` for one degree (a loop over the degree only)."""
        out = np.ones(X.shape[:-1] + (idx.shape[0],))
        for column in idx.T:
            out = out * X[..., column]
        return out

    def _degree_slice(self, degree: int) -> slice | None:
        """Slice of the features of one degree, or None when the degree is absent."""
        start = 0
        for d, idx in zip(self.degrees, self._index_tuples):
            if d == degree:
                return slice(start, start + idx.shape[0])
            start += idx.shape[0]
        return None

    def linear_indices(self) -> np.ndarray:
        """Indices of the degree-1 features, in state order.

        Returns
        -------
        ndarray of int, shape (n_states,)
            ``phi(X)[linear_indices()] == X``.

        Raises
        ------
        ValueError
            If degree 1 is not part of the basis.
        """
        block = self._degree_slice(1)
        if block is None:
            raise ValueError(f"basis with degrees {self.degrees} has no degree-1 features")
        return np.arange(block.start, block.stop)

    def constant_index(self) -> int | None:
        """Index of the degree-0 (constant) feature, or None when absent."""
        block = self._degree_slice(0)
        return None if block is None else block.start

    def describe(self) -> dict:
        """JSON-able description, inverse of :meth:`from_description`."""
        return {"n_states": self.n_states, "degrees": list(self.degrees)}

    @classmethod
    def from_description(cls, description: Mapping[str, Any]) -> "PolynomialBasis":
        """Rebuild a basis from the output of :meth:`describe`."""
        return cls(description["n_states"], description["degrees"])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PolynomialBasis):
            return NotImplemented
        return self.describe() == other.describe()

    def __hash__(self) -> int:
        return hash((self.n_states, self.degrees))

    def __repr__(self) -> str:
        return f"PolynomialBasis(n_states={self.n_states}, degrees={self.degrees}, n_features={self.n_features})"
