"""The safety rule: a crash, a flip or a lost vehicle stops the run (docs/decisions.md D9b).

A run stops at the first logged sample where a quadrotor's true state (the log's ``p``, ``v``,
``euler``, never the sensed one) breaks one of these, checked per quadrotor in team order and
per quadrotor in this order:

* **crashed**: its height ``z`` is below :attr:`SafetyLimits.floor_z` (the ground, 0 m, less a
  margin).  The floor counts whether or not the physics has contacts: a vehicle that falls
  through a floor without collisions has crashed all the same;
* **flipped**: its tilt, the angle between the body's thrust axis and the world's z axis
  (``cos tilt = cos φ cos θ``), stays beyond :attr:`SafetyLimits.max_tilt` for more than
  :attr:`SafetyLimits.tilt_hold_steps` samples in a row;
* **lost**: its formation error ``‖p_i − p_0 − δ_i‖`` is beyond
  :attr:`SafetyLimits.max_formation_error`, or its speed ``‖ṗ_i‖`` beyond
  :attr:`SafetyLimits.max_speed`.

The divergence rule (D9: a state no longer trustworthy, :meth:`~quadsim.sim.plants.base.Plant.check`)
says when the simulation cannot go on; this rule says when the flight is over though the
simulation could go on.  Both loops read the rule from the log rows they have written
(:meth:`SafetyRule.check_rows`, one compiled call): the Python loop after each sample, the
compiled loop after each compiled stretch on the rows it wrote, so both stop at the same sample.
The sample that breaks the rule is the log's last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadsim.controllers.jit import compiled
from quadsim.sim.plants.base import Divergence
from quadsim.sim.recorder import LogRecorder

#: What :func:`first_unsafe` found, by code: nothing, below the floor, tilted too long, too far, too fast.
SAFE, BELOW_FLOOR, TILTED, TOO_FAR, TOO_FAST = range(5)
#: The run's ``stop_kind`` for each code.
KIND = {BELOW_FLOOR: "crashed", TILTED: "flipped", TOO_FAR: "lost", TOO_FAST: "lost"}


@dataclass(frozen=True)
class SafetyLimits:
    """The bounds of the safety rule (None: that test is off).

    Attributes
    ----------
    floor_z : height below which a quadrotor has crashed [m]
    max_tilt : tilt beyond which a quadrotor is flipping [rad]
    tilt_hold_steps : samples in a row beyond ``max_tilt`` that make a flip (the hold time over the attitude period)
    max_formation_error : formation error beyond which a quadrotor is lost [m]
    max_speed : speed beyond which a quadrotor is lost [m/s]
    """

    floor_z: float | None = -0.5
    max_tilt: float | None = math.pi / 2
    tilt_hold_steps: int = 100
    max_formation_error: float | None = 10.0
    max_speed: float | None = 20.0

    def packed(self) -> np.ndarray:
        """``[floor_z, cos max_tilt, hold, max_error², max_speed²]`` for :func:`first_unsafe` (±inf for a test that is off)."""
        inf = math.inf
        return np.array(
            [
                -inf if self.floor_z is None else self.floor_z,
                -inf if self.max_tilt is None else math.cos(self.max_tilt),
                float(self.tilt_hold_steps),
                inf if self.max_formation_error is None else self.max_formation_error**2,
                inf if self.max_speed is None else self.max_speed**2,
            ]
        )


@compiled
def first_unsafe(rows, first, last, columns, offsets, limits, held, found):
    """The first of the log rows ``first … last`` that breaks the rule; ``found`` = ``[row, quad, code]``.

    ``rows`` is the log buffer (T, width) (:class:`~quadsim.sim.recorder.LogRecorder`),
    ``columns`` the first columns of ``p``, ``v``, ``euler`` (each (N, 3), row-major) and
    ``leader`` (6,) in a row; ``offsets`` (N, 3) δ_i, ``limits`` from :meth:`SafetyLimits.packed`;
    ``held`` (N,) counts each quadrotor's samples in a row beyond the tilt limit and carries over
    between calls.  ``found[2]`` is :data:`SAFE` when no row breaks the rule.
    """
    floor, cos_tilt, hold, err2, speed2 = limits[0], limits[1], limits[2], limits[3], limits[4]
    cp, cv, ce, cl = columns[0], columns[1], columns[2], columns[3]
    found[0], found[1], found[2] = -1, -1, SAFE
    for r in range(first, last + 1):
        row = rows[r]
        for i in range(offsets.shape[0]):
            p, v, e = cp + 3 * i, cv + 3 * i, ce + 3 * i
            code = SAFE
            if row[p + 2] < floor:
                code = BELOW_FLOOR
            if math.cos(row[e]) * math.cos(row[e + 1]) < cos_tilt:
                held[i] += 1
                if held[i] > hold and code == SAFE:
                    code = TILTED
            else:
                held[i] = 0
            if code == SAFE:
                dx = row[p] - row[cl] - offsets[i, 0]
                dy = row[p + 1] - row[cl + 1] - offsets[i, 1]
                dz = row[p + 2] - row[cl + 2] - offsets[i, 2]
                if dx * dx + dy * dy + dz * dz > err2:
                    code = TOO_FAR
                elif row[v] ** 2 + row[v + 1] ** 2 + row[v + 2] ** 2 > speed2:
                    code = TOO_FAST
            if code != SAFE and found[2] == SAFE:
                found[0], found[1], found[2] = r, i, code
        if found[2] != SAFE:
            return


class SafetyRule:
    """The safety rule of one run, read from its log rows as they are written.

    Parameters
    ----------
    limits : the run's :class:`SafetyLimits`
    offsets : (N, 3) δ_i [m]
    recorder : the run's :class:`~quadsim.sim.recorder.LogRecorder` (its rows ``p``, ``v``, ``euler``, ``leader``)
    """

    def __init__(self, limits: SafetyLimits, offsets: np.ndarray, recorder: LogRecorder):
        self.limits = limits
        self._packed = limits.packed()
        self._offsets = np.ascontiguousarray(offsets, dtype=float)
        self._rows, self._log = recorder.buffer, recorder.log
        self._columns = np.array([recorder.column(f) for f in ("p", "v", "euler", "leader")], dtype=np.int64)
        self._held = np.zeros(self._offsets.shape[0], dtype=np.int64)
        self._found = np.zeros(3, dtype=np.int64)

    def check_rows(self, first: int, last: int) -> tuple[int, Divergence] | None:
        """The first of the log rows ``first … last`` that breaks the rule, and why; None if none does."""
        if last < first:
            return None
        found = self._found
        first_unsafe(self._rows, first, last, self._columns, self._offsets, self._packed, self._held, found)
        if found[2] == SAFE:
            return None
        k, quad, code = int(found[0]), int(found[1]), int(found[2])
        return k, Divergence(float(self._log["t"][k]), quad, self._reason(code, k, quad), kind=KIND[code])

    def _reason(self, code: int, k: int, i: int) -> str:
        log, lim = self._log, self.limits
        p, v, euler = log["p"][k, i], log["v"][k, i], log["euler"][k, i]
        if code == BELOW_FLOOR:
            return f"crashed: height {p[2]:.3g} m below the floor's {lim.floor_z:g} m"
        if code == TILTED:
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(euler[0]) * math.cos(euler[1])))))
            return f"flipped: tilt {tilt:.1f} deg beyond {math.degrees(lim.max_tilt):g} deg for more than {lim.tilt_hold_steps} samples"
        if code == TOO_FAR:
            error = float(np.linalg.norm(p - log["leader"][k, :3] - self._offsets[i]))
            return f"lost: formation error {error:.3g} m beyond {lim.max_formation_error:g} m"
        return f"lost: speed {float(np.linalg.norm(v)):.3g} m/s beyond {lim.max_speed:g} m/s"
