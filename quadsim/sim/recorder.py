"""One log sample per attitude step: the loop's copies into the log, in one compiled call.

The log (:data:`quadsim.sim.log.LOG_FIELDS`) is one NaN-filled ``(T, width)`` buffer whose
columns are the fields, each seen as its own ``(T, …)`` array; a sample is one row, written
by :func:`record_row` from the measurement, the commands and the controller's ``signals``.
Signals that are not float or bool arrays of a field's shape (or ``(N, 1)``, broadcast) — a
plug-in's lists, say — take the plain numpy path, :meth:`LogRecorder.record_slow`, with its
broadcasting and its errors.
"""

from __future__ import annotations

import math

import numpy as np
from numba.core.errors import NumbaError

from quadsim.controllers.jit import compiled
from quadsim.sim.controller import LOGGED_SIGNALS, OPTIONAL_SIGNALS
from quadsim.sim.log import sample_shapes

#: :func:`record_row`'s answers: written, commands all finite; written, some command not; a shape did not fit.
FINITE, NOT_FINITE, FIT_FAILED = 0, 1, 2
#: Signals copied into the log field of the same name (``zeta`` goes to ``observer_error``).
SIGNAL_FIELDS = LOGGED_SIGNALS[1:] + OPTIONAL_SIGNALS
#: The fields a sample writes, in the order of the row (the rest are derived after the loop).
ROW_FIELDS = ("t", "p", "v", "euler", "euler_rate", "rotor_cmd", "leader", "effectiveness", "observer_error") + SIGNAL_FIELDS


class LogRecorder:
    """The log of a run of ``n_samples`` samples for ``n`` quadrotors, filled one sample at a time.

    :attr:`log` maps every field of :data:`~quadsim.sim.log.LOG_FIELDS` to an array
    (views into one buffer for the fields of :data:`ROW_FIELDS`), NaN until recorded.
    """

    def __init__(self, n_samples: int, n: int):
        shapes = sample_shapes(n)
        widths = [math.prod(shapes[f]) for f in ROW_FIELDS]
        self.buffer = np.full((n_samples, sum(widths)), np.nan)
        self.log: dict[str, np.ndarray] = {}
        self._columns: dict[str, int] = {}
        start = 0
        for field, width in zip(ROW_FIELDS, widths):
            self.log[field] = self.buffer[:, start : start + width].reshape(n_samples, *shapes[field])
            self._columns[field] = start
            start += width
        for field, shape in shapes.items():
            self.log.setdefault(field, np.full((n_samples, *shape), np.nan))
        # stand-ins for absent signals: NaN, as the buffer already holds
        self._absent = {key: np.full(shapes[key], np.nan) for key in SIGNAL_FIELDS}
        self._absent["zeta"] = np.full((n, 6), np.nan)
        self._compiled = True  # False once a signal is of a kind record_row cannot take

    def column(self, field: str) -> int:
        """The first column of ``field`` (one of :data:`ROW_FIELDS`) in a row of :attr:`buffer`."""
        return self._columns[field]

    def record(self, k: int, t: float, meas, commands: np.ndarray, signals: dict, leader: np.ndarray, effectiveness: np.ndarray) -> bool:
        """Sample ``k``: time, measurement, commands (N, 4), the leader's state, the true effectiveness and the signals.

        Returns whether every command is finite (the copy reads them all anyway).
        """
        if self._compiled:
            g, a = signals.get, self._absent
            row = self.buffer[k]
            try:
                done = record_row(
                    row, t, meas.p, meas.v, meas.euler, meas.euler_rate, commands, leader, effectiveness,
                    g("zeta", a["zeta"]), g("u_p", a["u_p"]), g("u_tau", a["u_tau"]), g("euler_ref", a["euler_ref"]),
                    g("u_hat_position", a["u_hat_position"]), g("u_hat_attitude", a["u_hat_attitude"]),
                    g("effectiveness_estimate", a["effectiveness_estimate"]), g("fault_detected", a["fault_detected"]),
                    g("allocation_level", a["allocation_level"]), True,
                )  # fmt: skip
            except (NumbaError, TypeError, ValueError):  # a signal numba cannot type (a list, a None): numpy from now on
                self._compiled, done = False, FIT_FAILED
            if done != FIT_FAILED:
                return done == FINITE
            row[:] = np.nan  # a shape that does not fit: the numpy path writes the sample (or says what is wrong)
        self.record_slow(k, t, meas, commands, signals, leader, effectiveness)
        return bool(np.isfinite(commands).all())

    def record_measurement(self, k: int, t: float, meas, leader: np.ndarray, effectiveness: np.ndarray) -> None:
        """Sample ``k`` without the controller's part (a step that failed): time, measurement, leader, effectiveness; commands NaN."""
        log = self.log
        self.buffer[k] = np.nan
        log["t"][k] = t
        log["p"][k], log["v"][k] = meas.p, meas.v
        log["euler"][k], log["euler_rate"][k] = meas.euler, meas.euler_rate
        log["leader"][k] = leader
        log["effectiveness"][k] = effectiveness

    def record_slow(self, k, t, meas, commands, signals, leader, effectiveness) -> None:
        """:meth:`record` with numpy's assignment (broadcasting, and its errors for a signal of the wrong shape)."""
        log = self.log
        log["t"][k] = t
        log["p"][k], log["v"][k] = meas.p, meas.v
        log["euler"][k], log["euler_rate"][k] = meas.euler, meas.euler_rate
        log["rotor_cmd"][k] = commands
        log["leader"][k] = leader
        zeta = signals.get("zeta")
        if zeta is not None:  # ς for now; turned into x̃ by derive_references (NaN for a controller without one)
            log["observer_error"][k] = zeta
        log["effectiveness"][k] = effectiveness
        for key in SIGNAL_FIELDS:
            value = signals.get(key)
            if value is not None:
                log[key][k] = value


@compiled
def _put(row, at, src, width, n):
    """``row[at : at + n·width] = src`` for ``src`` (n, width), or (n, 1) repeated; the next offset, or −1 if the shape does not fit."""
    if at < 0 or src.shape[0] != n:
        return -1
    if src.shape[1] == width:
        for i in range(n):
            for j in range(width):
                row[at + i * width + j] = src[i, j]
    elif src.shape[1] == 1:
        for i in range(n):
            for j in range(width):
                row[at + i * width + j] = src[i, 0]
    else:
        return -1
    return at + n * width


@compiled
def record_row(
    row, t, p, v, euler, euler_rate, commands, leader, effectiveness,
    zeta, u_p, u_tau, euler_ref, u_hat_position, u_hat_attitude, estimate, detected, level, realloc,
):  # fmt: skip
    """One sample into ``row``, in the order of :data:`ROW_FIELDS`: :data:`FINITE` or :data:`NOT_FINITE`
    (the commands), or :data:`FIT_FAILED` (the row partly written) if a shape does not fit.

    ``realloc`` False leaves the row's ``effectiveness_estimate``, ``fault_detected`` and
    ``allocation_level`` as they are (NaN in a fresh :class:`LogRecorder`): a compiled loop whose
    controller has none of them (a fifth of a row at N = 100) writes nothing there, rather than NaN
    copied from stand-ins (``estimate``, ``detected`` and ``level`` are then not read)."""
    n = p.shape[0]
    if leader.shape[0] != 6 or level.shape[0] != n:
        return FIT_FAILED
    row[0] = t
    at = _put(row, 1, p, 3, n)
    at = _put(row, at, v, 3, n)
    at = _put(row, at, euler, 3, n)
    at = _put(row, at, euler_rate, 3, n)
    at = _put(row, at, commands, 4, n)
    if at < 0:
        return FIT_FAILED
    finite = True
    for i in range(n):
        for j in range(4):
            finite = finite and math.isfinite(commands[i, j])
    for j in range(6):
        row[at + j] = leader[j]
    at = _put(row, at + 6, effectiveness, 4, n)
    at = _put(row, at, zeta, 6, n)
    at = _put(row, at, u_p, 3, n)
    at = _put(row, at, u_tau, 3, n)
    at = _put(row, at, euler_ref, 3, n)
    at = _put(row, at, u_hat_position, 3, n)
    at = _put(row, at, u_hat_attitude, 3, n)
    if at < 0:
        return FIT_FAILED
    if realloc:
        at = _put(row, at, estimate, 4, n)
        at = _put(row, at, detected, 4, n)
        if at < 0:
            return FIT_FAILED
        for i in range(n):
            row[at + i] = level[i]
    return FINITE if finite else NOT_FINITE
