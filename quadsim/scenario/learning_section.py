"""The scenario's ``learning`` section: the learning flights of Algorithms 3.2 and 3.3 and the learner's settings.

One module for the section (as :mod:`.network_section` for ``network``); its root is
:class:`quadsim.scenario.schema.Scenario`.  docs/learning.md explains each choice.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from quadsim.scenario.sections import Positive, StrictModel


class Exploration(StrictModel):
    amplitude: Positive | tuple[Positive, Positive, Positive] = Field(
        description="RMS of the exploration input on each channel, or one per channel (input units): a weak axis "
        "(the F450's yaw) needs more to stand out of the others' coupling"
    )
    n_sinusoids: int = Field(40, ge=4, description="sinusoids summed per input channel")
    frequency_range: tuple[Positive, Positive] = Field((0.1, 5.0), description="their frequencies, low < high [Hz]")

    @field_validator("frequency_range")
    @classmethod
    def _ordered(cls, v):
        if not v[0] < v[1]:
            raise ValueError(f"need low < high, got {list(v)}")
        return v


class LearnPhase(StrictModel):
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
    reference_rate: bool = Field(
        False,
        description="add the reference rate dx_r to the tracking error [e; ė] where the held-back data need it: drag "
        "damps the absolute rate dx = ė + dx_r, so with drag the error alone is not a state (per_axis always may)",
    )
    structure: Literal["coupled", "per_axis"] = Field(
        "coupled",
        description="one policy iteration on all three axes (coupled), or one per axis, each on its own "
        "error, rate (and delivered input), with the reference rate, the heading-frame velocity and a constant "
        "drift where its held-back data need them (per_axis picks its own bases; critic_degrees and "
        "actor_degrees are then not used; docs/learning.md)",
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
    behaviour_integral_gain: float = Field(
        0.5,
        ge=0,
        description="k_i on ∫e of the behaviour policy when the position policy is learned with integral action "
        "(controller.position.Q_integral): it keeps ∫e bounded against a steady force (drag, wind) during the flight",
    )
    critic_degrees: list[int] = Field([0, 1, 2], description="monomial degrees of the critic basis φ (affine: gravity)")
    actor_degrees: list[int] = Field([0, 1], description="monomial degrees of the actor basis ψ (affine: gravity)")


class Learning(StrictModel):
    interval: float = Field(0.05, gt=0, description="IRL integration interval Δt of (16)/(24) [s]")
    tolerance: float = Field(1e-6, gt=0, description="stop when the policy change is below this")
    max_iterations: int = Field(30, ge=1, description="policy-iteration limit")
    max_condition: float = Field(1e10, gt=1, description="largest accepted condition number of the LS matrix")
    max_holdout_residual: float = Field(
        0.05,
        gt=0,
        description="largest accepted Bellman residual (relative) of the learned policy on held-back intervals "
        "(docs/learning.md, 'Learning that knows when it failed')",
    )
    altitude: float = Field(2.0, description="height of the learning flights above the start [m]")
    altitude_gains: tuple[float, float, float] = Field(
        (6.0, 5.0, 4.0), description="(k_p, k_d, k_i) of the behaviour altitude hold of the attitude flight"
    )
    actuator: Literal["identify", "none"] = Field(
        "identify",
        description="identify the rotors' first-order lag from the attitude flight's data and learn with the "
        "delivered input in the attitude state (identify; an ideal actuator is found to have none), or take the "
        "command as delivered (none)",
    )
    wind: Literal["steady", "still"] = Field(
        "steady",
        description="the learning flights fly in the scenario's steady wind (gusts off, decision D14) or in still air: a "
        "wind's drag couples the tilt into the vertical force, which per-axis learning cannot represent; in still air "
        "the integral action (controller.position.Q_integral) takes the wind in flight (docs/learning.md)",
    )
    attitude: AttitudeLearning = AttitudeLearning()
    position: PositionLearning = PositionLearning()
