"""Compiled per-step kernels of the estimators (numba, loops over the team), and where every kernel lives.

The controller runs these at every attitude step (200 Hz on the paper scenario).  Written as
batched numpy they are a few dozen tiny array operations each, and on small teams numpy's
per-call overhead (≈ 1 µs a call) is the whole cost: about 1 ms per step for the estimator
alone.  Here each is one compiled call whose cost is the arithmetic.

Here: the measured outputs and the forgetting RLS of :mod:`.effectiveness`, the fault
detector's flags (:class:`.detectors.FaultDetector`) and the exact observer periods of
:mod:`.observer`.  Each law's kernel lives with the law and is named here too, for the compiled
chains (:mod:`.formation_kernels`): compensation (14)/(15), (22)/(23) in :mod:`.ftc`, the affine
policy in :mod:`.policy`, allocation (4) in :mod:`.allocation`, the attitude references and the
thrust-vector limit in :mod:`.attitude_reference`, angle wrapping in :mod:`.angles`, ``R(Θ) e3``
and ``W(Θ)`` in :mod:`.kinematics`.  The tests check the kernels against independent formulas
(``tests/oracles/``) and closed-form answers (weighted least squares, scipy's rotations).
Compiled on first use and cached on disk (:func:`.jit.compiled`): importing this module compiles
nothing.  Model-free: data arrays in, data arrays out.
"""

from __future__ import annotations

import math

import numpy as np

from .allocation import allocate_into
from .angles import near, wrap
from .attitude_reference import exact_reference_of, limit_thrust_of, paper_reference_of
from .ftc import bound_compensation, bound_law, bound_rate, signed_compensation
from .inlined import inlined
from .jit import compiled
from .kinematics import body_rate_of, thrust_axis_of
from .policy import affine_policy

__all__ = [
    "as_float64",
    "measured_outputs_into",
    "rls_update",
    "detector_update",
    "confidence_of",
    "confidence_into",
    "observer_dense_step",
    "observer_factored_step",
    "observer_factored_advance",
    # the laws' kernels, defined with their laws
    "bound_compensation",
    "bound_law",
    "bound_rate",
    "signed_compensation",
    "affine_policy",
    "allocate_into",
    "exact_reference_of",
    "paper_reference_of",
    "limit_thrust_of",
    "near",
    "wrap",
    "body_rate_of",
    "thrust_axis_of",
]


def as_float64(a) -> np.ndarray:
    """``a`` as a float64 array for the kernels, without a copy when it is one (any strides: they index, they do not copy)."""
    return a if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, dtype=float)


@compiled
def measured_outputs_into(out, rate_weight, v_prev, v, euler_prev, euler, rate_prev, rate, dt, gravity, rate_scale):
    """Outputs ``y = [f, ω̇]`` of one interval, ``(N, 4)``, and the sample weights, ``(N,)``, in place.

    ``f = ((v − v_prev)/dt + g e3)·R(Θ_mid) e3`` and ``ω̇ = (W(Θ)dΘ − W(Θ_prev)dΘ_prev)/dt``
    (see :func:`.effectiveness.measured_outputs`); ``rate_weight = 1 / (1 + |W(Θ)dΘ|² / rate_scale²)``
    (pass ``rate_scale = inf`` for weights of 1).
    """
    n = v.shape[0]
    for i in range(n):
        ax = (v[i, 0] - v_prev[i, 0]) / dt
        ay = (v[i, 1] - v_prev[i, 1]) / dt
        az = (v[i, 2] - v_prev[i, 2]) / dt + gravity
        mid0 = euler_prev[i, 0] + 0.5 * wrap(euler[i, 0] - euler_prev[i, 0])
        mid1 = euler_prev[i, 1] + 0.5 * wrap(euler[i, 1] - euler_prev[i, 1])
        mid2 = euler_prev[i, 2] + 0.5 * wrap(euler[i, 2] - euler_prev[i, 2])
        t0, t1, t2 = thrust_axis_of(mid0, mid1, mid2)
        out[i, 0] = ax * t0 + ay * t1 + az * t2
        px, py, pz = body_rate_of(euler_prev[i, 0], euler_prev[i, 1], rate_prev[i, 0], rate_prev[i, 1], rate_prev[i, 2])
        wx, wy, wz = body_rate_of(euler[i, 0], euler[i, 1], rate[i, 0], rate[i, 1], rate[i, 2])
        out[i, 1] = (wx - px) / dt
        out[i, 2] = (wy - py) / dt
        out[i, 3] = (wz - pz) / dt
        rate_weight[i] = 1.0 / (1.0 + (wx * wx + wy * wy + wz * wz) / (rate_scale * rate_scale))


@compiled
def _solve_small(A, B):
    """Solve ``A X = B`` in place (``B`` becomes ``X``) by Gaussian elimination with partial pivoting.

    For the 4 × 4 systems of one RLS sample: LAPACK's ``gesv`` does the same elimination, but
    through a call whose overhead is several times the arithmetic.  ``A`` is overwritten.
    """
    n, k = B.shape
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for j in range(n):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            for j in range(k):
                B[c, j], B[p, j] = B[p, j], B[c, j]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for j in range(c + 1, n):
                A[r, j] -= f * A[c, j]
            for j in range(k):
                B[r, j] -= f * B[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(k):
            acc = B[c, j]
            for r in range(c + 1, n):
                acc -= A[c, r] * B[r, j]
            B[c, j] = acc / A[c, c]


@compiled
def rls_update(rho, P, resid_var, Bw, cw, sigma, y, u, weight, samples, lam, rho_min, rho_max, p_min, p_max):
    """One forgetting-RLS sample for every quadrotor, in place (:meth:`.EffectivenessEstimator.update`).

    Per quadrotor, with ``M̃ = w diag(σ)⁻¹ B diag(u)`` and ``e = w (y/σ − c̃ − M̃ ρ̂)``::

        S = λ I + M̃ P M̃ᵀ,  ρ̂ += (M̃P)ᵀ S⁻¹ e,  P ← sym((P − (M̃P)ᵀ S⁻¹ M̃P) / λ),

    then the eigenvalues of P are clipped to ``[p_min, p_max]`` where the trace exceeds
    ``p_max`` (or always when ``p_min > 0``), the residual variance is updated from the
    normalised innovation ``eᵀ (I + M̃PM̃ᵀ/(1 + λ))⁻¹ e / 4`` with the running weight of
    ``samples`` (the count *after* this sample), and ρ̂ is clipped to ``[rho_min, rho_max]``.
    """
    n = rho.shape[0]
    Mw = np.empty((4, 4))
    MP = np.empty((4, 4))
    S = np.empty((4, 4))
    rhs = np.empty((4, 5))
    e = np.empty(4)
    ew = max(1.0 - lam, 1.0 / (samples + 1))
    for q in range(n):
        w = weight[q]
        for i in range(4):
            acc = y[q, i] / sigma[q, i] - cw[q, i]
            for j in range(4):
                Mw[i, j] = Bw[q, i, j] * u[q, j]
                acc -= Mw[i, j] * rho[q, j]
            e[i] = acc * w
            for j in range(4):
                Mw[i, j] *= w
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for k in range(4):
                    acc += Mw[i, k] * P[q, k, j]
                MP[i, j] = acc
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for k in range(4):
                    acc += MP[i, k] * Mw[j, k]
                S[i, j] = acc  # M̃ P M̃ᵀ for now
        A = S.copy()
        for i in range(4):
            A[i, i] += lam
            for j in range(4):
                rhs[i, j] = MP[i, j]
            rhs[i, 4] = e[i]
        _solve_small(A, rhs)
        sol = rhs
        for j in range(4):
            acc = 0.0
            for i in range(4):
                acc += MP[i, j] * sol[i, 4]
            rho[q, j] += acc
        Pn = np.empty((4, 4))
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for k in range(4):
                    acc += MP[k, i] * sol[k, j]
                Pn[i, j] = (P[q, i, j] - acc) / lam
        trace = 0.0
        for i in range(4):
            trace += Pn[i, i]
            for j in range(i + 1, 4):
                s = 0.5 * (Pn[i, j] + Pn[j, i])
                Pn[i, j] = s
                Pn[j, i] = s
        # the eigenvalue ceiling: λ_max ≤ trace, so nothing can exceed p_max where the trace does not
        if p_min > 0 or trace > p_max:
            ev, V = np.linalg.eigh(Pn)
            for k in range(4):
                ev[k] = min(max(ev[k], p_min), p_max)
            for i in range(4):
                for j in range(4):
                    acc = 0.0
                    for k in range(4):
                        acc += V[i, k] * ev[k] * V[j, k]
                    Pn[i, j] = acc
        for i in range(4):
            for j in range(4):
                P[q, i, j] = Pn[i, j]
        # normalised innovation squared against I + M̃PM̃ᵀ/(1 + λ)
        for i in range(4):
            for j in range(4):
                A[i, j] = S[i, j] / (1.0 + lam)
            A[i, i] += 1.0
        z = np.empty((4, 1))
        for i in range(4):
            z[i, 0] = e[i]
        _solve_small(A, z)
        nis = 0.0
        for i in range(4):
            nis += e[i] * z[i, 0]
        resid_var[q] = (1.0 - ew) * resid_var[q] + ew * (nis / 4.0)
        for j in range(4):
            rho[q, j] = min(max(rho[q, j], rho_min), rho_max)


@inlined
def confidence_of(p_jj, resid_var, lam):
    """Standard error of one ρ̂_j, ``sqrt(P_jj max(σ̂², 1) / (1 + λ))`` (:attr:`.EffectivenessEstimator.confidence`)."""
    return math.sqrt(p_jj * max(resid_var, 1.0) / (1.0 + lam))


@compiled
def confidence_into(out, P, resid_var, lam):
    """:func:`confidence_of` of every quadrotor and rotor, ``(N, 4)``, in place."""
    for i in range(P.shape[0]):
        for j in range(4):
            out[i, j] = confidence_of(P[i, j, j], resid_var[i], lam)


@compiled
def detector_update(flags, below_since, first, t, level, raise_level, clear_level, dwell):
    """Dwell-and-hysteresis fault flags, in place (:meth:`.FaultDetector.update`).

    A rotor below ``raise_level`` since ``t_b`` is flagged once ``t − t_b ≥ dwell`` (less a
    round-off allowance of ``1e−9·max(1, dwell)``); a flag clears above ``clear_level``; the
    first raise time is kept (NaN until then).
    """
    tol = dwell - 1e-9 * max(1.0, dwell)
    n = flags.shape[0]
    for q in range(n):
        for j in range(4):
            x = level[q, j]
            below = x < raise_level
            if below:
                if math.isnan(below_since[q, j]):
                    below_since[q, j] = t
            else:
                below_since[q, j] = np.nan
            held = below and (t - below_since[q, j] >= tol)
            if held and not flags[q, j] and math.isnan(first[q, j]):
                first[q, j] = t
            flags[q, j] = (flags[q, j] or held) and not (x > clear_level)


@compiled
def _stack_observer_input(stacked, zeta, leader):
    """``stacked[:6N] = ς`` (row by row), ``stacked[6N:6N+6] = x_p0``; the last entry (the 1) is left as it is."""
    n = zeta.shape[0]
    for i in range(n):
        for j in range(6):
            stacked[6 * i + j] = zeta[i, j]
    for j in range(6):
        stacked[6 * n + j] = leader[j]


@compiled
def observer_dense_step(transition, stacked, zeta, leader):
    """One exact observer period: ``T [ς; x_p0; 1]`` as a new ``(N, 6)`` array (``stacked`` is the work buffer).

    The product is BLAS's ``gemv`` (``np.dot``), as numpy's ``T @ z`` is.
    """
    _stack_observer_input(stacked, zeta, leader)
    return np.dot(transition, stacked).reshape((zeta.shape[0], 6))


@compiled
def _factored_rows(indptr, indices, data, leader_map, constant, shifted, leader, out):
    """``out = E_N shifted E_6ᵀ + 1 (E_6 x_p0)ᵀ + H`` for ``shifted = ς − 1 x_p0ᵀ`` (N, 6); ``out`` may be ``ς``.

    Each row of ``E_N shifted`` keeps its six sums apart (six independent chains, not one), in
    the order of the row's entries; then ``H_i + E_6 x_p0`` plus ``E_6`` times that row.
    """
    n = shifted.shape[0]
    m0 = m1 = m2 = m3 = m4 = m5 = 0.0
    for b in range(6):
        m0 += leader_map[0, b] * leader[b]
        m1 += leader_map[1, b] * leader[b]
        m2 += leader_map[2, b] * leader[b]
        m3 += leader_map[3, b] * leader[b]
        m4 += leader_map[4, b] * leader[b]
        m5 += leader_map[5, b] * leader[b]
    moved = (m0, m1, m2, m3, m4, m5)
    start = np.int64(indptr[0])
    for i in range(n):
        stop = np.int64(indptr[i + 1])
        r0 = r1 = r2 = r3 = r4 = r5 = 0.0
        for k in range(start, stop):
            j = np.uint64(indices[k])
            e = data[k]
            r0 += e * shifted[j, 0]
            r1 += e * shifted[j, 1]
            r2 += e * shifted[j, 2]
            r3 += e * shifted[j, 3]
            r4 += e * shifted[j, 4]
            r5 += e * shifted[j, 5]
        start = stop
        for a in range(6):
            acc = constant[i, a] + moved[a]
            acc += leader_map[a, 0] * r0
            acc += leader_map[a, 1] * r1
            acc += leader_map[a, 2] * r2
            acc += leader_map[a, 3] * r3
            acc += leader_map[a, 4] * r4
            acc += leader_map[a, 5] * r5
            out[i, a] = acc


@compiled
def _shifted(zeta, leader):
    """``ς − 1 x_p0ᵀ``, a new ``(N, 6)`` array."""
    n = zeta.shape[0]
    shifted = np.empty((n, 6))
    for i in range(n):
        for a in range(6):
            shifted[i, a] = zeta[i, a] - leader[a]
    return shifted


@compiled
def observer_factored_step(indptr, indices, data, leader_map, constant, zeta, leader):
    """One observer period of :class:`.observer.FactoredTransition`, a new ``(N, 6)`` array::

        ς⁺ = E_N (ς − 1 x_p0ᵀ) E_6ᵀ + 1 (E_6 x_p0)ᵀ + H

    ``E_N`` in compressed sparse rows (``indptr, indices, data``), ``E_6`` = ``leader_map``
    (6, 6), ``H`` = ``constant`` (N, 6) (:func:`_factored_rows`).
    """
    out = np.empty((zeta.shape[0], 6))
    _factored_rows(indptr, indices, data, leader_map, constant, _shifted(zeta, leader), leader, out)
    return out


@compiled
def observer_factored_advance(indptr, indices, data, leader_map, constant, zeta, leader):
    """:func:`observer_factored_step` written into ``zeta`` itself (every row reads the shifted copy)."""
    _factored_rows(indptr, indices, data, leader_map, constant, _shifted(zeta, leader), leader, zeta)
