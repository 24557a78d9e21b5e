"""Delaunay meshes and grid thinning of matched points, and the affines derived from them.

The one home of both mesh rules (RHE's edges,
:func:`hafpipe.methods.rhe_edges`, the affine stage, the benchmarks and the
pictures of :mod:`hafpipe.viz` all use them):

* :func:`delaunay_triangles` — a plane's Delaunay triangles without the
  long ones (longest edge > ``max_edge_factor`` × the median edge length),
  optionally without degenerate ones or ones covering other points;
* :func:`grid_thin` — at most one point per grid square (per plane), the
  first in order or the one nearest the square's centre.

Affines derived from the point correspondences themselves:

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
from scipy.spatial import Delaunay, QhullError, cKDTree

from ..errors import InputError
from ..geometry import Normalization, affine_from_homography, plane_compatible_basis, rank2
from ..solvers import three_point


def _mesh(x, max_edge_factor=4.0, max_edge=None, measure=None, drop_degenerate=False):
    """Delaunay mesh of points (N, 2): ``(mesh, triangles (T, 3) int64, keep (T,) bool)``.

    ``keep`` is the edge rule of :func:`delaunay_triangles` (and, with
    ``drop_degenerate``, its area rule). None when there is no mesh: fewer
    than 3 points, or qhull fails (all points collinear or coincident).
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 3:
        return None
    try:
        mesh = Delaunay(x)
    except (QhullError, ValueError):  # collinear, coincident or inf points; NaN (ValueError)
        return None
    tri = mesh.simplices.astype(np.int64)
    if not len(tri):
        return None
    m = x if measure is None else np.asarray(measure, dtype=np.float64)
    if m.shape != x.shape:
        raise InputError(f"measure must have shape {x.shape}, got {m.shape}")
    a, b, c = m[tri[:, 0]], m[tri[:, 1]], m[tri[:, 2]]
    e = np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                  np.linalg.norm(a - c, axis=1)], axis=1)
    if max_edge is None:
        # each interior edge is shared by two triangles; the median is robust to that
        max_edge = max_edge_factor * float(np.median(e))
    keep = e.max(axis=1) <= max_edge
    if drop_degenerate:
        area2 = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
        keep &= area2 > 1e-9 * max(max_edge, 1e-12) ** 2
    return mesh, tri, keep


def delaunay_triangles(x: np.ndarray, max_edge_factor: float = 4.0, *,
                       max_edge: float | None = None, measure=None, exclude=None,
                       drop_degenerate: bool = False) -> np.ndarray:
    """Delaunay triangles of one plane's 2D points, without the long ones.

    The Delaunay triangulation covers the convex hull, so a non-convex point
    set gets long, thin triangles across the gaps of the plane's support and
    along its hull. A triangle is dropped when its longest edge is longer
    than ``max_edge``, by default ``max_edge_factor`` × the median edge
    length of the whole triangulation (the median over the 3T edges of the T
    triangles, interior edges counted twice).

    Parameters
    ----------
    x : (N, 2) float
        The points.
    max_edge_factor : float
        Longest edge kept, as a multiple of the median edge length.
    max_edge : float, optional
        Absolute edge threshold (overrides ``max_edge_factor``).
    measure : (N, 2) float, optional
        Coordinates in which edge lengths are measured (default: ``x``), e.g.
        triangulate a 3D plane in its own coordinates but judge edges in the
        image, where point density does not fall off with depth.
    exclude : (K, 2) float, optional
        Points (e.g. of other planes) no kept triangle may contain: the
        triangles containing one are dropped. Non-finite rows are ignored.
    drop_degenerate : bool
        Also drop the triangles of (near) zero area: twice the area at most
        ``1e-9 · max_edge²``. The pictures of :mod:`hafpipe.viz` use it; the
        affine sources and :func:`hafpipe.methods.rhe_edges` do not (their
        outputs must not change), which is why it is a parameter.

    Returns
    -------
    (T, 3) int64
        Vertex indices into ``x``; empty (0, 3) when there are fewer than
        three points or all are collinear or coincident.
    """
    d = _mesh(x, max_edge_factor, max_edge, measure, drop_degenerate)
    if d is None:
        return np.empty((0, 3), dtype=np.int64)
    mesh, tri, keep = d
    if exclude is not None:
        ex = np.asarray(exclude, dtype=np.float64).reshape(-1, 2)
        ex = ex[np.all(np.isfinite(ex), axis=1)]
        if len(ex):
            hit = mesh.find_simplex(ex)
            keep[np.unique(hit[hit >= 0])] = False
    return tri[keep]


GRID_PICKS = ("first", "centre")
"""Which point a cell of :func:`grid_thin` keeps."""


def grid_thin(x: np.ndarray, cell: float, labels=None, *, origin=None,
              pick: str = "first") -> np.ndarray:
    """Indices of a thinned subset: at most one point per ``cell``×``cell`` square.

    The grid's squares are ``origin + cell·[i, i+1) × cell·[j, j+1)``.

    Parameters
    ----------
    x : (N, 2) float
        The points.
    cell : float
        Side of a square, in the units of ``x`` (> 0).
    labels : (N,) int, optional
        Thin each label (plane) separately, so that overlapping planes each
        keep their points; points with a negative label (outliers) are
        dropped. Without labels all points are one set.
    origin : (2,) float, optional
        Corner of the grid; default: the per-coordinate minimum of ``x``.
        Pass ``(0, 0)`` for a grid aligned with the image's pixel origin.
    pick : {"first", "centre"}
        The point a square keeps: ``"first"`` — the one with the smallest
        index (the matches are sorted best first, so the best match);
        ``"centre"`` — the one nearest the square's centre (ties: the smaller
        index), which spreads the kept points evenly (the arrows of
        :func:`hafpipe.viz.draw_normals`).

    Returns
    -------
    (M,) int64
        Sorted indices into ``x``.

    Raises
    ------
    InputError
        ``cell`` is not positive, ``pick`` unknown, or shapes disagree.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2:
        raise InputError(f"x must have shape (N, 2), got {x.shape}")
    if not cell > 0:
        raise InputError(f"grid cell must be > 0, got {cell}")
    if pick not in GRID_PICKS:
        raise InputError(f"pick must be one of {GRID_PICKS}, got {pick!r}")
    if labels is None:
        lab = np.zeros(len(x), np.int64)
    else:
        lab = np.asarray(labels).astype(np.int64).ravel()
        if lab.shape != (len(x),):
            raise InputError(f"labels must have shape ({len(x)},), got {lab.shape}")
    if len(x) == 0:
        return np.zeros(0, np.int64)
    o = x.min(axis=0) if origin is None else np.asarray(origin, dtype=np.float64)
    keep = []
    for k in np.unique(lab[lab >= 0]):
        idx = np.flatnonzero(lab == k)
        sq = np.floor((x[idx] - o) / cell)
        if pick == "first":
            _, first = np.unique(sq, axis=0, return_index=True)
            keep.append(idx[first])
        else:
            dist = np.linalg.norm(x[idx] - (o + (sq + 0.5) * cell), axis=1)
            order = np.lexsort((dist, sq[:, 1], sq[:, 0]))
            s = sq[order]
            first = np.ones(len(order), bool)
            first[1:] = np.any(s[1:] != s[:-1], axis=1)
            keep.append(idx[order[first]])
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, np.int64)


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
    d = _mesh(x1[sub], max_edge_factor)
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
    """Average the several ACs each point got (e.g. one per incident triangle).

    Parameters
    ----------
    n : int
        Number of points.
    point : (M,) int
        Point index of each AC.
    A : (M, 2, 2) float
        The ACs.

    Returns
    -------
    mean : (n, 2, 2) float64
        Mean AC per point, NaN for points without any.
    count : (n,) int64
        Number of ACs averaged per point.
    """
    acc = np.zeros((n, 2, 2))
    np.add.at(acc, point, A)
    count = np.bincount(point, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = acc / count[:, None, None]
    mean[count == 0] = np.nan
    return mean, count


def neighbour_affines(x1, x2, k: int = 8) -> np.ndarray:
    """Local affine fit ``x2 ≈ M x1 + b`` on each point's k nearest neighbours.

    Vectorised: one batched least-squares solve for all points (neighbours
    found in image 1, the point itself included, fit centred on the point).

    Parameters
    ----------
    x1, x2 : (N, 2) float
        Correspondences.
    k : int
        Neighbours per point (besides the point itself).

    Returns
    -------
    (N, 2, 2) float64
        ``M`` per point; NaN where the neighbourhood is degenerate
        (collinear, or fewer than 3 points in all).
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
