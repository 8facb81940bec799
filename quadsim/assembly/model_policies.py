"""The model's policies (the ``model_based`` baseline and ``controller.policy: model``): LQR on the known model.

These use the airframe's true numbers; the learning report grades learned policies against
the same model (:func:`model_input_map`).
"""

from __future__ import annotations

import numpy as np

from quadsim.assembly.policy_set import InputMap, PolicySet
from quadsim.assembly.spec import RunSpec
from quadsim.controllers.lqr import tracking_gain
from quadsim.controllers.policy import PolynomialPolicy
from quadsim.sim.airframe import Airframe
from quadsim.sim.blas_threads import one_blas_thread


def model_input_map(airframe: Airframe, n: int) -> InputMap:
    """``B = diag(b_p, b_τ) [G row 4; rows 1–3]`` of the known model (eq. (4), (6)), for the model-based baseline.

    ``G`` is the airframe's mixer (:attr:`Airframe.mixer`, the paper's ``G_m`` for its layout).  The
    outputs are ordered ``[f, ω̇_x, ω̇_y, ω̇_z]``, so the collective row of ``G`` comes first.

    The residual level is a nominal 1 % of hover's specific force and of a unit torque
    command's angular acceleration (the model has no noise to measure).
    """
    scale = np.concatenate([[airframe.b_p], np.asarray(airframe.b_tau, dtype=float)])
    B = scale[:, None] * airframe.mixer[[3, 0, 1, 2]]
    std = 0.01 * np.concatenate([[airframe.gravity], np.asarray(airframe.b_tau, dtype=float)])
    return InputMap(np.broadcast_to(B, (n, 4, 4)).copy(), np.zeros((n, 4)), np.broadcast_to(std, (n, 4)).copy(), np.full(n, np.nan))


@one_blas_thread
def model_policies(spec: RunSpec) -> PolicySet:
    """Discounted LQR on the known double-integrator models (the ``model_based`` baseline).

    Position: ``p̈ = b_p u_p − g e3`` around hover, so the deviation ``v = u_p − (m g/k_w) e3``
    sees ``b_p``; attitude: ``Θ̈ = b_τ u_τ``.  Gains from ``solve_continuous_are``.
    """
    n, airframe = spec.n_quads, spec.airframe
    c = spec.controller
    Kp = tracking_gain(np.full(3, airframe.b_p), np.diag(c.position.Q), np.diag(c.position.R), c.position.alpha)
    Ka = tracking_gain(airframe.b_tau, np.diag(c.attitude.Q), np.diag(c.attitude.R), c.attitude.alpha)
    return PolicySet(
        position=PolynomialPolicy.linear(np.broadcast_to(Kp, (n, 3, 12))),
        attitude=PolynomialPolicy.linear(np.broadcast_to(Ka, (n, 3, 12))),
        hover_command=np.full(n, airframe.hover_command),
        source="model",
        input_map=model_input_map(airframe, n),
    )
