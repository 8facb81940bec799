"""Several controllers on several plants under the same faults: one scenario, many runs.

``compare`` flies every (plant, controller) pair of a scenario, writes each run's
directory under ``DIR/runs/<plant>_<controller>/`` and a comparison of them all:
``comparison.json``, ``comparison.md`` and ``figures/``.  The verdict asks the paper's
question: does the compensated controller hold the formation after the fault, and how
much better than the plain optimal policies (``nominal``) is it?

JSON has no infinity.  In ``comparison.json`` (and ``envelope.json``) an infinite value
is written as the string ``"inf"`` (a diverged run's worst RMS; the improvement over a
diverged ``nominal``); ``null`` means undefined (no post-fault window, or both runs
diverged).  Non-finite values inside a run's metrics follow ``metrics.json`` (``null``).
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib.pyplot as plt
import numpy as np

from quadsim.assembly.policy_set import PolicySet
from quadsim.atomic import write_json, write_text
from quadsim.experiments.common import (
    DEFAULT_THRESHOLD_M,
    INF_NOTE,
    check_names,
    check_workers,
    first_fault_time,
    fmt,
    json_ready,
    largest,
    passes,
    plant_policies,
    variant,
    worst_rms,
)
from quadsim.experiments.engine import fly_runs, run_point
from quadsim.experiments.styles import COMPENSATED_STYLES, controller_colour, controller_style
from quadsim.output.figures import mark_faults, quad_colour, save  # also selects the Agg backend
from quadsim.output.metrics import chattering, control_effort, formation_error
from quadsim.run import fly, write_outputs
from quadsim.scenario import Scenario

if TYPE_CHECKING:
    from quadsim.learning.cache import CacheSettings

#: fault-tolerant controllers: the ones a verdict is about
COMPENSATED = ("ftc", "ftc_practical", "realloc", "ftc_realloc")
#: controllers with the additive compensation of (15), (23): the ones with û estimates to plot
WITH_BOUND_ESTIMATES = ("ftc", "ftc_practical", "ftc_realloc")

# --- flying ------------------------------------------------------------------------------


def fly_run(variant_scenario: Scenario, policies: PolicySet | None, out_dir: str | Path) -> tuple[dict[str, Any], dict]:
    """Fly one variant and write its run directory; return its report entry and its log.

    The point function of :func:`compare` on the sweep engine: it runs where the run flies
    (a worker), so ``out_dir`` must be reachable from there.
    """
    out_dir = Path(out_dir)
    result = fly(variant_scenario, policies=policies)
    run_dir = out_dir / "runs" / f"{variant_scenario.plant}_{variant_scenario.controller.name}"
    metrics = write_outputs(variant_scenario, result, run_dir)
    t_s = first_fault_time(variant_scenario)
    entry = {
        "controller": variant_scenario.controller.name,
        "plant": variant_scenario.plant,
        "run_dir": str(run_dir.relative_to(out_dir)),
        "metrics": metrics,
        "control_effort": control_effort(result.log),
        "chattering": chattering(result.log, since=0.0 if t_s is None else t_s),
    }
    return entry, result.log


# --- verdicts ------------------------------------------------------------------------------


def improvement(nominal_worst: float | None, worst: float | None) -> float | None:
    """``nominal_worst / worst`` with infinities (diverged runs) ordered; None where undefined."""
    if nominal_worst is None or worst is None or (math.isinf(nominal_worst) and math.isinf(worst)):
        return None
    if worst == 0.0:
        return None if nominal_worst == 0.0 else math.inf
    return nominal_worst / worst


def verdicts(runs: list[dict[str, Any]], threshold: float) -> list[dict[str, Any]]:
    """One verdict per run; ``improvement_over_nominal`` only where ``nominal`` flew that plant.

    ``holds_formation`` is None (undecided) when there is no post-fault window.
    """
    nominal = {r["plant"]: r for r in runs if r["controller"] == "nominal"}
    out = []
    for r in runs:
        worst = worst_rms(r["metrics"])
        v = {
            "plant": r["plant"],
            "controller": r["controller"],
            "holds_formation": passes(worst, threshold),
            "worst_rms_m": worst,
            "diverged_at_s": r["metrics"]["diverged_at_s"],
        }
        if r["plant"] in nominal and r["controller"] != "nominal":
            v["improvement_over_nominal"] = improvement(worst_rms(nominal[r["plant"]]["metrics"]), worst)
            v["nominal_worst_rms_m"] = worst_rms(nominal[r["plant"]]["metrics"])
            v["nominal_diverged_at_s"] = nominal[r["plant"]]["metrics"]["diverged_at_s"]
        out.append(v)
    return out


def _metres(value: float) -> str:
    return f"{1000 * value:.3g} mm" if value < 0.1 else f"{value:.3g} m"


def verdict_line(v: dict[str, Any], threshold: float) -> str:
    """One sentence per run, leading with the comparison against ``nominal``, then the threshold."""
    head = f"{v['plant']}: {v['controller']}"
    worst = v["worst_rms_m"]
    if worst is None:
        return f"{head}: no post-fault window (no fault, or the fault is less than 2 s before the end)"
    if "improvement_over_nominal" in v:
        ratio, ref = v["improvement_over_nominal"], v["nominal_worst_rms_m"]
        if math.isinf(worst) and math.isinf(ref):
            lead = f"diverged at {v['diverged_at_s']:.2f} s, nominal at {v['nominal_diverged_at_s']:.2f} s"
        elif math.isinf(worst):
            lead = f"diverged at {v['diverged_at_s']:.2f} s, where nominal stayed bounded ({_metres(ref)})"
        elif math.isinf(ref):
            lead = f"stays bounded ({_metres(worst)} worst post-fault RMS) where nominal diverged at {v['nominal_diverged_at_s']:.2f} s"
        else:
            better = f"{ratio:.3g}× better than" if ratio >= 1 else f"{1 / ratio:.3g}× worse than"
            lead = f"{better} nominal ({_metres(worst)} against {_metres(ref)} worst post-fault RMS)"
    elif math.isinf(worst):
        lead = f"diverged at {v['diverged_at_s']:.2f} s"
    else:
        lead = f"{_metres(worst)} worst post-fault RMS"
    held = v["holds_formation"]
    tail = f"holds the formation (≤ {threshold:g} m)" if held else f"does not hold the formation (> {threshold:g} m)"
    return f"{head}: {lead}; {tail}"


def verdict_lines(report: dict[str, Any]) -> list[str]:
    """The report's verdict sentences, one per run."""
    return [verdict_line(v, report["threshold_m"]) for v in report["verdicts"]]


# --- outputs ------------------------------------------------------------------------------


def _per_quad(values: list[float] | None, n: int) -> list[str]:
    """One cell per quadrotor (dashes where there is no value)."""
    return ["-"] * n if values is None else [fmt(v) for v in values]


def _diverged_cell(m: dict[str, Any]) -> str:
    if not m["diverged"]:
        return "no"
    who = f"quad {m['diverged_quad']}" if m["diverged_quad"] else "the team"
    return f"t = {m['diverged_at_s']:.3f} s, {who}"


def comparison_markdown(report: dict[str, Any]) -> str:
    """``comparison.md``: the verdicts first, then one table per metric with one column per quadrotor."""
    t_s = report["fault_time_s"]
    runs = report["runs"]
    n = runs[0]["metrics"]["n_quads"] if runs else 0
    quads = " | ".join(f"quad {i + 1}" for i in range(n))
    lines = [
        f"# Comparison: {report['scenario']}",
        "",
        f"Faults from t_s = {t_s} s." if t_s is not None else "No faults: post-fault columns are empty.",
        "",
        f"## Verdicts (threshold {report['threshold_m']:g} m worst post-fault RMS)",
        "",
        *[f"- {line}" for line in verdict_lines(report)],
        "",
        "RMS over [t_s + 2 s, end], max over [t_s, end], error at the last sample before t_s; control effort "
        "∫‖ω̄²‖dt; chattering: total variation of the rotor commands per second after t_s (after 0 without faults).",
    ]
    tables = (
        ("Post-fault RMS error [m]", lambda r: r["metrics"]["rms_error_post_fault_m"]),
        ("Max post-fault error [m]", lambda r: r["metrics"]["max_error_post_fault_m"]),
        ("Error at the fault [m]", lambda r: r["metrics"]["formation_error_at_fault_m"]),
        ("Control effort", lambda r: r["control_effort"]),
        ("Chattering [1/s]", lambda r: r["chattering"]),
    )
    for title, get in tables:
        lines += ["", f"### {title}", "", f"| plant | controller | diverged | {quads} |", "|---|---|---|" + "---|" * n]
        for r in runs:
            lines.append("| " + " | ".join([r["plant"], r["controller"], _diverged_cell(r["metrics"]), *_per_quad(get(r), n)]) + " |")
    return "\n".join(lines) + "\n"


def comparison_table(report: dict[str, Any]) -> str:
    """A compact terminal table: worst quadrotor per run, team effort, then the verdicts."""
    header = f"{'plant':<7} {'controller':<14} {'diverged':<20} {'worst RMS':>10} {'worst max':>10} {'team effort':>12} {'max chatter':>12}"
    lines = [f"{report['scenario']}  (faults from t = {report['fault_time_s']} s)", header, "-" * len(header)]
    for r in report["runs"]:
        m = r["metrics"]
        lines.append(
            f"{r['plant']:<7} {r['controller']:<14} {_diverged_cell(m):<20} "
            f"{fmt(largest(m['rms_error_post_fault_m'])):>10} {fmt(largest(m['max_error_post_fault_m'])):>10} "
            f"{fmt(sum(r['control_effort'])):>12} {fmt(largest(r['chattering'])):>12}"
        )
    lines += verdict_lines(report)
    return "\n".join(lines)


def errors_figure(plant: str, logs: dict[str, dict], diverged: set[str], t_s: float | None, threshold: float, path: Path) -> Path:
    """Formation error norm per quadrotor (one subplot each), every controller overlaid, log y; × = diverged."""
    n = next(iter(logs.values()))["p"].shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.9 * n + 0.8), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        # the threshold first: a positive value for the log axis even when every error is exactly 0
        ax.axhline(threshold, color="0.5", ls=":", lw=0.9, label=f"{threshold:g} m")
        for controller, log in logs.items():
            err = formation_error(log)[:, i]
            style = {"color": controller_colour(controller), "ls": controller_style(controller), "lw": 1.1}
            # dashed model_based on top: with controller.policy = model it coincides with nominal
            ax.plot(log["t"], err, label=controller, zorder=3 if controller == "model_based" else 2, **style)
            if controller in diverged:
                ax.plot(log["t"][-1], err[-1], "x", color=style["color"], ms=8, mew=2)
        ax.set_yscale("log")
        mark_faults(ax, [] if t_s is None else [t_s])
        ax.set_ylabel(f"quad {i + 1}\n$\\|p_i - p_0 - \\delta_i\\|$ [m]", color=quad_colour(i))
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[0, 0].set_title(f"Formation errors on the {plant} plant (×: the run diverged there)")
    axes[-1, 0].set_xlabel("t [s]")
    return save(fig, path)


ESTIMATORS = (
    ("u_hat_position", "\\hat u_{\\Delta p}", ("x", "y", "z")),
    ("u_hat_attitude", "\\hat u_{\\Delta\\Theta}", ("\\phi", "\\theta", "\\psi")),
)


def estimators_figure(plant: str, logs: dict[str, dict], t_s: float | None, path: Path) -> Path:
    """Bound estimates û_Δp (15) and û_ΔΘ (23) of the compensated controllers per quadrotor.

    One column per input channel: logs hold ``(T, N, 3)`` (the paper's single û repeated).
    """
    n_channels = next(iter(logs.values()))["u_hat_position"].shape[2]
    fig, axes = plt.subplots(2, n_channels, figsize=(4 + 3 * n_channels, 5), sharex=True, squeeze=False)
    for row, (key, symbol, channels) in zip(axes, ESTIMATORS):
        for controller, log in logs.items():
            u_hat = log[key]
            for i in range(u_hat.shape[1]):
                style = {"color": quad_colour(i), "ls": COMPENSATED_STYLES[controller], "lw": 1.1}
                for ax, u in zip(row, np.moveaxis(u_hat[:, i], 1, 0)):
                    ax.plot(log["t"], u, label=f"quad {i + 1}, {controller}", **style)
        for ax, channel in zip(row, channels):
            mark_faults(ax, [] if t_s is None else [t_s])
            ax.set_ylabel(f"${symbol}$" + (f" (${channel}$)" if n_channels > 1 else ""))
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper left", fontsize=7, ncol=2)
    fig.suptitle(f"Fault-bound estimators on the {plant} plant")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return save(fig, path)


def _plant_figures(plant: str, logs: dict[str, dict], diverged: set[str], t_s: float | None, out_dir: Path, threshold: float) -> list[Path]:
    paths = [errors_figure(plant, logs, diverged, t_s, threshold, out_dir / "figures" / f"errors_{plant}.png")]
    compensated = {c: log for c, log in logs.items() if c in WITH_BOUND_ESTIMATES}
    if compensated:
        paths.append(estimators_figure(plant, compensated, t_s, out_dir / "figures" / f"estimators_{plant}.png"))
    return paths


# --- the command -------------------------------------------------------------------------------


def compare(
    scenario: Scenario,
    controllers: list[str],
    plants: list[str],
    out_dir: Path,
    progress: bool = False,
    cache: CacheSettings | None = None,
    threshold: float = DEFAULT_THRESHOLD_M,
    workers: int | None = 0,
    scheduler: str | None = None,
) -> dict[str, Any]:
    """Fly every controller on every plant; write run directories, ``comparison.json/.md`` and figures.

    The runs fly on the sweep engine (:func:`quadsim.experiments.engine.dispatch`), each
    writing its own run directory; the policies are resolved here, once per plant.  The
    numbers do not depend on ``workers``.

    Parameters
    ----------
    scenario : the experiment; its ``plant`` and ``controller.name`` are replaced per run
    controllers : names among ftc, ftc_practical, nominal, model_based, realloc, ftc_realloc, or
        plug-ins (repeats ignored)
    plants : names among mujoco, paper (repeats ignored)
    out_dir : DIR; runs go to ``DIR/runs/<plant>_<controller>/``
    progress : show progress bars
    cache : where learned policies are cached (default: :class:`~quadsim.learning.cache.CacheSettings`)
    threshold : a run holds the formation at or below this worst post-fault RMS [m]
    workers : worker processes of an embedded Dask cluster (one thread each); None: one per
        core; 0: in this process, no Dask
    scheduler : address of a running ``dask scheduler`` (``tcp://host:8786``) instead; its
        workers write the run directories, so they must see ``out_dir``

    Returns
    -------
    dict
        The report written to ``DIR/comparison.json``: ``scenario``, ``fault_time_s``,
        ``threshold_m``, ``runs`` (per run: ``controller``, ``plant``, ``run_dir``,
        ``metrics`` as in its ``metrics.json``, per-quadrotor ``control_effort`` and
        ``chattering``), ``verdicts`` (per compensated run: ``holds_formation``,
        ``worst_rms_m``, ``improvement_over_nominal`` where nominal flew the plant),
        ``figures``.  In memory infinities are ``float('inf')``; in the JSON ``"inf"``.

    Raises
    ------
    ScenarioError
        For an unknown controller or plant or a negative ``workers``, before anything is
        written; for an unreachable scheduler.
    """
    controllers, plants = check_names(scenario, controllers, plants)
    check_workers(scenario, workers)
    out_dir = Path(out_dir)
    t_s = first_fault_time(scenario)
    points, policies = [], []
    for plant in plants:
        by_controller = plant_policies(scenario, plant, controllers, progress, cache)
        for controller in controllers:
            points.append(run_point(len(points), variant(scenario, plant, controller), {"plant": plant, "controller": controller}))
            policies.append(by_controller[controller])
    flown = fly_runs(points, partial(fly_run, out_dir=str(out_dir.resolve())), policies, workers, scheduler, progress, name="compare")
    runs, figures = [], []
    for plant in plants:
        logs, diverged = {}, set()
        for point, (entry, log) in zip(points, flown):
            if point.values["plant"] != plant:
                continue
            runs.append(entry)
            logs[entry["controller"]] = log
            if entry["metrics"]["diverged"]:
                diverged.add(entry["controller"])
        figures += [str(p.relative_to(out_dir)) for p in _plant_figures(plant, logs, diverged, t_s, out_dir, threshold)]
    report = {
        "scenario": scenario.name,
        "fault_time_s": t_s,
        "threshold_m": threshold,
        "runs": runs,
        "verdicts": verdicts(runs, threshold),
        "figures": figures,
        "note": INF_NOTE,
    }
    write_text(out_dir / "comparison.md", comparison_markdown(report))
    write_json(out_dir / "comparison.json", dict(report, verdicts=json_ready(report["verdicts"])))
    return report
