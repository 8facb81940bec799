"""Control allocation, eq. (4): ``[u_φ, u_θ, u_ψ, u_z]ᵀ = G ω̄²``.

``G`` is the airframe's mixer, which the flight computer is configured with (the paper gives
its ``G_m`` with the model): rows roll, pitch, yaw, collective, columns the rotors.  ``G_M``
is the paper's, the "+" layout of docs/decisions.md E1, and every function here defaults to
it; another airframe's mixer (an X frame's, ``quadsim.sim.mixer``) is passed in.
"""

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


def mixer_inverse(G) -> np.ndarray:
    """``G⁻¹`` of a mixer ``(4, 4)``: ``G_M_INV`` itself for the paper's ``G_M`` (the same numbers, bit for bit).

    Raises
    ------
    ValueError
        If ``G`` is not 4 × 4.
    """
    G = np.asarray(G, dtype=float)
    if G.shape != (4, 4):
        raise ValueError(f"a mixer must be 4 x 4, got {G.shape}")
    return G_M_INV if np.array_equal(G, G_M) else np.linalg.inv(G)


@compiled
def allocate_into(out, u_tau, u_z, g_inv):
    """Rotor commands ``ω̄² = G⁻¹ [u_τ; u_z]`` for the team, eq. (4), in place."""
    for i in range(u_tau.shape[0]):
        for r in range(4):
            out[i, r] = g_inv[r, 0] * u_tau[i, 0] + g_inv[r, 1] * u_tau[i, 1] + g_inv[r, 2] * u_tau[i, 2] + g_inv[r, 3] * u_z[i]


def allocate(u_tau: np.ndarray, u_z: np.ndarray, G=G_M) -> np.ndarray:
    """Rotor commands ``ω̄² = G⁻¹ [u_τ; u_z]`` for the team, ``(N, 4)``, eq. (4).

    Parameters
    ----------
    u_tau : (N, 3) attitude inputs ``[u_φ, u_θ, u_ψ]``
    u_z : (N,) collective input
    G : (4, 4) the airframe's mixer, default the paper's ``G_M``
    """
    out = np.empty((len(u_z), 4))
    allocate_into(out, np.ascontiguousarray(u_tau, dtype=float), np.ascontiguousarray(u_z, dtype=float), mixer_inverse(G))
    return out


def virtual_inputs(rotor_cmd: np.ndarray, G=G_M) -> np.ndarray:
    """``[u_φ, u_θ, u_ψ, u_z]`` of rotor commands, ``(..., 4)``, eq. (4), with the mixer ``G`` (default ``G_M``)."""
    return rotor_cmd @ np.asarray(G, dtype=float).T
