"""Scenario files: a typed, validated description of one experiment.

A scenario is YAML.  Every field has a unit in its description; unknown keys are
errors; indices of quadrotors and rotors are **1-based**, as in the paper (ρ_11 is
quadrotor 1, rotor 1).  ``load_scenario`` applies ``--set key.path=value`` overrides
(each value parsed as YAML) before validation, and every error names the file and the
field.  ``Scenario.resolved()`` is the fully resolved form a run writes next to its log.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

REPO_ROOT = Path(__file__).resolve().parent.parent

ControllerName = Literal["ftc", "ftc_practical", "nominal", "model_based"]
PlantName = Literal["mujoco", "paper"]
Vec3 = tuple[float, float, float]


class ScenarioError(ValueError):
    """Bad scenario input: the message names the file and the field."""

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field = source, field
        super().__init__(f"{source}: {field}: {message}" if field else f"{source}: {message}")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


NonNegative = Annotated[float, Field(ge=0)]
Positive = Annotated[float, Field(gt=0)]


class Physics(_Strict):
    timestep: float = Field(0.001, gt=0, description="physics step [s]")
    integrator: Literal["Euler", "RK4", "implicit", "implicitfast"] = Field(
        "Euler", description="MuJoCo integrator (the paper plant always uses fixed-step RK4)"
    )
    contacts: bool = Field(False, description="collisions between quadrotors and with the floor (MuJoCo plant only)")
    paper_attitude_model: Literal["constant", "exact"] = Field(
        "constant", description="paper plant: constant J_Θ as in (1) (paper) or exact J(Θ) = WᵀIW"
    )


class Rates(_Strict):
    attitude: float = Field(200.0, gt=0, description="attitude loop and logging rate [Hz]")
    position: float = Field(50.0, gt=0, description="position loop and observer output rate [Hz]")


class Leader(_Strict):
    dynamics: list[list[float]] | None = Field(
        None, description="A_p0 (6×6) of dx_p0/dt = A_p0 x_p0; default constant velocity [[0, I3], [0, 0]]"
    )
    initial_state: list[float] = Field(
        [0.0, 0.0, 0.0, 1.0, 1.0, 1.0], description="x_p0(0) = [p_0 (m); dp_0 (m/s)]"
    )

    def matrix(self) -> np.ndarray:
        if self.dynamics is None:
            A = np.zeros((6, 6))
            A[:3, 3:] = np.eye(3)
            return A
        return np.asarray(self.dynamics, dtype=float)


class Graph(_Strict):
    adjacency: list[list[float]] = Field(
        description="w_ij ≥ 0 (N×N): row i lists whom quadrotor i listens to; w_13 = 1 means 1 hears 3"
    )
    pin_gains: list[float] = Field(description="ρ_i ≥ 0 (N): > 0 where quadrotor i hears the leader")


class PairOffset(_Strict):
    i: int = Field(ge=1, description="quadrotor i (1-based)")
    j: int = Field(ge=1, description="quadrotor j (1-based)")
    delta: Vec3 = Field(description="δ_ij = δ_i − δ_j [m]")


class Formation(_Strict):
    offsets: list[Vec3] | None = Field(None, description="δ_i, each quadrotor's slot relative to the leader [m]")
    pair_offsets: list[PairOffset] | None = Field(
        None,
        description="δ_ij pairs; with no `offsets`, δ_i are solved from them with Σδ_i = 0 "
        "(the formation's centroid on the leader, PAPER.md E6)",
    )


class Observer(_Strict):
    gain: float = Field(80.0, gt=0, description="γ_i of the distributed observer (9)")
    initial_state: Literal["zero", "own_offset"] = Field(
        "zero", description="ς_i(0): zero, or the quadrotor's own offset δ̄_i (a leader assumed at rest at 0)"
    )


class Team(_Strict):
    initial_positions: list[Vec3] = Field(description="p_i(0) [m]; the team size N is its length")
    initial_velocities: list[Vec3] | None = Field(None, description="dp_i(0) [m/s], default 0")
    initial_euler: list[Vec3] | None = Field(None, description="Θ_i(0) [rad], default 0")


class Subsystem(_Strict):
    Q: tuple[NonNegative, NonNegative, NonNegative] = Field(
        description="diagonal of the tracking-error weight Q ≥ 0 (cost (11)/(20))"
    )
    R: tuple[Positive, Positive, Positive] = Field((1.0, 1.0, 1.0), description="diagonal of the input weight R > 0")
    alpha: float = Field(0.1, ge=0, description="discount α of (11)/(20) [1/s]")


class PracticalCompensation(_Strict):
    """``ftc_practical``: a practical variant of the compensation (E12), per input channel."""

    estimator: Literal["signed", "bound"] = Field(
        "signed",
        description="`signed`: u = u* + û with a signed loss estimate per input channel, dû/dt = k_σ(R u* − leak·û) "
        "(integral action); `bound`: the paper's law (14)/(22) on bound estimates (15)/(23) with σ(t) ≥ sigma_floor",
    )
    k_sigma_position: float = Field(1.0, gt=0, description="k_σ1 (tuned for `signed`; `bound` was tuned at 2)")
    k_sigma_attitude: float = Field(20.0, gt=0, description="k_σ2 (tuned for `signed`; `bound` was tuned at 2)")
    leak: float = Field(1e-4, ge=0, description="`signed`: leakage of the estimate [1/s per k_σ]")
    sigma_floor: float = Field(0.1, gt=0, description="`bound`: σ(t) = max(exp(−sigma_rate·t), sigma_floor)")
    per_channel: bool = Field(True, description="`bound`: one estimator per input channel (u_x, u_y, u_z; u_φ, u_θ, u_ψ)")
    u_hat_max_position: float = Field(50.0, gt=0, description="û_Δp projected onto [−this, this] (signed) or [0, this] (bound)")
    u_hat_max_attitude: float = Field(50.0, gt=0, description="û_ΔΘ projected onto [−this, this] (signed) or [0, this] (bound)")


class Compensation(_Strict):
    k_sigma_position: float = Field(0.1, gt=0, description="k_σ1 of (15) (Section 4: 0.1)")
    k_sigma_attitude: float = Field(0.1, gt=0, description="k_σ2 of (23) (Section 4: 0.1)")
    u_hat0_position: float = Field(0.1, ge=0, description="û_Δp(0) of (15) (Section 4: 0.1)")
    u_hat0_attitude: float = Field(0.1, ge=0, description="û_ΔΘ(0) of (23) (Section 4: 0.1)")
    sigma_rate: float = Field(1.0, gt=0, description="σ(t) = exp(−sigma_rate·t) [1/s] (Section 4: 1)")
    practical: PracticalCompensation = PracticalCompensation()


class Controller(_Strict):
    name: ControllerName = Field("ftc", description="ftc | ftc_practical | nominal | model_based")
    policy: Literal["learned", "model"] = Field(
        "learned",
        description="where u*_p, u*_τ come from: `learned` (IRL, Algorithms 3.2-3.3) or `model` "
        "(LQR on the known model); `model_based` always uses `model`",
    )
    policy_path: str | None = Field(
        None, description="policy.npz written by `quadsim learn` (relative to the working folder); default: learn and cache"
    )
    position: Subsystem = Subsystem(Q=(10.0, 10.0, 10.0))
    attitude: Subsystem = Subsystem(Q=(100.0, 100.0, 100.0))
    compensation: Compensation = Compensation()
    gravity: Literal["feedforward", "literal"] = Field(
        "feedforward",
        description="E11: `feedforward` keeps the hover thrust outside the compensated term of (14); "
        "`literal` puts it inside, as the paper writes it",
    )
    attitude_reference: Literal["exact", "paper"] = Field(
        "exact", description="E13: exact inversion of u_p = R(Θ)e3 u_z, or the paper's (17)"
    )
    yaw_reference: float = Field(0.0, description="desired yaw ψ_r [rad]")


class Exploration(_Strict):
    amplitude: float = Field(gt=0, description="RMS of the exploration input on each channel (input units)")
    n_sinusoids: int = Field(40, ge=4, description="sinusoids summed per input channel")
    frequency_range: tuple[Positive, Positive] = Field((0.1, 5.0), description="their frequencies, low < high [Hz]")

    @field_validator("frequency_range")
    @classmethod
    def _ordered(cls, v):
        if not v[0] < v[1]:
            raise ValueError(f"need low < high, got {list(v)}")
        return v


class LearnPhase(_Strict):
    """One learning flight (the defaults differ per subsystem: see the two subclasses)."""

    duration: float = Field(gt=0, description="length of the data-collection flight [s]")
    exploration: Exploration
    reference_amplitude: float = Field(gt=0, description="reference excursion (rad for attitude, m/s for position)")
    reference_hold: float = Field(gt=0, description="time between reference rate changes [s]")
    behaviour_gains: tuple[float, float] = Field(description="(k_p, k_d) of the admissible behaviour policy")
    critic_degrees: list[int] = Field(description="monomial degrees of the critic basis φ")
    actor_degrees: list[int] = Field(description="monomial degrees of the actor basis ψ")
    coordinates: Literal["error", "augmented"] = Field(
        "error",
        description="bases on the tracking error [e; ė] (translation invariant) or on the paper's full "
        "augmented state X = [x; dx; x_r; dx_r]",
    )

    @field_validator("critic_degrees", "actor_degrees")
    @classmethod
    def _degrees(cls, v, info):
        if not v or min(v) < 0 or len(set(v)) != len(v):
            raise ValueError(f"need distinct degrees ≥ 0, got {v}")
        if info.field_name == "actor_degrees" and 1 not in v:
            raise ValueError("the actor basis needs degree 1 (the linear gain)")
        if info.field_name == "critic_degrees" and 2 not in v:
            raise ValueError("the critic basis needs degree 2 (a quadratic value)")
        return v


class AttitudeLearning(LearnPhase):
    duration: float = Field(12.0, gt=0, description="length of the attitude flight [s]")
    exploration: Exploration = Exploration(amplitude=0.02, frequency_range=(0.2, 8.0))
    reference_amplitude: float = Field(0.05, gt=0, description="Θ_r knots uniform in ±this [rad]")
    reference_hold: float = Field(0.25, gt=0, description="time between reference rate changes [s]")
    behaviour_gains: tuple[float, float] = Field((0.5, 0.08), description="(k_p, k_d) of the behaviour PD on Θ")
    critic_degrees: list[int] = Field([2], description="monomial degrees of the critic basis φ")
    actor_degrees: list[int] = Field([1], description="monomial degrees of the actor basis ψ")


class PositionLearning(LearnPhase):
    duration: float = Field(30.0, gt=0, description="length of the position flight [s]")
    exploration: Exploration = Exploration(amplitude=0.8, frequency_range=(0.05, 2.0))
    reference_amplitude: float = Field(1.0, gt=0, description="reference speed bound per axis [m/s]")
    reference_hold: float = Field(0.5, gt=0, description="time between reference velocity changes [s]")
    behaviour_gains: tuple[float, float] = Field((2.0, 2.5), description="(k_p, k_d) of the behaviour PD on p")
    critic_degrees: list[int] = Field([0, 1, 2], description="monomial degrees of the critic basis φ (affine: gravity)")
    actor_degrees: list[int] = Field([0, 1], description="monomial degrees of the actor basis ψ (affine: gravity)")


class Learning(_Strict):
    interval: float = Field(0.05, gt=0, description="IRL integration interval Δt of (16)/(24) [s]")
    tolerance: float = Field(1e-6, gt=0, description="stop when the policy change is below this")
    max_iterations: int = Field(30, ge=1, description="policy-iteration limit")
    max_condition: float = Field(1e10, gt=1, description="largest accepted condition number of the LS matrix")
    altitude: float = Field(2.0, description="height of the learning flights above the start [m]")
    altitude_gains: tuple[float, float, float] = Field(
        (6.0, 5.0, 4.0), description="(k_p, k_d, k_i) of the behaviour altitude hold of the attitude flight"
    )
    attitude: AttitudeLearning = AttitudeLearning()
    position: PositionLearning = PositionLearning()


class FaultSpec(_Strict):
    quad: int = Field(ge=1, description="quadrotor (1-based)")
    rotor: int = Field(ge=1, le=4, description="rotor 1..4 (layout of PAPER.md E1)")
    effectiveness: float = Field(description="ρ_ij in (0, 1]: fraction of ω² the rotor still delivers")
    time: float = Field(ge=0, description="fault time t_s [s]")

    @field_validator("effectiveness")
    @classmethod
    def _in_unit_interval(cls, v: float) -> float:
        if not (0.0 < v <= 1.0):
            raise ValueError(f"effectiveness must be in (0, 1], got {v}")
        return v


class Scenario(_Strict):
    """One experiment (see README, "Scenario format")."""

    name: str = Field(
        min_length=1,
        pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$",
        description="run name (letters, digits, _ . -, not starting with a dot); default output folder runs/<name>",
    )
    seed: int = Field(0, ge=0, description="the one seed of every random number in the run")
    plant: PlantName = Field("mujoco", description="mujoco | paper")
    duration: float = Field(20.0, gt=0, description="simulated time [s]")
    airframe: str = Field("models/paper_quad/paper_quad.xml", description="MJCF airframe (repo-relative or absolute)")
    physics: Physics = Physics()
    rates: Rates = Rates()
    team: Team
    leader: Leader = Leader()
    graph: Graph
    formation: Formation
    observer: Observer = Observer()
    controller: Controller = Controller()
    learning: Learning = Learning()
    faults: list[FaultSpec] = Field([], description="rotor loss-of-effectiveness events")

    # --- derived, validated quantities ------------------------------------------------
    @property
    def n_quads(self) -> int:
        return len(self.team.initial_positions)

    @property
    def airframe_path(self) -> Path:
        p = Path(self.airframe)
        return p if p.is_absolute() else REPO_ROOT / p

    def offsets(self) -> np.ndarray:
        """δ_i, shape (N, 3) (from `offsets`, or solved from `pair_offsets`)."""
        return resolve_offsets(self.formation, self.n_quads, "<scenario>")

    def steps_per_attitude(self) -> int:
        return _whole_multiple(1.0 / self.rates.attitude, self.physics.timestep)

    def attitude_per_position(self) -> int:
        return _whole_multiple(1.0 / self.rates.position, 1.0 / self.rates.attitude)

    def resolved(self) -> dict[str, Any]:
        """Every field, defaults filled in, offsets resolved to δ_i (what a run writes)."""
        data = self.model_dump(mode="json")
        data["formation"]["offsets"] = self.offsets().tolist()
        return data


def _whole_multiple(period: float, step: float) -> int:
    k = period / step
    if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
        raise ValueError(f"period {period:g} s is not a whole multiple of {step:g} s")
    return int(round(k))


def resolve_offsets(formation: Formation, n: int, source: str) -> np.ndarray:
    """δ_i from the formation spec; pairs are checked against them (or solved with Σδ_i = 0)."""
    if formation.offsets is None and not formation.pair_offsets:
        raise ScenarioError(source, "formation", "give `offsets` (δ_i) or `pair_offsets` (δ_ij)")
    pairs = formation.pair_offsets or []
    for k, pr in enumerate(pairs):
        for side in ("i", "j"):
            if getattr(pr, side) > n:
                raise ScenarioError(source, f"formation.pair_offsets.{k}.{side}", f"quadrotor {getattr(pr, side)} > N = {n}")
        if pr.i == pr.j:
            raise ScenarioError(source, f"formation.pair_offsets.{k}", "i and j must differ")
    if formation.offsets is not None:
        delta = np.asarray(formation.offsets, dtype=float)
        if delta.shape != (n, 3):
            raise ScenarioError(source, "formation.offsets", f"expected {n} offsets of 3 numbers, got shape {delta.shape}")
    else:
        # least squares on δ_i − δ_j = δ_ij with the centroid row Σδ_i = 0
        rows = np.zeros((len(pairs) + 1, n))
        rhs = np.zeros((len(pairs) + 1, 3))
        for k, pr in enumerate(pairs):
            rows[k, pr.i - 1], rows[k, pr.j - 1], rhs[k] = 1.0, -1.0, pr.delta
        rows[-1] = 1.0
        if np.linalg.matrix_rank(rows) < n:
            raise ScenarioError(source, "formation.pair_offsets", "the pairs do not connect every quadrotor: δ_i is not determined")
        delta = np.linalg.lstsq(rows, rhs, rcond=None)[0]
    for k, pr in enumerate(pairs):
        got = delta[pr.i - 1] - delta[pr.j - 1]
        if np.max(np.abs(got - np.asarray(pr.delta))) > 1e-9 * max(1.0, float(np.max(np.abs(pr.delta)))):
            raise ScenarioError(
                source,
                f"formation.pair_offsets.{k}",
                f"δ_{pr.i}{pr.j} = {list(pr.delta)} is inconsistent with the other offsets (they give {got.round(6).tolist()})",
            )
    return delta


# --- loading --------------------------------------------------------------------------


def apply_overrides(data: dict, overrides: list[str], source: str) -> dict:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a raw scenario dict."""
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(source, item, "an override must look like key.path=value")
        path, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ScenarioError(source, path, f"value is not valid YAML: {exc}") from None
        keys = path.strip().split(".")
        node: Any = data
        for depth, key in enumerate(keys[:-1]):
            node = _child(node, key, ".".join(keys[: depth + 1]), source, create=True)
        last = keys[-1]
        if isinstance(node, list):
            idx = _index(last, node, path, source)
            node[idx] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ScenarioError(source, path, "cannot set a field inside a scalar")
    return data


def _index(key: str, node: list, path: str, source: str) -> int:
    if not key.isdigit() or int(key) >= len(node):
        raise ScenarioError(source, path, f"'{key}' is not an index of a list of {len(node)}")
    return int(key)


def _child(node: Any, key: str, path: str, source: str, create: bool) -> Any:
    if isinstance(node, list):
        return node[_index(key, node, path, source)]
    if isinstance(node, dict):
        if key not in node or node[key] is None:
            if not create:
                raise ScenarioError(source, path, "no such field")
            node[key] = {}
        return node[key]
    raise ScenarioError(source, path, "cannot descend into a scalar")


def _format_loc(loc: tuple) -> str:
    return ".".join(str(x) for x in loc)


def parse_scenario(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate a raw dict into a :class:`Scenario`; raise :class:`ScenarioError`."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "", "a scenario file must be a YAML mapping")
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = _format_loc(err["loc"])
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        more = len(exc.errors()) - 1
        raise ScenarioError(source, field, msg + (f" (and {more} more problem{'s' * (more > 1)})" if more else "")) from None
    check_scenario(scenario, source)
    return scenario


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, override and validate a scenario file."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(source, "", f"not valid YAML: {exc}") from None
    if overrides and isinstance(data, dict):
        try:  # apply onto every default, so `a.b.c=v` keeps the rest of `a.b`
            data = Scenario.model_validate(data).model_dump(mode="json")
        except ValidationError:
            pass  # the overrides may be what makes it valid: apply them to the file as written
        data = apply_overrides(data, overrides, source)
    return parse_scenario(data, source)


# --- cross-field checks -------------------------------------------------------------------


def _matrix(value: Any, shape: tuple[int, ...], source: str, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(source, field, f"expected a numeric array of shape {shape}") from None
    if arr.shape != shape:
        raise ScenarioError(source, field, f"expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ScenarioError(source, field, "must be finite")
    return arr


def check_scenario(s: Scenario, source: str) -> None:
    """Checks that span several fields: sizes, indices, graph, rates, fault times."""
    from quadsim.airframe import Airframe
    from quadsim.graph import CommunicationGraph, GraphError
    from quadsim.plants.base import PITCH_LIMIT

    n = s.n_quads
    if n < 1:
        raise ScenarioError(source, "team.initial_positions", "the team needs at least one quadrotor")
    for field in ("initial_velocities", "initial_euler"):
        val = getattr(s.team, field)
        if val is not None:
            _matrix(val, (n, 3), source, f"team.{field}")
    if s.team.initial_euler is not None and (np.abs(np.asarray(s.team.initial_euler)[:, 1]) >= PITCH_LIMIT).any():
        raise ScenarioError(source, "team.initial_euler", "|pitch| must be below 89° (the ZYX chart is singular at 90°)")
    _matrix(s.team.initial_positions, (n, 3), source, "team.initial_positions")
    if s.leader.dynamics is not None:
        _matrix(s.leader.dynamics, (6, 6), source, "leader.dynamics")
    _matrix(s.leader.initial_state, (6,), source, "leader.initial_state")
    W = _matrix(s.graph.adjacency, (n, n), source, "graph.adjacency")
    pins = _matrix(s.graph.pin_gains, (n,), source, "graph.pin_gains")
    try:
        CommunicationGraph(W, pins)
    except GraphError as exc:
        raise ScenarioError(source, exc.field, str(exc)) from None
    resolve_offsets(s.formation, n, source)
    if not s.airframe_path.is_file():
        raise ScenarioError(source, "airframe", f"no such file: {s.airframe_path}")
    try:
        Airframe.from_mjcf(s.airframe_path)
    except (ValueError, KeyError) as exc:
        raise ScenarioError(source, "airframe", f"not a quadsim airframe ({exc})") from None
    if abs(s.duration * s.rates.attitude - round(s.duration * s.rates.attitude)) > 1e-9:
        raise ScenarioError(source, "duration", "must be a whole number of attitude periods (rates.attitude)")
    try:
        s.steps_per_attitude()
    except ValueError as exc:
        raise ScenarioError(source, "rates.attitude", f"{exc} (physics.timestep)") from None
    try:
        s.attitude_per_position()
    except ValueError as exc:
        raise ScenarioError(source, "rates.position", f"{exc} (the attitude period)") from None
    if s.duration * s.rates.attitude < 2:
        raise ScenarioError(source, "duration", "shorter than two attitude periods")
    for k, f in enumerate(s.faults):
        if f.quad > n:
            raise ScenarioError(source, f"faults.{k}.quad", f"quadrotor {f.quad} does not exist (N = {n})")
        if f.time >= s.duration:
            raise ScenarioError(source, f"faults.{k}.time", f"fault at {f.time} s is not before the end ({s.duration} s)")
        steps = f.time / s.physics.timestep
        if not math.isclose(steps, round(steps), abs_tol=1e-6):
            raise ScenarioError(source, f"faults.{k}.time", "must be a whole number of physics steps")
