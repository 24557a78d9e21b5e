"""The one thread setting of a hafpipe process: OpenCV, the BLAS, numba, hafpipe's pools.

``hafpipe -j N`` (``--threads``, ``HAFPIPE_THREADS``) and ``hafpipe batch``'s
workers call :func:`set_threads`; library code asks :func:`threads` how many
threads its own pools may use (the ASIFT views, the FLANN queries). The
default is every core this process may run on (``os.sched_getaffinity``).

* OpenCV: ``cv2.setNumThreads(n)`` (its ``parallel_for_``; 1 runs serially).
* The BLAS (OpenBLAS under numpy/scipy): ``threadpoolctl.threadpool_limits(n)``,
  for the rest of the process, when threadpoolctl is installed (it is pinned
  in requirements.lock); the ``OMP_NUM_THREADS``/``OPENBLAS_NUM_THREADS``/
  ``MKL_NUM_THREADS`` variables are also set, for child processes and a BLAS
  loaded later.
* numba: ``numba.set_num_threads(n)`` when numba is already imported;
  otherwise ``NUMBA_NUM_THREADS`` is set, which numba reads when it is imported
  (importing numba only to set it would cost its import time on every run).

Results never depend on the thread count: every parallel piece of hafpipe
gathers its parts in a fixed order (tested with ``-j 1`` against ``-j 2``).
"""
from __future__ import annotations

import os
import sys

from .errors import InputError

__all__ = ["available_cores", "set_threads", "threads", "THREAD_VARS"]

#: Environment variables of the BLAS / OpenMP thread pools.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_threads: int | None = None


def available_cores() -> int:
    """Cores this process may run on (≥ 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def threads() -> int:
    """Threads hafpipe's own pools may use: the last :func:`set_threads`, else every core."""
    return _threads if _threads is not None else available_cores()


def set_threads(n: int | None = None) -> int:
    """Use ``n`` threads (None: every core) in OpenCV, the BLAS, numba and hafpipe.

    Parameters
    ----------
    n : int ≥ 1, or None for :func:`available_cores`.

    Returns
    -------
    int — the thread count set.

    Raises
    ------
    InputError
        ``n`` is not an integer ≥ 1.
    """
    global _threads
    if n is None:
        n = available_cores()
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"threads must be an integer ≥ 1, got {n!r}")
    import cv2

    cv2.setNumThreads(n)
    for var in THREAD_VARS:
        os.environ[var] = str(n)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - pinned; the variables above still hold
        pass
    else:
        threadpool_limits(limits=n)
    if "numba" in sys.modules:
        import numba

        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    else:
        os.environ["NUMBA_NUM_THREADS"] = str(n)
    _threads = n
    return n
