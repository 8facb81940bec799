"""Exploration signals for off-policy learning: sums of many sinusoids (docs/paper-notes.md §6).

One sinusoid per channel is not enough to excite every direction of the
least-squares problem; many random frequencies are.
"""

from __future__ import annotations

import numpy as np


class SumOfSinusoids:
    """``e(t) = Σ_k a sin(2π f_k t + φ_k)`` on every channel, seeded.

    Parameters
    ----------
    shape : channel layout, e.g. ``(N, 3)``
    n_sinusoids : sinusoids per channel
    frequency_range : (low, high) [Hz], frequencies drawn uniformly
    rms : root-mean-square value of each channel
    rng : numpy Generator (the run's one seed)
    """

    def __init__(self, shape, n_sinusoids: int, frequency_range, rms: float, rng: np.random.Generator):
        lo, hi = frequency_range
        if not (0 < lo < hi):
            raise ValueError(f"frequency range must satisfy 0 < low < high, got {frequency_range}")
        self.shape = tuple(shape)
        size = self.shape + (int(n_sinusoids),)
        self.omega = 2 * np.pi * rng.uniform(lo, hi, size)
        self.phase = rng.uniform(0, 2 * np.pi, size)
        self.amplitude = rms * np.sqrt(2.0 / n_sinusoids)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(self.omega * t + self.phase).sum(axis=-1)
