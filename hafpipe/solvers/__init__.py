"""Minimal and over-determined homography solvers, one problem per module.

Every solver is a pure function of arrays, vectorised over leading batch
dimensions, returning ``(H, ok)``; ``ok`` is False for samples that do not
determine a homography (``dlt``, ``three_point``, ``ha``, ``haf``; ``rhe/``,
the rotation-axis search of RHE; ``refine``, Levenberg–Marquardt).
:data:`SOLVERS` names the sampled solvers with what each needs: the one-shot
API (:func:`hafpipe.solvers.problem.estimate_homography`) and hafpipe's
RANSAC (:mod:`hafpipe.robust.homography`) dispatch on it; the stages, the
evaluations and the CLI go through the method registry
(:data:`hafpipe.methods.REGISTRY`), whose entries name a solver.

``problem.py``: the immutable :class:`~hafpipe.solvers.problem.Problem` that
prepares a correspondence set once (normalization, F basis, row weights);
``weighting.py``: the affine σ and row weights as values
(:class:`~hafpipe.solvers.weighting.AffineWeighting`); ``conditioning.py``:
how near a point set is to one that leaves H undetermined (the one-shot
fits refuse nearly collinear DLT/3PT points).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .dlt import dlt
from .ha import ha
from .haf import haf
from .refine import lm_refine, refine_homography
from .three_point import three_point


#: Cheap tests a robust estimator can run on a minimal sample before solving
#: it (:attr:`Solver.sample_test`; implemented by
#: :meth:`hafpipe.robust.homography.HomographyEstimator.sample_ok`):
#: ``"affine_det"`` — the ACs of a sample have one sign of det A (a plane
#: seen from the front of both cameras; samples of ≥ 2 ACs);
#: ``"triangles"`` — every triangle of a 4-point sample changes orientation
#: alike between the images (Marquez-Neila et al. 2013, as in OpenCV).
SAMPLE_TESTS = ("affine_det", "triangles")


@dataclass(frozen=True)
class Solver:
    """A homography solver and what it needs.

    Attributes
    ----------
    name : key in :data:`SOLVERS`.
    sample_size : minimal number of correspondences.
    uses_affines, uses_fundamental : what ``solve`` reads besides the points.
    solve : ``solve(x1, x2, A, basis, point_weight, affine_weight) -> (H, ok)``.
    summary : one line.
    sample_test : one of :data:`SAMPLE_TESTS` or None (no test).
    """

    name: str
    sample_size: int
    uses_affines: bool
    uses_fundamental: bool
    solve: Callable
    summary: str
    sample_test: str | None = None


SOLVERS: dict[str, Solver] = {
    "dlt": Solver("dlt", 4, False, False,
                  lambda x1, x2, A, basis, pw, aw: dlt(x1, x2, pw),
                  "normalized DLT from ≥4 points", sample_test="triangles"),
    "3pt": Solver("3pt", 3, False, True,
                  lambda x1, x2, A, basis, pw, aw: three_point(x1, x2, basis, pw),
                  "homography from ≥3 points and F (eq. 4 in DLT)"),
    "ha": Solver("ha", 2, True, False,
                 lambda x1, x2, A, basis, pw, aw: ha(x1, x2, A, pw, aw),
                 "homography from ≥2 affine correspondences (eqs. 5–7)",
                 sample_test="affine_det"),
    "haf": Solver("haf", 1, True, True,
                  lambda x1, x2, A, basis, pw, aw: haf(x1, x2, A, basis, pw, aw),
                  "homography from ≥1 affine correspondence and F (eq. 8)",
                  sample_test="affine_det"),
}

__all__ = ["SOLVERS", "SAMPLE_TESTS", "Solver", "dlt", "ha", "haf", "three_point",
           "refine_homography", "lm_refine"]
