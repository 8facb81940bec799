"""The paper's own quadrotor model, eqs (1)-(8), for a team, integrated by fixed-step RK4.

State per quadrotor: ``x = [p, ṗ, Θ, dΘ]`` (12 numbers), the team's kept as one
``(N, 12)`` array.  Inputs are the rotor commands ``ω̄²`` ``(N, 4)``; a fault scales
rotor ``k`` by its effectiveness ``ρ_k``, so the delivered inputs are

    u_z = Σ_k ρ_k ω_k²,   u_τ = [I3 0] G_m K_ρ ω̄²,

which is eqs (7)-(8) with the uncertainties ``u_Δ`` substituted.  The dynamics are

    p̈ = b_p R(Θ) e3 u_z − g e3                           (6) with (5); (7), erratum E2
    Θ̈ = −J_Θ⁻¹ C(Θ, dΘ) dΘ + b_τ ⊙ u_τ                   (6), constant J_Θ (E15)

or, with ``attitude_model="exact"``, the full Euler-angle rigid body of
docs/paper-notes.md §7, ``J(Θ) Θ̈ + C(Θ, dΘ) dΘ = Wᵀ τ_body``, ``τ_body = diag(k_t k_w, k_t k_w, l_τ) u_τ``.

Two backends integrate the same equations: ``"numba"`` (the default) calls the fused,
allocation-free kernels of :mod:`quadsim.sim.plants.paper_kernels`; ``"numpy"`` is the
vectorised reference below (``_derivative``), kept for the tests, which hold the two to
1e-12 (``tests/test_paper_kernels.py``).
"""

from __future__ import annotations

import numpy as np

from quadsim.sim.airframe import G_M, Airframe
from quadsim.sim.faults import FaultSchedule
from quadsim.sim.plants import paper_kernels
from quadsim.sim.plants.base import PITCH_LIMIT, SANE_BOUNDS, Divergence, Plant, TeamState, first_bad_quad, surely_sane
from quadsim.sim.plants.coriolis import coriolis_force_trig
from quadsim.sim.rotations import body_rate_matrix

#: Values accepted by ``PaperPlant(attitude_model=...)``.
ATTITUDE_MODELS = ("constant", "exact")
#: Values accepted by ``PaperPlant(backend=...)``: the numba kernels, or the numpy reference.
BACKENDS = ("numba", "numpy")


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
    backend : ``"numba"`` (fused RK4 kernels, compiled on the first step) or ``"numpy"``
        (the vectorised reference); they agree to round-off

    Raises
    ------
    ValueError
        If ``attitude_model`` is not one of :data:`ATTITUDE_MODELS` or ``backend`` not one of :data:`BACKENDS`.
    """

    name = "paper"

    def __init__(
        self,
        n_quads: int,
        airframe: Airframe,
        timestep: float,
        faults: FaultSchedule | None = None,
        attitude_model: str = "constant",
        backend: str = "numba",
    ):
        if attitude_model not in ATTITUDE_MODELS:
            raise ValueError(f"attitude_model must be one of {ATTITUDE_MODELS}, got {attitude_model!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        super().__init__(n_quads, timestep, faults)
        self.airframe = airframe
        self.attitude_model = attitude_model
        self.backend = backend
        self._moments = tuple(float(i) for i in airframe.inertia)
        self._inertia = np.array(self._moments)
        self._inv_inertia = 1.0 / self._inertia
        self._b_p = airframe.b_p
        self._gravity = airframe.gravity
        # u_τ → Θ̈ at rest (constant model) or → τ_body (exact model), eqs (3), (6)
        torque_gain = np.array([airframe.arm * airframe.thrust_coeff] * 2 + [airframe.yaw_coeff])
        self._input_gain = airframe.b_tau if attitude_model == "constant" else torque_gain
        self._rotational = self._rotational_constant if attitude_model == "constant" else self._rotational_exact
        self._x = np.zeros((self.n_quads, 12))
        self._set_effectiveness(self.effectiveness)
        if backend == "numba":  # compiled (or loaded from numba's cache) on the first step, not here
            self._params = paper_kernels.pack_params(
                self.timestep, self._b_p, self._gravity, self._moments, self._input_gain, airframe.rotor_range
            )
            self._exact = attitude_model == "exact"
            self._commands = np.zeros((self.n_quads, 4))
            self._work = np.zeros((paper_kernels.WORK_ROWS, 12))

    # --- Plant interface ------------------------------------------------------------
    def _reset_state(self, state: TeamState) -> None:
        # a fresh C-contiguous float64 array: the one layout the numba kernels are compiled for
        self._x = np.ascontiguousarray(np.concatenate([state.p, state.v, state.euler, state.euler_rate], axis=1), dtype=float)

    def _set_effectiveness(self, eff: np.ndarray) -> None:
        """Store ``K_ρ`` (eq. (8)) as the effective allocation ``G_m K_ρ``, ``(N, 4, 4)``."""
        self._allocation = G_M * np.asarray(eff, dtype=float)[:, None, :]

    def _advance(self, commands: np.ndarray, n_steps: int) -> None:
        """Integrate ``n_steps`` RK4 steps with the rotor commands held."""
        if commands.shape != (self.n_quads, 4):
            raise ValueError(f"commands must be shaped ({self.n_quads}, 4), got {commands.shape}")
        if self.backend == "numba":
            self._commands[...] = commands  # C-contiguous float64 whatever the caller passed
            paper_kernels.rk4_advance(self._x, self._allocation, self._commands, self._params, n_steps, self._exact, self._work)
        else:
            self._advance_numpy(commands, n_steps)

    def _advance_numpy(self, commands: np.ndarray, n_steps: int) -> None:
        """The numpy reference: ``n_steps`` RK4 steps of :meth:`_derivative`, commands held."""
        thrust_acc, input_acc = self._held_inputs(commands)
        h = self.timestep
        x = self._x
        for _ in range(n_steps):
            k1 = self._derivative(x, thrust_acc, input_acc)
            k2 = self._derivative(x + 0.5 * h * k1, thrust_acc, input_acc)
            k3 = self._derivative(x + 0.5 * h * k2, thrust_acc, input_acc)
            k4 = self._derivative(x + h * k3, thrust_acc, input_acc)
            x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        self._x = x

    def measure(self) -> TeamState:
        """Measured ``p, ṗ, Θ (ZYX), dΘ`` (copies), each ``(N, 3)`` and C-contiguous.

        One copy of the state, reordered ``(4, N, 3)``, whose four blocks are the arrays.
        """
        block = self._x.reshape(self.n_quads, 4, 3).transpose(1, 0, 2).copy()
        return TeamState(block[0], block[1], block[2], block[3])

    def check(self) -> Divergence | None:
        """A :class:`Divergence` for the first quadrotor with a non-finite or runaway state.

        A cheap sufficient test first (the numba kernel, or :func:`surely_sane`); only when
        it fails does :func:`first_bad_quad`, the one definition (D9), decide and explain.
        """
        if self.backend == "numba":
            bounds = SANE_BOUNDS
            unsure = paper_kernels.first_unsure_quad(self._x, bounds["max_position"], bounds["max_speed"], bounds["max_rate"], PITCH_LIMIT)
            if unsure < 0:
                return None
        elif surely_sane(self._state_view(), **SANE_BOUNDS):
            return None
        bad = first_bad_quad(self._state_view(), **SANE_BOUNDS)
        return None if bad is None else Divergence(self.time, bad[0], bad[1])

    # --- model ----------------------------------------------------------------------
    def _state_view(self) -> TeamState:
        x = self._x
        return TeamState(x[:, 0:3], x[:, 3:6], x[:, 6:9], x[:, 9:12])

    def _held_inputs(self, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-quad ``b_p u_z`` ``(N,)`` and the gained torque input ``(N, 3)``, eqs (4), (6), (8).

        Commands are clipped to ``[rotor_min, rotor_limit]`` (lower end 0 if unset) when the
        airframe has a limit, as MuJoCo clips a ``ctrllimited`` actuator.
        """
        bounds = self.airframe.rotor_range
        if bounds is not None:
            commands = np.clip(commands, *bounds)
        u = np.einsum("nij,nj->ni", self._allocation, commands)
        return self._b_p * u[:, 3], self._input_gain * u[:, :3]

    def _derivative(self, x: np.ndarray, thrust_acc: np.ndarray, input_acc: np.ndarray) -> np.ndarray:
        """``dx/dt`` of the whole team, ``(N, 12)``: eq. (6) with the faulty inputs of (8)."""
        sin, cos = np.sin(x[:, 6:9]), np.cos(x[:, 6:9])
        sf, st, ss = sin[:, 0], sin[:, 1], sin[:, 2]
        cf, ct, cs = cos[:, 0], cos[:, 1], cos[:, 2]
        dx = np.empty_like(x)
        dx[:, 0:3] = x[:, 3:6]
        # p̈ = b_p R(Θ) e3 u_z − g e3, with R e3 of docs/paper-notes.md §3
        tilt = thrust_acc * st * cf
        side = thrust_acc * sf
        dx[:, 3] = cs * tilt + ss * side
        dx[:, 4] = ss * tilt - cs * side
        dx[:, 5] = thrust_acc * ct * cf - self._gravity
        dx[:, 6:9] = x[:, 9:12]
        dx[:, 9:12] = self._rotational(x, sf, cf, st, ct, input_acc)
        return dx

    def _rotational_constant(self, x, sf, cf, st, ct, input_acc: np.ndarray) -> np.ndarray:
        """Θ̈ = −J_Θ⁻¹ C dΘ + b_τ ⊙ u_τ, eq. (6) with constant ``J_Θ = diag(inertia)``."""
        return input_acc - coriolis_force_trig(sf, cf, st, ct, x[:, 9:12], self._moments) * self._inv_inertia

    def _rotational_exact(self, x, sf, cf, st, ct, torque: np.ndarray) -> np.ndarray:
        """Θ̈ from ``J(Θ) Θ̈ = Wᵀ τ_body − C dΘ`` (docs/paper-notes.md §7), batched solve."""
        W_T = np.swapaxes(body_rate_matrix(x[:, 6:9]), 1, 2)
        J = (W_T * self._inertia) @ np.swapaxes(W_T, 1, 2)  # J(Θ) = Wᵀ I W, as euler_inertia
        rhs = W_T @ torque[:, :, None] - coriolis_force_trig(sf, cf, st, ct, x[:, 9:12], self._moments)[:, :, None]
        return np.linalg.solve(J, rhs)[:, :, 0]
