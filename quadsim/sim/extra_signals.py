"""A controller's signals beyond the known ones, logged as ``plugin.<name>``.

The log has fields for the signals of :data:`~quadsim.sim.controller.LOGGED_SIGNALS` and
:data:`~quadsim.sim.controller.OPTIONAL_SIGNALS`; any other key of a controller's ``signals``
(a plug-in's rate integrator, say) is logged here, as a float array ``(T, …)`` of the shape
the signal has at its first step (``(T, N, …)`` for a per-quadrotor signal), NaN where a step
did not set it.  A signal that is not numbers, or changes shape, is the controller's failure
(the loop ends the run with it).
"""

from __future__ import annotations

import numpy as np

from quadsim.sim.controller import LOGGED_SIGNALS, OPTIONAL_SIGNALS

#: Signals that have log fields of their own.
KNOWN_SIGNALS = frozenset(LOGGED_SIGNALS + OPTIONAL_SIGNALS)
#: The log key of an extra signal ``name``.
PREFIX = "plugin."


class ExtraSignals:
    """The extra signals of a run of ``n_samples`` samples, filled one sample at a time.

    ``prefix`` goes before each name in the log, and the names in ``known`` are not logged here
    (the plant's sensed signals, :meth:`~quadsim.sim.plants.base.Plant.sensed_signals`, take
    ``prefix=""`` and no known names: their names are their log keys).
    """

    def __init__(self, n_samples: int, prefix: str = PREFIX, known: frozenset = KNOWN_SIGNALS):
        self.n_samples = n_samples
        self.prefix, self.known = prefix, known
        self._arrays: dict[str, np.ndarray] = {}

    def record(self, k: int, signals: dict) -> None:
        """Sample ``k`` of every signal whose name is not a known one.

        Raises
        ------
        ValueError
            For a signal that is not numbers, or whose shape differs from its first step's.
        """
        if signals.keys() <= self.known:
            return
        for name in signals.keys() - self.known:
            try:
                value = np.asarray(signals[name], dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"signals[{name!r}] is {type(signals[name]).__name__}, not numbers (extra signals are logged)") from None
            arr = self._arrays.get(name)
            if arr is None:
                arr = self._arrays[name] = np.full((self.n_samples, *value.shape), np.nan)
            if value.shape != arr.shape[1:]:
                raise ValueError(f"signals[{name!r}] has shape {value.shape} at this step, {arr.shape[1:]} at its first")
            arr[k] = value

    def arrays(self, samples: int) -> dict[str, np.ndarray]:
        """The log's extra fields, ``plugin.<name>`` → ``(samples, …)``."""
        return {self.prefix + str(name): np.ascontiguousarray(arr[:samples]) for name, arr in sorted(self._arrays.items())}
