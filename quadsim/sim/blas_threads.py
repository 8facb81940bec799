"""One BLAS thread for every number a run depends on, so that any process gets the same ones.

OpenBLAS may split a product or a factorisation over threads, and the split changes the
order of its sums: on the machine of ``docs/benchmarks.md``, scipy's ``expm`` of the paper
team's 25 × 25 observer matrix differs in the last bit between two threads (a process left to
itself) and one (a Dask worker, which starts with ``OPENBLAS_NUM_THREADS=1``), and a run's log
then differs by 1e-15 m.  Every matrix here is small (at most a few hundred rows, once per
run), so one thread costs nothing measurable, and a point of a sweep gives the same numbers in
this process, on a worker and on a cluster.  :func:`one_blas_thread` wraps the functions that
build a run's matrices: learning, the model's policies, the controller with its observer, the
leader's trajectory.
"""

from __future__ import annotations

import functools

import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS is loaded with it, before the BLAS libraries are looked up)
from threadpoolctl import ThreadpoolController

__all__ = ["one_blas_thread"]

_controller: list[ThreadpoolController] = []


def _blas() -> ThreadpoolController:
    """The BLAS libraries loaded in this process, found once (after numpy and scipy are imported)."""
    if not _controller:
        _controller.append(ThreadpoolController())
    return _controller[0]


def one_blas_thread(fn):
    """``fn`` run with every loaded BLAS limited to one thread, the previous limits restored after."""

    @functools.wraps(fn)
    def limited(*args, **kwargs):
        with _blas().limit(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return limited
