"""Control allocation, eq. (4): ``[u_φ, u_θ, u_ψ, u_z]ᵀ = G_m ω̄²``."""

from __future__ import annotations

import numpy as np

from .kernels import allocate_into

#: G_m of eq. (4), rotor layout of docs/decisions.md E1.
G_M = np.array(
    [
        [0.0, 1.0, 0.0, -1.0],
        [1.0, 0.0, -1.0, 0.0],
        [1.0, -1.0, 1.0, -1.0],
        [1.0, 1.0, 1.0, 1.0],
    ]
)
G_M_INV = np.linalg.inv(G_M)


def allocate(u_tau: np.ndarray, u_z: np.ndarray) -> np.ndarray:
    """Rotor commands ``ω̄² = G_m⁻¹ [u_τ; u_z]`` for the team, ``(N, 4)``, eq. (4).

    Parameters
    ----------
    u_tau : (N, 3) attitude inputs ``[u_φ, u_θ, u_ψ]``
    u_z : (N,) collective input
    """
    out = np.empty((len(u_z), 4))
    allocate_into(out, np.ascontiguousarray(u_tau, dtype=float), np.ascontiguousarray(u_z, dtype=float), G_M_INV)
    return out


def virtual_inputs(rotor_cmd: np.ndarray) -> np.ndarray:
    """``[u_φ, u_θ, u_ψ, u_z]`` of rotor commands, ``(..., 4)``, eq. (4)."""
    return rotor_cmd @ G_M.T
