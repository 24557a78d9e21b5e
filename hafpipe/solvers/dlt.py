"""Normalized DLT: homography from ≥ 4 point correspondences (HZ alg. 4.2)."""
from __future__ import annotations

from ._linear import flatten_rows, homogeneous_solve, point_rows, weighted


def dlt(x1, x2, point_weight=None):
    """Homography from point correspondences by the direct linear transform.

    Parameters
    ----------
    x1, x2 : (..., N, 2), N ≥ 4 — already normalized by the caller if wanted.
    point_weight : scalar or (..., N), optional — rows are multiplied by it
        (1/σ of the point noise).

    Returns
    -------
    H : (..., 3, 3) with x2 ≃ H x1 (unit Frobenius norm), ok : (...,) bool.
    """
    B = flatten_rows(weighted(point_rows(x1, x2), point_weight))
    return homogeneous_solve(B, x1)
