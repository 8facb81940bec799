"""The numba paper plant against the numpy reference, the Coriolis matrix of §7, and the check's one definition.

``NumpyPaperPlant`` (``tests/oracles/paper_plant.py``: vectorised numpy, ``np.linalg.solve`` for
the exact model) is the oracle for the plant's kernel (:mod:`quadsim.sim.plants.paper_kernels`);
both are held to physics by ``tests/test_paper_plant.py``.

Floating-point floor of the comparison.  Both backends evaluate eqs (6)-(8) with the same
expressions in the same order and the same libm ``sin``/``cos``, and numba contracts no
``a*b + c`` into an FMA (no ``fastmath``).  ``np.einsum`` sums the four products
``(G_m K_ρ)_ij ω̄²_j`` of the reference in an order that depends on the layout of the
commands: ``(0 + 2) + (1 + 3)`` (two SIMD lanes) for C-contiguous ones, as the controllers
return, left to right otherwise; the kernel uses the first.  So for C-contiguous commands
the constant model agrees bit for bit on this machine, and otherwise by ≤ 1 ulp of u per
hold (~1e-15 in the state).  The exact model differs by design: numpy solves
``J(Θ) Θ̈ = r`` by LU with pivoting, the kernel in closed form as
``W⁻¹ I⁻¹ (τ − W⁻ᵀ C dΘ)``.  Both are backward stable and
``cond J = cond(W)² I_zz/I_xx ≲ 2 / cos² θ`` (< 3 in these flights), so Θ̈ differs by a few
ulp (~1e-15 relative) per evaluation.  Over 1000 steps of 1 ms under a stabilising feedback
these do not grow: about 4e-15 is observed (0 for the constant model), and 1e-12 (the
bound asked of the numba path) leaves a factor of more than 100.
"""

import dataclasses
import os
import subprocess
import sys
import textwrap

import numba
import numpy as np
import pytest
from oracles.coriolis import coriolis_matrix
from oracles.paper_plant import paper_plant

from quadsim.sim.airframe import G_M, Airframe
from quadsim.sim.faults import Fault, FaultSchedule
from quadsim.sim.plants import paper_kernels
from quadsim.sim.plants.base import PITCH_LIMIT, SANE_BOUNDS, TeamState, first_bad_quad
from quadsim.sim.plants.paper_plant import PaperPlant

AIRFRAME = Airframe.from_mjcf("models/paper_quad/paper_quad.xml")
MODELS = ("constant", "exact")
FLOOR = 1e-12


def stacked(state):
    return np.concatenate([state.p, state.v, state.euler, state.euler_rate], axis=1)


def random_state(rng, n):
    """Positions within 5 m, speeds 2 m/s, |φ|, |ψ| ≤ π, |θ| ≤ 1.2 rad (cos θ ≥ 0.36), rates 4 rad/s."""
    return TeamState(
        rng.uniform(-5.0, 5.0, (n, 3)),
        rng.uniform(-2.0, 2.0, (n, 3)),
        rng.uniform([-np.pi, -1.2, -np.pi], [np.pi, 1.2, np.pi], (n, 3)),
        rng.uniform(-4.0, 4.0, (n, 3)),
    )


def pair(n, model, faults=None, airframe=AIRFRAME):
    """The same plant on both backends: (numpy reference, numba)."""
    return tuple(paper_plant(n, airframe, 1e-3, faults=faults, attitude_model=model, backend=b) for b in ("numpy", "numba"))


def stabilising_commands(meas, k):
    """Rotor commands ω̄² = G_m⁻¹ [u_τ; u_z] (eq. (4)) of an attitude PD, Θ̈ ≈ −400 Θ − 40 dΘ,
    under a thrust that swells and ebbs by 20 % around hover (each quadrotor in its own phase)."""
    n = meas.n_quads
    u_tau = -(400.0 * meas.euler + 40.0 * meas.euler_rate) / AIRFRAME.b_tau
    u_z = AIRFRAME.hover_command * (1.0 + 0.2 * np.sin(0.05 * k + np.arange(n)))
    return np.ascontiguousarray(np.linalg.solve(G_M, np.column_stack([u_tau, u_z]).T).T)  # C order, as controllers give


def paper_faults(n):
    """The paper's ρ = 0.1, 0.3, 0.1 (Section 4) at t = 0.2513 s (inside a 5-step window), and more for N > 3."""
    faults = [Fault(quad=0, rotor=0, effectiveness=0.1, time=0.2513), Fault(quad=1, rotor=1, effectiveness=0.3, time=0.2513)]
    faults.append(Fault(quad=2, rotor=3, effectiveness=0.1, time=0.2513))
    faults += [Fault(quad=q, rotor=q % 4, effectiveness=0.5, time=0.6) for q in range(3, n)]
    return FaultSchedule(n, faults)


@pytest.mark.parametrize("n", [3, 7])
@pytest.mark.parametrize("model", MODELS)
def test_faulty_flight_matches_the_numpy_reference(model, n):
    """1000 steps (200 holds of 5, as the loop does) of a stabilised flight through the paper's faults.

    The commands come from the reference's state and go to both plants; the faults tilt the
    quadrotors by up to ~0.8 rad.  Deviation ≤ 1e-12 (module docstring: the floor).
    """
    rng = np.random.default_rng(11 + n)
    start = TeamState(rng.uniform(-3, 3, (n, 3)), rng.uniform(-1, 1, (n, 3)), rng.uniform(-0.3, 0.3, (n, 3)), rng.uniform(-1, 1, (n, 3)))
    reference, fast = pair(n, model, paper_faults(n))
    for plant in (reference, fast):
        plant.reset(start)
    tilt = 0.0
    for k in range(200):
        meas = reference.measure()
        tilt = max(tilt, np.abs(meas.euler[:, :2]).max())
        commands = stabilising_commands(meas, k)
        for plant in (reference, fast):
            plant.step(commands, 5)
    assert reference.steps == fast.steps == 1000
    np.testing.assert_array_equal(fast.effectiveness, reference.effectiveness)
    assert (reference.effectiveness < 1).sum() == n  # every fault happened
    assert tilt > 0.5  # a flight, not a hover
    assert reference.check() is None and fast.check() is None
    gap = np.abs(stacked(fast.measure()) - stacked(reference.measure())).max()
    assert gap <= FLOOR


@pytest.mark.parametrize("limited", [True, False], ids=["rotor-limit", "no-limit"])
@pytest.mark.parametrize("model", MODELS)
def test_one_step_matches_the_numpy_rk4(model, limited):
    """One RK4 step from 64 random states, inputs and faults: the kernel's step is the reference's.

    Some commands lie below the rotor range [0, 1000] and some above: both clip them, or,
    without a rotor limit, neither does.  A rotor at 1000 gives Θ̈ ~ 4e4 rad/s², so one step
    moves dΘ by ~40 rad/s; the exact model's solve then differs by ~cond J · ε · 40 ≲ 1e-13
    (cond J ≤ 15 at |θ| = 1.2 rad; 6e-14 observed), still under the 1e-12 bound.
    """
    airframe = AIRFRAME if limited else dataclasses.replace(AIRFRAME, rotor_limit=None, rotor_min=None)
    rng = np.random.default_rng(3)
    n = 64
    losses = [Fault(quad=q, rotor=int(rng.integers(4)), effectiveness=float(rng.uniform(0, 1)), time=0.0) for q in range(n)]
    faults = FaultSchedule(n, losses)
    reference, fast = pair(n, model, faults, airframe)
    start = random_state(rng, n)
    commands = AIRFRAME.hover_command / 4 * rng.uniform(-0.5, 3.0, (n, 4))
    commands[::5, 2] = 1.5 * AIRFRAME.rotor_limit
    assert (commands < 0).any() and (commands > AIRFRAME.rotor_limit).any()
    for plant in (reference, fast):
        plant.reset(start)
        plant.step(commands, 1)
    moved = stacked(reference.measure()) - stacked(start)
    assert np.abs(moved).max() > 1e-3  # the step did something
    gap = np.abs(stacked(fast.measure()) - stacked(reference.measure())).max()
    assert gap <= FLOOR


def test_kernel_coriolis_is_the_matrix_product():
    """``coriolis_force_one`` equals ``C(Θ, dΘ) dΘ`` with C as written in docs/paper-notes.md §7.

    Round-off: entries ~ I_zz |dΘ|², a dozen operations; 1e-14 of that scale bounds it.
    """
    rng = np.random.default_rng(20240611)
    inertia = np.array([3.1e-3, 4.7e-3, 8.3e-3])
    state = random_state(rng, 64)
    euler, rate = state.euler, state.euler_rate
    reference = np.einsum("nij,nj->ni", coriolis_matrix(euler, rate, inertia), rate)
    got = np.array(
        [
            paper_kernels.coriolis_force_one(np.sin(e[0]), np.cos(e[0]), np.sin(e[1]), np.cos(e[1]), *r, *inertia)
            for e, r in zip(euler, rate)
        ]
    )
    scale = inertia[2] * np.sum(rate**2, axis=1, keepdims=True)
    assert np.all(np.abs(got - reference) <= 1e-14 * scale)
    assert np.abs(reference).max() > 1e-3  # not vacuous


def test_kernels_compile_once_per_process():
    """Any N, both models, commands of any dtype or layout: one compiled signature per kernel."""
    rng = np.random.default_rng(0)
    for n in (1, 3, 7):
        for model in MODELS:
            plant = PaperPlant(n, AIRFRAME, 1e-3, attitude_model=model)
            state = random_state(rng, n)
            plant.reset(TeamState(state.p.astype(np.float32), state.v, state.euler, state.euler_rate))
            wide = np.full((n, 8), 2, dtype=np.int64)
            readonly = np.full((n, 4), 2.5)
            readonly.flags.writeable = False
            for commands in (wide[:, ::2], readonly, np.asfortranarray(readonly)):
                plant.step(commands, 3)
                plant.check()
    assert len(paper_kernels.rk4_advance.signatures) == 1
    assert len(paper_kernels.first_unsure_quad.signatures) == 1


def run_python(code: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env={**os.environ, **env})


def test_import_compiles_nothing():
    """Importing quadsim or building a paper plant compiles none of its kernels; the first step compiles (or loads) one."""
    code = """
        import numpy as np
        import quadsim, quadsim.run
        from quadsim.sim.airframe import Airframe
        from quadsim.sim.plants.base import TeamState
        from quadsim.sim.plants.paper_plant import PaperPlant
        plant = PaperPlant(2, Airframe.from_mjcf("models/paper_quad/paper_quad.xml"), 1e-3)
        from quadsim.sim.plants import paper_kernels as k
        kernels = (k.rk4_advance, k.first_unsure_quad, k.derivative_one, k.coriolis_force_one)
        assert all(not f.signatures for f in kernels)
        z = np.zeros((2, 3))
        plant.reset(TeamState(z, z, z, z))
        plant.step(np.ones((2, 4)), 5)
        print(len(k.rk4_advance.signatures), len(k.first_unsure_quad.signatures))
    """
    done = run_python(code)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "0"]


@pytest.mark.skipif(not hasattr(numba.core.config, "CACHE_LOCATOR_CLASSES"), reason="numba without NUMBA_CACHE_LOCATOR_CLASSES")
def test_no_writable_cache_folder_still_flies():
    """With no cache folder numba can use (as with a read-only install and no writable home), the
    kernels compile in memory, uncached, and the flight is the numpy reference's.

    ``NUMBA_CACHE_LOCATOR_CLASSES=IPythonCacheLocator`` leaves numba only a locator that refuses
    every file outside IPython, as a read-only package folder and home do.
    """
    code = """
        import numpy as np
        from quadsim.sim.airframe import Airframe
        from quadsim.sim.plants import paper_kernels
        from quadsim.sim.plants.base import TeamState
        import sys
        sys.path.insert(0, "tests")
        from oracles.paper_plant import paper_plant
        af = Airframe.from_mjcf("models/paper_quad/paper_quad.xml")
        rng = np.random.default_rng(1)
        start = TeamState(*(rng.uniform(-0.3, 0.3, (3, 3)) for _ in range(4)))
        commands = af.hover_command / 4 + rng.uniform(-0.1, 0.1, (3, 4))
        ends = []
        for backend in ("numpy", "numba"):
            plant = paper_plant(3, af, 1e-3, attitude_model="exact", backend=backend)
            plant.reset(start)
            plant.step(commands, 100)
            ends.append(np.concatenate(list(vars(plant.measure()).values()), axis=1))
        moved = np.abs(ends[0] - np.concatenate(list(vars(start).values()), axis=1)).max()
        print(paper_kernels.rk4_advance.stats.cache_path, np.abs(ends[0] - ends[1]).max(), moved)
    """
    done = run_python(code, NUMBA_CACHE_LOCATOR_CLASSES="IPythonCacheLocator")
    assert done.returncode == 0, done.stderr
    cache_path, gap, moved = done.stdout.split()
    assert cache_path == "None"  # compiled in memory: numba found no cache folder
    assert float(gap) <= FLOOR and float(moved) > 0.01


def check_cases():
    """Teams of 3 at and beyond every bound of D9, each field non-finite, the pitch limit."""
    base = np.zeros((3, 12))
    base[:, 0:3] = [1.0, 2.0, 3.0]
    cases = [base.copy()]
    for column, bound in ((0, SANE_BOUNDS["max_position"]), (4, SANE_BOUNDS["max_speed"]), (10, SANE_BOUNDS["max_rate"])):
        for factor in (1.0, 1.0 - 1e-15, 1.0 + 1e-15, 1.0 + 1e-6, 0.5):
            x = base.copy()
            x[1, column - column % 3 : column - column % 3 + 3] = 0.0
            x[1, column] = bound * factor
            cases.append(x)
    for column in range(12):
        for bad in (np.nan, np.inf, -np.inf):
            x = base.copy()
            x[2, column] = bad
            cases.append(x)
    for pitch in (PITCH_LIMIT, np.nextafter(PITCH_LIMIT, 2.0), -PITCH_LIMIT, 0.9 * PITCH_LIMIT):
        x = base.copy()
        x[0, 7] = pitch
        cases.append(x)
    return cases


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_check_is_first_bad_quad(backend):
    """Whatever the fast test first does, check() says exactly what first_bad_quad (D9) says."""
    plant = paper_plant(3, AIRFRAME, 1e-3, backend=backend)
    verdicts = set()
    for x in check_cases():
        state = TeamState(x[:, 0:3], x[:, 3:6], x[:, 6:9], x[:, 9:12])
        plant.reset(state)
        want = first_bad_quad(state, **SANE_BOUNDS)
        got = plant.check()
        assert (got is None) == (want is None), x
        if got is not None:
            assert (got.quad, got.message, got.time) == (want[0], want[1], 0.0)
        verdicts.add(got is None)
    assert verdicts == {True, False}


def test_fast_check_is_sufficient():
    """A team the kernel passes, first_bad_quad passes: 2000 random teams straddling every bound."""
    rng = np.random.default_rng(9)
    bounds = {"p": SANE_BOUNDS["max_position"], "v": SANE_BOUNDS["max_speed"], "r": SANE_BOUNDS["max_rate"]}
    passed = failed = 0
    for _ in range(2000):
        x = np.zeros((4, 12))
        for cols, bound in ((slice(0, 3), bounds["p"]), (slice(3, 6), bounds["v"]), (slice(9, 12), bounds["r"])):
            direction = rng.normal(size=(4, 3))
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            x[:, cols] = direction * bound * (1.0 + rng.uniform(-1e-8, 1e-9, (4, 1)))
        x[:, 7] = PITCH_LIMIT * (1.0 + rng.uniform(-1e-9, 1e-12, 4))
        unsure = paper_kernels.first_unsure_quad(x, bounds["p"], bounds["v"], bounds["r"], PITCH_LIMIT)
        if unsure < 0:
            passed += 1
            assert first_bad_quad(TeamState(x[:, 0:3], x[:, 3:6], x[:, 6:9], x[:, 9:12]), **SANE_BOUNDS) is None
        else:
            failed += 1
    assert passed > 100 and failed > 100  # both sides of the margin were visited
