"""Clipping of rotor commands to the range a rotor accepts (one place for it).

A rotor cannot push (ω² ≥ 0) and cannot spin faster than its motor allows.  The range is
an airframe's ``ctrlrange`` (:attr:`quadsim.sim.airframe.Airframe.rotor_range`).
"""

from __future__ import annotations

import numpy as np


def saturate(command, low: float | None, high: float | None) -> np.ndarray:
    """``command`` clipped to ``[low, high]`` (either end None: no limit there); a new array.

    Parameters
    ----------
    command : array_like
        Rotor commands ω², any shape (typically ``(N, 4)``).
    low, high : float or array_like or None
        The range, broadcastable to ``command``.
    """
    c = np.array(command, dtype=float)
    if low is None and high is None:
        return c
    return np.clip(c, low, high)


class Saturation:
    """A command range ``[low, high]``, applied by calling the object.

    Parameters
    ----------
    low, high : float or array_like or None
        The range [unit of the command, ω² for rotors]; None for no limit at that end.

    Examples
    --------
    >>> sat = Saturation(0.0, 10.0)
    >>> sat([[-1.0, 5.0, 12.0, 10.0]]).tolist()
    [[0.0, 5.0, 10.0, 10.0]]
    """

    def __init__(self, low: float | None, high: float | None):
        if low is not None and high is not None and np.any(np.asarray(low) > np.asarray(high)):
            raise ValueError(f"empty range [{low}, {high}]")
        self.low = low
        self.high = high

    @classmethod
    def from_range(cls, rotor_range: tuple[float, float] | None) -> "Saturation":
        """From an airframe's ``rotor_range`` (None: an unlimited actuator)."""
        return cls(None, None) if rotor_range is None else cls(*rotor_range)

    def __call__(self, command) -> np.ndarray:
        return saturate(command, self.low, self.high)

    def saturated(self, command) -> np.ndarray:
        """Boolean mask, same shape as ``command``: True where clipping changes the value."""
        c = np.asarray(command, dtype=float)
        return self(c) != c
