"""numpy's BLAS (OpenBLAS) kept to one thread in ldt's processes.

Why: OpenBLAS's threaded gemm (e.g. inside dgesdd, which `Generator.multivariate_normal` calls) busy-waits with
sched_yield for its helper thread. In a process whose torch OpenMP threads also spin after a training step, on an
oversubscribed machine the two pools starve each other: `ldt reproduce` stalled for over an hour inside
train-vae's prior-sample figure (CI, two reproductions at once on 2 cores), and a 256x256 SVD beside a torch
backward made no progress for minutes with three busy processes on the machine. ldt's numpy linear algebra is on
matrices of a few hundred columns, where a second thread buys nothing measurable. threadpoolctl changes only
libraries already loaded, so numpy is imported first.
"""

from __future__ import annotations


def single_threaded_blas():
    """Limit numpy's BLAS to one thread: process-wide when called, for a block when used as a context manager."""
    import numpy  # noqa: F401  (loads OpenBLAS so that threadpoolctl can find it)
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def blas_threads() -> list[int]:
    """The thread count of each BLAS library loaded in this process (for tests and diagnostics)."""
    from threadpoolctl import threadpool_info

    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]
