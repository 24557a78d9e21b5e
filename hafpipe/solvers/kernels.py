"""Compiled kernels of the estimators' hot loops (numba), with numpy references.

The final fits of hafpipe's RANSAC (:func:`hafpipe.solvers.refine.lm_refine`,
the variance-component σ estimate and the covariance of
:mod:`hafpipe.solvers.covariance`) spend their time building the weighted
residuals and the normal equations of the geometric cost of
:mod:`hafpipe.solvers.refine`, and in the Python overhead of the small
Levenberg–Marquardt loop around them. This module does both in compiled
code:

* :func:`normal_equations` — the cost, ``Pᵀ JᵀJ P`` and ``Pᵀ Jᵀ r`` (and the
  point terms' own sums) in one pass over the correspondences, without
  forming the (n, R, 9) Jacobian: each term's Jacobian row has at most six
  non-zero entries (:func:`hafpipe.solvers.refine._terms`), accumulated into
  the 9 × 9 normal matrix as they are computed;
* :func:`lm_loop` — the whole Levenberg–Marquardt iteration of ``lm_refine``
  (same damping, step test, stopping rules; the p × p systems by LU with
  partial pivoting, as LAPACK's ``gesv``);
* :func:`vce_loop` — the whole variance-component σ estimate (its LM
  steps, variance factors and t weights) of
  :meth:`hafpipe.solvers.problem.Problem.variance_component_sigma`;
* :func:`affine_residuals2` — the squared relative affine residuals of the
  t weights and the outlier gate;
* :func:`score_transfer` — RANSAC's scoring of a batch of models: the
  squared transfer errors and their robust loss (MSAC or the MAGSAC++
  table) in one pass, without the (3B, N) intermediate arrays;
* :func:`evaluate_transfer` — one model's squared transfer errors, loss row,
  IRLS weights and their sums (the local optimisation and the final fits);
* :func:`lm_refine_on` — ``lm_refine`` on an index set of a problem's
  arrays (the gather, the chart and the loop in one call; the final fits);
* :func:`covariance_core` — the sums, tests and inverses of
  :func:`hafpipe.solvers.covariance.fit_covariance` in one call;
* :func:`linear_solve` — the weighted linear solves of DLT, 3PT, HA and HAF
  (:meth:`hafpipe.solvers.problem.Problem.solve`: a batch of minimal
  samples, or one set) on index sets of the problem's arrays, with the
  same rows and the same singularity tests as
  :mod:`hafpipe.solvers._linear`; a tall system is reduced by a serial
  Householder QR first (LAPACK's ``dgeqr2`` steps: the threaded LAPACK QR
  stalled for milliseconds on a loaded machine) and the null vector comes
  from a one-sided Jacobi SVD instead of LAPACK's ``gesdd``.

The same formulas as the numpy reference; the order of summation, the QR
and the SVD round differently: the tests (``tests/test_kernels.py``) pin
both paths to each other to 1e-9. The kernels have no bounds checks: their
callers check the index sets first (:func:`hafpipe.solvers.problem.kernel_indices`).

Compilation. The kernels live in :mod:`hafpipe.solvers._kernels_numba`,
imported (with numba) on the first access to one of them, so commands that
never estimate a homography do not pay numba's import. ``@njit(cache=True)``:
nothing compiles at import; the first call of each kernel compiles it (about
30 s of CPU for all of them, once per installation, see
``docs/bench/speed.md``) and stores the machine code in ``__pycache__``
beside the module (or numba's user cache directory when that is not
writable), so later processes load it in a fraction of a second.
:func:`warm_up` compiles (or loads) them all on tiny data, for benchmarks
that must keep that out of their timings.

Threads. The kernels are serial (one small problem each; parallel loops
would cost more than they save at these sizes), so they use one thread
whatever ``numba.set_num_threads`` says and never compete with the
caller's threads.

Switch. :data:`ENABLED` is True when numba is installed (found, not yet
imported: it is imported at the first kernel call, so a broken install shows
there) and the environment variable ``HAFPIPE_KERNELS`` is not ``numpy``;
the callers use the numpy reference otherwise (and the tests compare the
two).
"""
from __future__ import annotations

import contextlib
import importlib.util
import os

import numpy as np

__all__ = ["ENABLED", "AVAILABLE", "normal_equations", "lm_loop", "affine_residuals2",
           "score_transfer", "vce_loop", "linear_solve", "evaluate_transfer", "lm_refine_on",
           "covariance_core", "warm_up", "use_kernels", "disabled",
           "LOSS_MSAC", "LOSS_TABLE", "SOLVE_KINDS"]

#: numba is installed (it is imported only when a kernel is first used, so
#: that commands which never estimate do not pay its import).
AVAILABLE = importlib.util.find_spec("numba") is not None

#: Whether the callers use the compiled kernels (numba installed and
#: ``HAFPIPE_KERNELS`` not set to ``numpy``).
ENABLED = AVAILABLE and os.environ.get("HAFPIPE_KERNELS", "numba").lower() != "numpy"

#: Loss kinds of :func:`score_transfer` (see :meth:`hafpipe.robust.loss.Loss.kernel_spec`).
LOSS_MSAC, LOSS_TABLE = 0, 1

_KERNELS = ("normal_equations", "lm_loop", "affine_residuals2", "score_transfer", "vce_loop",
            "linear_solve", "evaluate_transfer", "lm_refine_on", "covariance_core")

#: Solver names → kinds of :func:`linear_solve`.
SOLVE_KINDS = {"dlt": 0, "3pt": 1, "ha": 2, "haf": 3}


def __getattr__(name):
    """The kernels, from :mod:`hafpipe.solvers._kernels_numba` on first access."""
    if name in _KERNELS:
        from . import _kernels_numba as impl
        for k in _KERNELS:
            globals()[k] = getattr(impl, k)
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@contextlib.contextmanager
def disabled():
    """Within the block the callers use the numpy reference (benchmarks time
    both paths side by side; tests compare them)."""
    global ENABLED
    saved, ENABLED = ENABLED, False
    try:
        yield
    finally:
        ENABLED = saved


def use_kernels() -> bool:
    """True when the compiled path is on (:data:`ENABLED`, read at each call so
    that tests and benchmarks can switch it)."""
    return ENABLED


def warm_up() -> float:
    """Compile (or load from the cache) every kernel on tiny data; seconds taken.

    Benchmarks call it before timing so that the first-call cost, paid once
    per installation (then loaded from ``__pycache__``), is not in their
    figures. A no-op (0.0) when the kernels are off.
    """
    import time

    if not ENABLED:
        return 0.0
    t0 = time.perf_counter()
    X = np.array([[0.1, 0.2, 1.0], [0.5, -0.3, 1.0], [-0.4, 0.6, 1.0], [0.3, 0.3, 1.0]])
    x2 = X[:, :2] * 1.1
    A = np.tile(np.eye(2) * 1.1, (4, 1, 1))
    w = np.ones(4)
    H = np.diag([1.1, 1.1, 1.0])
    from . import _kernels_numba as k

    for P in (np.linalg.svd(H.reshape(1, 9))[2][1:].T.copy(), np.eye(9)[:, :3].copy()):
        for has_A in (True, False):
            k.normal_equations(H, X, x2, A, has_A, w, w, P, True)
            k.lm_loop(H.reshape(9) / np.linalg.norm(H), P, X, x2, A, has_A, w, w, 2, 1e-10, True)
    k.affine_residuals2(H, X[:, :2].copy(), A, w)
    M3, e3 = np.diag([1.0, 1.0, 0.0]), np.array([0.1, 0.2, 1.0])
    for hb in (False, True):
        k.vce_loop(H, hb, M3, e3, X[:, :2].copy(), x2, A, w, w, w, 0.05, 2, 1e-5, 1e2,
                   1e-12, 4.0, True)
    out = np.empty((1, 4))
    for kind in (LOSS_MSAC, LOSS_TABLE):
        k.score_transfer(H[None].copy(), X.T.copy(), x2[:, 0].copy(), x2[:, 1].copy(), 1.0,
                         kind, 4.0, np.linspace(0.0, 1.0, 5), out)
    for kind in (LOSS_MSAC, LOSS_TABLE):
        tab = np.linspace(0.0, 1.0, 5)
        k.evaluate_transfer(H, X.T.copy(), x2[:, 0].copy(), x2[:, 1].copy(), 1.0, kind, 4.0,
                            tab, tab, 1.0)
    # The solves with the argument types of a Problem's (read-only arrays).
    from .covariance import fit_covariance
    from .problem import prepare

    F = np.array([[0.0, -1.0, 0.2], [1.0, 0.0, -0.3], [-0.2, 0.3, 0.0]])
    xa = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0], [100.0, 100.0], [50.0, 20.0]])
    for name in SOLVE_KINDS:
        pb = prepare(xa, xa * 1.1, np.tile(np.eye(2) * 1.1, (5, 1, 1)), F, name)
        pb.solve(np.array([[0, 1, 2, 3]]), compiled=True)
        pb.solve(np.tile(np.arange(5), 15), compiled=True)
        pb.solve(np.arange(4), np.ones(4), compiled=True)
        pb.reference_fit(np.arange(5), compiled=True)
        H0 = pb.solve(np.arange(5), compiled=True)[0]
        pb.lm_fit(H0, np.arange(5), np.ones(5), pb.initial)
        pb.lm_fit(H0)
        fit_covariance(pb, H0, np.arange(5))
    return time.perf_counter() - t0
