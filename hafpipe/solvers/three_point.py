"""3PT: homography from ≥ 3 point correspondences and F (paper, section 2.1)."""
from __future__ import annotations

from ._linear import constrained_solve, flatten_rows, point_rows, weighted


def three_point(x1, x2, basis, point_weight=None):
    """Homography compatible with F from point correspondences.

    The compatible homographies ``H = M + e2 vᵀ`` (eq. 4, see
    :func:`hafpipe.geometry.plane_compatible_basis`) are substituted into the
    DLT rows; each point pair then gives one independent equation in ``v``
    (its two rows coincide when it satisfies the epipolar constraint), so
    three pairs determine H.

    Parameters
    ----------
    x1, x2 : (..., N, 2), N ≥ 3.
    basis : (M (3, 3), e2 (3,)) from ``plane_compatible_basis(F)`` in the
        same coordinates as the points.
    point_weight : scalar or (..., N), optional.

    Returns
    -------
    H : (..., 3, 3), ok : (...,) bool.
    """
    M, e = basis
    B = flatten_rows(weighted(point_rows(x1, x2), point_weight))
    return constrained_solve(B, M, e, x1)
