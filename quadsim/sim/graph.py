"""The communication graph: weighted digraph w_ij, pinning gains ρ_i, Laplacian (Section 2.1).

``w_ij > 0`` means quadrotor *i* receives quadrotor *j*'s observer state.  The leader
reaches quadrotor *i* when a directed path of such links leads from a pinned quadrotor
to *i*; a graph in which it does not reach everyone is rejected, naming who is cut off.
"""

from __future__ import annotations

import numpy as np


class GraphError(ValueError):
    """An unusable graph; ``field`` names the scenario field at fault."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


class CommunicationGraph:
    """Adjacency ``W`` (N, N), pinning gains ``P = diag(ρ)``, Laplacian ``L = D − W``."""

    def __init__(self, adjacency: np.ndarray, pin_gains: np.ndarray):
        W = np.asarray(adjacency, dtype=float)
        pins = np.asarray(pin_gains, dtype=float)
        n = W.shape[0]
        if W.shape != (n, n) or pins.shape != (n,):
            raise GraphError("graph", f"adjacency must be N×N and pin_gains N long (N = {n})")
        if (W < 0).any():
            i, j = np.argwhere(W < 0)[0]
            raise GraphError("graph.adjacency", f"negative weight w_{i + 1}{j + 1} = {W[i, j]}")
        if (pins < 0).any():
            raise GraphError("graph.pin_gains", "pinning gains must be ≥ 0")
        loops = np.flatnonzero(np.diag(W) != 0)
        if loops.size:
            raise GraphError("graph.adjacency", f"self-loop on quadrotor {loops[0] + 1} (w_{loops[0] + 1}{loops[0] + 1} ≠ 0)")
        self.adjacency = W
        self.pin_gains = pins
        unreachable = self.unreachable_from_leader()
        if unreachable:
            who = ", ".join(str(i + 1) for i in unreachable)
            raise GraphError(
                "graph",
                f"the leader does not reach quadrotor(s) {who} through a directed path "
                "(pin one of them or add links from a reached quadrotor)",
            )

    @property
    def n(self) -> int:
        return self.adjacency.shape[0]

    @property
    def laplacian(self) -> np.ndarray:
        """``L = D − W`` with ``D = diag(Σ_j w_ij)`` (in-degrees)."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    def unreachable_from_leader(self) -> list[int]:
        """0-based indices of quadrotors the leader's information never reaches."""
        reached = self.pin_gains > 0
        while True:
            # i is reached if it listens (w_ij > 0) to some reached j
            new = reached | ((self.adjacency > 0) & reached[None, :]).any(axis=1)
            if (new == reached).all():
                break
            reached = new
        return [int(i) for i in np.flatnonzero(~reached)]
