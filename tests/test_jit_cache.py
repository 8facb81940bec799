"""The kernels' on-disk cache cannot go stale: an edit to a callee's file recompiles its callers.

Numba keys a cached function on its own source file; ``controllers.jit.compiled`` adds a
digest of the call tree (``call_tree``: the callees' code and the module-level values they
read).  The end-to-end test builds a two-file package in a temporary folder, runs it in fresh
processes (as a user's next run would be), edits the callee's file only, and reads the
caller's answer, with numba's own ``cache=True`` beside it as the control that shows the trap.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from quadsim.controllers.jit import call_tree

REPO = Path(__file__).resolve().parent.parent

CALLER = """
from numba import njit
from quadsim.controllers.jit import compiled
from {pkg}.callee import step, step_plain

@compiled
def twice(x):
    return 2 * step(x)

@njit(cache=True)
def twice_plain(x):
    return 2 * step_plain(x)
"""

CALLEE = """
from numba import njit
from quadsim.controllers.jit import compiled

SCALE = {scale}

@compiled
def step(x):
    return SCALE * x + {add}

@njit(cache=True)
def step_plain(x):
    return SCALE * x + {add}
"""


def answers(root: Path, pkg: str) -> tuple[int, int]:
    """``twice(1)`` and ``twice_plain(1)`` in a fresh process."""
    code = f"from {pkg}.caller import twice, twice_plain; print(twice(1), twice_plain(1))"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(REPO)])}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root)
    assert done.returncode == 0, done.stderr
    got = done.stdout.split()
    return int(got[0]), int(got[1])


def test_editing_a_callee_recompiles_its_caller(tmp_path):
    pkg = "kernels_under_test"
    folder = tmp_path / pkg
    folder.mkdir()
    (folder / "__init__.py").write_text("")
    (folder / "caller.py").write_text(CALLER.format(pkg=pkg))
    (folder / "callee.py").write_text(CALLEE.format(add=1, scale=1))
    assert answers(tmp_path, pkg) == (4, 4)  # compiled and cached
    assert list((folder / "__pycache__").glob("caller.twice-*.nbi")), "the caller was not cached on disk"
    (folder / "callee.py").write_text(CALLEE.format(add=10, scale=1))  # the caller's file is untouched
    fixed, plain = answers(tmp_path, pkg)
    assert fixed == 22
    # the control: numba's own cache=True still answers from the caller's stale machine code
    assert plain == 4, "numba now tracks callees itself: controllers.jit's call-tree key may be dropped"
    assert answers(tmp_path, pkg) == (22, 4)  # and the new code is what stays cached
    # the entry of the old call tree is pruned: one data file per function and signature
    assert len(list((folder / "__pycache__").glob("caller.twice-*.nbc"))) == 1
    (folder / "callee.py").write_text(CALLEE.format(add=10, scale=3))  # a module-level value numba freezes
    assert answers(tmp_path, pkg)[0] == 26
    (folder / "caller.py").write_text("\n\n" + CALLER.format(pkg=pkg))  # the caller moves two lines down
    assert answers(tmp_path, pkg)[0] == 26
    files = sorted(p.name for p in (folder / "__pycache__").glob("caller.twice-*.nb?"))
    assert len(files) == 2 and len({name.split(".")[1] for name in files}) == 1, files  # its old line's files are gone


def test_compiling_is_stated_and_left_out_of_a_loops_time(capsys):
    """A cache miss says so on standard error with its time; :class:`Stopwatch` leaves it out."""
    import time

    from numba import njit
    from quadsim.controllers.jit import Stopwatch, compile_seconds

    from quadsim.progress import STEP, stated_compiles

    @njit
    def fresh(x):
        return x + 1

    before = compile_seconds()
    with stated_compiles(quiet_below=0.0):
        start = time.perf_counter()
        clock = Stopwatch()
        assert fresh(1) == 2
        loop, wall = clock(), time.perf_counter() - start
    compiling = compile_seconds() - before
    assert compiling > 0.01
    assert loop < wall - 0.9 * compiling
    err = capsys.readouterr().err
    assert err.count(STEP) == 1 and err.strip().endswith(" s"), err
    with stated_compiles(quiet_below=0.0):
        fresh(2)  # compiled already: nothing to say
    assert STEP not in capsys.readouterr().err


def test_the_loops_call_tree_is_seen():
    """The compiled loop's key covers every file whose kernels it inlines, read off its code's names."""
    from quadsim.sim.compiled_loop import _fly

    tree = call_tree(_fly.py_func)
    assert {"record_row", "formation_step", "advance_observer", "_call_mj_step", "observer_factored_advance"} <= {f.__name__ for f in tree}
    names = {Path(f.__code__.co_filename).resolve().relative_to(REPO).as_posix() for f in tree}
    assert names == {
        "quadsim/sim/compiled_loop.py",  # _call_mj_step, the intrinsic
        "controllers/formation_kernels.py",  # formation_step, advance_observer
        "controllers/network_observer.py",  # network_advance, the observer over a network
        "controllers/reference_feedforward.py",  # add_reference_feedforward, in the position chain
        "controllers/detectors.py",  # the fault detectors, called from effectiveness_chain
        "controllers/kernels.py",  # the estimators' kernels, called from formation_kernels
        "controllers/ftc.py",  # compensation (14)/(15), (22)/(23)
        "controllers/policy.py",  # affine_policy
        "controllers/allocation.py",  # allocate_into, eq. (4)
        "controllers/angles.py",  # wrap, in the measured outputs
        "controllers/kinematics.py",  # R(Θ) e3 and W(Θ) dΘ, in the measured outputs
        "controllers/attitude_reference.py",  # the attitude references (17) and the tilt limit, in the position chain
        "quadsim/sim/measure_kernels.py",  # screened_free_joints
        "quadsim/sim/plants/rotor_forces.py",  # body_wrench_into, generalized_forces_into
        "quadsim/sim/recorder.py",  # record_row
    }
