"""Learning references whose rate changes only at IRL interval boundaries (decision D5).

Inside every interval the reference then has exactly the leader's dynamics (no
acceleration), so the Bellman identity of (16)/(24) holds exactly, yet over the flight
the reference wanders and excites the reference part of the augmented state.
"""

from __future__ import annotations

import numpy as np

#: half-width of the box the position flight's reference stays in around its start [m]
REFERENCE_BOX_M = 3.0


class PiecewiseLinearReference:
    """A reference whose rate changes only every ``hold`` seconds (right-continuous).

    ``mode="angle"``: knots uniform in ``±amplitude`` [rad] around ``center``;
    ``mode="velocity"``: a random walk of knots whose speeds stay within ``±amplitude``
    [m/s] on each axis and whose positions stay within ``±box`` of ``center``.
    """

    def __init__(self, n, duration, hold, amplitude, rng, center, mode, box=REFERENCE_BOX_M):
        m = int(np.ceil(duration / hold)) + 1
        center = np.broadcast_to(np.asarray(center, dtype=float), (n, 3))
        if mode == "angle":
            knots = center + rng.uniform(-amplitude, amplitude, (m + 1, n, 3))
            knots[0] = center
        elif mode == "velocity":
            knots = np.empty((m + 1, n, 3))
            knots[0] = center
            for j in range(m):
                step = rng.uniform(-amplitude * hold, amplitude * hold, (n, 3))
                knots[j + 1] = np.clip(knots[j] + step, center - box, center + box)
        else:
            raise ValueError(f"mode must be 'angle' or 'velocity', got {mode!r}")
        self.hold = float(hold)
        self.knots = knots
        self.rates = np.diff(knots, axis=0) / hold  # (m, n, 3)

    def _segment(self, t):
        return np.minimum((np.asarray(t) / self.hold + 1e-9).astype(int), len(self.rates) - 1)

    def at(self, t: float) -> np.ndarray:
        """``[x_r; dx_r]`` (N, 6) at ``t`` (the new segment at a knot)."""
        j = int(self._segment(t))
        value = self.knots[j] + self.rates[j] * (t - j * self.hold)
        return np.concatenate([value, self.rates[j]], axis=1)

    def interval_samples(self, starts: np.ndarray, sample_time: float, steps: int) -> np.ndarray:
        """``(K, S+1, N, 6)``: the reference over each interval, all from the segment of its start."""
        j = self._segment(starts)  # (K,)
        t = starts[:, None] + sample_time * np.arange(steps + 1)[None, :]  # (K, S+1)
        local = (t - (j * self.hold)[:, None])[..., None, None]
        value = self.knots[j][:, None] + self.rates[j][:, None] * local
        rate = np.broadcast_to(self.rates[j][:, None], value.shape)
        return np.concatenate([value, rate], axis=-1)
