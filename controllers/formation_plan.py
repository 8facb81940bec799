"""The named structures the compiled chains of the formation controller take (:mod:`.formation_kernels`).

Each chain takes NamedTuples of constants (a ``…Law``) and of the buffers it updates in place
(a ``…State``), plus the per-step scalars as arguments of their own.  Numba unpacks a NamedTuple
field by field, as it unpacks separate arguments: a chain pays the same per-array reference
counting whichever way its arrays arrive, so every structure holds only what its chain reads.

* :class:`Compensation` and :class:`Estimate` — a compensator's constants and its estimate ``û``;
* :class:`PositionLaw`, :class:`PositionState` — the position chain (10), the leader's acceleration
  fed forward (:mod:`.reference_feedforward`), (14)/(15), (17);
* :class:`AttitudeLaw` — the attitude chain (18), (22)/(23), (4);
* :class:`EffectivenessLaw`, :class:`EffectivenessState` — the ``realloc`` chain;
* :class:`StepPlan` — a whole controller step: both laws and the controller's buffers;
* :class:`ObserverPlan` — one exact period of observer (9), :class:`DenseTransition` or :class:`FactoredTransition`.

:func:`no_effectiveness` and :func:`no_observer_form` are stand-ins of the same numba types, never
read, so that one compiled loop serves every controller.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .detectors import CusumLaw
from .formation_kernels import NO_COMPENSATION
from .network_observer import NetworkPlan, no_network
from .reference_feedforward import ReferenceFeedforward, no_reference_feedforward


class Compensation(NamedTuple):
    """Constants of one compensator in a chain (:func:`.kernels.bound_compensation`, :func:`.kernels.signed_compensation`).

    ``kind`` is one of :data:`.formation_kernels.NO_COMPENSATION`, ``BOUND``, ``SIGNED``; ``r_diag`` (3,) the
    diagonal of ``R``; ``clip_max`` the practical mode's cap on ``û`` (−1: none), ``u_hat_max``
    the signed variant's.
    """

    kind: int
    r_diag: np.ndarray
    k_sigma: float
    leak: float
    dt: float
    per_channel: bool
    clip_max: float
    u_hat_max: float


class Estimate(NamedTuple):
    """A compensator's estimate, (N, k) each (k = 3 per channel, 1 for the paper's single ``û``).

    ``used`` is the ``û`` the law applies at the step (logged); ``next`` the one the estimator
    writes.  A step first takes ``used ← next``, then writes ``next``.
    """

    used: np.ndarray
    next: np.ndarray


class PositionLaw(NamedTuple):
    """Constants of :func:`.formation_kernels.position_chain`.

    Attributes
    ----------
    lin, const : the affine position policy ``v* = X_pᵀ L + c`` (:func:`.kernels.affine_policy`)
    hover, hover_ff : (N,) ``u_h``, (N, 3) the policy at zero plus ``u_h e3`` (E11)
    feedforward : compensate ``u* − hover_ff`` (True) or the whole ``u*`` (False, as (14) writes it)
    compensation : the position compensator (14)/(15)
    limit, z_low, z_high, tan_tilt, u_max : the thrust-vector limit
        (:func:`.attitude_reference.limit_thrust_vector`), ``z_low = u_min cos(max_tilt)``,
        ``z_high = u_max``, ``tan_tilt = tan(max_tilt)``
    exact : the exact inversion of (5) (E13), else (17) as printed
    yaw_ref : ψ_r
    slew, slew_step : limit the roll/pitch reference's change to ``slew_step`` per step (along a line)
    period : the position period [s]
    reference : the leader's acceleration fed forward into ``u*_p``
        (:class:`.reference_feedforward.ReferenceFeedforward`; off by default)
    """

    lin: np.ndarray
    const: np.ndarray
    hover: np.ndarray
    hover_ff: np.ndarray
    feedforward: bool
    compensation: Compensation
    limit: bool
    z_low: float
    z_high: float
    tan_tilt: float
    u_max: float
    exact: bool
    yaw_ref: float
    slew: bool
    slew_step: float
    period: float
    reference: ReferenceFeedforward = no_reference_feedforward(0)
    integral: bool = False


class PositionState(NamedTuple):
    """What the position chain writes: ``u_p`` (N, 3), ``u_z`` (N,), ``Θ_r`` and ``dΘ_r`` (N, 3),
    ``limited`` (N,) bool, where the thrust-vector limit was active, and with integral action the
    integral of the tracking error ``∫e`` (N, 3).  ``euler_ref`` holds the last step's ``Θ_r`` on entry."""

    u_p: np.ndarray
    u_z: np.ndarray
    euler_ref: np.ndarray
    euler_ref_rate: np.ndarray
    limited: np.ndarray
    error_integral: np.ndarray = np.zeros((0, 3))


class AttitudeLaw(NamedTuple):
    """Constants of :func:`.formation_kernels.attitude_chain`: the affine attitude policy, the
    attitude compensator (22)/(23), whether the chain allocates by (4), ``G_m⁻¹``, and the
    actuator state: ``actuated`` (the policy reads the delivered input ``τ_d``) and ``decay``
    ``e^{−period/T}`` of the identified lag (:func:`.actuator.decay`); ``velocity``: the policy reads the
    heading-frame velocity last (:func:`.kinematics.heading_velocity_into`)."""

    lin: np.ndarray
    const: np.ndarray
    compensation: Compensation
    allocate: bool
    g_inv: np.ndarray
    actuated: bool
    decay: float
    velocity: bool


class EffectivenessLaw(NamedTuple):
    """Constants of :func:`.formation_kernels.effectiveness_chain`.

    Attributes
    ----------
    dt, gravity, rate_scale : of :func:`.kernels.measured_outputs_into`
    Bw, cw, sigma, lam, rho_min, rho_max, p_min, p_max : of :func:`.kernels.rls_update`
    confidence_sigmas : the detector sees ``ρ̂ + confidence_sigmas · standard error``
    raise_level, clear_level, dwell : of :func:`.kernels.detector_update`
    reallocate : invert ``G_m diag(ρ̂)`` (True) or allocate by (4)
    g_inv : ``G_m⁻¹``
    lo, hi : the rotor range
    lagged, decay, fraction : pair the outputs with the mean delivered command over each interval
        (the identified lag: :func:`.actuator.decay`, :func:`.actuator.mean_fraction`), not the command
    detector_kind : :data:`.detectors.THRESHOLD` (the three fields above) or :data:`.detectors.CUSUM`
    cusum : the CUSUM test's constants (:class:`.detectors.CusumLaw`; read for ``CUSUM`` only)
    """

    dt: float
    gravity: float
    rate_scale: float
    Bw: np.ndarray
    cw: np.ndarray
    sigma: np.ndarray
    lam: float
    rho_min: float
    rho_max: float
    p_min: float
    p_max: float
    confidence_sigmas: float
    raise_level: float
    clear_level: float
    dwell: float
    reallocate: bool
    g_inv: np.ndarray
    lo: float
    hi: float
    lagged: bool
    decay: float
    fraction: float
    detector_kind: int
    cusum: CusumLaw


class EffectivenessState(NamedTuple):
    """The buffers of the ``realloc`` chain: the commands applied since the last step (clipped),
    the outputs and weights of an interval, the last measurement, the estimator (``rho``, ``P``,
    ``resid_var``), the detector (``flags``, ``below_since``, ``first``, and ``statistic`` (N, 4)
    what it tests: the upper confidence level, or the CUSUM statistic; :func:`.detectors.detect`), and
    with a lag the delivered command per rotor at the last step (``delivered``) and its mean over the
    interval (``delivered_mean``)."""

    applied: np.ndarray
    y: np.ndarray
    weight: np.ndarray
    v_prev: np.ndarray
    euler_prev: np.ndarray
    rate_prev: np.ndarray
    rho: np.ndarray
    P: np.ndarray
    resid_var: np.ndarray
    flags: np.ndarray
    below_since: np.ndarray
    first: np.ndarray
    delivered: np.ndarray
    delivered_mean: np.ndarray
    statistic: np.ndarray


class StepPlan(NamedTuple):
    """A whole step of the controller (:func:`.formation_kernels.position_attitude_step`): both laws,
    the position loop's rate, both estimates, and the buffers that hold the controller's state
    (``u_tau`` (N, 3), ``commands`` (N, 4), ``delivered`` (N, 3) the delivered attitude input ``τ_d``)."""

    position: PositionLaw
    attitude: AttitudeLaw
    position_every: int
    position_hat: Estimate
    attitude_hat: Estimate
    out: PositionState
    u_tau: np.ndarray
    commands: np.ndarray
    delivered: np.ndarray


class DenseTransition(NamedTuple):
    """Observer (9) over one period as one matrix: ``transition`` (6N, 6N + 7) on ``[ς; x_p0; 1]``,
    ``stacked`` (6N + 7,) the buffer that vector is stacked in (:func:`.kernels.observer_dense_step`)."""

    transition: np.ndarray
    stacked: np.ndarray


class FactoredTransition(NamedTuple):
    """Observer (9) over one period in factors (:class:`.observer.FactoredTransition`):
    ``E_N``'s compressed rows ``indptr, indices, data``, ``E_6`` and ``H``
    (:func:`.kernels.observer_factored_advance`)."""

    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray
    leader: np.ndarray
    constant: np.ndarray


class ObserverPlan(NamedTuple):
    """One period of observer (9) (:func:`.formation_kernels.advance_observer`): over the ``network`` if
    ``is_networked`` (:mod:`.network_observer`), else exact, ``factored`` if ``is_factored``, else ``dense``;
    the forms not used hold empty arrays of the same types."""

    is_factored: bool
    dense: DenseTransition
    factored: FactoredTransition
    is_networked: bool
    network: NetworkPlan


def no_compensation(n: int, dt: float) -> tuple[Compensation, Estimate]:
    """The constants and a (never written) estimate of a law without compensation."""
    none_hat = np.zeros((n, 1))
    return Compensation(NO_COMPENSATION, np.ones(3), 1.0, 0.0, dt, False, -1.0, 0.0), Estimate(none_hat, none_hat)


def no_effectiveness() -> tuple[EffectivenessLaw, EffectivenessState]:
    """Stand-ins of the ``realloc`` chain's types for a controller without it (never read)."""
    empty, none = np.zeros((0, 4)), np.zeros((0, 3))
    law = EffectivenessLaw(
        0.0, 0.0, 0.0, np.zeros((0, 4, 4)), empty, empty, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False,
        np.zeros((4, 4)), 0.0, 0.0, False, 0.0, 0.0, 0, CusumLaw(0.0, 1.0, 1.0, 0.0, 0.0, 0.0, False),
    )  # fmt: skip
    state = EffectivenessState(
        empty, empty, np.zeros(0), none, none, none, empty, np.zeros((0, 4, 4)), np.zeros(0),
        np.zeros((0, 4), dtype=bool), empty, empty, empty, empty, empty,
    )  # fmt: skip
    return law, state


def observer_plan(transition, stacked, network: NetworkPlan | None = None) -> ObserverPlan:
    """The :class:`ObserverPlan` of an exact observer: ``transition`` a :class:`.observer.FactoredTransition`
    (``stacked`` unused) or the dense matrix, with ``stacked`` (6N + 7,) ones, the buffer of its input;
    or, given ``network`` (:class:`.network_observer.NetworkPlan`), of the observer over it."""
    dense = DenseTransition(np.zeros((0, 0)), np.zeros(0))
    factored = FactoredTransition(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0)))
    if network is not None:
        return ObserverPlan(False, dense, factored, True, network)
    if isinstance(transition, np.ndarray):
        return ObserverPlan(False, DenseTransition(transition, stacked), factored, False, no_network())
    return ObserverPlan(True, dense, FactoredTransition(*transition.rows, transition.leader, transition.constant), False, no_network())
