"""The paper plant's eqs (4)-(8) in numpy, integrated by RK4: the oracle of :mod:`quadsim.sim.plants.paper_kernels`.

:class:`NumpyPaperPlant` is a :class:`~quadsim.sim.plants.paper_plant.PaperPlant` whose step is the
vectorised numpy form (``np.einsum`` for the inputs, ``np.linalg.solve`` for the exact model's
``J(Θ) Θ̈ = Wᵀ τ − C dΘ``) instead of the compiled kernel.
"""

from __future__ import annotations

import numpy as np

from quadsim.sim.plants.base import SANE_BOUNDS, Divergence, first_bad_quad, surely_sane
from quadsim.sim.plants.paper_plant import PaperPlant
from quadsim.sim.rotations import body_rate_matrix

from .coriolis import coriolis_force_trig

#: The two ways a test can integrate the paper plant: the compiled kernel, or this oracle.
BACKENDS = ("numba", "numpy")


def paper_plant(*args, backend: str = "numba", **kwargs) -> PaperPlant:
    """A :class:`PaperPlant` (``backend="numba"``) or a :class:`NumpyPaperPlant` (``"numpy"``)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return (PaperPlant if backend == "numba" else NumpyPaperPlant)(*args, **kwargs)


class NumpyPaperPlant(PaperPlant):
    """The paper plant stepped by numpy: ``n_steps`` RK4 steps of :meth:`derivative`, commands held."""

    def _advance(self, commands: np.ndarray, n_steps: int) -> None:
        if commands.shape != (self.n_quads, 4):
            raise ValueError(f"commands must be shaped ({self.n_quads}, 4), got {commands.shape}")
        thrust_acc, input_acc = self.held_inputs(commands)
        h = self.timestep
        x = self._x
        for _ in range(n_steps):
            k1 = self.derivative(x, thrust_acc, input_acc)
            k2 = self.derivative(x + 0.5 * h * k1, thrust_acc, input_acc)
            k3 = self.derivative(x + 0.5 * h * k2, thrust_acc, input_acc)
            k4 = self.derivative(x + h * k3, thrust_acc, input_acc)
            x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        self._x = x

    def check(self) -> Divergence | None:
        state = self._state_view()
        if surely_sane(state, **SANE_BOUNDS):
            return None
        bad = first_bad_quad(state, **SANE_BOUNDS)
        return None if bad is None else Divergence(self.time, bad[0], bad[1])

    def held_inputs(self, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-quad ``b_p u_z`` ``(N,)`` and the gained torque input ``(N, 3)``, eqs (4), (6), (8), commands clipped."""
        bounds = self.airframe.rotor_range
        if bounds is not None:
            commands = np.clip(commands, *bounds)
        u = np.einsum("nij,nj->ni", self._allocation, commands)
        return self.airframe.b_p * u[:, 3], self._input_gain * u[:, :3]

    def derivative(self, x: np.ndarray, thrust_acc: np.ndarray, input_acc: np.ndarray) -> np.ndarray:
        """``dx/dt`` of the whole team, ``(N, 12)``: eq. (6) with the faulty inputs of (8)."""
        sin, cos = np.sin(x[:, 6:9]), np.cos(x[:, 6:9])
        sf, st, ss = sin[:, 0], sin[:, 1], sin[:, 2]
        cf, ct, cs = cos[:, 0], cos[:, 1], cos[:, 2]
        dx = np.empty_like(x)
        dx[:, 0:3] = x[:, 3:6]
        tilt = thrust_acc * st * cf
        side = thrust_acc * sf
        dx[:, 3] = cs * tilt + ss * side
        dx[:, 4] = ss * tilt - cs * side
        dx[:, 5] = thrust_acc * ct * cf - self.airframe.gravity
        dx[:, 6:9] = x[:, 9:12]
        moments = tuple(float(i) for i in self.airframe.inertia)
        coriolis = coriolis_force_trig(sf, cf, st, ct, x[:, 9:12], moments)
        if self.attitude_model == "constant":  # Θ̈ = −J_Θ⁻¹ C dΘ + b_τ ⊙ u_τ, constant J_Θ = diag(inertia)
            dx[:, 9:12] = input_acc - coriolis * (1.0 / np.array(moments))
        else:  # J(Θ) Θ̈ = Wᵀ τ_body − C dΘ, J(Θ) = Wᵀ I W (docs/paper-notes.md §7)
            W_T = np.swapaxes(body_rate_matrix(x[:, 6:9]), 1, 2)
            J = (W_T * np.array(moments)) @ np.swapaxes(W_T, 1, 2)
            dx[:, 9:12] = np.linalg.solve(J, W_T @ input_acc[:, :, None] - coriolis[:, :, None])[:, :, 0]
        return dx
