"""Minimal and over-determined homography solvers, one problem per module.

Every solver is a pure function of arrays, vectorised over leading batch
dimensions, returning ``(H, ok)``; ``ok`` is False for samples that do not
determine a homography. The registry :data:`SOLVERS` is what the API, RANSAC
and the CLI dispatch on.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .dlt import dlt
from .ha import ha
from .haf import haf
from .refine import lm_refine, refine_homography
from .three_point import three_point


@dataclass(frozen=True)
class Solver:
    """A homography solver and what it needs.

    ``solve(x1, x2, A, basis, point_weight, affine_weight) -> (H, ok)``.
    """

    name: str
    sample_size: int
    uses_affines: bool
    uses_fundamental: bool
    solve: Callable
    summary: str


SOLVERS: dict[str, Solver] = {
    "dlt": Solver("dlt", 4, False, False,
                  lambda x1, x2, A, basis, pw, aw: dlt(x1, x2, pw),
                  "normalized DLT from ≥4 points"),
    "3pt": Solver("3pt", 3, False, True,
                  lambda x1, x2, A, basis, pw, aw: three_point(x1, x2, basis, pw),
                  "homography from ≥3 points and F (eq. 4 in DLT)"),
    "ha": Solver("ha", 2, True, False,
                 lambda x1, x2, A, basis, pw, aw: ha(x1, x2, A, pw, aw),
                 "homography from ≥2 affine correspondences (eqs. 5–7)"),
    "haf": Solver("haf", 1, True, True,
                  lambda x1, x2, A, basis, pw, aw: haf(x1, x2, A, basis, pw, aw),
                  "homography from ≥1 affine correspondence and F (eq. 8)"),
}

__all__ = ["SOLVERS", "Solver", "dlt", "ha", "haf", "three_point", "refine_homography", "lm_refine"]
