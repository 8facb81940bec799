"""Compiled per-step chains of the formation controller (numba, loops over the team).

One call per loop and step instead of a few dozen tiny numpy operations (≈ 1 µs each of
per-call overhead on a small team):

* :func:`position_chain` — position state ``X_p = [p; ṗ; ς]`` (10), affine policy ``u*_p`` plus
  hover (E11), compensation (14)/(15) or the signed practical variant, the flight stack's
  thrust-vector limit with anti-windup, attitude references (17) (exact, E13, or as printed),
  the reference slew limit and the reference rate;
* :func:`attitude_chain` — ``Θ`` wrapped near ``Θ_r``, ``X_Θ = [Θ; dΘ; Θ_r; dΘ_r]`` (18), affine
  policy ``u*_τ``, compensation (22)/(23) or the signed variant, and allocation (4);
* :func:`effectiveness_chain` — the ``realloc`` step: measured outputs, forgetting RLS of ρ̂,
  the upper confidence bound, the fault detector and the attainable case of the fault-aware
  allocation ``ω² = diag(ρ̂)⁻¹ G_m⁻¹ v``;
* :func:`formation_step` and :func:`advance_observer` — the whole controller step from the
  three chains' argument tuples (:meth:`.formation.FormationController.compiled_plan`), for a
  loop that is itself compiled (``quadsim.sim.compiled_loop``); :func:`position_attitude_step`
  is that step for a controller without the estimator.

The numpy functions stay the documentation and the reference: :func:`.attitude_reference.
limit_thrust_vector`, :func:`.attitude_reference.exact_attitude_reference`,
:func:`.attitude_reference.paper_attitude_reference`, :func:`.tracking.angles_near`,
:func:`.ftc.compensated_input`, :func:`.fault_allocation.allocate_with_effectiveness`;
``tests/test_formation_kernels.py`` checks the chains against them.  The arithmetic is written
in the same order as there, and the compensation laws, the policy and the estimator are the
very kernels of :mod:`.kernels`, called from here.  Model-free: arrays in, arrays out.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import compiled
from .kernels import (
    affine_policy,
    allocate_into,
    bound_compensation,
    detector_update,
    measured_outputs_into,
    observer_dense_step,
    observer_factored_advance,
    rls_update,
    signed_compensation,
)

__all__ = [
    "NO_COMPENSATION", "BOUND", "SIGNED", "position_chain", "attitude_chain", "effectiveness_chain", "formation_step",
    "position_attitude_step", "advance_observer",
]  # fmt: skip

#: Compensation kinds of the chains: none, the bound law (14)/(22) with estimator (15)/(23), the signed variant.
NO_COMPENSATION, BOUND, SIGNED = 0, 1, 2

_MIN_THRUST = 1e-6  # as in .attitude_reference


@compiled
def _compensate(out, u_hat_next, u_star, kind, r_diag, u_hat, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max):
    """``out`` = the compensated input of ``u_star`` (a copy of it for ``NO_COMPENSATION``), ``û`` advanced."""
    if kind == BOUND:
        bound_compensation(out, u_hat_next, u_star, r_diag, u_hat, sigma, k_sigma, dt, per_channel, clip_max)
    elif kind == SIGNED:
        signed_compensation(out, u_hat_next, u_star, r_diag, u_hat, k_sigma, leak, dt, u_hat_max)
    else:
        out[:, :] = u_star


@compiled
def position_chain(
    u_p, u_z, euler_ref, euler_ref_rate, u_hat_next, limited,
    p, v, zeta, euler, lin, const, hover, hover_ff, feedforward,
    kind, r_diag, u_hat, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max,
    limit, z_low, z_high, tan_tilt, u_max, exact, yaw_ref, slew, slew_step, first, period,
):  # fmt: skip
    """One position-loop step for the team, in place.

    Parameters
    ----------
    u_p, u_z : out, (N, 3) position input after compensation and limits, (N,) collective ``u_z``
    euler_ref, euler_ref_rate : in/out, (N, 3): ``Θ_r`` of the last step in, the new ``Θ_r`` and
        ``dΘ_r = (Θ_r − Θ_r,prev)/period`` out (zero on the ``first`` step)
    u_hat_next : out, the estimator state after this step (shaped like ``u_hat``)
    limited : out, (N,) bool, where the thrust-vector limit was active
    p, v, zeta, euler : (N, 3), (N, 3), (N, 6) observer state ς, (N, 3) measured ``Θ``
    lin, const : the affine position policy ``v* = X_pᵀ L + c`` (:func:`.kernels.affine_policy`)
    hover, hover_ff : (N,) ``u_h``, (N, 3) the policy at zero plus ``u_h e3`` (E11)
    feedforward : compensate ``u* − hover_ff`` (True) or the whole ``u*`` (False, as (14) writes it)
    kind, r_diag, u_hat, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max : the compensation
        (``kind`` one of :data:`NO_COMPENSATION`, :data:`BOUND`, :data:`SIGNED`; see :mod:`.kernels`)
    limit, z_low, z_high, tan_tilt, u_max : the thrust-vector limit (:func:`.attitude_reference.limit_thrust_vector`)
        with ``z_low = u_min cos(max_tilt)``, ``z_high = u_max``, ``tan_tilt = tan(max_tilt)``
    exact : the exact inversion of (5) (E13), else (17) as printed
    yaw_ref : ψ_r
    slew, slew_step : limit the roll/pitch reference's change to ``slew_step`` per step (along a line)
    first, period : the first step (zero reference rate), the position period [s]
    """
    n = p.shape[0]
    X = np.empty((n, 12))
    for i in range(n):
        for j in range(3):
            X[i, j] = p[i, j]
            X[i, 3 + j] = v[i, j]
        for j in range(6):
            X[i, 6 + j] = zeta[i, j]
    u_star = np.empty((n, 3))
    affine_policy(u_star, X, lin, const)
    for i in range(n):
        u_star[i, 2] += hover[i]
    if feedforward and kind != NO_COMPENSATION:
        for i in range(n):
            for j in range(3):
                u_star[i, j] = u_star[i, j] - hover_ff[i, j]
    _compensate(u_p, u_hat_next, u_star, kind, r_diag, u_hat, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max)
    if feedforward and kind != NO_COMPENSATION:
        for i in range(n):
            for j in range(3):
                u_p[i, j] = hover_ff[i, j] + u_p[i, j]
    for i in range(n):
        limited[i] = False
        if limit:  # vertical priority: z in range, then the horizontal part scaled down, direction kept
            z = min(max(u_p[i, 2], z_low), z_high)
            hx, hy = u_p[i, 0], u_p[i, 1]
            h_norm = math.sqrt(hx * hx + hy * hy)
            h_max = min(z * tan_tilt, math.sqrt(max(u_max * u_max - z * z, 0.0)))
            scale = h_max / max(h_norm, 1e-300) if h_norm > h_max else 1.0
            if scale < 1.0 or z != u_p[i, 2]:
                limited[i] = True
                u_p[i, 0] = hx * scale
                u_p[i, 1] = hy * scale
                u_p[i, 2] = z
                if kind != NO_COMPENSATION:  # anti-windup (Compensator.hold): keep the estimate the law used
                    for k in range(u_hat.shape[1]):
                        u_hat_next[i, k] = u_hat[i, k]
        ux, uy, uz = u_p[i, 0], u_p[i, 1], u_p[i, 2]
        if exact:
            sy, cy = math.sin(euler[i, 2]), math.cos(euler[i, 2])
            u_z[i] = max(math.sqrt(ux * ux + uy * uy + uz * uz), _MIN_THRUST)
            phi_r = math.asin(min(max((ux * sy - uy * cy) / u_z[i], -1.0), 1.0))
            theta_r = math.atan2(ux * cy + uy * sy, uz)
        else:
            phi, theta, psi = euler[i, 0], euler[i, 1], euler[i, 2]
            c = uz / math.cos(theta) / math.cos(phi)
            u_z[i] = _MIN_THRUST if abs(c) < _MIN_THRUST else c
            phi_r = math.asin(min(max((math.cos(phi) * math.sin(theta) * math.sin(psi) - uy / u_z[i]) / math.cos(psi), -1.0), 1.0))
            theta_r = math.asin(min(max((ux / u_z[i] - math.sin(phi) * math.sin(psi)) / math.cos(psi) / math.cos(phi), -1.0), 1.0))
        if slew:  # along the straight line in (φ_r, θ_r), which keeps the tilt limit (convex there)
            d0, d1 = phi_r - euler_ref[i, 0], theta_r - euler_ref[i, 1]
            f = min(1.0, slew_step / max(math.sqrt(d0 * d0 + d1 * d1), 1e-300))
            phi_r = euler_ref[i, 0] + d0 * f
            theta_r = euler_ref[i, 1] + d1 * f
        new0, new1, new2 = phi_r, theta_r, yaw_ref
        if first:
            euler_ref_rate[i, 0] = euler_ref_rate[i, 1] = euler_ref_rate[i, 2] = 0.0
        else:
            euler_ref_rate[i, 0] = (new0 - euler_ref[i, 0]) / period
            euler_ref_rate[i, 1] = (new1 - euler_ref[i, 1]) / period
            euler_ref_rate[i, 2] = (new2 - euler_ref[i, 2]) / period
        euler_ref[i, 0], euler_ref[i, 1], euler_ref[i, 2] = new0, new1, new2


@compiled
def attitude_chain(
    u_tau, commands, euler, rate, euler_ref, euler_ref_rate, lin, const,
    kind, r_diag, u_hat, u_hat_next, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max,
    allocate, u_z, g_inv,
):  # fmt: skip
    """One attitude-loop step for the team, in place: ``u_τ`` (N, 3), and ``ω̄²`` (N, 4) by (4) if ``allocate``.

    ``Θ`` is taken within ±π of ``Θ_r`` (:func:`.tracking.angles_near`); the policy is
    :func:`.kernels.affine_policy` on ``X_Θ = [Θ; dΘ; Θ_r; dΘ_r]``; the compensation arguments are
    those of :func:`position_chain`; ``g_inv`` is ``G_m⁻¹`` of (4).
    """
    n = euler.shape[0]
    two_pi = 2.0 * math.pi
    X = np.empty((n, 12))
    for i in range(n):
        for j in range(3):
            r = euler_ref[i, j]
            wrapped = euler[i, j] - r + math.pi
            if wrapped < 0.0 or wrapped >= two_pi:  # within [0, 2π) the floor-mod returns it unchanged: skip it
                wrapped = wrapped % two_pi
            X[i, j] = r + wrapped - math.pi
            X[i, 3 + j] = rate[i, j]
            X[i, 6 + j] = r
            X[i, 9 + j] = euler_ref_rate[i, j]
    u_star = np.empty((n, 3))
    affine_policy(u_star, X, lin, const)
    _compensate(u_tau, u_hat_next, u_star, kind, r_diag, u_hat, sigma, k_sigma, leak, dt, per_channel, clip_max, u_hat_max)
    if allocate:
        allocate_into(commands, u_tau, u_z, g_inv)


@compiled
def effectiveness_chain(
    commands, applied, y, weight, v_prev, euler_prev, rate_prev, have_previous, v, euler, rate,
    dt, gravity, rate_scale, rho, P, resid_var, Bw, cw, sigma, samples, lam, rho_min, rho_max, p_min, p_max,
    confidence_sigmas, flags, below_since, first, t, raise_level, clear_level, dwell,
    reallocate, u_tau, u_z, g_inv, lo, hi,
):  # fmt: skip
    """The ``realloc`` step for the team, in place; True when the fault-aware allocation was attainable.

    With the interval since the last step (``have_previous``): outputs ``y`` and weights
    (:func:`.kernels.measured_outputs_into`), one RLS sample with the commands ``applied`` over it
    (:func:`.kernels.rls_update`, ``samples`` the count after it), and the detector
    (:func:`.kernels.detector_update`) on ``ρ̂ + confidence_sigmas · sqrt(max(σ̂², 1) P_jj / (1 + λ))``
    (:attr:`.effectiveness.EffectivenessEstimator.confidence`).  The measurement is then kept
    (``*_prev``).  Commands: ``G_m⁻¹ [u_τ; u_z]`` when not ``reallocate``; else
    ``w = (G_m⁻¹ v) / ρ̂`` when every ``ρ̂ > 0`` and ``lo ≤ w ≤ hi`` (the attainable case of
    :func:`.fault_allocation.allocate_with_effectiveness`) — otherwise False is returned,
    ``commands`` and ``applied`` are left to the caller.  ``applied`` = commands clipped to ``[lo, hi]``.
    """
    n = v.shape[0]
    if have_previous:
        measured_outputs_into(y, weight, v_prev, v, euler_prev, euler, rate_prev, rate, dt, gravity, rate_scale)
        rls_update(rho, P, resid_var, Bw, cw, sigma, y, applied, weight, samples, lam, rho_min, rho_max, p_min, p_max)
        level = np.empty((n, 4))
        for i in range(n):
            scale = max(resid_var[i], 1.0)
            for j in range(4):
                level[i, j] = rho[i, j] + confidence_sigmas * math.sqrt(P[i, j, j] * scale / (1.0 + lam))
        detector_update(flags, below_since, first, t, level, raise_level, clear_level, dwell)
    for i in range(n):
        for j in range(3):
            v_prev[i, j] = v[i, j]
            euler_prev[i, j] = euler[i, j]
            rate_prev[i, j] = rate[i, j]
    allocate_into(commands, u_tau, u_z, g_inv)
    if reallocate:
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
    for i in range(n):
        for j in range(4):
            applied[i, j] = min(max(commands[i, j], lo), hi)
    return True


# --------------------------------------------------------------------------- the whole step, for a compiled loop
# The slots of the chains' argument tuples that change from step to step (the rest are constants and
# the buffers the chains update in place), which formation_step sets; numba wants them as literals:
# position_chain: û_next 4, kind 15, û 17, σ 18, first 34; attitude_chain: kind 8, û 10, û_next 11,
# σ 12; effectiveness_chain: have_previous 7, samples 20, t 30.


@compiled
def formation_step(k, t, pos, att, eff, sigma_pos, sigma_att, position_every, samples0):
    """Attitude step ``k`` (time ``t``) of a :class:`.formation.FormationController` with the estimator, in place.

    ``pos``, ``att`` are the argument tuples of :func:`position_chain` and :func:`attitude_chain`,
    ``eff`` that of :func:`effectiveness_chain`, each holding the controller's buffers
    (:meth:`.formation.FormationController.compiled_plan`); the slots that change per step are
    set here: ``σ(t_k)`` from ``sigma_pos``/``sigma_att`` (per step), the first step, and for the
    estimator whether an interval lies behind (``k > 0``) and its sample count ``samples0 + k``.
    Each compensator keeps two buffers, the estimate the law uses (``û``, logged) and the one it
    writes (``û_next``): ``û`` takes ``û_next`` before each of its steps, as
    :meth:`.formation.FormationController._estimate_step` swaps them.  Returns False when the
    fault-aware allocation was not attainable (the caller then allocates, as the controller does).
    A controller without the estimator takes :func:`position_attitude_step` alone.
    """
    position_attitude_step(k, pos, att, sigma_pos, sigma_att, position_every)
    return effectiveness_chain(*(eff[:7] + (k > 0,) + eff[8:20] + (samples0 + k,) + eff[21:30] + (t,) + eff[31:]))


@compiled
def position_attitude_step(k, pos, att, sigma_pos, sigma_att, position_every):
    """The attitude step of a controller without the estimator (and the first part of
    :func:`formation_step`): the position chain on its steps, then the attitude chain.

    Kept apart so that such a controller's loop does not hand the estimator's ~30 stand-in
    arrays to a call every step: numba counts a reference to every array of an argument tuple on
    entry and exit, each an atomic instruction (about 0.3 µs a step for that tuple).
    """
    if k % position_every == 0:
        if pos[15] != NO_COMPENSATION:
            pos[17][:, :] = pos[4]
        position_chain(*(pos[:18] + (sigma_pos[k],) + pos[19:34] + (k == 0,) + pos[35:]))
    if att[8] != NO_COMPENSATION:
        att[10][:, :] = att[11]
    attitude_chain(*(att[:12] + (sigma_att[k],) + att[13:]))


@compiled
def advance_observer(zeta, is_factored, dense, factored, leader):
    """One exact period of observer (9) in place: ``factored = (indptr, indices, data, E_6, H)``
    (:func:`.kernels.observer_factored_advance`) if ``is_factored``, else ``dense = (T, stacked)``
    (:func:`.kernels.observer_dense_step`)."""
    if is_factored:
        observer_factored_advance(factored[0], factored[1], factored[2], factored[3], factored[4], zeta, leader)
    else:
        zeta[:, :] = observer_dense_step(dense[0], dense[1], zeta, leader)
