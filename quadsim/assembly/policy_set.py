"""The policies a formation controller flies: :class:`PolicySet`, and the healthy input map it may carry.

A :class:`PolicySet` is what the formation controller needs besides its structure: a
position policy (deviation from hover), an attitude policy and the hover command.  They come
from the known model (:mod:`quadsim.assembly.model_policies`), a ``policy.npz``
(:mod:`quadsim.learning.policy_npz`) or learning (:mod:`quadsim.learning.learn`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadsim.controllers.policy import PolynomialPolicy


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


@dataclass
class PolicySet:
    """Policies for the whole team, the healthy input map, and where they came from (``source``)."""

    position: PolynomialPolicy
    attitude: PolynomialPolicy
    hover_command: np.ndarray
    source: str
    input_map: InputMap | None = None
    #: the rotors' lag identified from the learning flights [s] (0: none; quadsim.controllers.actuator)
    actuator_time_constant: float = 0.0
    #: the attitude policy reads the heading-frame velocity last (per-axis learning with drag)
    attitude_velocity: bool = False
    #: the position policy reads the tracking error's integral last (integral action)
    position_integral: bool = False
