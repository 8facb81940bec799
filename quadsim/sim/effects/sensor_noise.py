"""Measurement imperfections: additive Gaussian noise and a transport delay of k samples.

Each call takes the true ``p, v, Θ, dΘ`` ``(N, 3)`` of the team, adds independent
zero-mean Gaussian noise with the stated standard deviations, and returns the noisy
measurement taken ``delay`` calls earlier (a ring buffer of ``delay + 1`` samples).
Noise is drawn when a sample is taken, so a delayed sample carries the noise of its own
time.  Angles are not wrapped after the noise is added (a yaw of π − ε may come back
slightly above π).
"""

from __future__ import annotations

import numpy as np

_FIELDS = ("p", "v", "euler", "euler_rate")


class SensorNoise:
    """Gaussian noise on p, v, Θ, dΘ and a delay of ``delay`` samples, for a team of N.

    Parameters
    ----------
    n_quads : int
        N.
    rng : numpy.random.Generator
        Source of the noise; same seed, same noise.
    std_p, std_v, std_euler, std_euler_rate : float or array_like, shape (3,)
        Standard deviations of the noise on position [m], velocity [m/s], ZYX Euler
        angles [rad] and their rates [rad/s]; a (3,) gives one per axis.  0: no noise.
    delay : int
        k ≥ 0: a call returns the measurement taken k calls before it.

    Notes
    -----
    :meth:`reset` (or, failing that, the first call) fills the whole buffer with noisy
    copies of the first state, so for the first k calls the output is the initial state
    plus fresh noise: what a sensor that had been reading the resting vehicle would give.
    """

    def __init__(self, n_quads: int, rng: np.random.Generator, std_p=0.0, std_v=0.0, std_euler=0.0, std_euler_rate=0.0, delay: int = 0):
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (e.g. np.random.default_rng(seed))")
        if int(delay) != delay or delay < 0:
            raise ValueError(f"delay must be a whole number of samples ≥ 0, got {delay}")
        self.n_quads, self.rng, self.delay = int(n_quads), rng, int(delay)
        self.std = np.concatenate([np.broadcast_to(np.asarray(s, dtype=float), (3,)) for s in (std_p, std_v, std_euler, std_euler_rate)])
        if np.any(self.std < 0):
            raise ValueError(f"standard deviations must be ≥ 0, got {self.std}")
        self._buf: np.ndarray | None = None
        self._head = 0

    def _noisy(self, stacked: np.ndarray) -> np.ndarray:
        return stacked + self.std * self.rng.standard_normal(stacked.shape)

    @staticmethod
    def _stack(p, v, euler, euler_rate) -> np.ndarray:
        return np.concatenate([np.asarray(x, dtype=float).reshape(-1, 3) for x in (p, v, euler, euler_rate)], axis=1)

    @staticmethod
    def _split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return x[:, 0:3].copy(), x[:, 3:6].copy(), x[:, 6:9].copy(), x[:, 9:12].copy()

    def reset(self, p, v, euler, euler_rate) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fill the buffer from the initial state; returns the first measurement ``(p, v, Θ, dΘ)``."""
        x = self._stack(p, v, euler, euler_rate)
        self._buf = np.stack([self._noisy(x) for _ in range(self.delay + 1)])
        self._head = 0
        return self._split(self._buf[(self._head + 1) % (self.delay + 1)])

    def __call__(self, p, v, euler, euler_rate) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Take one sample of the true state; returns the noisy one from ``delay`` calls ago, each ``(N, 3)``."""
        if self._buf is None:
            self.reset(p, v, euler, euler_rate)
        self._head = (self._head + 1) % (self.delay + 1)
        self._buf[self._head] = self._noisy(self._stack(p, v, euler, euler_rate))
        return self._split(self._buf[(self._head + 1) % (self.delay + 1)])
