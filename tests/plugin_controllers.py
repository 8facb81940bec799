"""Plug-in controllers for the tests of the experiment tools (``plugin_controllers:Hover``, …).

The tests folder is on ``sys.path`` under pytest, so these names load as any plug-in does.
"""

from __future__ import annotations

import numpy as np


class Hover:
    """Every rotor at its share of the hover command: the team holds still (and falls with a fault)."""

    def __init__(self, context):
        self.n = context.n_quads
        self.gain = float(context.params.get("gain", 1.0))
        self.command = np.full((self.n, 4), self.gain * context.hover_command / 4)

    def reset(self) -> None:
        self.signals: dict[str, np.ndarray] = {}

    def step(self, t: float, meas, leader_state: np.ndarray) -> np.ndarray:
        return self.command.copy()


class BrokenBuild(Hover):
    """A plug-in whose constructor raises: its runs fail, the others fly."""

    def __init__(self, context):
        raise RuntimeError("the gains file is missing")
