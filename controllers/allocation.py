"""Control allocation, eq. (4): ``[u_φ, u_θ, u_ψ, u_z]ᵀ = G_m ω̄²``."""

from __future__ import annotations

import numpy as np

from .jit import compiled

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


@compiled
def allocate_into(out, u_tau, u_z, g_inv):
    """Rotor commands ``ω̄² = G⁻¹ [u_τ; u_z]`` for the team, eq. (4), in place."""
    for i in range(u_tau.shape[0]):
        for r in range(4):
            out[i, r] = g_inv[r, 0] * u_tau[i, 0] + g_inv[r, 1] * u_tau[i, 1] + g_inv[r, 2] * u_tau[i, 2] + g_inv[r, 3] * u_z[i]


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
