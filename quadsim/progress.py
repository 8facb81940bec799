"""Progress bars that behave in a log file: a live bar on a terminal, one final line elsewhere;
and the kernels' compilation stated as its own step (:func:`stated_compiles`).

When standard error is not a terminal (CI, ``nohup``, a pipe), tqdm's carriage-return
redraws turn into pages of noise; :class:`Progress` then prints nothing while it runs
and a single summary line when it closes.
"""

from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager

from tqdm import tqdm

from quadsim.controllers.jit import watch_compiles


class Progress:
    """``with Progress(total, desc, unit, enabled) as bar: bar.update(k)``.

    Parameters
    ----------
    total : number of units of work
    desc : what is being done (the bar's label)
    unit : the unit's name ("step", "run", "frame")
    enabled : False for no output at all (``--quiet``)
    leave : keep the finished bar on a terminal
    """

    def __init__(self, total: int, desc: str, unit: str = "step", enabled: bool = True, leave: bool = False):
        self.total, self.desc, self.unit, self.enabled = int(total), desc, unit, bool(enabled)
        self.tty = bool(enabled) and sys.stderr.isatty()
        self.n = 0
        self._start = time.perf_counter()
        self._bar = tqdm(total=total, desc=desc, unit=unit, disable=not self.tty, leave=leave, mininterval=0.5)
        self._closed = False

    def update(self, k: int = 1) -> None:
        self.n += k
        self._bar.update(k)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._bar.close()
        if self.enabled and not self.tty:
            elapsed = time.perf_counter() - self._start
            print(f"{self.desc}: {self.n}/{self.total} {self.unit}s in {elapsed:.1f} s", file=sys.stderr)

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress_over(items, desc: str, unit: str, enabled: bool):
    """Iterate over ``items`` (a sized iterable) with a :class:`Progress`."""
    with Progress(len(items), desc, unit, enabled, leave=True) as bar:
        for item in items:
            yield item
            bar.update()


#: What the line says: why this run compiles.
STEP = "compiling kernels, first run after an install or a change"
#: A compilation shorter than this (seconds) is not worth a line.
QUIET_BELOW = 0.5


def _write(line: str) -> None:
    tqdm.write(line, file=sys.stderr)  # above a live progress bar, if one is drawn


@contextmanager
def stated_compiles(enabled: bool = True, quiet_below: float = QUIET_BELOW):
    """State each compilation of a kernel (a disk-cache miss) that takes ``quiet_below`` s or more.

    On a terminal a line when it starts (``compiling kernels, … …``) and one with its time when
    it ends (``compiling kernels, …: 18 s``); elsewhere (a log, CI) the final line only.
    """
    if not enabled:
        yield
        return
    tty = sys.stderr.isatty()
    state = {}

    def start(name: str) -> None:
        state["since"] = time.perf_counter()
        state["said"] = False
        if tty:

            def say() -> None:
                state["said"] = True
                _write(f"{STEP} ...")

            state["timer"] = threading.Timer(quiet_below, say)
            state["timer"].daemon = True
            state["timer"].start()

    def end(name: str) -> None:
        if "since" not in state:
            return
        if "timer" in state:
            state.pop("timer").cancel()
        seconds = time.perf_counter() - state.pop("since")
        if seconds >= quiet_below or state["said"]:
            _write(f"{STEP}: {seconds:.0f} s")

    with watch_compiles(start, end):
        yield
