"""The BLAS threads of the process.

numpy's and SciPy's OpenBLAS start one thread per core and split every product above a small
size across them. The planner's matrices are small (at most ~1000 x 64) and every process of the
system runs beside others on few cores: a threaded BLAS then makes the calling thread spin while
it waits for a core that is busy with the teleop loop, the mocap source or the simulated arm.
Measured with ``bench plan`` on the 2-core VM with other processes running: OpenBLAS's default
took the solve from 6.4-7.0 ms to 24-26 ms of the solving thread's CPU time at the median, and
from 10-17 ms to 50-86 ms of wall time. Every ``throwopt`` program and every planner therefore
runs its BLAS on one thread (:func:`limit_blas_threads`, through threadpoolctl, which reaches the
libraries already loaded, as ``OPENBLAS_NUM_THREADS=1`` would before the import).
"""

from __future__ import annotations

import logging

__all__ = ["limit_blas_threads"]

logger = logging.getLogger(__name__)


def limit_blas_threads(threads: int = 1) -> int:
    """Set every BLAS loaded in this process (OpenBLAS, MKL, BLIS) to ``threads`` threads and
    return how many libraries took it (0: none was found; logged at debug level). The limit
    stays for the life of the process."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads={threads!r} must be an int >= 1")
    import numpy  # noqa: F401  (its BLAS is the one that matters: loaded with it)
    import scipy.linalg  # noqa: F401  (SciPy ships a BLAS of its own)
    from threadpoolctl import threadpool_info, threadpool_limits

    threadpool_limits(limits=threads, user_api="blas")
    libraries = [info for info in threadpool_info() if info.get("user_api") == "blas"]
    if not libraries:
        logger.debug("no BLAS found to limit to %d threads", threads)
    return len(libraries)
