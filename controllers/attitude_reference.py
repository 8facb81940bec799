"""Attitude references from the position input, eq. (17) and its exact form (docs/decisions.md E13).

The position loop asks for ``u_p = R(Θ) e3 u_z`` (eq. (5)).  Given a yaw ψ, the exact
inversion is ``u_z = ‖u_p‖``, ``φ_r = asin((u_px sψ − u_py cψ)/u_z)``,
``θ_r = atan2(u_px cψ + u_py sψ, u_pz)``.  The paper's (17) divides by the *current*
angles instead; it is kept as an option.  Before either, a flight stack limits the thrust
vector's tilt and size (:func:`limit_thrust_vector`).

Each law is one compiled kernel for one quadrotor (:func:`exact_reference_of`,
:func:`paper_reference_of`, :func:`limit_thrust_of`), which the compiled chains call; the
array functions are thin wrappers that run it over the team.
"""

from __future__ import annotations

import math

import numpy as np

from .inlined import inlined
from .jit import compiled

__all__ = [
    "MIN_THRUST", "NO_TILT_LIMIT", "exact_reference_of", "paper_reference_of", "limit_thrust_of", "limit_constants",
    "exact_attitude_reference", "paper_attitude_reference", "limit_thrust_vector",
]  # fmt: skip

#: Smallest collective ``u_z`` an attitude reference divides by (input units).
MIN_THRUST = 1e-6

#: The tilt limit where only the thrust range is set: just short of π/2, where ``tan`` is finite.
NO_TILT_LIMIT = np.pi / 2 - 1e-9


@inlined
def exact_reference_of(ux, uy, uz, yaw):
    """``(u_z, φ_r, θ_r)`` with ``R(φ_r, θ_r, ψ) e3 u_z = u_p`` exactly (E13), for one quadrotor."""
    sy, cy = math.sin(yaw), math.cos(yaw)
    u_z = max(math.sqrt(ux * ux + uy * uy + uz * uz), MIN_THRUST)
    phi_r = math.asin(min(max((ux * sy - uy * cy) / u_z, -1.0), 1.0))
    theta_r = math.atan2(ux * cy + uy * sy, uz)
    return u_z, phi_r, theta_r


@inlined
def paper_reference_of(ux, uy, uz, phi, theta, psi):
    """``(u_z, φ_r, θ_r)`` exactly as eq. (17) writes them, with the current ``Θ``, for one quadrotor."""
    c = uz / math.cos(theta) / math.cos(phi)
    u_z = MIN_THRUST if abs(c) < MIN_THRUST else c
    phi_r = math.asin(min(max((math.cos(phi) * math.sin(theta) * math.sin(psi) - uy / u_z) / math.cos(psi), -1.0), 1.0))
    theta_r = math.asin(min(max((ux / u_z - math.sin(phi) * math.sin(psi)) / math.cos(psi) / math.cos(phi), -1.0), 1.0))
    return u_z, phi_r, theta_r


@inlined
def limit_thrust_of(ux, uy, uz, z_low, z_high, tan_tilt, u_max):
    """``(ux, uy, uz, limited)``: one quadrotor's thrust vector within the tilt and thrust limits.

    Vertical priority: ``z`` clipped to ``[z_low, z_high]``, then the horizontal part scaled down,
    direction kept, to at most ``min(z tan_tilt, sqrt(u_max² − z²))``; ``limited`` where either acted
    (the vector is then the limited one, else the input unchanged).  ``z_low = u_min cos(max_tilt)``,
    ``z_high = u_max``, ``tan_tilt = tan(max_tilt)`` (:func:`limit_thrust_vector`).
    """
    z = min(max(uz, z_low), z_high)
    h_norm = math.sqrt(ux * ux + uy * uy)
    h_max = min(z * tan_tilt, math.sqrt(max(u_max * u_max - z * z, 0.0)))
    scale = h_max / max(h_norm, 1e-300) if h_norm > h_max else 1.0
    if scale < 1.0 or z != uz:
        return ux * scale, uy * scale, z, True
    return ux, uy, uz, False


@compiled
def _exact_into(out, u_p, yaw):
    for i in range(u_p.shape[0]):
        out[0, i], out[1, i], out[2, i] = exact_reference_of(u_p[i, 0], u_p[i, 1], u_p[i, 2], yaw[i])


@compiled
def _paper_into(out, u_p, euler):
    for i in range(u_p.shape[0]):
        out[0, i], out[1, i], out[2, i] = paper_reference_of(u_p[i, 0], u_p[i, 1], u_p[i, 2], euler[i, 0], euler[i, 1], euler[i, 2])


@compiled
def _limit_into(out, limited, u_p, z_low, z_high, tan_tilt, u_max):
    """:func:`limit_thrust_of` for the team; True where any limit acted."""
    any_limited = False
    for i in range(u_p.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], limited[i] = limit_thrust_of(u_p[i, 0], u_p[i, 1], u_p[i, 2], z_low, z_high, tan_tilt, u_max)
        any_limited = any_limited or limited[i]
    return any_limited


def limit_constants(max_tilt: float, u_min: float, u_max: float) -> tuple[float, float, float, float]:
    """``(z_low, z_high, tan_tilt, u_max)`` of :func:`limit_thrust_of` for a tilt limit and a collective range."""
    return float(u_min * np.cos(max_tilt)), float(u_max), float(np.tan(max_tilt)), float(u_max)


def _team(u_p) -> np.ndarray:
    return np.ascontiguousarray(u_p, dtype=float)


def exact_attitude_reference(u_p: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(u_z, φ_r, θ_r)`` with ``R(φ_r, θ_r, ψ) e3 u_z = u_p`` exactly (E13), each ``(N,)``."""
    u_p = _team(u_p)
    out = np.empty((3, u_p.shape[0]))
    _exact_into(out, u_p, np.ascontiguousarray(np.broadcast_to(yaw, u_p.shape[:1]), dtype=float))
    return out[0], out[1], out[2]


def paper_attitude_reference(u_p: np.ndarray, euler: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(u_z, φ_r, θ_r)`` exactly as eq. (17) writes them, with the current ``Θ``, each ``(N,)``."""
    u_p = _team(u_p)
    out = np.empty((3, u_p.shape[0]))
    _paper_into(out, u_p, _team(euler))
    return out[0], out[1], out[2]


def limit_thrust_vector(u_p: np.ndarray, max_tilt: float, u_min: float, u_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The position input a flight stack would pass on: tilt within ``max_tilt``, thrust within range.

    Vertical priority, as flight stacks do it: the vertical component is kept in
    ``[u_min cos(max_tilt), u_max]`` (so the thrust vector never points down and the vehicle
    never flips), then the horizontal component is scaled down, direction kept, until the
    tilt is at most ``max_tilt`` and the total at most ``u_max``.  Inside the limits ``u_p``
    is returned unchanged.

    Parameters
    ----------
    u_p : (N, 3) requested ``R(Θ) e3 u_z`` (eq. (5)), input units
    max_tilt : largest angle of the thrust axis from the vertical [rad], in (0, π/2)
    u_min, u_max : collective range (input units), ``0 ≤ u_min < u_max``

    Returns
    -------
    (N, 3) the limited input, and (N,) bool: where a limit was active.
    """
    team = _team(u_p)
    out, limited = np.empty_like(team), np.empty(team.shape[0], dtype=bool)
    if not _limit_into(out, limited, team, *limit_constants(max_tilt, u_min, u_max)):
        return u_p, limited
    return out, limited
