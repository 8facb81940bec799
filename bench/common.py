"""What the benchmark scripts share: the machine line every table records, and the closed-loop rate.

The scripts run as ``python bench/<script>.py``, so this folder is first on ``sys.path``.
"""

from __future__ import annotations

import os
import platform

import numpy as np


def machine() -> str:
    """CPU model, cores and the versions the figures depend on, as one line."""
    import mujoco
    import numba

    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, MuJoCo {mujoco.__version__}, "
        f"numpy {np.__version__}, numba {numba.__version__}"
    )


def closed_loop_rate(scenario, repeats: int) -> float:
    """Best real-time factor of ``repeats`` runs of the scenario's closed loop (building and learning excluded)."""
    from quadsim.sim.run import execute

    best = np.inf
    for _ in range(repeats):
        result = execute(scenario)
        if result.diverged:
            raise SystemExit(f"{scenario.name}: the benchmark run diverged ({result.divergence})")
        best = min(best, result.wall_time)
    return scenario.duration / best
