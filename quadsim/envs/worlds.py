"""K independent worlds of one scenario, stepped together: the engine under every env of :mod:`quadsim.envs`.

One MuJoCo model holds the K teams (``K·N`` quadrotors, composed as :func:`~quadsim.sim.team.build_team`
composes one team; no contacts, so no world touches another) and one ``MjData`` steps them all, one
``mj_step`` per physics step, the rotors acting as forces (:class:`~quadsim.sim.plants.rotor_forces.RotorForces`:
the site actuators' Jacobian over every degree of freedom would grow as (K·N)²).
Each world has its own clock, start state, faults and random
generator, and its own built-in team controller (:func:`~quadsim.assembly.build.build_controller`: the
other vehicles fly it, and its observer (9) gives every vehicle its ς_i).  The learning vehicles'
rows of the rotor commands come from their actions (:class:`~quadsim.envs.actions.ActionMap`).
Measurement, the safety rule (:mod:`quadsim.envs.rules`) and the reward are numpy over ``(K, …)``; the
built-in controllers are one compiled call per world.

A fault scales its rotor's gain (thrust and drag torque together, as
:class:`~quadsim.sim.plants.mujoco_plant.MujocoPlant` does) from the first env step at or after its time.
A MuJoCo warning (a state MuJoCo itself resets), or a non-finite rotor command (which turns every rotor
off, as MuJoCo's ``mjWARN_BADCTRL`` does), ends every world: they share one ``MjData``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from quadsim.assembly.build import build_controller, build_leader
from quadsim.assembly.plugin_context import context_of
from quadsim.envs.actions import ActionMap, observation
from quadsim.envs.config import EnvConfig, env_spec
from quadsim.envs.rules import rewards, stop_kinds, unsafe
from quadsim.errors import ScenarioError
from quadsim.run import resolve_policies
from quadsim.sim.measure_kernels import screened_free_joints
from quadsim.sim.plants.base import SANE_BOUNDS, TeamState, screen_limits
from quadsim.sim.plants.rotor_forces import RotorForces
from quadsim.sim.rotations import euler_rates_to_body_rates, euler_to_quat
from quadsim.sim.safety import SAFE
from quadsim.sim.team import build_team

NEVER = np.iinfo(np.int64).max


class Worlds:
    """``n_worlds`` worlds of ``config``'s scenario; ``learners`` the 1-based vehicles that take actions.

    Arrays are ``(K, N, …)`` over worlds and vehicles, ``(K, L, …)`` over worlds and learning vehicles.
    """

    def __init__(self, config: EnvConfig, n_worlds: int, learners: tuple[int, ...] | None = None):
        self.config = config
        self.scenario, spec = env_spec(config)
        self.spec = spec
        k, n = int(n_worlds), spec.n_quads
        if k < 1:
            raise ValueError(f"n_worlds must be at least 1, got {n_worlds}")
        self.n_worlds, self.n_quads = k, n
        self.learners = np.array(learners if learners is not None else (config.learner,), dtype=np.int64) - 1
        if np.any(self.learners < 0) or np.any(self.learners >= n):
            raise ScenarioError(spec.name, "learner", f"learners {list(self.learners + 1)} not all in a team of {n}")
        policies = resolve_policies(self.scenario)
        self.controllers = [build_controller(spec, policies) for _ in range(k)]
        team = build_team(spec.airframe_path, k * n, spec.timestep, False, spec.integrator, actuators=False)
        self.model, self.data = team.model, mujoco.MjData(team.model)
        bodies, wrench = team.rotor_wrench()
        self.rotors = RotorForces(team.rotors, bodies, wrench, self.model, self.data)
        self._eff = np.ones((k, n, 4))
        self._qpos_adr = np.ascontiguousarray(team.qpos_adr, dtype=np.int64)
        self._qvel_adr = np.ascontiguousarray(team.qvel_adr, dtype=np.int64)
        self._rates = (self._qvel_adr[:, None] + 3 + np.arange(3)).reshape(k, n, 3)
        self._screen = screen_limits(**SANE_BOUNDS)
        self.context = context_of(spec)
        self.actions = ActionMap(self.context, config.action_mode, k * len(self.learners), config.max_rate, config.rate_bandwidth)
        self.dt, self.substeps = spec.attitude_period, spec.steps_per_attitude
        self.n_steps = int(round(config.episode_s / self.dt))
        times = np.arange(self.n_steps + 1) * self.dt
        self.leader = build_leader(spec).states(times, self.dt)  # (T + 1, 6): every world's leader on its own clock
        self.offsets = np.array(spec.offsets)
        self.steps = np.zeros(k, dtype=np.int64)
        self.held = np.zeros((k, n), dtype=np.int64)
        self.previous_action = np.zeros((k, len(self.learners), 4))
        self.faults: list[list[tuple[int, int, float, int]]] = [[] for _ in range(k)]
        self.next_fault = np.full(k, NEVER, dtype=np.int64)
        self.rngs: list[np.random.Generator | None] = [None] * k
        self.stop_kind: list[str | None] = [None] * k
        self._measure()

    # --- the state ------------------------------------------------------------------------
    def _measure(self) -> bool:
        """Measure every vehicle (fresh arrays, ``(K, N, 3)``); True iff no warning and every state sane."""
        kn = self.n_worlds * self.n_quads
        p, v, euler, rate = (np.empty((kn, 3)) for _ in range(4))
        d = self.data
        sane = screened_free_joints(p, v, euler, rate, d.qpos, d.qvel, self._qpos_adr, self._qvel_adr, d.warning.number, *self._screen)
        shape = (self.n_worlds, self.n_quads, 3)
        self.p, self.v, self.euler, self.euler_rate = (a.reshape(shape) for a in (p, v, euler, rate))
        self.body_rate = d.qvel[self._rates]
        return bool(sane)

    def zeta(self) -> np.ndarray:
        """Every vehicle's observer state ς_i now ``(K, N, 6)`` (the one its next step uses)."""
        return np.stack([c.zeta for c in self.controllers])

    def observations(self) -> np.ndarray:
        """The learning vehicles' observations ``(K, L, 18)`` (:data:`~quadsim.envs.actions.OBSERVATION_NAMES`)."""
        i = self.learners
        obs = observation(self.p[:, i], self.v[:, i], self.euler[:, i], self.body_rate[:, i], self.zeta()[:, i])
        return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)

    def slot_error(self) -> np.ndarray:
        """``p_i − p_0 − δ_i`` ``(K, N, 3)``, the true leader on each world's clock."""
        lead = self.leader[np.minimum(self.steps, self.n_steps), :3]
        return self.p - lead[:, None, :] - self.offsets

    # --- reset ----------------------------------------------------------------------------
    def reset_world(self, k: int, rng: np.random.Generator, options: dict | None = None) -> None:
        """Put world ``k`` at t = 0: its start state, its faults (drawn, or ``options["faults"]``), a reset controller."""
        options = options or {}
        self.rngs[k] = rng
        n, spec, c = self.n_quads, self.spec, self.config
        if c.start == "slot":
            sp, sv, se = c.start_noise
            p = self.leader[0, :3] + self.offsets + rng.normal(0.0, sp, (n, 3))
            v = self.leader[0, 3:] + rng.normal(0.0, sv, (n, 3))
            euler = rng.normal(0.0, se, (n, 3))
        else:
            p, v, euler = np.array(spec.initial_p), np.array(spec.initial_v), np.array(spec.initial_euler)
        faults = options["faults"] if "faults" in options else self._draw_faults(rng)
        self.faults[k] = sorted((self._fault(f) for f in faults), key=lambda f: f[3])
        d = self.data
        qpos = self._qpos_adr.reshape(self.n_worlds, n)[k][:, None]
        qvel = self._qvel_adr.reshape(self.n_worlds, n)[k][:, None]
        d.qpos[qpos + np.arange(3)] = p
        d.qpos[qpos + 3 + np.arange(4)] = euler_to_quat(euler)
        d.qvel[qvel + np.arange(3)] = v
        d.qvel[qvel + 3 + np.arange(3)] = euler_rates_to_body_rates(euler, np.zeros((n, 3)))
        self._eff[k] = 1.0
        self.steps[k] = 0
        self.held[k] = 0
        self.previous_action[k] = 0.0
        self.stop_kind[k] = None
        self.controllers[k].reset()
        L = len(self.learners)
        self.actions.reset(slice(k * L, (k + 1) * L))
        self._apply_faults(k)
        self._measure()

    def _fault(self, f: dict) -> tuple[int, int, float, int]:
        """A fault ``{quad, rotor, effectiveness, time}`` (1-based, s) as ``(quad, rotor, ρ, env step)``, 0-based."""
        quad, rotor, level = int(f["quad"]), int(f["rotor"]), float(f["effectiveness"])
        if not (1 <= quad <= self.n_quads and 1 <= rotor <= 4 and 0.0 <= level <= 1.0):
            raise ValueError(f"fault {f}: quad in 1..{self.n_quads}, rotor in 1..4, effectiveness in [0, 1]")
        return quad - 1, rotor - 1, level, int(np.ceil(float(f["time"]) / self.dt - 1e-9))

    def _draw_faults(self, rng: np.random.Generator) -> list[dict]:
        """One fault of :class:`~quadsim.envs.config.FaultRange` with its probability (the draws in a fixed order)."""
        r = self.config.faults
        quads = r.quads if r.quads is not None else tuple(int(i) + 1 for i in self.learners)
        u = rng.random(5)
        if u[0] >= r.probability:
            return []
        return [
            {
                "quad": quads[int(u[1] * len(quads))],
                "rotor": r.rotors[int(u[2] * len(r.rotors))],
                "effectiveness": r.level[0] + u[3] * (r.level[1] - r.level[0]),
                "time": r.time[0] + u[4] * (r.time[1] - r.time[0]),
            }
        ]

    def _apply_faults(self, k: int) -> None:
        """Set world ``k``'s faults due by its step; its next fault's step."""
        due = [f for f in self.faults[k] if f[3] <= self.steps[k]]
        for quad, rotor, level, _ in due:
            self._eff[k, quad, rotor] = level
        self.rotors.set_effectiveness(self._eff.reshape(-1, 4))
        later = [f[3] for f in self.faults[k] if f[3] > self.steps[k]]
        self.next_fault[k] = min(later) if later else NEVER

    def effectiveness(self) -> np.ndarray:
        """Each rotor's true effectiveness now ``(K, N, 4)``."""
        return self._eff.copy()

    # --- step -----------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One env step of every world: observations, rewards ``(K, L)``, terminated, truncated ``(K,)``, info.

        ``action`` ``(K, L, 4)`` in ``[-1, 1]``.  A world past its end must be reset before it steps again.
        """
        k_all, L = self.n_worlds, len(self.learners)
        action = np.asarray(action, dtype=float).reshape(k_all, L, 4)
        commands = np.empty((k_all, self.n_quads, 4))
        t = self.steps * self.dt
        lead = self.leader[np.minimum(self.steps, self.n_steps)]
        for k, ctrl in enumerate(self.controllers):
            meas = TeamState(self.p[k], self.v[k], self.euler[k], self.euler_rate[k])
            commands[k] = ctrl.step(float(t[k]), meas, lead[k])
        i = self.learners
        own = self.actions.commands(action.reshape(k_all * L, 4), self.body_rate[:, i].reshape(k_all * L, 3))
        commands[:, i] = own.reshape(k_all, L, 4)
        self.rotors.command(commands.reshape(-1, 4))
        for _ in range(self.substeps):
            self.rotors.apply()
            mujoco.mj_step(self.model, self.data)
        self.steps += 1
        for k in np.flatnonzero(self.steps >= self.next_fault):
            self._apply_faults(int(k))
        sane = self._measure() and self.rotors.bad_ctrl is None
        diverged = np.zeros(k_all, dtype=bool) if sane else self._diverged()
        error = self.slot_error()
        code = unsafe(self.spec.safety, self.p, self.v, self.euler, error, self.held)
        terminated = diverged | (code != SAFE).any(axis=1)
        kinds = stop_kinds(code)
        for k in np.flatnonzero(terminated):
            self.stop_kind[k] = "diverged" if diverged[k] else kinds[k]
        truncated = (self.steps >= self.n_steps) & ~terminated
        reward, terms = rewards(self.config.reward, error[:, i], self.euler[:, i], action, self.previous_action, terminated)
        self.previous_action = np.clip(action, -1.0, 1.0)
        info = {"reward_terms": terms, "slot_error": np.linalg.norm(error[:, i], axis=-1), "stop_kind": list(self.stop_kind)}
        return self.observations(), reward, terminated, truncated, info

    def _diverged(self) -> np.ndarray:
        """The worlds whose state is not a flight any more (every world after a MuJoCo warning)."""
        if self.data.warning.number.any() or self.rotors.bad_ctrl is not None:
            self.data.warning.number[:] = 0
            self.rotors.reset()
            return np.ones(self.n_worlds, dtype=bool)
        s = np.concatenate([self.p, self.v, self.euler_rate], axis=-1)
        lim = SANE_BOUNDS
        bad = ~np.isfinite(s).all(axis=-1)
        for a, bound in ((self.p, lim["max_position"]), (self.v, lim["max_speed"]), (self.euler_rate, lim["max_rate"])):
            bad |= np.einsum("knj,knj->kn", a, a) > bound * bound
        bad |= np.abs(self.euler[..., 1]) > self._screen[3]
        return bad.any(axis=1)
