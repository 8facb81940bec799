"""The MuJoCo plant: the composed team as a full rigid-body simulation.

Measurements are converted once, here, from MuJoCo's free-joint coordinates
(position, quaternion ``[w, x, y, z]``, world linear velocity, body angular velocity)
to the paper's ``p, ṗ, Θ (ZYX), dΘ``.  A fault scales the actuator's gain, which
scales thrust and yaw drag torque together.  Any MuJoCo warning stops the run:
``mjWARN_BADQACC`` silently resets the state, so the time is checked as well.
"""

from __future__ import annotations

import mujoco
import numpy as np

from quadsim.sim.faults import FaultSchedule
from quadsim.sim.plants.base import SANE_BOUNDS, Divergence, Plant, TeamState, first_bad_quad, surely_sane
from quadsim.sim.rotations import body_rates_to_euler_rates, euler_rates_to_body_rates, euler_to_quat, quat_to_euler
from quadsim.sim.team import Team

_WARNING_NAMES = {int(w): name for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING"}


class MujocoPlant(Plant):
    """A :class:`~quadsim.team.Team` stepped by ``mj_step``, ``nstep`` at a time."""

    name = "mujoco"

    def __init__(self, team: Team, faults: FaultSchedule | None = None):
        super().__init__(team.n_quads, float(team.model.opt.timestep), faults)
        self.team = team
        self.model = team.model
        self.data = mujoco.MjData(self.model)
        self._qpos = team.qpos_index
        self._qvel = team.qvel_index
        self._act = team.actuator_ids.ravel()
        self._gain0 = self.model.actuator_gainprm[self._act, 0].copy()
        # dof and actuator index → quadrotor, for naming the culprit of a warning
        self._dof_owner = np.full(self.model.nv, -1)
        self._dof_owner[self._qvel.ravel()] = np.repeat(np.arange(self.n_quads), 6)
        self._qpos_owner = np.full(self.model.nq, -1)
        self._qpos_owner[self._qpos.ravel()] = np.repeat(np.arange(self.n_quads), 7)
        self._act_owner = np.full(self.model.nu, -1)
        self._act_owner[self._act] = np.repeat(np.arange(self.n_quads), 4)

    def _reset_state(self, state: TeamState) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qpos[:, :3]] = state.p
        self.data.qpos[self._qpos[:, 3:]] = euler_to_quat(state.euler)
        self.data.qvel[self._qvel[:, :3]] = state.v
        self.data.qvel[self._qvel[:, 3:]] = euler_rates_to_body_rates(state.euler, state.euler_rate)
        mujoco.mj_forward(self.model, self.data)
        self._measured: tuple[int, TeamState] | None = None

    def _advance(self, commands: np.ndarray, n_steps: int) -> None:
        self.data.ctrl[self._act] = commands.ravel()
        mujoco.mj_step(self.model, self.data, nstep=n_steps)
        self._measured = None

    def _set_effectiveness(self, eff: np.ndarray) -> None:
        self.model.actuator_gainprm[self._act, 0] = self._gain0 * eff.ravel()

    def measure(self) -> TeamState:
        if self._measured is not None:
            return self._measured
        q = self.data.qpos[self._qpos]
        w = self.data.qvel[self._qvel]
        euler = quat_to_euler(q[:, 3:])
        self._measured = TeamState(q[:, :3], w[:, :3], euler, body_rates_to_euler_rates(euler, w[:, 3:]))
        return self._measured

    def _warning(self) -> Divergence | None:
        if not self.data.warning.number.any():
            return None
        for idx, name in _WARNING_NAMES.items():
            info = self.data.warning[idx]
            if info.number > 0:
                last = int(info.lastinfo)
                owner = -1
                if name in ("mjWARN_BADQACC", "mjWARN_BADQVEL") and 0 <= last < self.model.nv:
                    owner = int(self._dof_owner[last])
                elif name == "mjWARN_BADQPOS" and 0 <= last < self.model.nq:
                    owner = int(self._qpos_owner[last])
                elif name == "mjWARN_BADCTRL" and 0 <= last < self.model.nu:
                    owner = int(self._act_owner[last])
                extra = " (MuJoCo reset the state)" if name == "mjWARN_BADQACC" else ""
                return Divergence(self.time, owner, f"MuJoCo warning {name}{extra}")
        return None

    def check(self) -> Divergence | None:
        found = self._warning()
        if found is not None:
            return found
        if abs(self.data.time - self.time) > 0.5 * self.timestep:
            return Divergence(self.time, -1, f"MuJoCo time {self.data.time:.4f} s ≠ {self.time:.4f} s: the state was reset")
        m = self.measure()
        if surely_sane(m, **SANE_BOUNDS):  # one reduction per array while all is well
            return None
        bad = first_bad_quad(m, **SANE_BOUNDS)
        return None if bad is None else Divergence(self.time, bad[0], bad[1])
