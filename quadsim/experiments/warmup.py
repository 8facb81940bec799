"""``quadsim warmup``: compile (or load) ahead the kernels a demo's runs fly, so that those runs start warm.

Numba compiles a kernel on its first call and keeps the machine code on disk
(:mod:`quadsim.controllers.jit`), so the first run after an install or an edit of a kernel spends
tens of seconds compiling before its loop flies (stated on standard error by
:func:`quadsim.progress.stated_compiles`, and left out of the run's real-time factor).
:func:`warmup` flies the runs whose kernels a demo needs, one process per plant side by side.
"""

from __future__ import annotations

import subprocess
import sys
import time

from quadsim.learning.cache import CacheSettings
from quadsim.run import fly
from quadsim.scenario import load_scenario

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
    base = load_scenario(scenario, [])
    faults = ", ".join(f"{{quad: {f.quad}, rotor: {f.rotor}, effectiveness: {f.effectiveness}, time: {FAULT_AT}}}" for f in base.faults)
    brief = [f"faults=[{faults}]", f"duration={min(base.duration, FAULT_AT + AFTER_FAULT)}"]
    for name in controllers:
        fly(load_scenario(scenario, [f"plant={plant}", f"controller.name={name}", *brief]), cache=CacheSettings(None))


def warmup(scenario: str = "paper_triangle", progress: bool = True) -> float:
    """Compile (or load) every kernel the demo's runs of ``scenario`` fly; returns the wall time [s].

    Each plant's flights run in a process of their own, side by side: numba compiles in one
    thread per process, and kernels that two flights share are compiled once per process at
    worst (the disk cache then holds one copy).
    """
    start = time.perf_counter()
    code = "import sys; from quadsim.experiments.warmup import fly_each; fly_each(sys.argv[1], sys.argv[2], sys.argv[3].split(','))"
    children = [subprocess.Popen([sys.executable, "-c", code, scenario, plant, names]) for plant, names in DEMO_FLIGHTS]
    failed = [child.wait() for child in children]
    if any(failed):
        raise RuntimeError(f"warmup: a flight of {scenario} failed (exit codes {failed})")
    seconds = time.perf_counter() - start
    if progress:
        print(f"kernels compiled and cached for {scenario} on {', '.join(p for p, _ in DEMO_FLIGHTS)}: {seconds:.0f} s", file=sys.stderr)
    return seconds
