"""Affines derived from the point correspondences themselves.

* :func:`delaunay_affines` — the paper's method (section 4.2): triangulate a
  plane's points in image 1 (Delaunay), fit the 3PT homography of each
  triangle (its three vertices and F), and take that homography's affine
  (eqs. 9–13) at each vertex: every incident triangle gives one AC.
* :func:`grid_delaunay_affines` — the same on a mesh of the plane's points
  thinned to one per grid cell: every point gets the affine, at the point,
  of the 3PT homography of the coarse triangle that contains it. On dense
  ASIFT matches the paper's triangles are a few pixels across and their
  affines err by 10–40 %; on a 32 px grid by 0.5–3 % (``hafpipe bench
  affine``).
* :func:`neighbour_affines` — a local affine least-squares fit on each
  point's k nearest neighbours (no F needed); a starting point for
  segmentation and photometric refinement when a matcher gave no frames.

Both inherit the point noise, and their errors are correlated with it.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from ..solvers.problem import rank2
from ..geometry import Normalization, affine_from_homography, plane_compatible_basis
from ..solvers import three_point


def _delaunay(x: np.ndarray, max_edge_factor: float):
    """Delaunay mesh of points (N, 2): (mesh, triangles (T, 3) int64, short (T,) bool).

    ``short`` marks the triangles whose longest edge is at most
    ``max_edge_factor`` × the median edge length (the others bridge gaps of
    the plane's support). None when there is no mesh (fewer than 3 points,
    or qhull fails: all points collinear/coincident).
    """
    if len(x) < 3:
        return None
    try:
        mesh = Delaunay(x)
    except Exception:  # qhull: all points collinear/coincident
        return None
    tri = mesh.simplices.astype(np.int64)
    e = np.stack([np.linalg.norm(x[tri[:, i]] - x[tri[:, (i + 1) % 3]], axis=1)
                  for i in range(3)], axis=1)
    return mesh, tri, e.max(axis=1) <= max_edge_factor * np.median(e)


def delaunay_triangles(x: np.ndarray, max_edge_factor: float = 4.0) -> np.ndarray:
    """Delaunay triangles (T, 3) of points (N, 2), dropping sliver/long ones.

    Triangles with an edge longer than ``max_edge_factor`` × the median edge
    length (they bridge gaps of the plane's support) are removed.
    """
    d = _delaunay(x, max_edge_factor)
    if d is None:
        return np.empty((0, 3), dtype=np.int64)
    _, tri, keep = d
    return tri[keep]


def grid_thin(x: np.ndarray, cell: float) -> np.ndarray:
    """Indices (sorted) of one point per ``cell``×``cell`` square (the first in order)."""
    keys = np.floor((x - x.min(axis=0)) / max(float(cell), 1e-9)).astype(np.int64)
    _, first = np.unique(keys[:, 0] * 1_000_003 + keys[:, 1], return_index=True)
    return np.sort(first)


def _three_point_homographies(x1, x2, F, tri):
    """3PT homography (pixels) of each triangle (T, 3) and its ok flag."""
    norm = Normalization.from_points(x1, x2)
    basis = plane_compatible_basis(rank2(norm.fundamental(F)))
    Hn, ok = three_point(norm.points1(x1)[tri], norm.points2(x2)[tri], basis)
    return norm.denormalize_homography(Hn), ok


def grid_delaunay_affines(x1, x2, F, cell: float, max_edge_factor=4.0):
    """One AC per point from the 3PT homographies of a thinned Delaunay mesh.

    Parameters
    ----------
    x1, x2 : (N, 2) the plane's correspondences; F : (3, 3).
    cell : grid cell (px) of the thinning.

    Returns
    -------
    point : (M,) indices of the points inside the coarse mesh, A : (M, 2, 2),
    triangle : (M,) index of the coarse triangle.
    """
    empty = (np.empty(0, np.int64), np.empty((0, 2, 2)), np.empty(0, np.int64))
    sub = grid_thin(x1, cell)
    d = _delaunay(x1[sub], max_edge_factor)
    if d is None:
        return empty
    mesh, tri, usable = d
    H, ok = _three_point_homographies(x1, x2, F, sub[tri])
    usable &= ok
    s = mesh.find_simplex(x1)
    inside = s >= 0
    inside[inside] &= usable[s[inside]]
    point = np.nonzero(inside)[0]
    A = affine_from_homography(H[s[point]], x1[point][:, None, :])[:, 0]
    good = np.all(np.isfinite(A), axis=(1, 2))
    return point[good], A[good], s[point][good]


def delaunay_affines(x1, x2, F, triangles=None, max_edge_factor=4.0):
    """The paper's Delaunay/3PT affines of one plane.

    Parameters
    ----------
    x1, x2 : (N, 2) the plane's correspondences.
    F : (3, 3) fundamental matrix.
    triangles : (T, 3) optional; Delaunay of x1 by default.

    Returns
    -------
    point : (M,) index of the vertex each AC belongs to (M ≤ 3T).
    A : (M, 2, 2) the affine of its triangle's 3PT homography at the vertex.
    triangle : (M,) index of the triangle.
    """
    tri = delaunay_triangles(x1, max_edge_factor) if triangles is None else triangles
    if len(tri) == 0:
        return np.empty(0, np.int64), np.empty((0, 2, 2)), np.empty(0, np.int64)
    H, ok = _three_point_homographies(x1, x2, F, tri)  # (T, 3, 3), batched
    tri_ids = np.nonzero(ok)[0]
    point = tri[tri_ids].ravel()
    triangle = np.repeat(tri_ids, 3)
    A = affine_from_homography(H[triangle], x1[point][:, None, :])[:, 0]
    good = np.all(np.isfinite(A), axis=(1, 2))
    return point[good], A[good], triangle[good]


def mean_per_point(n: int, point: np.ndarray, A: np.ndarray):
    """Average several ACs of the same point: returns (A_mean (n,2,2), count (n,))."""
    acc = np.zeros((n, 2, 2))
    np.add.at(acc, point, A)
    count = np.bincount(point, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = acc / count[:, None, None]
    mean[count == 0] = np.nan
    return mean, count


def neighbour_affines(x1, x2, k: int = 8) -> np.ndarray:
    """Local affine fit x2 ≈ M x1 + b on each point's k nearest neighbours (N, 2, 2).

    Vectorised: one batched least-squares solve for all points. Points with
    degenerate neighbourhoods get NaN.
    """
    n = len(x1)
    k = min(k + 1, n)
    if k < 3:
        return np.full((n, 2, 2), np.nan)
    _, nb = cKDTree(x1).query(x1, k)
    X = x1[nb] - x1[:, None, :]  # centred on the point: (n, k, 2)
    Y = x2[nb] - x2[:, None, :]
    XtX = np.einsum("nki,nkj->nij", X, X)
    XtY = np.einsum("nki,nkj->nij", X, Y)
    det = np.linalg.det(XtX)
    ok = det > 1e-9 * np.einsum("nii->n", XtX) ** 2
    M = np.full((n, 2, 2), np.nan)
    M[ok] = np.swapaxes(np.linalg.solve(XtX[ok], XtY[ok]), 1, 2)
    return M
