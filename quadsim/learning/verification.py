"""The learner's checks of its own results, model-free: convergence, held-back data, the learned value.

:func:`self_checks` measures them for one fit; :func:`failed_checks` says which fail;
:func:`raise_if_failed` stops learning with a :class:`LearningFailure` that carries the report
(docs/learning.md, "Learning that knows when it failed").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim.controllers.bases import PolynomialBasis
from quadsim.controllers.irl import ExcitationError, bellman_residual, critic_quadratic_form, solve_off_policy_irl
from quadsim.learning.flights import LearningError


class LearningFailure(LearningError):
    """A learned policy failed the learner's own checks; ``report`` is the learning report, marked failed."""

    def __init__(self, source: str, field: str, message: str, report: dict[str, Any]):
        super().__init__(source, field, message)
        self.report = report


ADVICE = {
    "converged": "policy iteration hit learning.max_iterations: lengthen the learning flight "
    "(learning.{sub}.duration), or raise learning.max_iterations",
    "holdout_residual": "the policy does not predict flight data it was not fitted to: the data do not follow one "
    "control-affine law (collisions, contact with the floor or another vehicle, saturation); check physics.contacts, "
    "lower learning.{sub}.exploration.amplitude or learning.{sub}.reference_amplitude",
    "value": "the learned value is not positive definite, so it cannot certify the learned closed loop: "
    "lengthen learning.{sub}.duration or raise the exploration",
}


def value_tolerance(checks: dict[str, Any]) -> float:
    """How far below zero the learned value's smallest eigenvalue may lie and still count as positive.

    The data resolve the value only to their held-back Bellman residual (relative): an eigenvalue
    within ``holdout_residual · largest eigenvalue`` of zero is zero at that resolution.  A direction
    the cost does not weigh and the plant forgets fast (the rotors' delivered input, which the lag
    pulls to the command within 50 ms) has a true eigenvalue 10⁻⁵–10⁻⁸ of the largest, below it.
    """
    return max(float(checks["holdout_residual"]), 0.0) * max(float(checks["value_max_eigenvalue"]), 0.0)


def failed_checks(c: dict[str, Any], iterations: int = 0) -> list[tuple[str, Any, Any]]:
    """The self-checks ``c`` fails, as ``(check, value, limit)``."""
    failed = []
    if not c["converged"]:
        failed.append(("converged", iterations, iterations))
    if not c["holdout_residual"] <= c["max_holdout_residual"]:
        failed.append(("holdout_residual", c["holdout_residual"], c["max_holdout_residual"]))
    if not c["value_min_eigenvalue"] > -value_tolerance(c):
        failed.append(("value", c["value_min_eigenvalue"], f"> {-value_tolerance(c):.3g}"))
    return failed


def check_failures(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Every failed self-check, as ``{quad, subsystem, check, value, limit, advice}`` (1-based quad)."""
    out = []
    for sub, res in results.items():
        for i, rep in enumerate(res.reports):
            failed = failed_checks(rep["checks"], rep["iterations"])
            for check, value, limit in failed:
                out.append(
                    {
                        "quad": i + 1,
                        "subsystem": sub,
                        "check": check,
                        "value": value,
                        "limit": limit,
                        "advice": ADVICE[check].format(sub=sub),
                    }
                )
    return out


def raise_if_failed(scenario, results: dict[str, Any]) -> None:
    """Stop learning with a :class:`LearningFailure` (a report marked failed) if any check failed."""
    failures = check_failures(results)
    if not failures:
        return
    report = {
        "scenario": scenario.name,
        "plant": scenario.plant,
        "failed": True,
        "failures": failures,
        "checks": {sub: [rep["checks"] for rep in res.reports] for sub, res in results.items()},
    }
    first = failures[0]
    what = {
        "converged": lambda f: f"did not converge in {f['value']} iterations",
        "holdout_residual": lambda f: f"fails on held-back data (Bellman residual {f['value']:.3g}, limit {f['limit']:g})",
        "value": lambda f: f"has a value that is not positive definite (smallest eigenvalue {f['value']:.3g})",
    }[first["check"]](first)
    message = f"the learned {first['subsystem']} policy of quadrotor {first['quad']} {what}; {first['advice']}" + (
        f" ({len(failures) - 1} more failed check{'s' * (len(failures) > 2)} in the report)" if len(failures) > 1 else ""
    )
    raise LearningFailure(scenario.name, f"learning.{first['subsystem']} (quadrotor {first['quad']})", message, report)


#: every this many intervals one is held back from the validation fit (20 %)
HOLDOUT_EVERY = 5


def self_checks(intervals, R, W0, res, critic: PolynomialBasis, lr, exogenous=()) -> dict[str, Any]:
    """Checks the learner makes on its own data, model-free: did it converge, does the policy
    predict intervals it was not fitted to, is the learned value a Lyapunov function candidate.

    The policy that flies is fitted on every interval (as always); the held-back check refits on
    four fifths of them and measures the Bellman residual of that fit on the fifth it never saw.
    The value is checked on the coordinates the loop controls: ``exogenous`` ones (the reference
    rate, which no input moves) are left out, as the value need only have a minimum in the others
    for each of their values (its quadratic form restricted to them positive definite).
    """
    held = np.arange(intervals.n_intervals) % HOLDOUT_EVERY == HOLDOUT_EVERY - 1
    try:
        fit = solve_off_policy_irl(intervals.select(~held), R, W0, lr.tolerance, lr.max_iterations, lr.max_condition)
        holdout = bellman_residual(intervals.select(held), R, fit.critic_weights[-1], fit.actor_weights[-1])
    except ExcitationError:
        holdout = float("inf")
    P = critic_quadratic_form(critic, res.critic_weights[-1])
    keep = np.setdiff1d(np.arange(P.shape[0]), np.asarray(exogenous, dtype=int))
    eig = np.linalg.eigvalsh(P[np.ix_(keep, keep)])
    return {
        "converged": bool(res.converged),
        "holdout_residual": holdout,
        "max_holdout_residual": lr.max_holdout_residual,
        "value_min_eigenvalue": float(eig[0]),
        "value_max_eigenvalue": float(eig[-1]),
    }
