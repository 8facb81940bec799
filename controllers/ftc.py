"""Fault-tolerant compensation: laws (14)/(22) and bound estimators (15)/(23).

Both subsystems use the same structure::

    u = ½ u* + û² R u* / (‖R u*‖ û + σ(t))              (14), (22)
    dû/dt = −k_σ σ(t) û + 2 k_σ ‖R u*‖                   (15), (23)

The paper's ``σ(t) = e^{−t}`` vanishes, so the law tends to ``û·u*/‖u*‖`` (PAPER.md
E12).  ``mode="practical"`` keeps ``σ(t) ≥ σ_floor`` (a continuous law) and projects
``û`` onto ``[0, û_max]`` (a bounded estimator).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def compensated_input(u_star: np.ndarray, r_diag: np.ndarray, u_hat: np.ndarray, sigma: float) -> np.ndarray:
    """Fault-tolerant input of eq. (14) (position) or eq. (22) (attitude), ``(N, m)``.

    Parameters
    ----------
    u_star : (N, m) the optimal policy's output ``u*``
    r_diag : (m,) diagonal of ``R``
    u_hat : (N,) bound estimate ``û``
    sigma : ``σ(t) > 0``
    """
    Ru = u_star * r_diag
    norm = np.linalg.norm(Ru, axis=1)
    return 0.5 * u_star + (u_hat**2 / (norm * u_hat + sigma))[:, None] * Ru


def estimator_rate(u_star: np.ndarray, r_diag: np.ndarray, u_hat: np.ndarray, sigma: float, k_sigma: float) -> np.ndarray:
    """``dû/dt`` of eq. (15) (position) or eq. (23) (attitude), ``(N,)``."""
    return -k_sigma * sigma * u_hat + 2.0 * k_sigma * np.linalg.norm(u_star * r_diag, axis=1)


@dataclass(frozen=True)
class CompensatorConfig:
    """Parameters of one subsystem's compensation (scenario ``controller.compensation``)."""

    k_sigma: float
    u_hat0: float
    sigma_rate: float = 1.0
    mode: str = "paper"  # "paper" | "practical"
    sigma_floor: float = 0.0
    u_hat_max: float = np.inf


class Compensator:
    """State ``û`` (N,) of one subsystem's estimator and the law that uses it."""

    def __init__(self, n: int, r_diag: np.ndarray, config: CompensatorConfig):
        if config.mode not in ("paper", "practical"):
            raise ValueError(f"compensation mode must be 'paper' or 'practical', got {config.mode!r}")
        self.config = config
        self.r_diag = np.asarray(r_diag, dtype=float)
        self.u_hat = np.full(n, float(config.u_hat0))

    def sigma(self, t: float) -> float:
        """``σ(t) = e^{−rate·t}``, floored at ``σ_floor`` in practical mode."""
        s = float(np.exp(-self.config.sigma_rate * t))
        return max(s, self.config.sigma_floor) if self.config.mode == "practical" else s

    def step(self, t: float, u_star: np.ndarray, dt: float) -> np.ndarray:
        """Compensated input at ``t``, then advance ``û`` by ``dt`` (forward Euler)."""
        sigma = self.sigma(t)
        u = compensated_input(u_star, self.r_diag, self.u_hat, sigma)
        self.u_hat = self.u_hat + dt * estimator_rate(u_star, self.r_diag, self.u_hat, sigma, self.config.k_sigma)
        if self.config.mode == "practical":
            self.u_hat = np.clip(self.u_hat, 0.0, self.config.u_hat_max)
        return u
