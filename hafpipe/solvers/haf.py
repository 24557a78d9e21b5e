"""HAF: homography from ≥ 1 affine correspondence and F (paper, section 2.3)."""
from __future__ import annotations

from ._linear import affine_rows, constrained_solve, flatten_rows, point_rows, weighted


def haf(x1, x2, A, basis, point_weight=None, affine_weight=None):
    """Homography compatible with F from affine correspondences.

    Substituting ``H = M + e2 vᵀ`` into the affine rows gives the paper's
    eq. 8 (``C y = d`` with ``y = v = h3`` when ``e2 = (ex, ey, 1)`` and
    ``M = [f2; −f1; 0]``); the two DLT rows of each pair are added as in 3PT.
    One AC gives 4 + 2 equations for the 3 unknowns, solved in the least
    squares sense.

    Parameters
    ----------
    x1, x2 : (..., N, 2), N ≥ 1.
    A : (..., N, 2, 2).
    basis : (M, e2) from ``plane_compatible_basis(F)`` in the same coordinates.
    point_weight, affine_weight : scalar or (..., N), optional.

    Returns
    -------
    H : (..., 3, 3), ok : (...,) bool.
    """
    M, e = basis
    B = flatten_rows(
        weighted(point_rows(x1, x2), point_weight),
        weighted(affine_rows(x1, x2, A), affine_weight),
    )
    return constrained_solve(B, M, e, x1)
