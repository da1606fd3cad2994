"""numpy's BLAS on one thread, where a result must not depend on how many it has.

OpenBLAS (numpy's BLAS) splits a large matrix product among its threads, one a core by
default, and the split can change the last bits of a sum: the plane fit's bootstrap, a
(1000, n) by (n, 9) product, gave moments 6·10⁻¹⁴ apart with one thread and with two on
n = 300 frames (`tests/test_bootstrap_threads.py`). A batch's workers start with one BLAS
thread each (two processes on two cores must not each run a pool), a single toss with
numpy's default pool, so the same toss could report intervals that differ in their last
digits. :func:`one_thread` runs a block with one BLAS thread, through threadpoolctl's
documented API (no environment variable: those are read only when numpy is imported), and
restores the count after. The single toss's analysis runs in it
(:func:`coinvision.pipeline.analyse_toss`), as do the bootstrap's products
(:func:`coinvision.estimate.methods.bootstrap_plane_psi`, also called on its own); on a
shared machine one thread is also the faster for the project's products, which are small:
the bootstrap's took 0.2–0.7 ms against 4–15 ms with two threads waiting for a core
(measured on this project's 2-core machine).
"""

from __future__ import annotations

import contextlib
from typing import Any

_controller: Any = None


def one_thread() -> contextlib.AbstractContextManager[Any]:
    """A context in which numpy's BLAS runs on one thread (restored on exit).

    The controller (which BLAS libraries numpy loaded, found by threadpoolctl) is made once
    per process, at the first call (≈ 1.5 ms, threadpoolctl's import ≈ 5 ms); each entry
    then costs ≈ 20 µs. The thread count is the process's, not the calling thread's: other
    threads' numpy products run on one thread meanwhile too, and blocks entered and left by
    several threads at once restore in the order they leave.
    """
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")
