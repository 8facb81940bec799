"""The closed loop: measure → controller → rotor commands → plant, at explicit rates.

The loop produces a log (a dict of arrays, documented in :data:`LOG_FIELDS`) and
nothing else: metrics, figures and videos read the log afterwards.  A run that
diverges stops at the attitude step where the plant reports it; the log then ends
there and the result says when and which quadrotor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from quadsim.leader import Leader
from quadsim.plants.base import Divergence, Plant, TeamState

#: Arrays of ``log.npz``: name → (shape, unit, meaning).  T samples at the attitude rate.
LOG_FIELDS = {
    "t": ("(T,)", "s", "sample time"),
    "p": ("(T, N, 3)", "m", "position p_i"),
    "v": ("(T, N, 3)", "m/s", "velocity dp_i"),
    "euler": ("(T, N, 3)", "rad", "ZYX Euler angles Θ_i = [φ, θ, ψ]"),
    "euler_rate": ("(T, N, 3)", "rad/s", "Euler-angle rates dΘ_i"),
    "rotor_cmd": ("(T, N, 4)", "ω² (input units)", "rotor commands held until the next sample"),
    "p_ref": ("(T, N, 3)", "m", "true reference p_0 + δ_i"),
    "p_ref_hat": ("(T, N, 3)", "m", "observer estimate p̂_ri (first half of ς_i)"),
    "observer_error": ("(T, N, 6)", "m, m/s", "x̃_i = ς_i − δ̄_i − x_p0 (Section 3.1)"),
    "leader": ("(T, 6)", "m, m/s", "leader state x_p0 = [p_0; dp_0]"),
    "effectiveness": ("(T, N, 4)", "1", "true rotor effectiveness ρ_ij (never shown to the controller)"),
    "u_p": ("(T, N, 3)", "input units", "position input u_p after compensation, eq. (14)"),
    "u_tau": ("(T, N, 3)", "input units", "attitude input u_τ after compensation, eq. (22)"),
    "euler_ref": ("(T, N, 3)", "rad", "attitude reference Θ_r from (17)"),
    "u_hat_position": ("(T, N, 3)", "input units", "bound estimate û_Δp of (15) per input channel (the paper's single û repeated; 0 without compensation)"),
    "u_hat_attitude": ("(T, N, 3)", "input units", "bound estimate û_ΔΘ of (23) per input channel (as above)"),
}


@dataclass
class RunResult:
    """A finished (or stopped) run: its log, how it ended, and how long it took."""

    log: dict[str, np.ndarray]
    divergence: Divergence | None
    wall_time: float

    @property
    def diverged(self) -> bool:
        return self.divergence is not None


def _allocate(n_samples: int, n: int) -> dict[str, np.ndarray]:
    shapes = {
        "t": (n_samples,),
        "leader": (n_samples, 6),
        "rotor_cmd": (n_samples, n, 4),
        "effectiveness": (n_samples, n, 4),
        "observer_error": (n_samples, n, 6),
    }
    return {k: np.full(shapes.get(k, (n_samples, n, 3)), np.nan) for k in LOG_FIELDS}


def simulate(
    plant: Plant,
    controller,
    leader: Leader,
    initial_state: TeamState,
    offsets: np.ndarray,
    duration: float,
    attitude_period: float,
    steps_per_attitude: int,
    progress: bool = False,
    desc: str = "simulating",
) -> RunResult:
    """Fly ``duration`` seconds; one controller step and one log sample per attitude period.

    Parameters
    ----------
    plant : a reset-able :class:`~quadsim.plants.base.Plant`
    controller : object with ``reset()``, ``step(t, meas, leader_state) -> (N, 4)`` and ``signals``
    leader : the virtual leader (the pinned quadrotors' information)
    initial_state : state of the team at t = 0
    offsets : (N, 3) δ_i, for the true reference in the log
    """
    n_steps = int(round(duration / attitude_period))
    n = initial_state.n_quads
    log = _allocate(n_steps + 1, n)
    times = np.arange(n_steps + 1) * attitude_period
    leader_states = leader.states(times, attitude_period)
    delta_bar = np.concatenate([offsets, np.zeros_like(offsets)], axis=1)
    plant.reset(initial_state)
    controller.reset()
    divergence = None
    bar = tqdm(total=n_steps, desc=desc, unit="step", disable=not progress, leave=False, mininterval=0.5)
    start = time.perf_counter()
    k = 0
    commands = np.zeros((n, 4))
    for k in range(n_steps + 1):
        meas = plant.measure()
        x0 = leader_states[k]
        if k < n_steps:
            commands = controller.step(times[k], meas, x0)
        signals = controller.signals if k < n_steps else dict(controller.signals, zeta=controller.zeta)
        _record(log, k, times[k], meas, commands, signals, x0, delta_bar, plant.effectiveness)
        if k == n_steps:
            break
        plant.step(commands, steps_per_attitude)
        divergence = plant.check()
        if divergence is not None:
            break
        if (k + 1) % 200 == 0:
            bar.update(200)
    bar.update(k - bar.n)
    bar.close()
    wall = time.perf_counter() - start
    if divergence is not None:
        # the state after the failing step is not trustworthy: the log ends before it
        log = {key: arr[: k + 1] for key, arr in log.items()}
    _derive_references(log, delta_bar)
    return RunResult(log=log, divergence=divergence, wall_time=wall)


def _record(log, k, t, meas, commands, signals, x0, delta_bar, effectiveness) -> None:
    """One sample: only copies (what can be derived is derived after the loop)."""
    log["t"][k] = t
    log["p"][k], log["v"][k] = meas.p, meas.v
    log["euler"][k], log["euler_rate"][k] = meas.euler, meas.euler_rate
    log["rotor_cmd"][k] = commands
    log["leader"][k] = x0
    log["observer_error"][k] = signals["zeta"]  # ς for now; turned into x̃ by _derive_references
    log["effectiveness"][k] = effectiveness
    for key in ("u_p", "u_tau", "euler_ref", "u_hat_position", "u_hat_attitude"):
        log[key][k] = signals[key]


def _derive_references(log, delta_bar) -> None:
    """True reference p_0 + δ_i, observer estimate p̂_ri and error x̃_i = ς_i − δ̄_i − x_p0, for all samples."""
    zeta = log["observer_error"]
    leader = log["leader"][:, None, :]
    log["p_ref"] = leader[..., :3] + delta_bar[None, :, :3]
    log["p_ref_hat"] = zeta[..., :3].copy()
    log["observer_error"] = zeta - delta_bar[None] - leader
