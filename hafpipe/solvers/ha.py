"""HA: homography from ≥ 2 affine correspondences (paper, section 2.2)."""
from __future__ import annotations

from ._linear import affine_rows, flatten_rows, homogeneous_solve, point_rows, weighted


def ha(x1, x2, A, point_weight=None, affine_weight=None):
    """Homography from point pairs and their local affine transformations.

    Each AC gives the four affine rows of eq. 5 (with the misprints of the
    printed eq. 7 corrected, see ``NOTES.md``) and the two DLT rows of eq. 6;
    the stacked homogeneous system ``B h = 0`` (eq. 7) is solved by SVD.

    Parameters
    ----------
    x1, x2 : (..., N, 2), N ≥ 2.
    A : (..., N, 2, 2) Jacobians ∂x2/∂x1.
    point_weight, affine_weight : scalar or (..., N), optional — row weights
        (1/σ of the point noise in the current units, 1/σ of each affine
        entry's noise).

    Returns
    -------
    H : (..., 3, 3) unit Frobenius norm, ok : (...,) bool.
    """
    B = flatten_rows(
        weighted(point_rows(x1, x2), point_weight),
        weighted(affine_rows(x1, x2, A), affine_weight),
    )
    return homogeneous_solve(B, x1)
