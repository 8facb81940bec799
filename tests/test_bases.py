"""Polynomial feature bases of the IRL critic and actor."""

from __future__ import annotations

import json
from itertools import combinations_with_replacement
from math import comb

import numpy as np
import pytest
from quadsim.controllers.bases import PolynomialBasis


def direct_monomials(X: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """Reference evaluation: prod_i x_i^{e_i}, one feature at a time."""
    return np.stack([np.prod(X**e, axis=-1) for e in exponents], axis=-1)


@pytest.mark.parametrize("n", [1, 2, 3, 6, 12])
@pytest.mark.parametrize("degree", [0, 1, 2, 3, 4])
def test_feature_count_is_multiset_count(n, degree):
    basis = PolynomialBasis(n, (degree,))
    assert basis.n_features == comb(n + degree - 1, degree)
    assert basis.exponents.shape == (basis.n_features, n)
    assert np.all(basis.exponents.sum(axis=1) == degree)
    assert len({tuple(e) for e in basis.exponents}) == basis.n_features


def test_quadratic_count_and_mixed_degrees():
    assert PolynomialBasis(12, (2,)).n_features == 12 * 13 // 2
    assert PolynomialBasis(4, (0, 1, 2)).n_features == 1 + 4 + 10
    assert PolynomialBasis(4, (2, 0, 1, 2)).degrees == (0, 1, 2)


def test_ordering():
    basis = PolynomialBasis(3, (0, 1, 2))
    expected = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 0, 0], [1, 1, 0], [1, 0, 1], [0, 2, 0], [0, 1, 1], [0, 0, 2]]
    np.testing.assert_array_equal(basis.exponents, expected)
    cubic = PolynomialBasis(3, (3,))
    order = [tuple(np.repeat(np.arange(3), e)) for e in cubic.exponents]
    assert order == list(combinations_with_replacement(range(3), 3))


@pytest.mark.parametrize("degrees", [(2,), (0, 1, 2), (1,), (0, 1), (3,), (1, 3, 4)])
def test_values_match_direct_product_of_powers(degrees):
    rng = np.random.default_rng(0)
    X = rng.standard_normal((5, 7, 4))
    basis = PolynomialBasis(4, degrees)
    values = basis(X)
    assert values.shape == (5, 7, basis.n_features)
    np.testing.assert_allclose(values, direct_monomials(X, basis.exponents), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(basis(X[0, 0]), values[0, 0], rtol=0, atol=0)


def test_quadratic_form_identity():
    """x^T P x = w^T phi(x) with w_ii = P_ii and w_ij = 2 P_ij (i < j)."""
    rng = np.random.default_rng(1)
    n = 5
    M = rng.standard_normal((n, n))
    P = M + M.T
    basis = PolynomialBasis(n, (2,))
    i, j = np.triu_indices(n)
    w = np.where(i == j, 1.0, 2.0) * P[i, j]
    X = rng.standard_normal((10, n))
    np.testing.assert_allclose(basis(X) @ w, np.einsum("ki,ij,kj->k", X, P, X), rtol=1e-12)


def test_linear_and_constant_indices():
    basis = PolynomialBasis(3, (0, 1, 2))
    x = np.array([2.0, -3.0, 5.0])
    np.testing.assert_array_equal(basis(x)[basis.linear_indices()], x)
    assert basis.constant_index() == 0 and basis(x)[0] == 1.0
    assert PolynomialBasis(3, (1, 2)).constant_index() is None
    np.testing.assert_array_equal(PolynomialBasis(3, (1,)).linear_indices(), [0, 1, 2])
    with pytest.raises(ValueError, match="degree-1"):
        PolynomialBasis(3, (2,)).linear_indices()


def test_describe_round_trip():
    basis = PolynomialBasis(12, (0, 1, 2))
    description = json.loads(json.dumps(basis.describe()))
    assert description == {"n_states": 12, "degrees": [0, 1, 2]}
    rebuilt = PolynomialBasis.from_description(description)
    assert rebuilt == basis
    np.testing.assert_array_equal(rebuilt.exponents, basis.exponents)


@pytest.mark.parametrize("n,degrees", [(0, (2,)), (2, ()), (2, (-1,)), (2, (1.5,))])
def test_invalid_arguments(n, degrees):
    with pytest.raises(ValueError):
        PolynomialBasis(n, degrees)


def test_wrong_state_dimension():
    with pytest.raises(ValueError, match="last dimension 3"):
        PolynomialBasis(3, (2,))(np.zeros((4, 2)))
