"""Fault-tolerant compensation: laws (14)/(22) and bound estimators (15)/(23), and a practical variant.

Both subsystems use the same structure::

    u = ½ u* + û² R u* / (‖R u*‖ û + σ(t))              (14), (22)
    dû/dt = −k_σ σ(t) û + 2 k_σ ‖R u*‖                   (15), (23)

The paper's ``σ(t) = e^{−t}`` vanishes, so the law tends to ``û·u*/‖u*‖``
(docs/decisions.md E12).  ``mode="practical"`` keeps ``σ(t) ≥ σ_floor`` (a continuous law) and projects
``û`` onto ``[0, û_max]`` (a bounded estimator), optionally one estimator per input
channel.  ``signed=True`` (practical, per channel) replaces the law by integral
action on the policy's demand: ``u = u* + û``, ``dû/dt = k_σ(R u* − λ û)``, which
can hold a constant input loss with zero steady error (the bound law cannot without
σ → 0, i.e. without chattering).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .inlined import inlined
from .jit import compiled

__all__ = [
    "bound_law", "bound_rate", "bound_compensation", "signed_compensation", "compensated_input", "estimator_rate",
    "CompensatorConfig", "Compensator",
]  # fmt: skip


# --------------------------------------------------------------------------- the laws, one quadrotor and channel


@inlined
def bound_law(u_star, ru, mag, h, sigma):
    """Law (14)/(22) for one input channel: ``½ u* + û² (R u*) / (‖R u*‖ û + σ)``.

    ``ru`` is that channel's ``R u*``, ``mag`` the magnitude ``‖R u*‖`` (or ``|R u*|`` per channel).
    """
    return 0.5 * u_star + h * h / (mag * h + sigma) * ru


@inlined
def bound_rate(h, mag, sigma, k_sigma):
    """Estimator (15)/(23): ``dû/dt = −k_σ σ û + 2 k_σ ‖R u*‖``."""
    return -k_sigma * sigma * h + 2.0 * k_sigma * mag


# --------------------------------------------------------------------------- the team, in place


@inlined
def weighted_norm(u_star, r_diag, i):
    """``‖R u*_i‖``: the 2-norm over the channels of row ``i``, each weighted by ``R``'s diagonal."""
    norm2 = 0.0
    for j in range(u_star.shape[1]):
        ru = u_star[i, j] * r_diag[j]
        norm2 += ru * ru
    return math.sqrt(norm2)


@compiled
def bound_compensation(out, u_hat_next, u_star, r_diag, u_hat, sigma, k_sigma, dt, per_channel, clip_max):
    """Law (14)/(22) and one forward-Euler step of estimator (15)/(23), in place.

    ``u = ½ u* + û² R u* / (‖R u*‖ û + σ)``, ``û_next = û + dt (−k_σ σ û + 2 k_σ ‖R u*‖)``,
    with ``‖·‖`` the 2-norm over the channels, or each channel's magnitude when ``per_channel``
    (``u_hat`` is then ``(N, m)``, else ``(N, 1)``).  ``û_next`` is projected onto ``[0, clip_max]``
    when ``clip_max ≥ 0`` (practical mode); pass ``clip_max < 0`` for the paper's unprojected law.
    """
    n, m = u_star.shape
    for i in range(n):
        norm = weighted_norm(u_star, r_diag, i)
        for j in range(m):
            mag = abs(u_star[i, j] * r_diag[j]) if per_channel else norm
            k = j if per_channel else 0
            h = u_hat[i, k]
            out[i, j] = bound_law(u_star[i, j], u_star[i, j] * r_diag[j], mag, h, sigma)
            if per_channel or j == 0:
                nxt = h + dt * bound_rate(h, mag, sigma, k_sigma)
                if clip_max >= 0.0:
                    nxt = min(max(nxt, 0.0), clip_max)
                u_hat_next[i, k] = nxt


@compiled
def signed_compensation(out, u_hat_next, u_star, r_diag, u_hat, k_sigma, leak, dt, u_hat_max):
    """``u = u* + û``, ``û_next = clip(û + dt k_σ (R u* − λ û), ±û_max)``, in place (the practical signed variant)."""
    n, m = u_star.shape
    for i in range(n):
        for j in range(m):
            h = u_hat[i, j]
            out[i, j] = u_star[i, j] + h
            nxt = h + dt * (k_sigma * (u_star[i, j] * r_diag[j] - leak * h))
            u_hat_next[i, j] = min(max(nxt, -u_hat_max), u_hat_max)


@compiled
def _bound_law_into(out, u_star, r_diag, u_hat, sigma, per_channel):
    """:func:`bound_law` for the team, ``u_hat`` (N, m) per channel or (N, 1)."""
    n, m = u_star.shape
    for i in range(n):
        norm = weighted_norm(u_star, r_diag, i)
        for j in range(m):
            mag = abs(u_star[i, j] * r_diag[j]) if per_channel else norm
            out[i, j] = bound_law(u_star[i, j], u_star[i, j] * r_diag[j], mag, u_hat[i, j if per_channel else 0], sigma)


@compiled
def _bound_rate_into(out, u_star, r_diag, u_hat, sigma, k_sigma, per_channel):
    """:func:`bound_rate` for the team, into ``out`` shaped like ``u_hat`` ((N, m) per channel or (N, 1))."""
    for i in range(u_hat.shape[0]):
        norm = weighted_norm(u_star, r_diag, i)
        for k in range(u_hat.shape[1]):
            mag = abs(u_star[i, k] * r_diag[k]) if per_channel else norm
            out[i, k] = bound_rate(u_hat[i, k], mag, sigma, k_sigma)


def compensated_input(u_star: np.ndarray, r_diag: np.ndarray, u_hat: np.ndarray, sigma: float, per_channel: bool = False) -> np.ndarray:
    """Fault-tolerant input of eq. (14) (position) or eq. (22) (attitude), ``(N, m)``.

    Parameters
    ----------
    u_star : (N, m) the optimal policy's output ``u*``
    r_diag : (m,) diagonal of ``R``
    u_hat : (N,) bound estimate ``û`` (paper), or (N, m) one per input channel
    sigma : ``σ(t) > 0``
    per_channel : apply the law to each input channel as a scalar subsystem
    """
    u_star = np.ascontiguousarray(u_star, dtype=float)
    out = np.empty_like(u_star)
    r_diag, u_hat = np.ascontiguousarray(r_diag, dtype=float), _columns(np.asarray(u_hat, dtype=float))
    _bound_law_into(out, u_star, r_diag, u_hat, float(sigma), per_channel)
    return out


def estimator_rate(
    u_star: np.ndarray, r_diag: np.ndarray, u_hat: np.ndarray, sigma: float, k_sigma: float, per_channel: bool = False
) -> np.ndarray:
    """``dû/dt`` of eq. (15) (position) or eq. (23) (attitude), shaped like ``u_hat``."""
    u_hat = np.asarray(u_hat, dtype=float)
    out = np.empty(_columns(u_hat).shape)
    _bound_rate_into(
        out, np.ascontiguousarray(u_star, dtype=float), np.ascontiguousarray(r_diag, dtype=float), _columns(u_hat),
        float(sigma), float(k_sigma), per_channel,
    )  # fmt: skip
    return out.reshape(u_hat.shape)


@dataclass(frozen=True)
class CompensatorConfig:
    """Parameters of one subsystem's compensation (scenario ``controller.compensation``)."""

    k_sigma: float
    u_hat0: float
    sigma_rate: float = 1.0
    mode: str = "paper"  # "paper" | "practical"
    sigma_floor: float = 0.0
    u_hat_max: float = np.inf
    per_channel: bool = False
    signed: bool = False
    leak: float = 0.0


class Compensator:
    """State ``û`` (N,) of one subsystem's estimator and the law that uses it."""

    def __init__(self, n: int, r_diag: np.ndarray, config: CompensatorConfig):
        if config.mode not in ("paper", "practical"):
            raise ValueError(f"compensation mode must be 'paper' or 'practical', got {config.mode!r}")
        self.config = config
        self.r_diag = np.asarray(r_diag, dtype=float)
        if config.signed and not (config.per_channel and config.mode == "practical"):
            raise ValueError("a signed estimator is per channel and practical-mode only")
        shape = (n, len(self.r_diag)) if config.per_channel else (n,)
        self.u_hat = np.full(shape, float(config.u_hat0))
        self.applied = self.u_hat  # the estimate the law used at the last step

    def sigma(self, t: float) -> float:
        """``σ(t) = e^{−rate·t}``, floored at ``σ_floor`` in practical mode."""
        s = float(np.exp(-self.config.sigma_rate * t))
        return max(s, self.config.sigma_floor) if self.config.mode == "practical" else s

    def sigmas(self, times: np.ndarray) -> np.ndarray:
        """:meth:`sigma` at every time of ``times`` in one array operation (the same numbers:
        numpy's exponential rounds an array as it rounds each element, ``tests/test_ftc_laws.py``).
        A compiled loop takes σ of all its steps at once; one call per step cost 1 µs each."""
        s = np.exp(-self.config.sigma_rate * np.asarray(times, dtype=float))
        return np.maximum(s, self.config.sigma_floor) if self.config.mode == "practical" else s

    def hold(self, mask: np.ndarray) -> None:
        """Anti-windup: undo the last estimator update of the quadrotors in ``mask`` (N,) bool.

        Called when the compensated input of those quadrotors was cut by a limit downstream
        (tilt, thrust): integrating a demand the vehicle was not given would wind ``û`` up.
        """
        if mask.any():
            self.u_hat = self.u_hat.copy()
            self.u_hat[mask] = self.applied[mask]

    def step(self, t: float, u_star: np.ndarray, dt: float) -> np.ndarray:
        """Compensated input at ``t``, then advance ``û`` by ``dt`` (forward Euler)."""
        self.applied = self.u_hat
        if self.config.signed:
            return self._signed_step(u_star, dt)
        c = self.config
        u_star = np.ascontiguousarray(u_star, dtype=float)
        u, u_hat = np.empty_like(u_star), np.empty_like(self.u_hat)
        clip_max = c.u_hat_max if c.mode == "practical" else -1.0  # projection onto [0, û_max] (practical) or none
        bound_compensation(
            u, _columns(u_hat), u_star, self.r_diag, _columns(self.u_hat), self.sigma(t), c.k_sigma, dt, c.per_channel, clip_max
        )
        self.u_hat = u_hat
        return u

    def _signed_step(self, u_star: np.ndarray, dt: float) -> np.ndarray:
        """Signed per-channel loss estimate: ``u = u* + û``, ``dû/dt = k_σ (R u* − λ û)``.

        ``λ`` is the config's ``leak``.

        The estimate integrates the optimal policy's demand, so a constant input loss is
        cancelled with zero steady error and ``u → u*`` in healthy flight; projected onto
        ``|û| ≤ û_max``.
        """
        c = self.config
        u_star = np.ascontiguousarray(u_star, dtype=float)
        u, u_hat = np.empty_like(u_star), np.empty_like(self.u_hat)
        signed_compensation(u, u_hat, u_star, self.r_diag, self.u_hat, c.k_sigma, c.leak, dt, c.u_hat_max)
        self.u_hat = u_hat
        return u


def _columns(u_hat: np.ndarray) -> np.ndarray:
    """``û`` as ``(N, k)``: a one-column view of the paper's single estimate per quadrotor."""
    return u_hat if u_hat.ndim == 2 else u_hat[:, None]
