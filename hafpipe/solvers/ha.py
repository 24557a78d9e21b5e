"""HA: homography from ≥ 2 affine correspondences (paper, section 2.2)."""
from __future__ import annotations

from ._linear import affine_rows, flatten_rows, homogeneous_solve, point_rows, weighted


def ha(x1, x2, A, point_weight=None, affine_weight=None):
    """Homography from point pairs and their local affine transformations.

    Each AC gives the four affine rows of eq. 5 — the Jacobian relations of
    eqs. 9–13 multiplied by the scale ``s = h31 u1 + h32 v1 + h33`` — and the
    two DLT rows of eq. 6; the stacked homogeneous system ``B h = 0`` (eq. 7)
    is solved by SVD. The matrix printed as eq. 7 in the paper (Barath &
    Hajder) has two misprints that the rows here
    (:func:`hafpipe.solvers._linear.affine_rows`, derived from eq. 5) do not
    copy: in row 1 the h32 coefficient is −a11·v1, in row 4 the h31
    coefficient is −a22·u1, as expanding eq. 5 gives.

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
