"""``quadsim calibrate-detector``: set the fault detector's threshold by replaying healthy flights.

PX4 tunes its motor-failure check this way: fly healthy, see how far the test statistic goes,
put the threshold above that with a margin.  Here, for each seed (the scenario's ``seed`` and
the ones after it), the scenario flies with its faults removed and its physics effects as
they are (``duration`` seconds, the scenario's controller and policies, resolved once), and
each rotor's detector statistic is recorded at every step.  The statistic is the one the
alarm compares with its limit (docs/detection.md):

* ``cusum``: the CUSUM statistic ``s`` (:mod:`quadsim.controllers.detectors`), limit ``h``;
* ``threshold``: the shortfall ``1 − (ρ̂ + c σ)`` of the upper confidence level, limit
  ``threshold`` (an alarm is a level below ``1 − threshold``, i.e. a shortfall above it).

The detector does not act on the flight (the allocation reads ρ̂, not the flags), so one
healthy flight gives the statistic for every limit.  The suggested limit is the largest
statistic seen on any seed times ``margin``: by construction no held alarm rises on those
flights at it.  Each seed's largest *held* statistic (the largest value the statistic stays
above for the hold time, what an alarm actually needs) is reported too.  When the scenario
has faults, one more flight checks the suggestion: the scenario with its faults and the
suggested limit, and each fault's detection delay.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from quadsim.assembly import build
from quadsim.assembly.spec import run_spec
from quadsim.atomic import write_json
from quadsim.experiments.common import json_ready
from quadsim.output.detection import detection_metrics
from quadsim.output.figures import new_figure, save
from quadsim.progress import Progress
from quadsim.run import fly, resolve_policies
from quadsim.scenario import Scenario, ScenarioError, parse_scenario

if TYPE_CHECKING:
    from quadsim.learning.cache import CacheSettings

#: the controllers with a fault detector
DETECTING = build.REALLOCATING
#: the default factor between the largest healthy statistic and the suggested limit
DEFAULT_MARGIN = 1.5


class _Recording:
    """The scenario's controller, its detector's statistic, ρ̂ and ρ̂'s standard error kept at every step."""

    def __init__(self, inner):
        self.inner = inner
        self.signals: dict[str, np.ndarray] = {}
        self.times: list[float] = []
        self.rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def reset(self) -> None:
        self.inner.reset()
        self.times, self.rows = [], []

    def step(self, t, meas, leader_state):
        commands = self.inner.step(t, meas, leader_state)
        self.signals = self.inner.signals
        est = self.inner.estimator
        self.times.append(float(t))
        self.rows.append((np.array(self.inner.detector.statistic), est.estimate, est.confidence))
        return commands

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``t`` (T,) and the statistic, ρ̂, σ, each (T, N, 4)."""
        stat, rho, std = (np.array([row[k] for row in self.rows]) for k in range(3))
        return np.array(self.times), stat, rho, std


def evidence(kind: str, statistic: np.ndarray) -> np.ndarray:
    """The detector's statistic as evidence of a fault, which an alarm compares with its limit: ``s``, or ``1 − level``."""
    return statistic if kind == "cusum" else 1.0 - statistic


def held_maximum(t: np.ndarray, e: np.ndarray, hold: float) -> float:
    """The largest ``x`` such that ``e > x`` holds over a stretch of at least ``hold`` seconds (``e`` (T, …), per series)."""
    steps = int(np.ceil(hold / (t[1] - t[0]) - 1e-9)) if t.size > 1 and hold > 0 else 0
    if steps == 0:
        return float(np.max(e))
    if e.shape[0] <= steps:
        return float("-inf")
    windows = np.lib.stride_tricks.sliding_window_view(e, steps + 1, axis=0)  # samples k .. k+steps: a stretch of `hold` s
    return float(np.max(windows.min(axis=-1)))


def _settings(scenario: Scenario) -> tuple[str, str, float, float]:
    """The detector's kind, the scenario field of its limit, the limit now and the hold time."""
    e = scenario.controller.effectiveness
    if e.detector.kind == "cusum":
        return "cusum", "controller.effectiveness.detector.h", e.detector.h, e.detector.hold
    return "threshold", "controller.effectiveness.threshold", e.threshold, e.dwell


def healthy_variant(scenario: Scenario, seed: int, duration: float) -> Scenario:
    """The scenario with no faults, on ``seed``, ``duration`` seconds long (its effects as they are)."""
    data = scenario.resolved()
    data.update(seed=seed, duration=duration, faults=[])
    data["name"] = f"{scenario.name}_healthy_seed{seed}"
    return parse_scenario(data, scenario.name, base_dir=scenario.base_dir)


def _with_limit(scenario: Scenario, kind: str, limit: float) -> Scenario:
    data = scenario.resolved()
    if kind == "cusum":
        data["controller"]["effectiveness"]["detector"]["h"] = limit
    else:
        data["controller"]["effectiveness"]["threshold"] = limit
    return parse_scenario(data, scenario.name, base_dir=scenario.base_dir)


def _fly_recorded(scenario: Scenario, policies):
    recording = _Recording(build.build_controller(run_spec(scenario), policies))
    result = fly(scenario, policies=policies, controller=recording, controller_name=scenario.controller.name, compiled=False)
    return result, recording.arrays()


def check_arguments(scenario: Scenario, seeds: int, duration: float, margin: float) -> None:
    """ScenarioError naming the option, for a controller without a detector or a bad count, length or margin."""
    if scenario.controller.name not in DETECTING:
        raise ScenarioError(
            scenario.name, "controller.name", f"{scenario.controller.name!r} has no fault detector: use one of {', '.join(DETECTING)}"
        )
    if seeds < 1:
        raise ScenarioError(scenario.name, "--seeds", f"need at least 1 seed, got {seeds}")
    if not duration > 0:
        raise ScenarioError(scenario.name, "--duration", f"need a positive duration, got {duration}")
    if not margin >= 1:
        raise ScenarioError(scenario.name, "--margin", f"need a margin of at least 1, got {margin}")


def calibrate_detector(
    scenario: Scenario,
    out_dir: Path,
    seeds: int = 3,
    duration: float = 60.0,
    margin: float = DEFAULT_MARGIN,
    progress: bool = False,
    cache: CacheSettings | None = None,
) -> dict[str, Any]:
    """Fly ``seeds`` healthy flights, suggest the detector's limit; write ``calibration.json`` and ``calibration.png``.

    Returns
    -------
    dict
        ``{"scenario", "controller", "detector", "effects", "duration_s", "margin", "seeds": [{"seed",
        "max_statistic", "held_max_statistic", "where": {"quad", "rotor", "time_s"}, "false_detections_now"}, …],
        "largest_statistic", "limit_field", "limit_now", "margin_now", "suggested": {field: value},
        "check", "check_limit"}`` (``check``: the detection metrics of the scenario with its faults at
        ``check_limit``, the suggested limit, or the scenario's where the healthy statistic stayed 0;
        null without faults or where no limit is suggested; ``note`` says why none is).

    Raises
    ------
    ScenarioError
        For a controller without a detector, fewer than one seed, a non-positive duration or a margin below 1.
    """
    check_arguments(scenario, seeds, duration, margin)
    out_dir = Path(out_dir)
    kind, field, limit_now, hold = _settings(scenario)
    policies = resolve_policies(healthy_variant(scenario, scenario.seed, duration), progress=progress, cache=cache)
    entries, traces = [], []
    flights = seeds + (1 if scenario.faults else 0)
    with Progress(flights, "calibrate-detector", "flight", enabled=progress, leave=True) as bar:
        for seed in range(scenario.seed, scenario.seed + seeds):
            result, (t, stat, _, _) = _fly_recorded(healthy_variant(scenario, seed, duration), policies)
            e = evidence(kind, stat)
            k, i, j = np.unravel_index(int(np.argmax(e)), e.shape)
            det = detection_metrics(result.log, ())
            entries.append(
                {
                    "seed": seed,
                    "flown_s": float(t[-1]) if t.size else 0.0,
                    "stopped": result.stop_kind,
                    "max_statistic": float(e[k, i, j]),
                    "held_max_statistic": held_maximum(t, e, hold),
                    "where": {"quad": int(i) + 1, "rotor": int(j) + 1, "time_s": float(t[k])},
                    "false_detections_now": det["n_false_detections"] if det else None,
                }
            )
            traces.append((seed, t, e.reshape(len(t), -1).max(axis=1)))
            bar.update()
        largest = max(x["max_statistic"] for x in entries)
        suggested = margin * largest
        report: dict[str, Any] = {
            "scenario": scenario.name,
            "controller": scenario.controller.name,
            "detector": kind,
            "statistic": "CUSUM s" if kind == "cusum" else "1 − (ρ̂ + c σ), the shortfall of the upper confidence level",
            "effects": active_effects(scenario),
            "duration_s": duration,
            "margin": margin,
            "hold_s": hold,
            "seeds": entries,
            "largest_statistic": largest,
            "limit_field": field,
            "limit_now": limit_now,
            "margin_now": limit_now / largest if largest > 0 else None,
            "suggested": {field: suggested},
            "check": None,
        }
        check_limit = suggested
        if not largest > 0:
            report["suggested"] = {}
            report["note"] = "the healthy statistic never left 0: every limit passes these flights (checked at the scenario's)"
            check_limit = suggested = limit_now
        elif kind == "threshold" and not suggested < 1:
            report["suggested"] = {}
            report["note"] = f"the healthy shortfall × margin is {suggested:.3g} ≥ 1: no threshold separates a healthy rotor"
            check_limit = None
        if scenario.faults and check_limit is not None:
            result = fly(_with_limit(scenario, kind, check_limit), policies=policies)
            report["check"] = detection_metrics(result.log, tuple((f.quad, f.rotor, f.effectiveness, f.time) for f in scenario.faults))
            report["check_limit"] = check_limit
            bar.update()
    shown = report["suggested"][field] if report["suggested"] else None
    report["figure"] = calibration_figure(traces, kind, shown, limit_now, out_dir / "calibration.png").name
    write_json(out_dir / "calibration.json", json_ready(report))
    return report


def active_effects(scenario: Scenario) -> list[str]:
    """The names of the scenario's physics effects that are on."""
    e = scenario.physics.effects
    n = e.noise
    on = {
        "motor_lag": e.motor_lag.enabled,
        "drag": e.drag.rotor_coefficient > 0 or e.drag.body_coefficient > 0,
        "wind": e.wind.gusts or any(e.wind.mean),
        "noise": n.delay_steps > 0 or any(x > 0 for x in (n.position_std, n.velocity_std, n.euler_std, n.euler_rate_std)),
        "sensors": e.sensors.enabled,
        "saturation": bool(e.saturation),
    }
    return [name for name, flag in on.items() if flag]


def calibration_figure(traces, kind: str, suggested: float | None, now: float, path: Path) -> Path:
    """Each seed's largest statistic over the team's rotors against time, with the suggested (None: none) and the current limit."""
    fig = new_figure((7.0, 3.6), (0.8, 0.2, 0.35, 0.55))
    ax = fig.add_subplot(1, 1, 1)
    for seed, t, e in traces:
        ax.plot(t, e, lw=0.8, label=f"seed {seed}")
    if suggested is not None:
        ax.axhline(suggested, color="k", lw=1.2, label=f"suggested limit {suggested:.3g}")
    ax.axhline(now, color="0.4", lw=1.0, ls="--", label=f"scenario's limit {now:.3g}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("CUSUM s" if kind == "cusum" else "1 − (ρ̂ + cσ)")
    ax.set_title(f"healthy flights: the largest {kind} statistic over every rotor", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", ncol=5)
    ax.set_ylim(top=max(suggested or now, now, *(float(np.max(e)) for _, _, e in traces)) * 1.25)
    path.parent.mkdir(parents=True, exist_ok=True)
    return save(fig, path)


def calibration_lines(report: dict[str, Any]) -> list[str]:
    """What the command prints: per seed the largest statistic, the margin, the suggested fields and the check."""
    lines = [f"{report['scenario']}: {report['detector']} detector, effects: {', '.join(report['effects']) or 'none'}"]
    for x in report["seeds"]:
        w = x["where"]
        stop = f", stopped early ({x['stopped']}) at {x['flown_s']:.1f} s" if x["stopped"] else ""
        lines.append(
            f"  seed {x['seed']}: largest statistic {x['max_statistic']:.4g} (quad {w['quad']} rotor {w['rotor']} at "
            f"{w['time_s']:.2f} s), held {report['hold_s']:g} s: {x['held_max_statistic']:.4g}; "
            f"false detections now: {x['false_detections_now']}{stop}"
        )
    now = report["margin_now"]
    lines.append(
        f"largest {report['largest_statistic']:.4g}; the scenario's {report['limit_field']} = {report['limit_now']:g} "
        f"is {'n/a' if now is None else f'{now:.3g}'}× it; suggested: {report['margin']:g}× it"
    )
    lines += [f"  --set {k}={v:.6g}" for k, v in report["suggested"].items()] or [f"  {report.get('note', '')}"]
    check = report["check"]
    if check:
        lines.append(f"  check: the scenario's faults at {report['limit_field']} = {report['check_limit']:.6g}")
        for f in check["faults"]:
            d = f["detection_delay_s"]
            lines.append(
                f"  check: fault quad {f['quad']} rotor {f['rotor']} → {'not detected' if d is None else f'detected in {d:.3f} s'}"
            )
        lines.append(f"  check: {check['n_false_detections']} false detections")
    return lines
