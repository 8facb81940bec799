"""The paper's own quadrotor model, eqs (1)-(8), for a team, integrated by fixed-step RK4.

State per quadrotor: ``x = [p, ṗ, Θ, dΘ]`` (12 numbers), the team's kept as one
``(N, 12)`` array.  Inputs are the rotor commands ``ω̄²`` ``(N, 4)``; a fault scales
rotor ``k`` by its effectiveness ``ρ_k``, so the delivered inputs are

    u_z = Σ_k ρ_k ω_k²,   u_τ = [I3 0] G K_ρ ω̄²,

which is eqs (7)-(8) with the uncertainties ``u_Δ`` substituted.  ``G`` is the airframe's mixer
(:attr:`Airframe.mixer`): the paper's ``G_m`` for its "+" layout; for another layout (the F450's X)
the same equations hold on its virtual inputs, since (1)–(8) see the rotors only through (4)
(:mod:`quadsim.sim.mixer`).  The model keeps ``J_Θ`` diagonal: an airframe's products of inertia
(the F450's) are left out here and flown by MuJoCo.  The dynamics are

    p̈ = b_p R(Θ) e3 u_z − g e3                           (6) with (5); (7), erratum E2
    Θ̈ = −J_Θ⁻¹ C(Θ, dΘ) dΘ + b_τ ⊙ u_τ                   (6), constant J_Θ (E15)

or, with ``attitude_model="exact"``, the full Euler-angle rigid body of
docs/paper-notes.md §7, ``J(Θ) Θ̈ + C(Θ, dΘ) dΘ = Wᵀ τ_body``, ``τ_body = diag(k_t k_w, k_t k_w, l_τ) u_τ``.

The step is the fused, allocation-free kernel of :mod:`quadsim.sim.plants.paper_kernels`;
the tests hold it to a numpy oracle of the same equations (``tests/oracles/paper_plant.py``).
"""

from __future__ import annotations

import numpy as np

from quadsim.sim.airframe import Airframe
from quadsim.sim.faults import FaultSchedule
from quadsim.sim.plants import paper_kernels
from quadsim.sim.plants.base import PITCH_LIMIT, SANE_BOUNDS, Divergence, Plant, TeamState, first_bad_quad

#: Values accepted by ``PaperPlant(attitude_model=...)``.
ATTITUDE_MODELS = ("constant", "exact")


class PaperPlant(Plant):
    """A team of quadrotors obeying eqs (1)-(8), vectorised over the team.

    Parameters
    ----------
    n_quads : N
    airframe : parameters shared by every quadrotor
    timestep : RK4 step [s]
    faults : rotor loss-of-effectiveness schedule (healthy if None)
    attitude_model : ``"constant"`` (the paper's constant ``J_Θ = diag(inertia)``, E15)
        or ``"exact"`` (``J(Θ) = Wᵀ I W``, docs/paper-notes.md §7)

    Raises
    ------
    ValueError
        If ``attitude_model`` is not one of :data:`ATTITUDE_MODELS`.
    """

    name = "paper"

    def __init__(
        self,
        n_quads: int,
        airframe: Airframe,
        timestep: float,
        faults: FaultSchedule | None = None,
        attitude_model: str = "constant",
    ):
        if attitude_model not in ATTITUDE_MODELS:
            raise ValueError(f"attitude_model must be one of {ATTITUDE_MODELS}, got {attitude_model!r}")
        self._mixer = airframe.mixer
        super().__init__(n_quads, timestep, faults)
        self.airframe = airframe
        self.attitude_model = attitude_model
        self._moments = tuple(float(i) for i in airframe.inertia)
        # u_τ → Θ̈ at rest (constant model) or → τ_body (exact model), eqs (3), (6)
        torque_gain = np.array([airframe.arm * airframe.thrust_coeff] * 2 + [airframe.yaw_coeff])
        self._input_gain = airframe.b_tau if attitude_model == "constant" else torque_gain
        self._x = np.zeros((self.n_quads, 12))
        self._set_effectiveness(self.effectiveness)
        # the kernel compiles (or loads from numba's cache) on the first step, not here
        self._params = paper_kernels.pack_params(
            self.timestep, airframe.b_p, airframe.gravity, self._moments, self._input_gain, airframe.rotor_range
        )
        self._exact = attitude_model == "exact"
        self._commands = np.zeros((self.n_quads, 4))
        self._work = np.zeros((paper_kernels.WORK_ROWS, 12))

    # --- Plant interface ------------------------------------------------------------
    def _reset_state(self, state: TeamState) -> None:
        # a fresh C-contiguous float64 array: the one layout the numba kernels are compiled for
        self._x = np.ascontiguousarray(np.concatenate([state.p, state.v, state.euler, state.euler_rate], axis=1), dtype=float)

    def _set_effectiveness(self, eff: np.ndarray) -> None:
        """Store ``K_ρ`` (eq. (8)) as the effective allocation ``G K_ρ``, ``(N, 4, 4)``, ``G`` the airframe's mixer."""
        self._allocation = self._mixer * np.asarray(eff, dtype=float)[:, None, :]

    def _advance(self, commands: np.ndarray, n_steps: int) -> None:
        """Integrate ``n_steps`` RK4 steps with the rotor commands held."""
        if commands.shape != (self.n_quads, 4):
            raise ValueError(f"commands must be shaped ({self.n_quads}, 4), got {commands.shape}")
        self._commands[...] = commands  # C-contiguous float64 whatever the caller passed
        paper_kernels.rk4_advance(self._x, self._allocation, self._commands, self._params, n_steps, self._exact, self._work)

    def measure(self) -> TeamState:
        """Measured ``p, ṗ, Θ (ZYX), dΘ`` (copies), each ``(N, 3)`` and C-contiguous.

        One copy of the state, reordered ``(4, N, 3)``, whose four blocks are the arrays.
        """
        block = self._x.reshape(self.n_quads, 4, 3).transpose(1, 0, 2).copy()
        return TeamState(block[0], block[1], block[2], block[3])

    def check(self) -> Divergence | None:
        """A :class:`Divergence` for the first quadrotor with a non-finite or runaway state.

        A cheap sufficient test first (:func:`.paper_kernels.first_unsure_quad`); only when
        it fails does :func:`first_bad_quad`, the one definition (D9), decide and explain.
        """
        bounds = SANE_BOUNDS
        unsure = paper_kernels.first_unsure_quad(self._x, bounds["max_position"], bounds["max_speed"], bounds["max_rate"], PITCH_LIMIT)
        if unsure < 0:
            return None
        bad = first_bad_quad(self._state_view(), **SANE_BOUNDS)
        return None if bad is None else Divergence(self.time, bad[0], bad[1])

    # --- model ----------------------------------------------------------------------
    def _state_view(self) -> TeamState:
        x = self._x
        return TeamState(x[:, 0:3], x[:, 3:6], x[:, 6:9], x[:, 9:12])
