"""No silent partition: the intervals in which link events leave quadrotors without a path from the leader.

The links that are up at a time form a directed graph (``j → i``: *i* hears *j*; the leader is node N);
a quadrotor the leader cannot reach along it estimates the leader from nothing but stale messages.
Between two link events the graph is fixed, so the intervals follow from the events alone, before a run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsim.sim.network import LinkEvent, down_intervals


@dataclass(frozen=True)
class CutOff:
    """From ``start`` to ``end`` [s] the quadrotors ``quads`` (0-based) have no directed path from the leader."""

    start: float
    end: float
    quads: tuple[int, ...]

    def describe(self) -> str:
        """A line naming the quadrotors (1-based) and the times."""
        names = ", ".join(str(q + 1) for q in self.quads)
        word = "quadrotor" if len(self.quads) == 1 else "quadrotors"
        return f"{word} {names} cut off from the leader from {self.start:g} s to {self.end:g} s ({self.end - self.start:g} s)"


def reachable(n: int, senders, receivers, up: np.ndarray) -> np.ndarray:
    """Which of the ``n`` quadrotors the leader (node ``n``) reaches along the links that are ``up`` (bool (n,))."""
    seen = np.zeros(n + 1, dtype=bool)
    seen[n] = True
    frontier = [n]
    while frontier:
        j = frontier.pop()
        for e in np.flatnonzero(up & (np.asarray(senders) == j)):
            i = int(receivers[e])
            if not seen[i]:
                seen[i] = True
                frontier.append(i)
    return seen[:n]


def cut_offs(n: int, senders, receivers, events: list[LinkEvent], duration: float) -> list[CutOff]:
    """Every interval of ``[0, duration]`` in which some quadrotors are cut off from the leader.

    Consecutive pieces with the same quadrotors cut off are one interval.  The team's graph itself
    (every link up) may leave some out: that is an interval from 0 to the end too.
    """
    senders, receivers = np.asarray(senders), np.asarray(receivers)
    down = [down_intervals(events, int(j), int(i), duration) for j, i in zip(senders, receivers)]
    cuts = sorted({0.0, duration, *(t for e in events if 0 <= e.time < duration for t in (e.time,))})
    out: list[CutOff] = []
    for start, end in zip(cuts[:-1], cuts[1:]):
        mid = 0.5 * (start + end)
        up = np.array([not any(a <= mid < b for a, b in iv) for iv in down], dtype=bool)
        quads = tuple(int(q) for q in np.flatnonzero(~reachable(n, senders, receivers, up)))
        if not quads:
            continue
        if out and out[-1].quads == quads and out[-1].end == start:
            out[-1] = CutOff(out[-1].start, end, quads)
        else:
            out.append(CutOff(start, end, quads))
    return out


def cut_off_seconds(n: int, intervals: list[CutOff]) -> list[float]:
    """How long each quadrotor is cut off in all, [s] (n,)."""
    total = [0.0] * n
    for c in intervals:
        for q in c.quads:
            total[q] += c.end - c.start
    return total
