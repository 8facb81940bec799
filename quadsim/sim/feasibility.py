"""Is a fault survivable at all?  Hover with full attitude control under the faults, up front.

For each fault of a scenario, the team member's effectiveness once that fault is in force
(every earlier fault on the same quadrotor included) is checked against the airframe's
command range: hover needs ``G_m diag(ρ) ω² = (0, 0, 0, u_h)`` with every ``ω²`` inside
the range, and full attitude control needs a margin of torque around it in every
direction.  The attainable set of the allocation is convex, so the check and its margin
are closed-form (:func:`quadsim.controllers.fault_allocation.hover_margin`).  This uses the
airframe's true numbers: it is the simulator's statement about the plant, not something
the controller knows.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim.controllers.fault_allocation import hover_margin
from quadsim.scenario import Scenario
from quadsim.sim.airframe import Airframe


def _range(airframe: Airframe) -> tuple[float, float]:
    bounds = airframe.rotor_range
    return (0.0, np.inf) if bounds is None else (float(bounds[0]), float(bounds[1]))


def fault_feasibility(scenario: Scenario) -> list[dict[str, Any]]:
    """One entry per fault (scenario order): the quadrotor's effectiveness then, attainable, margin.

    ``margin`` is the largest torque input r (G_m units) such that every roll, pitch and yaw
    demand with ``|u| ≤ r`` is attainable at hover; ``healthy_margin`` the same with no
    fault; ``margin_fraction`` their ratio.  A negative margin means hover is not attainable.
    """
    airframe = Airframe.from_mjcf(scenario.airframe_path)
    lo, hi = _range(airframe)
    entries = []
    for f in scenario.faults:
        rho = np.ones(4)
        for g in sorted(scenario.faults, key=lambda g: g.time):
            if g.quad == f.quad and g.time <= f.time:
                rho[g.rotor - 1] = g.effectiveness
        m = hover_margin(rho, lo, hi, airframe.hover_command)
        entries.append(
            {
                "quad": f.quad,
                "rotor": f.rotor,
                "effectiveness": f.effectiveness,
                "time_s": f.time,
                "quad_effectiveness": rho.tolist(),
                "attainable": bool(m.attainable and m.margin > 0),
                "margin": float(m.margin),
                "healthy_margin": float(m.healthy_margin),
                "margin_fraction": float(m.margin / m.healthy_margin),
                "limiting_rotor": int(m.limiting_rotor) + 1,
            }
        )
    return entries


def lowest_attainable_effectiveness(airframe: Airframe, rotor: int, tol: float = 1e-6) -> float:
    """The smallest effectiveness of one rotor (1-based) at which hover with attitude control is attainable.

    Bisection on the closed-form margin, which is monotone in one rotor's effectiveness.
    """
    lo, hi = _range(airframe)

    def margin(level: float) -> float:
        rho = np.ones(4)
        rho[rotor - 1] = level
        return float(hover_margin(rho, lo, hi, airframe.hover_command).margin)

    if margin(1.0) <= 0:
        return 1.0
    a, b = 1e-9, 1.0
    if margin(a) > 0:
        return a
    while b - a > tol:
        mid = 0.5 * (a + b)
        a, b = (a, mid) if margin(mid) > 0 else (mid, b)
    return b


def feasibility_lines(entries: list[dict[str, Any]]) -> list[str]:
    """A person's reading of :func:`fault_feasibility`, one line per fault."""
    lines = []
    for e in entries:
        verdict = "attainable" if e["attainable"] else "NOT attainable"
        lines.append(
            f"fault quad {e['quad']} rotor {e['rotor']} at {e['time_s']:g} s (ρ = {e['effectiveness']:g}): hover with "
            f"attitude control {verdict}, torque margin {e['margin']:.3g} ({100 * e['margin_fraction']:.0f} % of healthy)"
        )
    return lines
