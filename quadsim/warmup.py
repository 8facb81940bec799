"""The kernels' compilation as its own step: stated while it runs, and done ahead with ``quadsim warmup``.

Numba compiles a kernel on its first call and keeps the machine code on disk
(:mod:`quadsim.controllers.jit`), so the first run after an install or an edit of a kernel spends
tens of seconds compiling before its loop flies, and every later run loads the code in a
fraction of a second.  :func:`stated_compiles` says so on standard error while it happens (the
run's real-time factor leaves that time out: :class:`~quadsim.controllers.jit.Stopwatch`);
:func:`warmup` flies the runs whose kernels a demo needs, two processes at a time, so that the
demo's own runs start warm.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from contextlib import contextmanager

from quadsim.controllers.jit import watch_compiles

#: What the line says: why this run compiles.
STEP = "compiling kernels, first run after an install or a change"
#: A compilation shorter than this (seconds) is not worth a line.
QUIET_BELOW = 0.5


def _write(line: str) -> None:
    from tqdm import tqdm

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


#: The flights ``make demo`` needs compiled: (plant, controllers); the rest of each run is shared.
DEMO_FLIGHTS = (
    ("mujoco", "ftc,ftc_practical,nominal,model_based,realloc,ftc_realloc"),
    ("paper", "ftc,ftc_practical,nominal,model_based,realloc,ftc_realloc"),
)


#: Each warm-up flight moves the scenario's faults to this time [s] and ends this long after it:
#: every path a fault opens (the event, its detection, the re-allocation) runs once, in a second.
FAULT_AT, AFTER_FAULT = 0.5, 0.5


def fly_each(scenario: str, plant: str, controllers: list[str]) -> None:
    """Fly ``scenario`` on ``plant`` briefly once per controller, writing nothing (its kernels compile and are cached).

    The faults move to :data:`FAULT_AT` and the flight ends :data:`AFTER_FAULT` later; neither
    the faults' times nor the duration are part of the policies' key, so the cached policies serve.
    """
    from quadsim.learning.cache import CacheSettings
    from quadsim.scenario import load_scenario
    from quadsim.sim.run import execute

    base = load_scenario(scenario, [])
    faults = ", ".join(f"{{quad: {f.quad}, rotor: {f.rotor}, effectiveness: {f.effectiveness}, time: {FAULT_AT}}}" for f in base.faults)
    brief = [f"faults=[{faults}]", f"duration={min(base.duration, FAULT_AT + AFTER_FAULT)}"]
    for name in controllers:
        execute(load_scenario(scenario, [f"plant={plant}", f"controller.name={name}", *brief]), cache=CacheSettings(None))


def warmup(scenario: str = "paper_triangle", progress: bool = True) -> float:
    """Compile (or load) every kernel the demo's runs of ``scenario`` fly; returns the wall time [s].

    Each plant's flights run in a process of their own, side by side: numba compiles in one
    thread per process, and kernels that two flights share are compiled once per process at
    worst (the disk cache then holds one copy).
    """
    start = time.perf_counter()
    code = "import sys; from quadsim.warmup import fly_each; fly_each(sys.argv[1], sys.argv[2], sys.argv[3].split(','))"
    children = [subprocess.Popen([sys.executable, "-c", code, scenario, plant, names]) for plant, names in DEMO_FLIGHTS]
    failed = [child.wait() for child in children]
    if any(failed):
        raise RuntimeError(f"warmup: a flight of {scenario} failed (exit codes {failed})")
    seconds = time.perf_counter() - start
    if progress:
        print(f"kernels compiled and cached for {scenario} on {', '.join(p for p, _ in DEMO_FLIGHTS)}: {seconds:.0f} s", file=sys.stderr)
    return seconds
