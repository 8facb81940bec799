"""Effectiveness-aware allocation and the hover margin (controllers/fault_allocation.py).

Reference answers come from elsewhere: ``numpy.linalg.solve`` per quadrotor for the exact
case, ``allocation.allocate`` for ρ = 1, scipy's HiGHS linear programs (one quadrotor at a
time) for every saturated case, and hand arithmetic for the hover margins.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from quadsim.controllers.allocation import G_M, allocate
from quadsim.controllers.fault_allocation import (
    ATTITUDE_SCALED,
    CLIPPED,
    EXACT,
    THRUST_LIMITED,
    YAW_LIMITED,
    allocate_with_effectiveness,
    hover_margin,
)
from scipy.optimize import linprog

#: HiGHS meets its constraints to ~1e-9 relative; the vertex enumeration to ~1e-9 (1 + |d|):
#: on a box of width 10, 1e-6 is a generous common tolerance for LP optima.
LP_TOL = 1e-6


def A_of(rho):
    """G_m diag(ρ) for one quadrotor."""
    return G_M * np.asarray(rho)[None, :]


def lp_extreme(rho, lo, hi, eq_rows, eq_values, objective_row, sense):
    """min (sense=+1) or max (sense=-1) of row `objective_row` of A ω over the box, with
    rows `eq_rows` of A ω fixed to `eq_values`.  One quadrotor, scipy HiGHS."""
    A = A_of(rho)
    res = linprog(sense * A[objective_row], A_eq=A[eq_rows], b_eq=eq_values, bounds=list(zip(lo, hi)), method="highs")
    assert res.status == 0, res.message
    return sense * res.fun


def random_case(rng, n, lo=0.0, hi=10.0, rho_min=0.1):
    rho = rng.uniform(rho_min, 1.0, (n, 4))
    return rho, np.full((n, 4), lo), np.full((n, 4), hi)


# --------------------------------------------------------------------------- attainable demands


def test_exact_inside_the_attainable_set():
    rng = np.random.default_rng(0)
    n = 400
    rho, lo, hi = random_case(rng, n)
    w_true = rng.uniform(0.2, 9.8, (n, 4))
    v = np.einsum("ij,nj->ni", G_M, rho * w_true)
    out = allocate_with_effectiveness(v, rho, lo, hi)
    assert np.all(out.level == EXACT)
    # independent: solve G diag(ρ) ω² = v per quadrotor; ‖(G diag ρ)⁻¹‖ ≤ ‖G⁻¹‖/ρ_min ≈ 10 and
    # |v| ≲ 40, so both sides agree to ~1e-13; 1e-9 is the requested accuracy
    ref = np.array([np.linalg.solve(A_of(rho[i]), v[i]) for i in range(n)])
    np.testing.assert_allclose(out.commands, ref, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,nj->ni", G_M, rho * out.commands), v, atol=1e-9)
    np.testing.assert_allclose(out.achieved, v, atol=1e-9)


def test_healthy_rotors_reproduce_allocate_exactly():
    rng = np.random.default_rng(1)
    n = 300
    v = np.einsum("ij,nj->ni", G_M, rng.uniform(0.0, 1000.0, (n, 4)))
    out = allocate_with_effectiveness(v, np.ones(4), 0.0, 1000.0)
    assert np.all(out.level == EXACT)
    np.testing.assert_array_equal(out.commands, allocate(v[:, :3], v[:, 3]))


# --------------------------------------------------------------------------- saturated demands


def test_yaw_is_given_up_first():
    """Roll, pitch and collective attainable (built from commands inside the box), yaw demand ±50
    far beyond reach: the first three are met exactly and yaw is the extreme attainable one."""
    rng = np.random.default_rng(2)
    n = 60
    rho, lo, hi = random_case(rng, n)
    v = np.einsum("ij,nj->ni", G_M, rho * rng.uniform(2.0, 8.0, (n, 4)))
    y0 = v[:, 2].copy()  # an attainable yaw for these roll/pitch/collective (not always 0 is)
    v[:, 2] = rng.choice([-50.0, 50.0], n)
    out = allocate_with_effectiveness(v, rho, lo, hi)
    assert np.all(out.level == YAW_LIMITED)
    np.testing.assert_allclose(out.achieved[:, [0, 1, 3]], v[:, [0, 1, 3]], atol=1e-9)
    # yaw moved from y0 towards the demand, not reaching it
    assert np.all((out.achieved[:, 2] - y0) * np.sign(v[:, 2] - y0) >= -1e-12)
    assert np.all(np.abs(out.achieved[:, 2] - v[:, 2]) < np.abs(y0 - v[:, 2]))
    for i in range(n):
        best = lp_extreme(rho[i], lo[i], hi[i], [0, 1, 3], v[i, [0, 1, 3]], 2, -np.sign(v[i, 2]))
        assert out.achieved[i, 2] == pytest.approx(best, abs=LP_TOL)


@pytest.mark.parametrize("collective", [400.0, -5.0])
def test_unattainable_thrust_keeps_roll_and_pitch(collective):
    """Collective far above (or below) reach: roll/pitch exact, collective the nearest attainable
    (HiGHS max/min with roll and pitch fixed), yaw then the nearest attainable at that collective."""
    rng = np.random.default_rng(3)
    n = 40
    rho, lo, hi = random_case(rng, n)
    v = np.einsum("ij,nj->ni", G_M, rho * rng.uniform(0.0, 10.0, (n, 4)))  # roll/pitch attainable
    v[:, 2] += rng.uniform(-3, 3, n)
    v[:, 3] = collective
    out = allocate_with_effectiveness(v, rho, lo, hi)
    assert np.all(out.level == THRUST_LIMITED)
    np.testing.assert_allclose(out.achieved[:, :2], v[:, :2], atol=1e-9)
    sense = -1 if collective > 0 else 1
    for i in range(n):
        c_best = lp_extreme(rho[i], lo[i], hi[i], [0, 1], v[i, :2], 3, sense)
        assert out.achieved[i, 3] == pytest.approx(c_best, abs=LP_TOL)
        # at that collective the yaw range may be a single point; relax the equality by LP_TOL
        A = A_of(rho[i])
        yaw = []
        for s in (1, -1):
            res = linprog(
                s * A[2],
                A_ub=np.vstack([A[3], -A[3]]),
                b_ub=[c_best + LP_TOL, -(c_best - LP_TOL)],
                A_eq=A[:2],
                b_eq=v[i, :2],
                bounds=list(zip(lo[i], hi[i])),
                method="highs",
            )
            assert res.status == 0
            yaw.append(s * res.fun)
        assert yaw[0] - 1e-5 <= out.achieved[i, 2] <= yaw[1] + 1e-5
        assert out.achieved[i, 2] == pytest.approx(np.clip(v[i, 2], yaw[0], yaw[1]), abs=1e-4)


def test_unattainable_roll_pitch_is_scaled_with_its_direction_kept():
    """Roll/pitch demand ~100 on a box of width 10: scaled by the largest attainable α (HiGHS:
    max α s.t. rows 0, 1 of A ω = α v_rp, ω in the box), direction kept; thrust then as close as possible."""
    rng = np.random.default_rng(4)
    n = 40
    rho, lo, hi = random_case(rng, n)
    v = np.column_stack([rng.normal(0, 100, (n, 2)), rng.uniform(-2, 2, n), np.full(n, 20.0)])
    out = allocate_with_effectiveness(v, rho, lo, hi)
    assert np.all(out.level == ATTITUDE_SCALED)
    alpha = np.einsum("ni,ni->n", out.achieved[:, :2], v[:, :2]) / np.einsum("ni,ni->n", v[:, :2], v[:, :2])
    np.testing.assert_allclose(out.achieved[:, :2], alpha[:, None] * v[:, :2], atol=1e-6)  # parallel
    for i in range(n):
        A = A_of(rho[i])
        a_eq = np.hstack([A[:2], -v[i, :2, None]])
        res = linprog([0, 0, 0, 0, -1.0], A_eq=a_eq, b_eq=[0, 0], bounds=list(zip(lo[i], hi[i])) + [(0, 1)], method="highs")
        assert res.status == 0
        assert alpha[i] == pytest.approx(-res.fun, abs=LP_TOL)
    assert np.all((alpha > 0) & (alpha < 1))


def test_outputs_always_within_bounds_and_levels_consistent():
    """Wild demands, random per-rotor ranges with lo > 0 included: commands in [lo, hi], finite,
    and whatever a level promises holds (levels ≤ 2 keep roll/pitch, ≤ 1 keep the collective)."""
    rng = np.random.default_rng(5)
    n = 2000
    rho = rng.uniform(0.01, 1.0, (n, 4))
    lo = rng.uniform(0.0, 1.0, (n, 4)) * rng.integers(0, 2, (n, 1))
    hi = lo + rng.uniform(0.5, 20.0, (n, 4))
    v = rng.normal(0, 1, (n, 4)) * rng.choice([0.1, 1.0, 10.0, 100.0], (n, 4)) + [0, 0, 0, 5]
    out = allocate_with_effectiveness(v, rho, lo, hi)
    assert np.all(np.isfinite(out.commands))
    assert np.all(out.commands >= lo) and np.all(out.commands <= hi)
    assert set(np.unique(out.level)) <= {EXACT, YAW_LIMITED, THRUST_LIMITED, ATTITUDE_SCALED, CLIPPED}
    assert {EXACT, YAW_LIMITED, THRUST_LIMITED, ATTITUDE_SCALED} <= set(np.unique(out.level))  # not vacuous
    np.testing.assert_allclose(out.achieved, np.einsum("ij,nj->ni", G_M, rho * out.commands), atol=1e-9)
    scale = 1.0 + np.abs(v).max(axis=1)
    err = np.abs(out.achieved - v) / scale[:, None]
    assert err[out.level <= THRUST_LIMITED][:, :2].max() < 1e-8
    assert err[out.level <= YAW_LIMITED][:, 3].max() < 1e-8
    assert err[out.level == EXACT].max() < 1e-9
    # a zero-torque hover exists whenever lo = 0, so CLIPPED only ever appears with lo > 0
    assert np.all(lo[out.level == CLIPPED].max(axis=1) > 0)


def test_batched_equals_one_at_a_time():
    rng = np.random.default_rng(6)
    n = 50
    rho, lo, hi = random_case(rng, n, rho_min=0.02)
    v = rng.normal(0, 1, (n, 4)) * [20, 20, 20, 30] + [0, 0, 0, 15]
    out = allocate_with_effectiveness(v, rho, lo, hi)
    for i in range(n):
        one = allocate_with_effectiveness(v[i : i + 1], rho[i], lo[i], hi[i])
        np.testing.assert_allclose(one.commands[0], out.commands[i], atol=1e-12)
        assert one.level[0] == out.level[i]


def test_invalid_effectiveness_is_rejected():
    with pytest.raises(ValueError, match="rho"):
        allocate_with_effectiveness(np.zeros((1, 4)), [1, 1, 0, 1], 0, 10)


# --------------------------------------------------------------------------- hover margin


def test_hover_margin_by_hand():
    """ρ = 1, ω² ∈ [0, 10], u_h = 4.  G_m⁻¹ gives ω1 = u_z/4 + u_θ/2 + u_ψ/4, ω2 = u_z/4 + u_φ/2 − u_ψ/4,
    ω3 = u_z/4 − u_θ/2 + u_ψ/4, ω4 = u_z/4 − u_φ/2 − u_ψ/4: hover at ω² = 1 each, and the worst
    corner of the torque cube |u|∞ ≤ r moves every rotor by r (1/2 + 1/4) = 3r/4.  The lower bound
    binds first (slack 1 vs 9): 1 − 3r/4 ≥ 0 → r = 4/3."""
    m = hover_margin(np.ones(4), 0.0, 10.0, 4.0)
    assert m.attainable is True
    assert m.margin == pytest.approx(4 / 3, abs=1e-12)
    assert m.healthy_margin == pytest.approx(4 / 3, abs=1e-12)
    np.testing.assert_allclose(m.hover_commands, 1.0)


def test_hover_margin_negative_when_hover_is_unattainable():
    """ρ = (1, 1, 1, 0.2), ω² ∈ [0, 10], u_h = 12: hover needs ω² = 3 on rotors 1-3 (slack
    min(7, 3) = 3, row ℓ1 = 3/4: 4) and 3/0.2 = 15 > 10 on rotor 4 (slack −5, row ℓ1 = 3/4/0.2
    = 3.75: −4/3).  Healthy: ω² = 3 everywhere, margin 3/(3/4) = 4."""
    m = hover_margin(np.array([1.0, 1.0, 1.0, 0.2]), 0.0, 10.0, 12.0)
    assert m.attainable is False
    assert m.margin == pytest.approx(-4 / 3, abs=1e-12)
    assert m.healthy_margin == pytest.approx(4.0, abs=1e-12)
    assert m.limiting_rotor == 3
    np.testing.assert_allclose(m.hover_commands, [3, 3, 3, 15])


def test_hover_margin_is_the_largest_attainable_torque_cube():
    """Brute force over the 8 corners with numpy.linalg.solve: attainable at r (1 − 1e-9), some
    corner not at r (1 + 1e-6); batched input gives (N,) outputs."""
    rng = np.random.default_rng(7)
    n = 30
    rho = rng.uniform(0.2, 1.0, (n, 4))
    m = hover_margin(rho, 0.0, 10.0, 8.0)
    assert m.margin.shape == (n,) and m.attainable.dtype == bool
    corners = np.array(list(itertools.product([-1.0, 1.0], repeat=3)))

    def all_corners_ok(i, r):
        w = [np.linalg.solve(A_of(rho[i]), np.append(r * s, 8.0)) for s in corners]
        return all(np.all((x >= -1e-12) & (x <= 10 + 1e-12)) for x in w)

    for i in range(n):
        assert m.attainable[i]
        assert all_corners_ok(i, m.margin[i] * (1 - 1e-9))
        assert not all_corners_ok(i, m.margin[i] * (1 + 1e-6))


@pytest.mark.parametrize("rotor", range(4))
def test_paper_airframe_keeps_single_rotor_faults_hoverable(rotor):
    """ω² ∈ [0, 1000], u_h = 9.81: a single rotor at ρ = 0.01 hovers at 9.81/4/0.01 = 245.25 < 1000.
    The margin is set by the *healthy* rotors' lower bound: slack 9.81/4 = 2.4525, ℓ1 3/4, so
    r = 3.27 whatever the fault (the faulty rotor's ratio is the same 245.25/75).  Below
    ρ = 9.81/4000 ≈ 0.00245 the faulty rotor would need more than 1000."""
    for r in (1.0, 0.5, 0.1, 0.01):
        rho = np.ones(4)
        rho[rotor] = r
        m = hover_margin(rho, 0.0, 1000.0, 9.81)
        assert m.attainable
        assert m.margin == pytest.approx(2.4525 / 0.75, rel=1e-12)
        assert m.healthy_margin == pytest.approx(3.27, rel=1e-12)
    rho = np.ones(4)
    rho[rotor] = 0.002
    m = hover_margin(rho, 0.0, 1000.0, 9.81)
    assert not m.attainable and m.margin < 0 and m.limiting_rotor == rotor
    # and the allocator finds that hover at ρ = 0.01 exactly, with the clip on
    rho[rotor] = 0.01
    out = allocate_with_effectiveness(np.array([[0.0, 0.0, 0.0, 9.81]]), rho, 0.0, 1000.0)
    assert out.level[0] == EXACT
    np.testing.assert_allclose(out.commands[0], np.where(np.arange(4) == rotor, 245.25, 2.4525))


def test_lexicographic_priority_matches_sequential_lps():
    """Random demands across all levels (ρ down to 0.01) against the priority solved as a chain of
    HiGHS programs: (1) max α with roll/pitch = α v_rp; (2) min |u_z − v_z| with roll/pitch
    fixed there; (3) min |u_ψ − v_ψ| with the collective fixed too.  Each stage's optimum is what
    the allocator achieves (LP_TOL)."""
    rng = np.random.default_rng(8)
    n = 150
    rho = rng.uniform(0.01, 1.0, (n, 4))
    lo, hi = np.zeros((n, 4)), np.full((n, 4), 10.0)
    v = rng.normal(0, 1, (n, 4)) * rng.choice([1.0, 5.0, 30.0], (n, 4)) + [0, 0, 0, 10]
    out = allocate_with_effectiveness(v, rho, lo, hi)
    assert {EXACT, YAW_LIMITED, THRUST_LIMITED, ATTITUDE_SCALED} <= set(np.unique(out.level))

    def nearest(A, row, target, A_eq, b_eq, bounds):
        """min t s.t. |A[row] ω − target| ≤ t, A_eq ω = b_eq: variables (ω, t)."""
        res = linprog(
            [0, 0, 0, 0, 1.0],
            A_ub=[np.append(A[row], -1.0), np.append(-A[row], -1.0)],
            b_ub=[target, -target],
            A_eq=np.hstack([A_eq, np.zeros((len(A_eq), 1))]),
            b_eq=b_eq,
            bounds=bounds + [(0, None)],
            method="highs",
        )
        assert res.status == 0, res.message
        return A[row] @ res.x[:4]

    for i in range(n):
        A, bounds = A_of(rho[i]), list(zip(lo[i], hi[i]))
        res = linprog([0, 0, 0, 0, -1.0], A_eq=np.hstack([A[:2], -v[i, :2, None]]), b_eq=[0, 0], bounds=bounds + [(0, 1)], method="highs")
        alpha = -res.fun
        rp = alpha * v[i, :2]
        c = nearest(A, 3, v[i, 3], A[:2], rp, bounds)
        yaw = nearest(A, 2, v[i, 2], A[[0, 1, 3]], np.append(rp, c), bounds)
        np.testing.assert_allclose(out.achieved[i], [rp[0], rp[1], yaw, c], atol=LP_TOL)
