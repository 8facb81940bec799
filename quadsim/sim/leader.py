"""The virtual leader ``dx_p0/dt = A_p0 x_p0`` (Section 3.1), solved exactly."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from quadsim.sim.blas_threads import one_blas_thread


class Leader:
    """Leader state ``x_p0(t) = expm(A_p0 t) x_p0(0)`` at any time, ``(6,)``."""

    def __init__(self, dynamics: np.ndarray, initial_state: np.ndarray):
        self.A = np.asarray(dynamics, dtype=float)
        self.x0 = np.asarray(initial_state, dtype=float)

    @one_blas_thread
    def state(self, t: float) -> np.ndarray:
        return expm(self.A * t) @ self.x0

    @one_blas_thread
    def states(self, times: np.ndarray, period: float) -> np.ndarray:
        """States at uniformly spaced ``times`` (spacing ``period``), ``(T, 6)``, by repeated exact steps."""
        step = expm(self.A * period)
        out = np.empty((len(times), 6))
        x = self.state(float(times[0]))
        for k in range(len(times)):
            out[k] = x
            x = step @ x
        return out
