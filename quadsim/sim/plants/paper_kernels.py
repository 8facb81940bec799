"""Numba kernels of the paper plant: eqs (6)-(8) integrated by RK4 for a whole team, and its sanity test.

:class:`~quadsim.sim.plants.paper_plant.PaperPlant` calls :func:`rk4_advance` once per
``step(commands, n_steps)``: it clips the held rotor commands, forms the faulty inputs of
eq. (8), and advances every quadrotor ``n_steps`` fixed RK4 steps without allocating.  This is
the plant's one implementation of its step; the tests hold it to a numpy oracle of the same
equations (``tests/oracles/paper_plant.py``, with
``coriolis_force_trig`` of ``tests/oracles/coriolis.py``), which agrees to round-off except the
exact model's 3×3 solve (closed form here, LU there; ``tests/test_paper_kernels.py`` states the
floor).

Nothing here is compiled at import: each kernel is compiled (or loaded from numba's on-disk
cache) on its first call, once per process, for the one signature the plant passes
(C-contiguous float64 arrays, an int64 step count, a boolean model flag).  The kernels go
through :func:`quadsim.controllers.jit.compiled`: numba caches in ``$NUMBA_CACHE_DIR`` if
set, else in ``__pycache__`` beside this file, else (a read-only install) in the user-wide
``~/.cache/numba``; with none writable they compile in memory in each process.

State layout: ``x`` is ``(N, 12)``, each row ``[p, ṗ, Θ, dΘ]`` with ZYX ``Θ = [φ, θ, ψ]``.
"""

from __future__ import annotations

import math

import numpy as np

from quadsim.controllers.jit import compiled

#: Layout of the ``params`` vector of :func:`rk4_advance`.
PARAM_NAMES = (
    "timestep", "b_p", "gravity", "I_xx", "I_yy", "I_zz",
    "gain_phi", "gain_theta", "gain_psi", "rotor_low", "rotor_high", "clip",
)  # fmt: skip
#: Rows of the work buffer :func:`rk4_advance` needs: the state, four slopes and one stage.
WORK_ROWS = 6


def pack_params(timestep, b_p, gravity, inertia, input_gain, rotor_range) -> np.ndarray:
    """The ``params`` vector of :func:`rk4_advance`, in the order of :data:`PARAM_NAMES`.

    Parameters
    ----------
    timestep : RK4 step h [s]
    b_p : position input gain of eq. (6)
    gravity : g [m/s²]
    inertia : ``(I_xx, I_yy, I_zz)`` [kg m²]
    input_gain : (3,) ``b_τ`` (constant model, eq. (6)) or ``diag(k_t k_w, k_t k_w, l_τ)`` (exact model)
    rotor_range : ``(low, high)`` the commands are clipped to, or None for no clipping
    """
    low, high = (0.0, 0.0) if rotor_range is None else rotor_range
    values = [timestep, b_p, gravity, *inertia, *input_gain, low, high, 0.0 if rotor_range is None else 1.0]
    return np.array(values, dtype=float)


@compiled
def coriolis_force_one(sf, cf, st, ct, dphi, dth, dpsi, Ixx, Iyy, Izz):
    """``C(Θ, dΘ) dΘ`` of eq. (1) for one quadrotor (docs/paper-notes.md §7), a 3-tuple.

    The same expressions, in the same order, as
    ``coriolis_force_trig`` of ``tests/oracles/coriolis.py``: with ``D = I_yy − I_zz``,
    ``E = I_xx − I_yy sφ² − I_zz cφ²``, ``A± = cθ (D cos 2φ ± I_xx)``::

        (C dΘ)₁ = D sφcφ (θ̇² − ψ̇² cθ²) − A₊ θ̇ψ̇
        (C dΘ)₂ = A₊ φ̇ψ̇ − 2D sφcφ φ̇θ̇ − E sθcθ ψ̇²
        (C dΘ)₃ = 2D sφcφ cθ² φ̇ψ̇ + A₋ φ̇θ̇ − D sφcφ sθ θ̇² + 2E sθcθ θ̇ψ̇

    Parameters
    ----------
    sf, cf, st, ct : ``sin φ, cos φ, sin θ, cos θ``
    dphi, dth, dpsi : Euler-angle rates [rad/s]
    Ixx, Iyy, Izz : principal moments [kg m²]
    """
    D = Iyy - Izz
    sf2, cf2 = sf * sf, cf * cf
    Dsc = D * sf * cf
    Dcos2 = D * (cf2 - sf2)
    ct2 = ct * ct
    Estct = (Ixx - Iyy * sf2 - Izz * cf2) * (st * ct)
    A_plus = ct * (Dcos2 + Ixx)
    A_minus = ct * (Dcos2 - Ixx)
    th_psi = dth * dpsi
    psi2 = dpsi * dpsi
    c0 = Dsc * (dth * dth - psi2 * ct2) - A_plus * th_psi
    c1 = dphi * (A_plus * dpsi - 2.0 * Dsc * dth) - Estct * psi2
    c2 = dphi * (2.0 * Dsc * ct2 * dpsi + A_minus * dth) + dth * (2.0 * Estct * dpsi - Dsc * st * dth)
    return c0, c1, c2


@compiled
def derivative_one(s, thrust_acc, in0, in1, in2, params, exact, out):
    """``dx/dt`` of one quadrotor, eq. (6) with the held faulty inputs of (8), into ``out`` (12,).

    Translation, eqs (5)-(6): ``p̈ = b_p R(Θ) e3 u_z − g e3`` with ``R e3`` of
    docs/paper-notes.md §3.  Rotation, eq. (6) with constant ``J_Θ = diag(I)`` (E15)::

        Θ̈ = b_τ ⊙ u_τ − J_Θ⁻¹ C(Θ, dΘ) dΘ

    or, ``exact``, the rigid body of docs/paper-notes.md §7, ``J(Θ) Θ̈ = Wᵀ τ − C dΘ`` with
    ``J(Θ) = Wᵀ I W``.  Its 3×3 solve is done in closed form,
    ``Θ̈ = W⁻¹ I⁻¹ (τ − W⁻ᵀ C dΘ)``, with ``W`` of §3 (``det W = cos θ``)::

        y = W⁻ᵀ c :  y₁ = c₁,  a = (c₃ + sθ c₁) / cθ,  y₂ = cφ c₂ + sφ a,  y₃ = −sφ c₂ + cφ a
        ω̇ = I⁻¹ (τ − y),  Θ̈₃ = (sφ ω̇₂ + cφ ω̇₃) / cθ,  Θ̈₁ = ω̇₁ + sθ Θ̈₃,  Θ̈₂ = cφ ω̇₂ − sφ ω̇₃

    Parameters
    ----------
    s : (12,) the state ``[p, ṗ, Θ, dΘ]``
    thrust_acc : ``b_p u_z`` [m/s²]
    in0, in1, in2 : ``b_τ ⊙ u_τ`` [rad/s²] (constant model) or ``τ_body`` [N m] (exact model)
    params : the vector of :func:`pack_params`
    exact : whether to use ``J(Θ)`` (True) or the constant ``J_Θ`` (False)
    out : (12,) written with ``dx/dt``
    """
    gravity, Ixx, Iyy, Izz = params[2], params[3], params[4], params[5]
    sf, cf = math.sin(s[6]), math.cos(s[6])
    st, ct = math.sin(s[7]), math.cos(s[7])
    ss, cs = math.sin(s[8]), math.cos(s[8])
    dphi, dth, dpsi = s[9], s[10], s[11]
    out[0], out[1], out[2] = s[3], s[4], s[5]
    tilt = thrust_acc * st * cf
    side = thrust_acc * sf
    out[3] = cs * tilt + ss * side
    out[4] = ss * tilt - cs * side
    out[5] = thrust_acc * ct * cf - gravity
    out[6], out[7], out[8] = dphi, dth, dpsi
    c0, c1, c2 = coriolis_force_one(sf, cf, st, ct, dphi, dth, dpsi, Ixx, Iyy, Izz)
    if exact:
        a = (c2 + st * c0) / ct
        w0 = (in0 - c0) / Ixx
        w1 = (in1 - (cf * c1 + sf * a)) / Iyy
        w2 = (in2 - (cf * a - sf * c1)) / Izz
        psi_acc = (sf * w1 + cf * w2) / ct
        out[9] = w0 + st * psi_acc
        out[10] = cf * w1 - sf * w2
        out[11] = psi_acc
    else:
        out[9] = in0 - c0 * (1.0 / Ixx)
        out[10] = in1 - c1 * (1.0 / Iyy)
        out[11] = in2 - c2 * (1.0 / Izz)


@compiled
def _clip(value, low, high):
    """``min(max(value, low), high)`` as ``np.clip`` computes it (a nan stays nan)."""
    value = low if value < low else value
    return high if value > high else value


@compiled
def rk4_advance(x, allocation, commands, params, n_steps, exact, work):
    """Advance the team ``n_steps`` RK4 steps in place, rotor commands held (eqs (4), (6)-(8)).

    The delivered inputs are ``u = G_m K_ρ clip(ω̄²)`` (eq. (8), ``allocation = G_m K_ρ``),
    ``b_p u_z`` and ``gain ⊙ u_τ`` (eq. (6)); then, per quadrotor (their dynamics do not
    couple), the classical RK4 step ``x ← x + h/6 (k₁ + 2 (k₂ + k₃) + k₄)``.

    Parameters
    ----------
    x : (N, 12) team state, overwritten
    allocation : (N, 4, 4) ``G_m K_ρ``
    commands : (N, 4) rotor commands ω̄²
    params : the vector of :func:`pack_params`
    n_steps : number of RK4 steps
    exact : attitude model, as in :func:`derivative_one`
    work : (:data:`WORK_ROWS`, 12) scratch, overwritten
    """
    h = params[0]
    half_h = 0.5 * h
    sixth_h = h / 6.0
    b_p = params[1]
    g0, g1, g2 = params[6], params[7], params[8]
    low, high, clip = params[9], params[10], params[11] != 0.0
    s, k1, k2, k3, k4, stage = work[0], work[1], work[2], work[3], work[4], work[5]
    for i in range(x.shape[0]):
        c0, c1, c2, c3 = commands[i, 0], commands[i, 1], commands[i, 2], commands[i, 3]
        if clip:
            c0, c1, c2, c3 = _clip(c0, low, high), _clip(c1, low, high), _clip(c2, low, high), _clip(c3, low, high)
        a = allocation[i]
        # u = G_m K_ρ ω̄², summed (0 + 2) + (1 + 3) as np.einsum does for C-contiguous commands (two SIMD lanes)
        u0 = (a[0, 0] * c0 + a[0, 2] * c2) + (a[0, 1] * c1 + a[0, 3] * c3)
        u1 = (a[1, 0] * c0 + a[1, 2] * c2) + (a[1, 1] * c1 + a[1, 3] * c3)
        u2 = (a[2, 0] * c0 + a[2, 2] * c2) + (a[2, 1] * c1 + a[2, 3] * c3)
        u3 = (a[3, 0] * c0 + a[3, 2] * c2) + (a[3, 1] * c1 + a[3, 3] * c3)
        thrust_acc = b_p * u3
        in0, in1, in2 = g0 * u0, g1 * u1, g2 * u2
        for m in range(12):
            s[m] = x[i, m]
        for _ in range(n_steps):
            derivative_one(s, thrust_acc, in0, in1, in2, params, exact, k1)
            for m in range(12):
                stage[m] = s[m] + half_h * k1[m]
            derivative_one(stage, thrust_acc, in0, in1, in2, params, exact, k2)
            for m in range(12):
                stage[m] = s[m] + half_h * k2[m]
            derivative_one(stage, thrust_acc, in0, in1, in2, params, exact, k3)
            for m in range(12):
                stage[m] = s[m] + h * k3[m]
            derivative_one(stage, thrust_acc, in0, in1, in2, params, exact, k4)
            for m in range(12):
                s[m] = s[m] + sixth_h * (k1[m] + 2.0 * (k2[m] + k3[m]) + k4[m])
        for m in range(12):
            x[i, m] = s[m]


@compiled
def first_unsure_quad(x, max_position, max_speed, max_rate, pitch_limit):
    """Index of the first quadrotor not surely sane, or −1: a sufficient test for ``first_bad_quad``.

    A quadrotor passes when ``|p|² , |ṗ|², |dΘ|²`` are within ``(1 − 1e-9)`` of the squared
    bounds and ``|θ| ≤ pitch_limit`` (non-finite values fail every comparison).  The margin
    covers the summation round-off of :func:`quadsim.sim.plants.base.first_bad_quad`, so a
    team that passes here passes there; on failure that function decides (D9 of
    docs/decisions.md).
    """
    margin = 1.0 - 1e-9
    bp, bv, br = margin * max_position * max_position, margin * max_speed * max_speed, margin * max_rate * max_rate
    for i in range(x.shape[0]):
        sp = x[i, 0] * x[i, 0] + x[i, 1] * x[i, 1] + x[i, 2] * x[i, 2]
        sv = x[i, 3] * x[i, 3] + x[i, 4] * x[i, 4] + x[i, 5] * x[i, 5]
        sr = x[i, 9] * x[i, 9] + x[i, 10] * x[i, 10] + x[i, 11] * x[i, 11]
        if not (sp <= bp and sv <= bv and sr <= br and abs(x[i, 7]) <= pitch_limit):
            return i
    return -1
