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


def closed_loop_rate(scenario, repeats: int, compiled: bool = True) -> float:
    """Best real-time factor of ``repeats`` runs of the scenario's closed loop (building and learning excluded);
    ``compiled=False``: the Python loop even where the compiled one flies (``quadsim.sim.compiled_loop``)."""
    from quadsim.run import fly

    best = np.inf
    for _ in range(repeats):
        result = fly(scenario, compiled=compiled)
        if result.diverged:
            raise SystemExit(f"{scenario.name}: the benchmark run diverged ({result.divergence})")
        best = min(best, result.wall_time)
    return scenario.duration / best


#: The motion of :func:`bare_step_rate_of`'s bodies with ``moving``: the ring's leader velocity [m/s]
#: and a slow turn [rad/s] about body axes, as a formation in flight has (both small, both non-zero).
MOVING_VELOCITY, MOVING_BODY_RATE = (1.0, 0.5, 0.2), (0.2, -0.1, 0.3)


def bare_step_rate_of(team, seconds: float, repeats: int = 1, moving: bool = False) -> float:
    """Best real-time factor of ``repeats`` runs of ``mj_step`` alone on ``team``'s model, hover commands.

    One ``mj_step`` call per physics step, as the plant makes them.  A team compiled without
    rotor actuators (``physics.actuation: forces``) has the hover force written into its free
    joints' generalised forces (``qfrc_applied``) from numpy before every step, as the plant
    writes the rotor forces; otherwise every ``ctrl`` holds the paper airframe's hover command.

    ``moving``: every body starts with :data:`MOVING_VELOCITY` and :data:`MOVING_BODY_RATE`
    instead of at rest.  MuJoCo's step costs more for bodies in motion than for bodies at rest
    (15–20 % for 100 free bodies here; at rest, for one, the orientation's integration has no
    rotation to apply), and a formation in flight is in motion: this is the bare step of the
    closed loop's own physics.  With the rotors as forces (the teams ``moving`` is used with), the
    hover force along world z still balances gravity; an actuated team's thrust would turn with it.
    """
    import time

    import mujoco

    model = team.model
    steps = int(round(seconds / model.opt.timestep))
    best = np.inf
    for _ in range(repeats):
        data = mujoco.MjData(model)
        if moving:
            for adr in team.qvel_adr:
                data.qvel[adr : adr + 3] = MOVING_VELOCITY
                data.qvel[adr + 3 : adr + 6] = MOVING_BODY_RATE
        if team.actuated:
            data.ctrl[:] = 9.81 / 4
            start = time.perf_counter()
            for _ in range(steps):
                mujoco.mj_step(model, data)
        else:
            lift = team.qvel_adr + 2  # the world-z dof of each free joint
            hover = model.body_subtreemass[team.body_ids] * -model.opt.gravity[2]
            start = time.perf_counter()
            for _ in range(steps):
                data.qfrc_applied[lift] = hover
                mujoco.mj_step(model, data)
        best = min(best, time.perf_counter() - start)
    return seconds / best
