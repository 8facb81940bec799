"""Where the policies u*_p, u*_τ come from: the known model (``model``) or learning (``learned``).

A :class:`PolicySet` is what the formation controller needs besides its structure: a
position policy (deviation from hover), an attitude policy and the hover command.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsim.controllers.allocation import G_M
from quadsim.controllers.effectiveness import STANDARD_GRAVITY  # noqa: F401  (learn.py and build.py read it here)
from quadsim.controllers.lqr import tracking_gain
from quadsim.controllers.policy import PolynomialPolicy
from quadsim.scenario import Scenario
from quadsim.sim.airframe import Airframe
from quadsim.sim.blas_threads import one_blas_thread


@dataclass
class InputMap:
    """The healthy input map of every quadrotor: ``y = B ω² + offset``, ``y = [f, ω̇_x, ω̇_y, ω̇_z]``.

    ``f`` is the specific force along the thrust axis [m/s²], ``ω̇`` the body angular
    acceleration [rad/s²], ``ω²`` the four rotor commands.  Learned from flight data, or
    from the known model for the model-based baseline.

    Attributes
    ----------
    B : (N, 4, 4)
    offset : (N, 4)
    residual_std : (N, 4) the fit's residual per output (the noise the estimator expects)
    condition : (N,) condition number of the regressor (nan for a model's map)
    """

    B: np.ndarray
    offset: np.ndarray
    residual_std: np.ndarray
    condition: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays ``policy.npz`` stores."""
        return {
            "input_map_B": self.B,
            "input_map_offset": self.offset,
            "input_map_residual_std": self.residual_std,
            "input_map_condition": self.condition,
        }

    @classmethod
    def from_arrays(cls, z) -> "InputMap":
        return cls(
            np.array(z["input_map_B"]),
            np.array(z["input_map_offset"]),
            np.array(z["input_map_residual_std"]),
            np.array(z["input_map_condition"]),
        )


def model_input_map(airframe: Airframe, n: int) -> InputMap:
    """``B = diag(b_p, b_τ) [G_m row 4; rows 1–3]`` of the known model (eq. (4), (6)), for the model-based baseline.

    The outputs are ordered ``[f, ω̇_x, ω̇_y, ω̇_z]``, so the collective row of ``G_m`` comes first.

    The residual level is a nominal 1 % of hover's specific force and of a unit torque
    command's angular acceleration (the model has no noise to measure).
    """
    scale = np.concatenate([[airframe.b_p], np.asarray(airframe.b_tau, dtype=float)])
    B = scale[:, None] * G_M[[3, 0, 1, 2]]
    std = 0.01 * np.concatenate([[airframe.gravity], np.asarray(airframe.b_tau, dtype=float)])
    return InputMap(np.broadcast_to(B, (n, 4, 4)).copy(), np.zeros((n, 4)), np.broadcast_to(std, (n, 4)).copy(), np.full(n, np.nan))


@dataclass
class PolicySet:
    """Policies for the whole team, the healthy input map, and where they came from (``source``)."""

    position: PolynomialPolicy
    attitude: PolynomialPolicy
    hover_command: np.ndarray
    source: str
    input_map: InputMap | None = None


@one_blas_thread
def model_policies(scenario: Scenario, airframe: Airframe) -> PolicySet:
    """Discounted LQR on the known double-integrator models (the ``model_based`` baseline).

    Position: ``p̈ = b_p u_p − g e3`` around hover, so the deviation ``v = u_p − (m g/k_w) e3``
    sees ``b_p``; attitude: ``Θ̈ = b_τ u_τ``.  Gains from ``solve_continuous_are``.
    """
    n = scenario.n_quads
    c = scenario.controller
    Kp = tracking_gain(np.full(3, airframe.b_p), np.diag(c.position.Q), np.diag(c.position.R), c.position.alpha)
    Ka = tracking_gain(airframe.b_tau, np.diag(c.attitude.Q), np.diag(c.attitude.R), c.attitude.alpha)
    return PolicySet(
        position=PolynomialPolicy.linear(np.broadcast_to(Kp, (n, 3, 12))),
        attitude=PolynomialPolicy.linear(np.broadcast_to(Ka, (n, 3, 12))),
        hover_command=np.full(n, airframe.hover_command),
        source="model",
        input_map=model_input_map(airframe, n),
    )
