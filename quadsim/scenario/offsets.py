"""Formation offsets δ_i: given directly, or solved from pair offsets δ_ij with Σδ_i = 0."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from quadsim.errors import ScenarioError


def resolve_offsets(offsets: Sequence[Any] | None, pair_offsets: Sequence[Any] | None, n: int, source: str) -> np.ndarray:
    """δ_i from ``formation.offsets`` or ``formation.pair_offsets`` (records with ``i``, ``j``, ``delta``);
    pairs are checked against the offsets (or the offsets solved from them with Σδ_i = 0)."""
    if offsets is None and not pair_offsets:
        raise ScenarioError(source, "formation", "give `offsets` (δ_i) or `pair_offsets` (δ_ij)")
    pairs = pair_offsets or []
    for k, pr in enumerate(pairs):
        for side in ("i", "j"):
            if getattr(pr, side) > n:
                raise ScenarioError(source, f"formation.pair_offsets.{k + 1}.{side}", f"quadrotor {getattr(pr, side)} > N = {n}")
        if pr.i == pr.j:
            raise ScenarioError(source, f"formation.pair_offsets.{k + 1}", "i and j must differ")
    if offsets is not None:
        delta = np.asarray(offsets, dtype=float)
        if delta.shape != (n, 3):
            raise ScenarioError(source, "formation.offsets", f"expected {n} offsets of 3 numbers, got shape {delta.shape}")
    else:
        # least squares on δ_i − δ_j = δ_ij with the centroid row Σδ_i = 0
        rows = np.zeros((len(pairs) + 1, n))
        rhs = np.zeros((len(pairs) + 1, 3))
        for k, pr in enumerate(pairs):
            rows[k, pr.i - 1], rows[k, pr.j - 1], rhs[k] = 1.0, -1.0, pr.delta
        rows[-1] = 1.0
        if np.linalg.matrix_rank(rows) < n:
            raise ScenarioError(source, "formation.pair_offsets", "the pairs do not connect every quadrotor: δ_i is not determined")
        delta = np.linalg.lstsq(rows, rhs, rcond=None)[0]
    for k, pr in enumerate(pairs):
        got = delta[pr.i - 1] - delta[pr.j - 1]
        if np.max(np.abs(got - np.asarray(pr.delta))) > 1e-9 * max(1.0, float(np.max(np.abs(pr.delta)))):
            raise ScenarioError(
                source,
                f"formation.pair_offsets.{k + 1}",
                f"δ_{pr.i}{pr.j} = {list(pr.delta)} is inconsistent with the other offsets (they give {got.round(6).tolist()})",
            )
    return delta
