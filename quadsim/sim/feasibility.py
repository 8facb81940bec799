"""Is a fault survivable at all?  Hover with full attitude control under the faults, up front.

For each fault, the team member's effectiveness once that fault is in force (every earlier
fault on the same quadrotor included) is checked against the rotors' command range: hover
needs ``G diag(ρ) ω² = (0, 0, 0, u_h)`` (``G`` the airframe's mixer) with every ``ω²`` inside the range, and full
attitude control needs a margin of torque around it in every direction.  The attainable set
of the allocation is convex, so the check and its margin are closed-form
(:func:`quadsim.controllers.fault_allocation.hover_margin`).  This uses the airframe's true
numbers: it is the simulator's statement about the plant, not something the controller knows.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim.controllers.fault_allocation import hover_margin
from quadsim.sim.airframe import Airframe


def feasibility(
    faults: list[tuple[int, int, float, float]], rotor_range: tuple[float, float], hover_command: float, mixer: np.ndarray
) -> list[dict[str, Any]]:
    """One entry per fault ``(quad, rotor, effectiveness, time)`` (1-based, in the given order): the
    quadrotor's effectiveness then, attainable, margin, on the airframe's ``mixer`` (4, 4).

    ``margin`` is the largest torque input r (units of the mixer's virtual inputs) such that every roll, pitch and yaw
    demand with ``|u| ≤ r`` is attainable at hover; ``healthy_margin`` the same with no
    fault; ``margin_fraction`` their ratio.  A negative margin means hover is not attainable.
    """
    lo, hi = rotor_range
    entries = []
    for quad, rotor, effectiveness, time in faults:
        rho = np.ones(4)
        for g_quad, g_rotor, g_effectiveness, g_time in sorted(faults, key=lambda g: g[3]):
            if g_quad == quad and g_time <= time:
                rho[g_rotor - 1] = g_effectiveness
        m = hover_margin(rho, lo, hi, hover_command, G=mixer)
        entries.append(
            {
                "quad": quad,
                "rotor": rotor,
                "effectiveness": effectiveness,
                "time_s": time,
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
    lo, hi = airframe.command_range
    mixer = airframe.mixer

    def margin(level: float) -> float:
        rho = np.ones(4)
        rho[rotor - 1] = level
        return float(hover_margin(rho, lo, hi, airframe.hover_command, G=mixer).margin)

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
    """A person's reading of :func:`feasibility`, one line per fault."""
    lines = []
    for e in entries:
        verdict = "attainable" if e["attainable"] else "NOT attainable"
        lines.append(
            f"fault quad {e['quad']} rotor {e['rotor']} at {e['time_s']:g} s (ρ = {e['effectiveness']:g}): hover with "
            f"attitude control {verdict}, torque margin {e['margin']:.3g} ({100 * e['margin_fraction']:.0f} % of healthy)"
        )
    return lines
