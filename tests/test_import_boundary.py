"""The learner's boundary (docs/paper-notes.md §1): ``controllers/`` sees data arrays, never the simulator.

``controllers/`` installs as ``quadsim.controllers``: its modules import each other relatively
and nothing of the rest of ``quadsim`` (whose package ``__init__`` imports nothing).

``tests/test_irl_oracle.py::test_learner_sees_only_data`` already rejects ``import``s of
``quadsim``/``mujoco``/``dm_control`` and bare ``open(...)`` calls.  This file adds what that
check cannot see:

(a) a static scan with an *allow-list* of imported modules (so ``pickle``, ``json``, ``os``,
    ``pathlib``, ``importlib``, ``h5py``, ``yaml`` … are rejected too), relative imports that
    climb out of the package, dynamic imports (``__import__``, ``importlib.import_module``,
    ``exec``/``eval``), and file I/O through attributes (``np.load``, ``Path.read_text``,
    ``io.open``, ``np.save`` …), with a self-test that the scanner does flag such code;
(b) a subprocess in which importing any ``quadsim`` module outside ``quadsim.controllers``,
    ``mujoco`` or ``dm_control`` raises and
    every file-reading entry point raises, which imports every ``controllers`` module and
    runs ``solve_off_policy_irl`` (and the closed-loop pieces) on synthetic data — catching
    lazy imports inside functions and imports reached indirectly, which a scan of import
    statements misses.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONTROLLERS = REPO / "controllers"
MODULE_FILES = sorted(CONTROLLERS.glob("*.py"))

FORBIDDEN_ROOTS = {"quadsim", "mujoco", "dm_control"}
#: What the learner and the controller may import: numerics and pure-language helpers.
ALLOWED_ROOTS = {
    "__future__",
    "numpy",
    "scipy",
    "numba",
    "controllers",
    "dataclasses",
    "typing",
    "itertools",
    "math",
    "functools",
    "collections",
    "abc",
    "enum",
    "numbers",
    "warnings",
    "hashlib",
    "types",  # jit.py's cache key: digests of code objects, nothing read from disk
}
#: ``jit.py`` alone may also use these: numba's disk cache is pruned of stale entries in its own
#: cache folder (``os``, ``re`` for the entries' file names, ``re.compile`` its pattern), and the
#: kernels' compilation is timed and stated while it runs (``threading``, ``time``, ``contextlib``).
#: It is the compiler's plumbing; no controller or learner module reads anything through it.
JIT_ONLY = {"os", "re", "threading", "time", "contextlib"}
JIT_CALLS = {"re.compile"}
#: Calls that import by name or run code from strings.
DYNAMIC_NAMES = {"__import__", "exec", "eval", "compile"}
#: Names that read or write files when called, bare or as attributes (np.load, Path.read_text, io.open…).
FILE_NAMES = {
    "open",
    "load",
    "loadtxt",
    "genfromtxt",
    "fromfile",
    "memmap",
    "read_text",
    "read_bytes",
    "readlines",
    "save",
    "savez",
    "savez_compressed",
    "savetxt",
    "tofile",
    "write_text",
    "write_bytes",
    "import_module",
    "exec_module",
}


def violations(source: str, filename: str = "<source>") -> list[str]:
    """Every boundary violation in one module's source, as readable strings."""
    allowed = ALLOWED_ROOTS | JIT_ONLY if filename == "jit.py" else ALLOWED_ROOTS
    calls = JIT_CALLS if filename == "jit.py" else set()
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        where = f"{filename}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Import):
            for alias in node.names:
                root = alias.name.split(".")[0]
                if root not in allowed:
                    found.append(f"{where}: import {alias.name}")
        elif isinstance(node, ast.ImportFrom):
            if node.level > 1:
                found.append(f"{where}: relative import leaves the package (level {node.level})")
            elif node.level == 0 and (node.module or "").split(".")[0] not in allowed:
                found.append(f"{where}: from {node.module} import ...")
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if (name in DYNAMIC_NAMES or name in FILE_NAMES) and ast.unparse(f) not in calls:
                found.append(f"{where}: call {ast.unparse(f)}(...)")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            # a module name in a string is how dynamic imports smuggle it in
            if node.value.split(".")[0] in FORBIDDEN_ROOTS:
                found.append(f"{where}: string {node.value!r}")
    return found


def test_scanner_flags_what_it_should():
    """The scan can fail: each of these lines is one violation, the clean ones none."""
    bad = {
        "import mujoco": 1,
        "from quadsim.sim.airframe import Airframe": 1,
        "from .. import quadsim": 1,
        "import pickle": 1,
        "import os": 1,  # outside jit.py
        "from pathlib import Path": 1,
        "x = np.load('w.npz')": 1,
        "x = Path('a').read_text()": 1,
        "with io.open('f') as fh: pass": 1,
        "np.savez('f', a=1)": 1,
        "m = importlib.import_module('scipy')": 1,
        "m = __import__('numpy')": 1,
        "exec('y = 1')": 1,
        "name = 'dm_control.suite'": 1,
    }
    for line, count in bad.items():
        assert len(violations(line)) == count, (line, violations(line))
    clean = "from __future__ import annotations\nimport numpy as np\nfrom scipy.linalg import expm\nfrom .bases import B\nx = np.zeros(3)\n"
    assert violations(clean) == []


def test_controllers_source_respects_the_boundary():
    """(a) the static scan over every ``controllers/*.py``."""
    names = {p.stem for p in MODULE_FILES}
    assert {"irl", "bases", "ftc", "formation", "policy", "observer"} <= names  # the scan is not vacuous
    found = [v for path in MODULE_FILES for v in violations(path.read_text(), path.name)]
    assert found == [], "\n".join(found)


CHILD = textwrap.dedent(
    r'''
    import builtins, importlib, importlib.abc, io, json, os, pathlib, sys
    sys.dont_write_bytecode = True
    FORBIDDEN = ("quadsim", "mujoco", "dm_control")
    attempts, reads, compiler_reads = [], [], []

    def forbidden(name):
        """The simulator side: mujoco, dm_control, and quadsim.* except the bare package and quadsim.controllers."""
        if name.split(".")[0] in ("mujoco", "dm_control"):
            return True
        return name.startswith("quadsim.") and not (name == "quadsim.controllers" or name.startswith("quadsim.controllers."))

    class Poison(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if forbidden(name):
                attempts.append(name)
                raise ImportError(f"boundary test: import of {name} is forbidden")
            return None

    for name in [m for m in sys.modules if m.split(".")[0] in FORBIDDEN]:
        del sys.modules[name]
    sys.meta_path.insert(0, Poison())

    import numpy as np            # the allowed third-party dependencies, imported before
    import scipy.linalg           # file access is poisoned (their own imports read files)
    import numba                  # noqa: F401  (the compiler of controllers/kernels.py; with files denied
                                  # it finds no cache location and compiles in memory, controllers/jit.py)
    from scipy.linalg import expm, solve_continuous_are

    numba_dir = os.path.dirname(numba.__file__)

    def deny(what):
        def raiser(*args, **kwargs):
            # every file access raises; one made by numba itself (probing for a writable kernel
            # cache, controllers/jit.py) is the compiler's, counted apart from the controllers' own
            frame, by_compiler = sys._getframe(1), False
            while frame is not None and not by_compiler:
                by_compiler = frame.f_code.co_filename.startswith(numba_dir)
                frame = frame.f_back
            (compiler_reads if by_compiler else reads).append(what)
            raise PermissionError(f"boundary test: {what} called")
        return raiser

    builtins.open = io.open = deny("open")
    for fn in ("load", "loadtxt", "genfromtxt", "fromfile", "memmap", "save", "savez", "savetxt"):
        setattr(np, fn, deny(f"numpy.{fn}"))
    for fn in ("open", "read_text", "read_bytes", "write_text", "write_bytes"):
        setattr(pathlib.Path, fn, deny(f"Path.{fn}"))

    modules = sys.argv[1:]
    for m in modules:
        importlib.import_module(m)

    from quadsim.controllers.allocation import allocate
    from quadsim.controllers.bases import PolynomialBasis
    from quadsim.controllers.exploration import SumOfSinusoids
    from quadsim.controllers.formation import FormationConfig, FormationController
    from quadsim.controllers.ftc import CompensatorConfig
    from quadsim.controllers.irl import actor_gain, integrate_intervals, solve_off_policy_irl
    from quadsim.controllers.lqr import tracking_gain
    from quadsim.controllers.observer import DistributedObserver
    from quadsim.controllers.policy import PolynomialPolicy

    # synthetic data: dx1 = x2, dx2 = u, sampled at h, input held (exact ZOH), behaviour
    # u = -K0 x + sum of sinusoids; the learner gets only the arrays.
    A = np.array([[0.0, 1.0], [0.0, 0.0]]); B = np.array([[0.0], [1.0]])
    Q, R, alpha, h, S, K_int = np.diag([1.0, 0.5]), np.eye(1), 0.1, 1e-3, 50, 60
    M = expm(np.block([[A, B], [np.zeros((1, 3))]]) * h)
    Ad, Bd = M[:2, :2], M[:2, 2:]
    K0 = np.array([[2.0, 3.0]])
    rng = np.random.default_rng(0)
    explore = SumOfSinusoids((1,), 10, (0.1, 3.0), 0.5, rng)
    x = np.array([1.0, -0.5]); X = np.empty((K_int, S + 1, 2)); U = np.empty((K_int, S, 1))
    for k in range(K_int):
        X[k, 0] = x
        for s in range(S):
            t = (k * S + s) * h
            u = -K0 @ x + explore(t)
            x = Ad @ x + Bd @ u
            U[k, s], X[k, s + 1] = u, x
    critic, actor = PolynomialBasis(2, (2,)), PolynomialBasis(2, (1,))
    data = integrate_intervals(X, U, h, alpha, Q, critic, actor)
    W0 = np.zeros((actor.n_features, 1)); W0[actor.linear_indices()] = -K0.T
    res = solve_off_policy_irl(data, R, W0, 1e-10, 30)
    P = solve_continuous_are(A - 0.5 * alpha * np.eye(2), B, Q, R)
    oracle = np.linalg.solve(R, B.T @ P)
    gain = actor_gain(actor, res.actor_weights[-1])
    rel = float(np.linalg.norm(gain - oracle) / np.linalg.norm(oracle))

    # the closed-loop pieces as well: a few controller steps of a 2-quadrotor team
    n = 2
    Kp = tracking_gain(np.ones(3), np.diag([10.0] * 3), np.eye(3), 0.1)
    Ka = tracking_gain(np.array([41.0, 41.0, 113.0]), np.diag([100.0] * 3), np.eye(3), 0.1)
    comp = CompensatorConfig(0.1, 0.1)
    cfg = FormationConfig(0.005, 4, PolynomialPolicy.linear(np.broadcast_to(Kp, (n, 3, 12))),
                          PolynomialPolicy.linear(np.broadcast_to(Ka, (n, 3, 12))), np.full(n, 9.81),
                          position_compensation=comp, attitude_compensation=comp)
    A0 = np.zeros((6, 6)); A0[:3, 3:] = np.eye(3)
    ctrl = FormationController(cfg, DistributedObserver(np.array([[0, 1], [1, 0]]), [1, 0], 80.0, A0, np.zeros((n, 3))))
    class Meas:
        p = np.ones((n, 3)); v = np.zeros((n, 3)); euler = np.zeros((n, 3)); euler_rate = np.zeros((n, 3))
    for k in range(8):
        cmd = ctrl.step(k * 0.005, Meas, np.array([0, 0, 0, 1.0, 1.0, 1.0]))
    finite = bool(np.all(np.isfinite(cmd))) and allocate(np.zeros((1, 3)), np.ones(1)).shape == (1, 4)

    # negative controls: the poison itself works
    checks = {}
    try:
        import quadsim.sim.airframe  # noqa: F401
        checks["import"] = False
    except ImportError:
        checks["import"] = True
    try:
        open(os.devnull)
        checks["open"] = False
    except PermissionError:
        checks["open"] = True
    controls = {"attempts": attempts[-1:], "reads": reads[-1:]}
    del attempts[-1], reads[-1]

    print(json.dumps({
        "attempts": attempts, "reads": reads, "compiler_reads": compiler_reads, "checks": checks, "controls": controls,
        "loaded": sorted(m for m in sys.modules if m == "quadsim.controllers" or m.startswith("quadsim.controllers.")),
        "forbidden_loaded": sorted(m for m in sys.modules if forbidden(m) and sys.modules[m] is not None),
        "relative_error": rel, "converged": res.converged, "rank": res.report["rank"],
        "n_unknowns": res.report["n_unknowns"], "finite": finite,
    }))
    '''
)


@pytest.fixture(scope="module")
def child_report():
    modules = ["quadsim.controllers"] + [f"quadsim.controllers.{p.stem}" for p in MODULE_FILES if p.stem != "__init__"]
    proc = subprocess.run([sys.executable, "-c", CHILD, *modules], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return modules, json.loads(proc.stdout.strip().splitlines()[-1])


def test_controllers_import_and_learn_without_simulator_or_files(child_report):
    """(b) with the simulator unimportable and file access raising, every module imports and the
    learner runs; nothing even *tried* to import the simulator or touch a file."""
    modules, rep = child_report
    assert rep["checks"] == {"import": True, "open": True}, "the poison must bite (negative control)"
    assert rep["controls"] == {"attempts": ["quadsim.sim"], "reads": ["open"]}
    assert rep["attempts"] == [], rep["attempts"]
    assert rep["reads"] == [], rep["reads"]
    assert rep["forbidden_loaded"] == []
    assert set(modules) <= set(rep["loaded"])
    assert rep["finite"]


def test_learner_in_isolation_still_learns(child_report):
    """The isolated learner is the real one: on the synthetic double integrator it reaches the
    Riccati gain.  Exact-ZOH data at h = 1 ms with trapezoid integrals: the quadrature bias is
    O(h²), ~1e−4 relative on a double integrator (docs/paper-notes.md §6); 1e−3 is ten times that."""
    _, rep = child_report
    assert rep["rank"] == rep["n_unknowns"] == 3 + 2
    assert rep["converged"]
    assert rep["relative_error"] < 1e-3, rep["relative_error"]
