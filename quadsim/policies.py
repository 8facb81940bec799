"""Where the policies u*_p, u*_τ come from: the known model (``model``) or learning (``learned``).

A :class:`PolicySet` is what the formation controller needs besides its structure: a
position policy (deviation from hover), an attitude policy and the hover command.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.lqr import tracking_gain
from controllers.policy import PolynomialPolicy
from quadsim.airframe import Airframe
from quadsim.scenario import Scenario


@dataclass
class PolicySet:
    """Policies for the whole team and where they came from (``source``)."""

    position: PolynomialPolicy
    attitude: PolynomialPolicy
    hover_command: np.ndarray
    source: str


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
    )
