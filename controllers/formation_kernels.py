"""Compiled per-step chains of the formation controller (numba, loops over the team).

One call per loop and step instead of a few dozen tiny numpy operations (≈ 1 µs each of
per-call overhead on a small team).  Each chain takes the named structures of
:mod:`.formation_plan` (the constants of its law, the buffers it updates in place) and the
per-step scalars as arguments of their own:

* :func:`position_chain` — position state ``X_p = [p; ṗ; ς]`` (10), with integral action ``[p; ṗ; ς; ∫e]``
  (held while the thrust-vector limit acts), affine policy ``u*_p`` plus
  hover (E11), compensation (14)/(15) or the signed practical variant, the flight stack's
  thrust-vector limit with anti-windup, attitude references (17) (exact, E13, or as printed),
  the reference slew limit and the reference rate;
* :func:`attitude_chain` — ``Θ`` wrapped near ``Θ_r``, ``X_Θ = [Θ; dΘ; Θ_r; dΘ_r]`` (18), affine
  policy ``u*_τ``, compensation (22)/(23) or the signed variant, and allocation (4);
* :func:`effectiveness_chain` — the ``realloc`` step: measured outputs, forgetting RLS of ρ̂,
  the upper confidence bound, the fault detector and the attainable case of the fault-aware
  allocation ``ω² = diag(ρ̂)⁻¹ G_m⁻¹ v``;
* :func:`position_attitude_step` and :func:`formation_step` — a whole controller step, without
  and with the estimator: what :meth:`.formation.FormationController.step` calls, and what a
  compiled loop calls (``quadsim.sim.compiled_loop``); :func:`advance_observer` — one period of (9).

Each law of one quadrotor is its own kernel, inlined here: :func:`.angles.near`,
:func:`.attitude_reference.limit_thrust_of`, :func:`.attitude_reference.exact_reference_of`,
:func:`.attitude_reference.paper_reference_of`; the compensation laws, the policy and the
estimator are the team kernels of :mod:`.kernels`, the detectors those of :mod:`.detectors`.  The numpy forms
(:func:`.attitude_reference.limit_thrust_vector`, :func:`.ftc.compensated_input`,
:func:`.fault_allocation.allocate_with_effectiveness`, …) are their wrappers;
``tests/test_formation_kernels.py`` checks the chains against them.  Model-free: arrays in, arrays out.
"""

from __future__ import annotations

import math

import numpy as np

from .angles import near
from .attitude_reference import exact_reference_of, limit_thrust_of, paper_reference_of
from .detectors import detect
from .jit import compiled
from .kernels import (
    affine_policy,
    allocate_into,
    bound_compensation,
    measured_outputs_into,
    observer_dense_step,
    observer_factored_advance,
    rls_update,
    signed_compensation,
)
from .kinematics import heading_velocity_into
from .network_observer import network_advance
from .reference_feedforward import add_reference_feedforward

__all__ = [
    "NO_COMPENSATION", "BOUND", "SIGNED", "position_chain", "attitude_chain", "effectiveness_chain", "formation_step",
    "position_attitude_step", "advance_observer",
]  # fmt: skip

#: Compensation kinds of the chains (:class:`.formation_plan.Compensation`): none, the bound law (14)/(22)
#: with estimator (15)/(23), the signed variant.  Here, with the kernels that freeze them when compiled.
NO_COMPENSATION, BOUND, SIGNED = 0, 1, 2


@compiled
def _compensate(out, u_star, comp, hat, sigma):
    """``out`` = the compensated input of ``u_star`` (a copy of it for ``NO_COMPENSATION``); the
    estimate ``hat`` (:class:`.formation_plan.Estimate`) takes its step: ``used ← next``, then ``next`` written."""
    if comp.kind == NO_COMPENSATION:
        out[:, :] = u_star
        return
    hat.used[:, :] = hat.next
    if comp.kind == BOUND:
        bound_compensation(out, hat.next, u_star, comp.r_diag, hat.used, sigma, comp.k_sigma, comp.dt, comp.per_channel, comp.clip_max)
    elif comp.kind == SIGNED:
        signed_compensation(out, hat.next, u_star, comp.r_diag, hat.used, comp.k_sigma, comp.leak, comp.dt, comp.u_hat_max)


@compiled
def position_chain(law, state, hat, p, v, zeta, euler, sigma, first):
    """One position-loop step for the team, in place.

    ``u*_p`` is the affine policy plus hover, plus the leader's acceleration fed forward where
    ``law.reference`` is on (:func:`.reference_feedforward.add_reference_feedforward`).

    Parameters
    ----------
    law : :class:`.formation_plan.PositionLaw`
    state : :class:`.formation_plan.PositionState`, written (``euler_ref`` holds the last step's
        ``Θ_r`` on entry; ``dΘ_r = (Θ_r − Θ_r,prev)/period``, zero on the ``first`` step)
    hat : :class:`.formation_plan.Estimate` of the position compensator
    p, v, zeta, euler : (N, 3), (N, 3), (N, 6) observer state ς, (N, 3) measured ``Θ``
    sigma : σ(t) of the compensator at this step
    first : the first step of the run
    """
    comp = law.compensation
    u_p, u_z, euler_ref, euler_ref_rate, limited = state.u_p, state.u_z, state.euler_ref, state.euler_ref_rate, state.limited
    compensated = comp.kind != NO_COMPENSATION
    n = p.shape[0]
    X = np.empty((n, 15 if law.integral else 12))
    for i in range(n):
        for j in range(3):
            X[i, j] = p[i, j]
            X[i, 3 + j] = v[i, j]
        for j in range(6):
            X[i, 6 + j] = zeta[i, j]
    if law.integral:
        for i in range(n):
            for j in range(3):
                X[i, 12 + j] = state.error_integral[i, j]
    u_star = np.empty((n, 3))
    affine_policy(u_star, X, law.lin, law.const)
    hover_ff = law.hover_ff
    for i in range(n):
        u_star[i, 2] += law.hover[i]
    add_reference_feedforward(u_star, zeta, law.reference)
    if law.feedforward and compensated:
        for i in range(n):
            for j in range(3):
                u_star[i, j] = u_star[i, j] - hover_ff[i, j]
    _compensate(u_p, u_star, comp, hat, sigma)
    if law.feedforward and compensated:
        for i in range(n):
            for j in range(3):
                u_p[i, j] = hover_ff[i, j] + u_p[i, j]
    z_low, z_high, tan_tilt, u_max = law.z_low, law.z_high, law.tan_tilt, law.u_max
    for i in range(n):
        limited[i] = False
        if law.limit:  # vertical priority: z in range, then the horizontal part scaled down, direction kept
            ux, uy, uz, was_limited = limit_thrust_of(u_p[i, 0], u_p[i, 1], u_p[i, 2], z_low, z_high, tan_tilt, u_max)
            if was_limited:
                limited[i] = True
                u_p[i, 0], u_p[i, 1], u_p[i, 2] = ux, uy, uz
                if compensated:  # anti-windup (Compensator.hold): keep the estimate the law used
                    for k in range(hat.used.shape[1]):
                        hat.next[i, k] = hat.used[i, k]
        if law.integral and not limited[i]:  # ∫e takes its step; anti-windup: it holds while the limit acts
            for j in range(3):
                state.error_integral[i, j] += law.period * (p[i, j] - zeta[i, j])
        if law.exact:
            u_z[i], phi_r, theta_r = exact_reference_of(u_p[i, 0], u_p[i, 1], u_p[i, 2], euler[i, 2])
        else:
            u_z[i], phi_r, theta_r = paper_reference_of(u_p[i, 0], u_p[i, 1], u_p[i, 2], euler[i, 0], euler[i, 1], euler[i, 2])
        if law.slew:  # along the straight line in (φ_r, θ_r), which keeps the tilt limit (convex there)
            d0, d1 = phi_r - euler_ref[i, 0], theta_r - euler_ref[i, 1]
            f = min(1.0, law.slew_step / max(math.sqrt(d0 * d0 + d1 * d1), 1e-300))
            phi_r = euler_ref[i, 0] + d0 * f
            theta_r = euler_ref[i, 1] + d1 * f
        new0, new1, new2 = phi_r, theta_r, law.yaw_ref
        if first:
            euler_ref_rate[i, 0] = euler_ref_rate[i, 1] = euler_ref_rate[i, 2] = 0.0
        else:
            euler_ref_rate[i, 0] = (new0 - euler_ref[i, 0]) / law.period
            euler_ref_rate[i, 1] = (new1 - euler_ref[i, 1]) / law.period
            euler_ref_rate[i, 2] = (new2 - euler_ref[i, 2]) / law.period
        euler_ref[i, 0], euler_ref[i, 1], euler_ref[i, 2] = new0, new1, new2


@compiled
def attitude_chain(law, hat, u_tau, commands, delivered, v, euler, rate, euler_ref, euler_ref_rate, u_z, sigma):
    """One attitude-loop step for the team, in place: ``u_τ`` (N, 3), and ``ω̄²`` (N, 4) by (4) if ``law.allocate``.

    ``law`` is an :class:`.formation_plan.AttitudeLaw`, ``hat`` the compensator's
    :class:`.formation_plan.Estimate` and ``sigma`` its σ(t).  ``Θ`` is taken within ±π of
    ``Θ_r`` (:func:`.tracking.angles_near`); the policy is :func:`.kernels.affine_policy` on
    ``X_Θ = [Θ; dΘ; Θ_r; dΘ_r]``, or with ``law.actuated`` on ``[Θ; dΘ; Θ_r; dΘ_r; τ_d]``: the
    delivered input ``τ_d`` first takes its step through the lag with the ``u_τ`` held since the
    last step (the buffer's value on entry), ``τ_d ← u_τ + (τ_d − u_τ) e^{−period/T}``.  With
    ``law.velocity`` the heading-frame velocity ``v_h`` of ``v`` (:func:`.kinematics.heading_velocity_into`)
    comes last.
    """
    n = euler.shape[0]
    base = 15 if law.actuated else 12
    width = base + 3 if law.velocity else base
    X = np.empty((n, width))
    for i in range(n):
        for j in range(3):
            r = euler_ref[i, j]
            X[i, j] = near(euler[i, j], r)
            X[i, 3 + j] = rate[i, j]
            X[i, 6 + j] = r
            X[i, 9 + j] = euler_ref_rate[i, j]
    if law.actuated:
        for i in range(n):
            for j in range(3):
                delivered[i, j] = u_tau[i, j] + (delivered[i, j] - u_tau[i, j]) * law.decay
                X[i, 12 + j] = delivered[i, j]
    if law.velocity:
        v_h = np.empty((n, 3))
        heading_velocity_into(v_h, v, euler)
        for i in range(n):
            for j in range(3):
                X[i, base + j] = v_h[i, j]
    u_star = np.empty((n, 3))
    affine_policy(u_star, X, law.lin, law.const)
    _compensate(u_tau, u_star, law.compensation, hat, sigma)
    if law.allocate:
        allocate_into(commands, u_tau, u_z, law.g_inv)


@compiled
def effectiveness_chain(law, state, commands, v, euler, rate, u_tau, u_z, have_previous, samples, t):
    """The ``realloc`` step for the team, in place; True when the fault-aware allocation was attainable.

    ``law`` is an :class:`.formation_plan.EffectivenessLaw`, ``state`` an
    :class:`.formation_plan.EffectivenessState`.  With the interval since the last step
    (``have_previous``): outputs ``y`` and weights (:func:`.kernels.measured_outputs_into`), one
    RLS sample with the commands ``applied`` over it (with ``law.lagged``, their mean delivered value
    through the identified lag, ``delivered_mean``) (:func:`.kernels.rls_update`, ``samples`` the
    count after it), and the detector (:func:`.kernels.detector_update`) at time ``t`` on
    ``ρ̂ + confidence_sigmas · sqrt(max(σ̂², 1) P_jj / (1 + λ))``
    (:attr:`.effectiveness.EffectivenessEstimator.confidence`).  The measurement is then kept
    (``*_prev``).  Commands: ``G_m⁻¹ [u_τ; u_z]`` when not ``reallocate``; else
    ``w = (G_m⁻¹ v) / ρ̂`` when every ``ρ̂ > 0`` and ``lo ≤ w ≤ hi`` (the attainable case of
    :func:`.fault_allocation.allocate_with_effectiveness`) — otherwise False is returned,
    ``commands`` and ``applied`` are left to the caller.  ``applied`` = commands clipped to ``[lo, hi]``.
    """
    n = v.shape[0]
    s = state
    rho, P, lo, hi = s.rho, s.P, law.lo, law.hi
    if have_previous:
        measured_outputs_into(s.y, s.weight, s.v_prev, v, s.euler_prev, euler, s.rate_prev, rate, law.dt, law.gravity, law.rate_scale)
        used = s.applied
        if law.lagged:  # what the lagging rotors delivered over the interval, on average
            used = s.delivered_mean
            for i in range(n):
                for j in range(4):
                    u = s.applied[i, j]
                    used[i, j] = u + (s.delivered[i, j] - u) * law.fraction
                    s.delivered[i, j] = u + (s.delivered[i, j] - u) * law.decay
        rls_update(
            rho, P, s.resid_var, law.Bw, law.cw, law.sigma, s.y, used, s.weight, samples, law.lam, law.rho_min,
            law.rho_max, law.p_min, law.p_max,
        )  # fmt: skip
        detect(law, s, t)  # the threshold on the upper confidence level, or the CUSUM test
    for i in range(n):
        for j in range(3):
            s.v_prev[i, j] = v[i, j]
            s.euler_prev[i, j] = euler[i, j]
            s.rate_prev[i, j] = rate[i, j]
    allocate_into(commands, u_tau, u_z, law.g_inv)
    if law.reallocate:
        for i in range(n):
            for j in range(4):
                if not (rho[i, j] > 0.0):
                    return False
        for i in range(n):
            for j in range(4):
                w = commands[i, j] / rho[i, j]
                if not (w >= lo and w <= hi):  # NaN fails too: the full allocation then
                    return False
                commands[i, j] = w
    applied = s.applied
    for i in range(n):
        for j in range(4):
            applied[i, j] = min(max(commands[i, j], lo), hi)
    return True


@compiled
def position_attitude_step(plan, p, v, euler, rate, zeta, k, sigma_position, sigma_attitude):
    """Attitude step ``k`` of a controller without the estimator, in place (and the first part of
    :func:`formation_step`): the position chain on its steps, then the attitude chain.

    ``plan`` is the controller's :class:`.formation_plan.StepPlan`; ``p, v, euler, rate`` the
    measurement, ``zeta`` (N, 6) the observer state ς; ``sigma_position``, ``sigma_attitude`` σ(t)
    of the two compensators at this step.  Kept apart from :func:`formation_step` so that such a
    controller's step is not handed the estimator's stand-in arrays: numba counts a reference to
    every array of its arguments on entry and exit, each an atomic instruction.
    """
    out = plan.out
    if k % plan.position_every == 0:
        position_chain(plan.position, out, plan.position_hat, p, v, zeta, euler, sigma_position, k == 0)
    attitude_chain(
        plan.attitude, plan.attitude_hat, plan.u_tau, plan.commands, plan.delivered, v, euler, rate, out.euler_ref,
        out.euler_ref_rate, out.u_z, sigma_attitude,
    )  # fmt: skip


@compiled
def formation_step(plan, law, state, p, v, euler, rate, zeta, k, t, sigma_position, sigma_attitude, samples):
    """Attitude step ``k`` (time ``t``) of a controller with the estimator, in place.

    :func:`position_attitude_step`, then :func:`effectiveness_chain` with ``law`` and ``state``
    (an interval lies behind for ``k > 0``; ``samples`` the estimator's count after this step).
    Returns False when the fault-aware allocation was not attainable (the caller then allocates).
    """
    position_attitude_step(plan, p, v, euler, rate, zeta, k, sigma_position, sigma_attitude)
    return effectiveness_chain(law, state, plan.commands, v, euler, rate, plan.u_tau, plan.out.u_z, k > 0, samples, t)


@compiled
def advance_observer(zeta, observer, leader):
    """One period of observer (9) in place, as :class:`.formation_plan.ObserverPlan` ``observer``
    holds it: :func:`.network_observer.network_advance` over a network, else exact,
    :func:`.kernels.observer_factored_advance` or :func:`.kernels.observer_dense_step`."""
    if observer.is_networked:
        network_advance(zeta, observer.network, leader)
    elif observer.is_factored:
        f = observer.factored
        observer_factored_advance(f.indptr, f.indices, f.data, f.leader, f.constant, zeta, leader)
    else:
        zeta[:, :] = observer_dense_step(observer.dense.transition, observer.dense.stacked, zeta, leader)
