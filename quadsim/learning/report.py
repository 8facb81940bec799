"""The learning report: each learned gain beside the oracle's, iterations, rank, conditioning."""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim.assembly.model_policies import model_input_map
from quadsim.assembly.policy_set import InputMap
from quadsim.controllers.tracking import ATTITUDE_STATE, POSITION_STATE
from quadsim.learning.flights import FlightData
from quadsim.learning.key import learning_key
from quadsim.learning.oracle import oracle_gain, relative_error, subsystem_gains


def learning_report(
    scenario, results: dict[str, Any], data: dict[str, FlightData], hover, input_map: InputMap | None = None, lag_fit=None
) -> dict[str, Any]:
    """``learning_report.json``: per quadrotor and subsystem the learned gain beside the oracle's
    (the ARE on the airframe's known linearised model, :mod:`.oracle`), and the solver's diagnostics.

    ``results`` maps each subsystem to its :class:`~quadsim.learning.learn.SubsystemResult`;
    ``lag_fit`` the identified rotor lag (:class:`quadsim.controllers.actuator.LagFit`), graded against
    the scenario's motor lag.  With a lag the attitude oracle is the model with the lag.
    """
    lag = 0.0 if lag_fit is None else lag_fit.time_constant
    true_lag = scenario.physics.effects.motor_lag.time_constant if scenario.physics.effects.motor_lag.enabled else 0.0
    airframe = scenario.read_airframe()
    b = subsystem_gains(airframe)
    oracle_map = model_input_map(airframe, 1).B[0]
    quads = []
    for i in range(scenario.n_quads):
        entry: dict[str, Any] = {"quad": i + 1, "hover_command": float(hover[i])}
        for name, res in results.items():
            sub = getattr(scenario.controller, name)
            rep = res.reports[i]
            oracle = oracle_gain(
                b[name], np.diag(sub.Q), np.diag(sub.R), sub.alpha, true_lag if name == "attitude" and lag > 0 else 0.0,
                sub.Q_integral if name == "position" else None,
            )  # fmt: skip
            # states the oracle's model has no term of (the heading-frame velocity): a zero gain there
            oracle = np.pad(oracle, ((0, 0), (0, max(0, np.shape(rep["gain"])[1] - oracle.shape[1]))))
            entry[name] = {
                "Q": list(sub.Q),
                "R": list(sub.R),
                "alpha": sub.alpha,
                "iterations": rep["iterations"],
                "converged": rep["converged"],
                "rank": rep["rank"],
                "n_unknowns": rep["n_unknowns"],
                "n_intervals": rep["n_equations"],
                "condition_number": rep["condition_number"],
                "residual_rms": rep["residual_rms"][-1],
                "state_order": list(
                    POSITION_STATE
                    if name == "position"
                    else ATTITUDE_STATE
                    + (("tau_d_phi", "tau_d_theta", "tau_d_psi") if lag > 0 else ())
                    + (("v_left", "v_forward", "v_up") if res.velocity else ())
                ),
                "learning_coordinates": getattr(scenario.learning, name).coordinates,
                "gain": rep["gain"],
                "oracle_gain": oracle,
                "relative_error": relative_error(rep["gain"], oracle),
                "checks": rep.get("checks"),
                # the states and drift each axis (per_axis) or the subsystem took (quadsim.learning.actuated)
                **{k: rep[k] for k in ("per_axis", "optional_states", "tried") if k in rep},
            }
        if input_map is not None:
            entry["input_map"] = input_map_entry(input_map, i, oracle_map)
        quads.append(entry)
    return {
        "scenario": scenario.name,
        "plant": scenario.plant,
        "key": learning_key(scenario),
        "hover_command_oracle": airframe.hover_command,
        "data": {
            name: {
                "duration_s": getattr(scenario.learning, name).duration,
                "intervals": int(d.X.shape[1]),
                "samples_per_interval": int(d.X.shape[2] - 1),
                "sample_time_s": d.sample_time,
            }
            for name, d in data.items()
        },
        "quads": quads,
        "actuator": {
            "identified_time_constant_s": lag,
            "unexplained_share": None if lag_fit is None else lag_fit.residual,
            "unexplained_share_without_lag": None if lag_fit is None else lag_fit.residual_without_lag,
            "scenario_motor_lag_s": true_lag,
        },
    }


def input_map_entry(input_map: InputMap, i: int, oracle: np.ndarray) -> dict[str, Any]:
    """One quadrotor's learned input map beside the model's (the oracle ``diag(b_p, b_τ) G_m``).

    ``relative_error`` is per output row, ``‖B̂_row − B_row‖ / ‖B_row‖``: the thrust row and
    each torque row have different units.
    """
    B = input_map.B[i]
    rows = np.linalg.norm(B - oracle, axis=1) / np.linalg.norm(oracle, axis=1)
    return {
        "outputs": ["f", "omega_dot_x", "omega_dot_y", "omega_dot_z"],
        "B": B,
        "oracle_B": oracle,
        "offset": input_map.offset[i],
        "residual_std": input_map.residual_std[i],
        "condition_number": float(input_map.condition[i]),
        "relative_error": rows.tolist(),
    }


def report_table(report: dict[str, Any]) -> str:
    """Terminal summary of a learning report."""
    lines = [f"learned on {report['plant']} for {report['scenario']} in {report['timing_s']['total']:.1f} s"]
    head = f"{'quad':>4} {'subsystem':>9} {'iter':>4} {'rank':>9} {'cond':>9} {'rel. error':>10}"
    lines += [head, "-" * len(head)]
    for q in report["quads"]:
        for name in ("attitude", "position"):
            s = q[name]
            lines.append(
                f"{q['quad']:>4} {name:>9} {s['iterations']:>4} {s['rank']:>4}/{s['n_unknowns']:<4} "
                f"{s['condition_number']:>9.2e} {s['relative_error']:>10.4f}"
            )
        if "input_map" in q:
            errs = ", ".join(f"{e:.4f}" for e in q["input_map"]["relative_error"])
            lines.append(f"{q['quad']:>4} {'input map':>9}  rows f, ω̇x, ω̇y, ω̇z: rel. error {errs}")
    lines.append(
        f"hover thrust fed forward (u_h + v*(0)): {[round(q['hover_feedforward'], 4) for q in report['quads']]}, "
        f"model m g/k_w = {report['hover_command_oracle']:.4f} (measured u_h alone: {report['quads'][0]['hover_command']:.4f})"
    )
    return "\n".join(lines)
