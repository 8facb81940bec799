"""Learning both policies from flight data (Algorithms 3.2 and 3.3), on any plant.

The simulator side flies; the learner (``controllers.irl``) only receives data arrays.

1. **Attitude flight** (Algorithm 3.3): each quadrotor airborne, an admissible PD
   behaviour policy plus a sum-of-sinusoids exploration on ``u_τ``, an altitude hold
   on ``u_z`` (whose integrator gives the hover command ``u_h``, *measured*), and an
   attitude reference ``Θ_r`` that is piecewise linear: its rate changes only at IRL
   interval boundaries, so inside each interval the reference has no acceleration and
   ``[Θ_r; dΘ_r]`` is a measured signal that excites the reference part of ``X_Θ``
   (PAPER.md E14, §6).
2. **Position flight** (Algorithm 3.2): the learned attitude loop in place, a PD
   behaviour policy plus exploration on ``u_p``, the reference ``[p_r; dp_r]``
   piecewise linear in the same way (it stands in for the converged observer).  The
   applied input is ``u_p = R(Θ) e3 u_z`` (eq. (5)) from the measured attitude and the
   commanded thrust, minus the measured hover command (gravity, E11).
3. **IRL** per quadrotor and subsystem on the physics-rate samples (PAPER.md §6).

Learned policies are cached under ``.cache/policies`` by a key of every field that
affects them.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from controllers.allocation import allocate, virtual_inputs
from controllers.bases import PolynomialBasis
from controllers.exploration import SumOfSinusoids
from controllers.formation import FormationConfig, FormationController
from controllers.irl import ExcitationError, actor_gain, integrate_intervals, solve_off_policy_irl
from controllers.observer import DistributedObserver
from controllers.policy import PolynomialPolicy
from controllers.tracking import (
    ATTITUDE_STATE,
    angles_near,
    POSITION_STATE,
    error_coordinates,
    error_state_weight,
    pd_gain,
    tracking_state_weight,
)
from quadsim import build
from quadsim.airframe import Airframe
from quadsim.atomic import write_json, write_npz
from quadsim.oracle import oracle_gain, relative_error, subsystem_gains
from quadsim.plants.base import Plant, TeamState
from quadsim.policies import PolicySet
from quadsim.rotations import thrust_direction
from quadsim.scenario import REPO_ROOT, LearnPhase, Scenario, ScenarioError

#: Bump when the learning procedure changes: old cache entries are then ignored.
CACHE_VERSION = 3
CACHE_DIR = REPO_ROOT / ".cache" / "policies"
WARMUP_S = 3.0  # behaviour flight before data collection: the altitude hold settles


class LearningError(ScenarioError):
    """Learning cannot produce a trustworthy policy (e.g. poor excitation)."""


@dataclass
class FlightData:
    """Physics-rate data of one learning flight, per quadrotor and IRL interval.

    Attributes
    ----------
    X : (N, K, S+1, 12) augmented states, intervals as separate blocks
    U : (N, K, S, 3) applied inputs, held on each physics step
    sample_time : physics step h [s]
    """

    X: np.ndarray
    U: np.ndarray
    sample_time: float


class PiecewiseLinearReference:
    """A reference whose rate changes only every ``hold`` seconds (right-continuous).

    ``mode="angle"``: knots uniform in ``±amplitude`` [rad] around ``center``;
    ``mode="velocity"``: a random walk of knots whose speeds stay within ``±amplitude``
    [m/s] on each axis and whose positions stay within ``±box`` of ``center``.
    """

    def __init__(self, n, duration, hold, amplitude, rng, center, mode, box=3.0):
        m = int(np.ceil(duration / hold)) + 1
        center = np.broadcast_to(np.asarray(center, dtype=float), (n, 3))
        if mode == "angle":
            knots = center + rng.uniform(-amplitude, amplitude, (m + 1, n, 3))
            knots[0] = center
        elif mode == "velocity":
            knots = np.empty((m + 1, n, 3))
            knots[0] = center
            for j in range(m):
                step = rng.uniform(-amplitude * hold, amplitude * hold, (n, 3))
                knots[j + 1] = np.clip(knots[j] + step, center - box, center + box)
        else:
            raise ValueError(f"mode must be 'angle' or 'velocity', got {mode!r}")
        self.hold = float(hold)
        self.knots = knots
        self.rates = np.diff(knots, axis=0) / hold  # (m, n, 3)

    def _segment(self, t):
        return np.minimum((np.asarray(t) / self.hold + 1e-9).astype(int), len(self.rates) - 1)

    def at(self, t: float) -> np.ndarray:
        """``[x_r; dx_r]`` (N, 6) at ``t`` (the new segment at a knot)."""
        j = int(self._segment(t))
        value = self.knots[j] + self.rates[j] * (t - j * self.hold)
        return np.concatenate([value, self.rates[j]], axis=1)

    def interval_samples(self, starts: np.ndarray, sample_time: float, steps: int) -> np.ndarray:
        """``(K, S+1, N, 6)``: the reference over each interval, all from the segment of its start."""
        j = self._segment(starts)  # (K,)
        t = starts[:, None] + sample_time * np.arange(steps + 1)[None, :]  # (K, S+1)
        local = (t - (j * self.hold)[:, None])[..., None, None]
        value = self.knots[j][:, None] + self.rates[j][:, None] * local
        rate = np.broadcast_to(self.rates[j][:, None], value.shape)
        return np.concatenate([value, rate], axis=-1)


# --- flights --------------------------------------------------------------------------


def _phase_timing(scenario: Scenario, phase: LearnPhase, name: str) -> tuple[int, int, int]:
    """(intervals K, physics steps per interval S, attitude steps per interval)."""
    lr = scenario.learning
    h = scenario.physics.timestep
    t_att = 1.0 / scenario.rates.attitude
    checks = {
        f"learning.interval ({lr.interval} s) / physics.timestep": lr.interval / h,
        f"learning.interval ({lr.interval} s) / attitude period": lr.interval / t_att,
        f"learning.{name}.reference_hold / learning.interval": phase.reference_hold / lr.interval,
    }
    if name == "position":  # the reference moves the position loop: it changes on its clock
        checks[f"learning.{name}.reference_hold / position period"] = phase.reference_hold * scenario.rates.position
    for what, ratio in checks.items():
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise LearningError(str(scenario.name), f"learning.{name}", f"{what} = {ratio:g} must be a whole number")
    return int(round(phase.duration / lr.interval)), int(round(lr.interval / h)), int(round(lr.interval / t_att))


def _start_state(scenario: Scenario) -> TeamState:
    s0 = build.initial_state(scenario)
    s0.p = s0.p + np.array([0.0, 0.0, scenario.learning.altitude])
    s0.v[:] = 0.0
    s0.euler[:] = 0.0
    return s0


def _fly(plant: Plant, n_control: int, steps_per_control: int, record_from: int, control, probe, bar) -> list:
    """Fly ``n_control`` control steps; from control step ``record_from`` on, return
    ``probe(meas)`` at every physics step (and once more at the end)."""
    samples = []
    for k in range(n_control):
        meas = plant.measure()
        commands = control(k, meas)
        for _ in range(steps_per_control):
            if k >= record_from:
                samples.append(probe(meas))
            plant.step(commands, 1)
            meas = plant.measure()
        div = plant.check()
        if div is not None:
            raise LearningError(
                "learning flight",
                f"quadrotor {div.quad + 1}" if div.quad >= 0 else "team",
                f"the behaviour policy lost control at t = {div.time:.3f} s ({div.message}); "
                "lower the exploration amplitude or change learning.*.behaviour_gains",
            )
        bar.update(1)
    samples.append(probe(plant.measure()))
    return samples


def rotor_bounds(scenario: Scenario) -> tuple[float, float]:
    """Limits every rotor command is clipped to (the actuator's ``ctrlrange``; none if unlimited)."""
    bounds = Airframe.from_mjcf(scenario.airframe_path).rotor_range
    return (-np.inf, np.inf) if bounds is None else bounds


def applied_inputs(commands: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """``[u_φ, u_θ, u_ψ, u_z]`` (N, 4) the rotors really received: eq. (4) on the clipped commands.

    A flight computer knows its commands and its actuators' limits; using the
    commanded rather than the applied input would corrupt the data whenever a
    rotor saturates.
    """
    return virtual_inputs(np.clip(commands, *bounds))


def _split_intervals(samples: np.ndarray, K: int, S: int) -> np.ndarray:
    """(J+1, N, d) physics samples → (N, K, S+1, d) interval blocks (shared ends)."""
    idx = np.arange(K)[:, None] * S + np.arange(S + 1)[None, :]
    return np.transpose(samples[idx], (2, 0, 1, 3))


def _flight_data(scenario: Scenario, samples: np.ndarray, ref: PiecewiseLinearReference, K: int, S: int) -> FlightData:
    """Physics-rate probes ``[x (3), dx (3), applied input (3)]`` (J+1, N, 9) and the reference
    → interval blocks of ``X = [x; dx; x_r; dx_r]`` and ``U``."""
    blocks = _split_intervals(samples, K, S)  # (N, K, S+1, 9)
    starts = np.arange(K) * scenario.learning.interval
    reference = np.transpose(ref.interval_samples(starts, scenario.physics.timestep, S), (2, 0, 1, 3))
    X = np.concatenate([blocks[..., :6], reference], axis=-1)
    return FlightData(X, blocks[:, :, :-1, 6:9], scenario.physics.timestep)


def attitude_flight(scenario: Scenario, rng: np.random.Generator, bar) -> tuple[FlightData, np.ndarray]:
    """Behaviour flight for Algorithm 3.3; returns its data and the measured hover command (N,)."""
    ph = scenario.learning.attitude
    K, S, per_interval = _phase_timing(scenario, ph, "attitude")
    n, t_att, spc = scenario.n_quads, 1.0 / scenario.rates.attitude, scenario.steps_per_attitude()
    warm = int(round(WARMUP_S / t_att))
    plant = build.build_plant(scenario, with_faults=False)
    start = _start_state(scenario)
    plant.reset(start)
    ref = PiecewiseLinearReference(n, ph.duration, ph.reference_hold, ph.reference_amplitude, rng, 0.0, "angle")
    ex = ph.exploration
    explore = SumOfSinusoids((n, 3), ex.n_sinusoids, ex.frequency_range, ex.amplitude, rng)
    kp, kd = ph.behaviour_gains
    kpz, kdz, kiz = scenario.learning.altitude_gains
    z_ref = start.p[:, 2].copy()
    bounds = rotor_bounds(scenario)
    state = {"u_int": np.zeros(n), "applied": np.zeros((n, 4)), "trim": []}

    def control(k, meas):
        t = (k - warm) * t_att
        r = ref.at(t) if k >= warm else np.zeros((n, 6))
        u_tau = -kp * (angles_near(meas.euler, r[:, :3]) - r[:, :3]) - kd * (meas.euler_rate - r[:, 3:])
        if k >= warm:
            u_tau = u_tau + explore(t)
        ez = z_ref - meas.p[:, 2]
        state["u_int"] = state["u_int"] + t_att * kiz * ez
        tilt = np.maximum(np.cos(meas.euler[:, 0]) * np.cos(meas.euler[:, 1]), 0.5)
        u_z = (state["u_int"] + kpz * ez - kdz * meas.v[:, 2]) / tilt
        if k >= warm:
            state["trim"].append(state["u_int"])
        commands = allocate(u_tau, u_z)
        state["applied"] = applied_inputs(commands, bounds)
        return commands

    def probe(meas):
        return np.concatenate([meas.euler, meas.euler_rate, state["applied"][:, :3]], axis=1)

    samples = np.asarray(_fly(plant, warm + K * per_interval, spc, warm, control, probe, bar))
    return _flight_data(scenario, samples, ref, K, S), np.mean(state["trim"], axis=0)


def position_flight(
    scenario: Scenario, attitude: PolynomialPolicy, hover: np.ndarray, rng: np.random.Generator, bar
) -> FlightData:
    """Behaviour flight for Algorithm 3.2 with the learned attitude loop in place."""
    ph = scenario.learning.position
    K, S, per_interval = _phase_timing(scenario, ph, "position")
    n, t_att, spc = scenario.n_quads, 1.0 / scenario.rates.attitude, scenario.steps_per_attitude()
    warm = int(round(WARMUP_S / t_att))
    t_warm = warm * t_att
    plant = build.build_plant(scenario, with_faults=False)
    start = _start_state(scenario)
    plant.reset(start)
    ref = PiecewiseLinearReference(n, ph.duration, ph.reference_hold, ph.reference_amplitude, rng, start.p, "velocity")
    ex = ph.exploration
    explore = SumOfSinusoids((n, 3), ex.n_sinusoids, ex.frequency_range, ex.amplitude, rng)
    hold_start = np.concatenate([start.p, np.zeros((n, 3))], axis=1)
    kp, kd = ph.behaviour_gains
    config = FormationConfig(
        attitude_period=t_att,
        position_every=scenario.attitude_per_position(),
        position_policy=PolynomialPolicy.linear(np.broadcast_to(pd_gain(kp, kd), (n, 3, 12))),
        attitude_policy=attitude,
        hover_command=hover,
        attitude_reference=scenario.controller.attitude_reference,
        yaw_reference=scenario.controller.yaw_reference,
        reference_override=lambda t: ref.at(t - t_warm) if t >= t_warm - 1e-12 else hold_start,
        position_exploration=lambda t: explore(t - t_warm) if t >= t_warm - 1e-12 else np.zeros((n, 3)),
    )
    observer = DistributedObserver(np.zeros((n, n)), np.ones(n), 1.0, np.zeros((6, 6)), np.zeros((n, 3)))
    controller = FormationController(config, observer)
    leader = np.zeros(6)
    bounds = rotor_bounds(scenario)
    u_z = {"applied": hover.copy()}

    def control(k, meas):
        commands = controller.step(k * t_att, meas, leader)
        u_z["applied"] = applied_inputs(commands, bounds)[:, 3]
        return commands

    def probe(meas):
        applied = thrust_direction(meas.euler) * u_z["applied"][:, None]  # u_p = R(Θ) e3 u_z, eq. (5)
        applied[:, 2] -= hover
        return np.concatenate([meas.p, meas.v, applied], axis=1)

    samples = np.asarray(_fly(plant, warm + K * per_interval, spc, warm, control, probe, bar))
    return _flight_data(scenario, samples, ref, K, S)


# --- learning ----------------------------------------------------------------------------


@dataclass
class SubsystemResult:
    """One subsystem's learned policy for the whole team."""

    actor_basis: PolynomialBasis
    critic_basis: PolynomialBasis
    actor_weights: np.ndarray  # (N, nψ, 3)
    critic_weights: np.ndarray  # (N, nφ)
    input_map: np.ndarray | None  # learning coordinates z = T X (None: z = X)
    reports: list[dict]

    def policy(self) -> PolynomialPolicy:
        return PolynomialPolicy(self.actor_basis, self.actor_weights, self.input_map)


def coordinate_map(coordinates: str) -> np.ndarray | None:
    """``T`` of the learning coordinates: tracking error (6×12) or None (the full X)."""
    return error_coordinates() if coordinates == "error" else None


def learn_subsystem(scenario: Scenario, name: str, data: FlightData) -> SubsystemResult:
    """Off-policy IRL (16)/(24) for every quadrotor of one subsystem."""
    phase: LearnPhase = getattr(scenario.learning, name)
    sub = getattr(scenario.controller, name)
    T = coordinate_map(phase.coordinates)
    behaviour = pd_gain(*phase.behaviour_gains)
    if T is None:
        X_all, Q_X, K0 = data.X, tracking_state_weight(np.diag(sub.Q)), behaviour
    else:
        X_all, Q_X, K0 = data.X @ T.T, error_state_weight(np.diag(sub.Q)), behaviour[:, :6]
    n_states = X_all.shape[-1]
    critic = PolynomialBasis(n_states, phase.critic_degrees)
    actor = PolynomialBasis(n_states, phase.actor_degrees)
    R = np.diag(sub.R)
    W0 = np.zeros((actor.n_features, 3))
    W0[actor.linear_indices()] = -K0.T
    actors, critics, reports = [], [], []
    for i in range(data.X.shape[0]):
        intervals = integrate_intervals(X_all[i], data.U[i], data.sample_time, sub.alpha, Q_X, critic, actor)
        lr = scenario.learning
        try:
            res = solve_off_policy_irl(intervals, R, W0, lr.tolerance, lr.max_iterations, lr.max_condition)
        except ExcitationError as exc:
            raise LearningError(scenario.name, f"learning.{name} (quadrotor {i + 1}, {name} subsystem)", str(exc)) from None
        actors.append(res.actor_weights[-1])
        critics.append(res.critic_weights[-1])
        gain = actor_gain(actor, res.actor_weights[-1])
        reports.append(dict(res.report, gain=gain if T is None else gain @ T))
    return SubsystemResult(actor, critic, np.array(actors), np.array(critics), T, reports)


def learning_key(scenario: Scenario) -> str:
    """Hash of every field the learned policies depend on (and of the airframe file)."""
    s = scenario.resolved()
    relevant = {
        "version": CACHE_VERSION,
        "seed": s["seed"],
        "plant": s["plant"],
        "airframe": scenario.airframe_path.read_bytes().decode(errors="replace"),
        "physics": s["physics"],
        "rates": s["rates"],
        "learning": s["learning"],
        "initial_positions": s["team"]["initial_positions"],
        "position": s["controller"]["position"],
        "attitude": s["controller"]["attitude"],
        "attitude_reference": s["controller"]["attitude_reference"],
        "yaw_reference": s["controller"]["yaw_reference"],
    }
    return hashlib.sha256(json.dumps(relevant, sort_keys=True).encode()).hexdigest()[:16]


def learn(scenario: Scenario, progress: bool = False) -> tuple[PolicySet, dict[str, Any], dict[str, np.ndarray]]:
    """Learn both policies on the scenario's plant: (policies, report, arrays for policy.npz)."""
    rng = np.random.default_rng(scenario.seed)
    lr = scenario.learning
    t_att = 1.0 / scenario.rates.attitude
    total = sum(int(round((WARMUP_S + ph.duration) / t_att)) for ph in (lr.attitude, lr.position))
    started = time.perf_counter()
    with tqdm(total=total, desc=f"learning [{scenario.plant}]", unit="step", disable=not progress, leave=False) as bar:
        att_data, hover = attitude_flight(scenario, rng, bar)
        t_fly_att = time.perf_counter() - started
        attitude = learn_subsystem(scenario, "attitude", att_data)
        attitude_policy = attitude.policy()
        t_mid = time.perf_counter()
        pos_data = position_flight(scenario, attitude_policy, hover, rng, bar)
        t_fly_pos = time.perf_counter() - t_mid
        position = learn_subsystem(scenario, "position", pos_data)
    wall = time.perf_counter() - started
    policies = PolicySet(
        position=position.policy(),
        attitude=attitude_policy,
        hover_command=hover,
        source="learned",
    )
    report = _report(scenario, {"position": position, "attitude": attitude}, {"position": pos_data, "attitude": att_data}, hover)
    # what the learned position loop really feeds forward at zero error: u_h + v*(0)_z
    feedforward = hover + policies.position.at_zero()[:, 2]
    for q, ff in zip(report["quads"], feedforward):
        q["hover_feedforward"] = float(ff)
    report["timing_s"] = {
        "total": wall,
        "attitude_flight": t_fly_att,
        "position_flight": t_fly_pos,
        "least_squares": wall - t_fly_att - t_fly_pos,
    }
    arrays = {
        "position_actor_weights": position.actor_weights,
        "position_critic_weights": position.critic_weights,
        "attitude_actor_weights": attitude.actor_weights,
        "attitude_critic_weights": attitude.critic_weights,
        "hover_command": hover,
        "meta": np.array(
            json.dumps(
                {
                    "scenario": scenario.name,
                    "plant": scenario.plant,
                    "key": learning_key(scenario),
                    "position_actor_basis": position.actor_basis.describe(),
                    "position_critic_basis": position.critic_basis.describe(),
                    "attitude_actor_basis": attitude.actor_basis.describe(),
                    "attitude_critic_basis": attitude.critic_basis.describe(),
                    "position_coordinates": scenario.learning.position.coordinates,
                    "attitude_coordinates": scenario.learning.attitude.coordinates,
                    "learned_on": scenario.resolved(),
                }
            )
        ),
    }
    return policies, report, arrays


def _report(scenario, results: dict[str, SubsystemResult], data: dict[str, FlightData], hover) -> dict[str, Any]:
    airframe = Airframe.from_mjcf(scenario.airframe_path)
    b = subsystem_gains(airframe)
    quads = []
    for i in range(scenario.n_quads):
        entry: dict[str, Any] = {"quad": i + 1, "hover_command": float(hover[i])}
        for name, res in results.items():
            sub = getattr(scenario.controller, name)
            rep = res.reports[i]
            oracle = oracle_gain(b[name], np.diag(sub.Q), np.diag(sub.R), sub.alpha)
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
                "state_order": list(POSITION_STATE if name == "position" else ATTITUDE_STATE),
                "learning_coordinates": getattr(scenario.learning, name).coordinates,
                "gain": rep["gain"],
                "oracle_gain": oracle,
                "relative_error": relative_error(rep["gain"], oracle),
            }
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
    }


def _load_policy_file(path: Path) -> PolicySet:
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        pos = PolynomialPolicy(
            PolynomialBasis.from_description(meta["position_actor_basis"]),
            z["position_actor_weights"],
            coordinate_map(meta["position_coordinates"]),
        )
        att = PolynomialPolicy(
            PolynomialBasis.from_description(meta["attitude_actor_basis"]),
            z["attitude_actor_weights"],
            coordinate_map(meta["attitude_coordinates"]),
        )
        return PolicySet(position=pos, attitude=att, hover_command=z["hover_command"].copy(), source=f"learned:{path}")


def load_policy(path: str | Path, scenario: Scenario) -> PolicySet:
    """A ``policy.npz`` written by ``quadsim learn``, checked against the scenario's team size."""
    path = Path(path)
    try:
        policies = _load_policy_file(path)
    except (OSError, KeyError, ValueError) as exc:
        raise ScenarioError(scenario.name, "controller.policy_path", f"cannot read policy file {path}: {exc}") from None
    if policies.position.n_quads != scenario.n_quads:
        raise ScenarioError(
            scenario.name, "controller.policy_path", f"{path} holds {policies.position.n_quads} quadrotors, the scenario {scenario.n_quads}"
        )
    return policies


def learn_and_write(scenario: Scenario, out_dir: Path, progress: bool = False) -> dict[str, Any]:
    """``quadsim learn``: learn, write ``policy.npz`` and ``learning_report.json``."""
    policies, report, arrays = learn(scenario, progress=progress)
    out_dir = Path(out_dir)
    write_npz(out_dir / "policy.npz", arrays)
    write_json(out_dir / "learning_report.json", report)
    _store_cache(scenario, arrays, report)
    return report


def _cache_paths(scenario: Scenario) -> tuple[Path, Path]:
    key = learning_key(scenario)
    return CACHE_DIR / f"{key}.npz", CACHE_DIR / f"{key}.json"


def _store_cache(scenario: Scenario, arrays, report) -> None:
    npz, rep = _cache_paths(scenario)
    write_npz(npz, arrays)
    write_json(rep, report)


def learned_policies(scenario: Scenario, progress: bool = False) -> PolicySet:
    """The scenario's learned policies: from ``controller.policy_path``, the cache, or learned now."""
    if scenario.controller.policy_path:
        return load_policy(Path(scenario.controller.policy_path), scenario)
    npz, _ = _cache_paths(scenario)
    if npz.is_file():
        try:
            return _load_policy_file(npz)
        except (OSError, KeyError, ValueError):
            npz.unlink(missing_ok=True)  # a damaged cache entry is relearned
    policies, report, arrays = learn(scenario, progress=progress)
    _store_cache(scenario, arrays, report)
    return policies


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
    lines.append(
        f"hover thrust fed forward (u_h + v*(0)): {[round(q['hover_feedforward'], 4) for q in report['quads']]}, "
        f"model m g/k_w = {report['hover_command_oracle']:.4f} (measured u_h alone: {report['quads'][0]['hover_command']:.4f})"
    )
    return "\n".join(lines)
