"""Found planes against ground-truth planes: the rules of ``hafpipe eval planes``.

Pure functions of arrays and small records, so that they can be tested on
hand-built run results (:mod:`hafpipe.eval.planes` reads the run folders and
builds the records).

Support
-------
A found plane's inlier match ``(x1, x2)`` *supports* a ground-truth plane
``k`` of the pair when both hold:

* the plane's ground-truth homography ``H_k`` (from the cameras) maps it
  within ``support_px``: ``‖x2 − H_k x1‖ < support_px`` — the match is
  consistent with a point *on* that plane;
* ``x1`` lies in the plane's projected region in image 1, dilated by
  ``region_margin_px``: the convex hull of all its 3D points projected by
  P1 (the extent of the plane the data set knows). ``H_k`` alone is satisfied by
  every point near the plane's infinite extension (along the intersection
  line with another plane, or anywhere when the parallax is small); the
  region keeps the support to the plane's extent.

A match supporting several planes supports the one whose ``H`` maps it
closest (:func:`support_labels`; −1 for none).

Matching
--------
A found plane is *on* ground-truth plane ``k`` when a strict majority
(share > ``majority``, 0.5 by default) of its inliers supports ``k``
(:func:`match_planes`). Each ground-truth plane is *found* by the found
plane on it with the most supporting inliers; every other found plane is
*spurious*, with its reason:

* ``split`` — a second found plane on a ground-truth plane already found
  (the plane was cut in two);
* ``mixture`` — no ground-truth plane holds the majority, and at least half
  of its inliers support some ground-truth plane (points of several planes
  mixed into one "plane");
* ``off-plane`` — most of its inliers support no ground-truth plane (a
  plane of matches off the scene's large planes: outliers, clutter, or a
  structure with no ground-truth plane).

A found plane on a ground-truth plane that is not scored (fewer 3D points
than ``min_points``) is neither found nor spurious: it is listed as
*unscored*.

Measures
--------
*Normal error*: the angle between the found plane's normal (the pipeline's
``normals.json``, camera-1 frame, ``nᵀX1 = d`` with ``d > 0``) and the
ground-truth normal in the same frame and orientation (signs matter).
*Coverage*: the share of the ground-truth plane's corners (projected into
image 1) inside the found plane's region, the Delaunay mesh of its inliers
in image 1 without the long triangles — the mesh the pipeline draws in
``render/planes.png`` (:func:`hafpipe.features.delaunay.delaunay_triangles`
with the run's ``affine.max_edge_factor``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..geometry import transfer_error
from ..geometry.normals import angle_between

__all__ = ["GroundTruthPlane", "FoundPlane", "MatchOptions", "PairMatching",
           "points_in_triangles", "in_hull", "support_labels", "match_planes",
           "normal_error_deg"]


@dataclass(frozen=True, eq=False)
class GroundTruthPlane:
    """A ground-truth plane in one pair, in camera-1 coordinates.

    Attributes
    ----------
    name : ``"P<k>"`` (k: the index of the world plane).
    normal : (3,) unit normal, ``nᵀX1 = d``, ``d > 0``; d : float.
    H : (3, 3) ground-truth homography image 1 → image 2.
    corners1 : (M, 2) its ground-truth corners projected into image 1 (its
        3D points seen in both views).
    region1 : (R, 2) the points whose convex hull is its region in image 1
        (all its 3D points in front of camera 1, projected).
    n_world_points : 3D points of the world plane.
    scored : whether the plane is evaluated (``n_world_points`` ≥ the
        evaluation's ``min_points``).
    """

    name: str
    normal: np.ndarray
    d: float
    H: np.ndarray
    corners1: np.ndarray
    region1: np.ndarray
    n_world_points: int
    scored: bool = True


@dataclass(frozen=True, eq=False)
class FoundPlane:
    """A plane the pipeline reported (``summary.json``/``normals.json``).

    Attributes
    ----------
    id : plane id of the run.
    x1, x2 : (M, 2) its inlier matches.
    normal : (3,) its normal in camera-1 coordinates, or None.
    normal_from_points : (3,) the robust mean of its per-point normals, or None.
    triangles : (T, 3) its region: a triangle mesh on ``x1`` (indices).
    """

    id: int
    x1: np.ndarray
    x2: np.ndarray
    normal: np.ndarray | None = None
    normal_from_points: np.ndarray | None = None
    triangles: np.ndarray = field(default_factory=lambda: np.empty((0, 3), np.int64))


@dataclass(frozen=True)
class MatchOptions:
    """The thresholds of the support and matching rules (module docstring).

    Attributes
    ----------
    support_px : transfer error under a ground-truth H of a supporting match (px).
    region_margin_px : dilation of a ground-truth plane's projected region (px).
    majority : share of a found plane's inliers that must support one
        ground-truth plane for the found plane to be on it (strictly more).
    """

    support_px: float = 3.0
    region_margin_px: float = 20.0
    majority: float = 0.5


@dataclass
class PairMatching:
    """The outcome of :func:`match_planes` for one pair.

    Attributes
    ----------
    per_plane : one dict per scored ground-truth plane: ``gt_plane``,
        ``n_points``, ``found``, ``plane`` (found id or None), ``n_inliers``,
        ``purity`` (share of the found plane's inliers on it),
        ``normal_error_deg``, ``points_normal_error_deg``, ``coverage``,
        ``nearest_normal_deg`` (smallest angle to any found plane's normal).
    spurious : one dict per spurious found plane: ``plane``, ``n_inliers``,
        ``reason`` (text), ``kind`` (``split``/``mixture``/``off-plane``),
        ``shares`` (ground-truth plane name or ``"none"`` → share).
    unscored : found planes on a ground-truth plane that is not scored
        (``plane``, ``n_inliers``, ``gt_plane``, ``share``).
    """

    per_plane: list = field(default_factory=list)
    spurious: list = field(default_factory=list)
    unscored: list = field(default_factory=list)


def points_in_triangles(p, vertices, triangles) -> np.ndarray:
    """(N,) bool: which points ``p`` (N, 2) lie in at least one triangle.

    Parameters
    ----------
    p : (N, 2) query points.
    vertices : (V, 2); triangles : (T, 3) indices into ``vertices``.

    Returns
    -------
    (N,) bool (boundary points count as inside, to 1e-9 relative).
    """
    p = np.asarray(p, np.float64).reshape(-1, 2)
    out = np.zeros(len(p), bool)
    tri = np.asarray(triangles, np.int64).reshape(-1, 3)
    if not len(p) or not len(tri):
        return out
    v = np.asarray(vertices, np.float64)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    e1, e2 = b - a, c - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 0
    a, e1, e2, det = a[ok], e1[ok], e2[ok], det[ok]
    eps = 1e-9
    step = max(1, 2_000_000 // max(len(a), 1))
    for s in range(0, len(p), step):
        q = p[s:s + step, None, :] - a[None]                    # (n, T, 2)
        u = (q[..., 0] * e2[:, 1] - q[..., 1] * e2[:, 0]) / det
        w = (e1[:, 0] * q[..., 1] - e1[:, 1] * q[..., 0]) / det
        out[s:s + step] = np.any((u >= -eps) & (w >= -eps) & (u + w <= 1 + eps), axis=1)
    return out


def in_hull(p, points, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: which points ``p`` lie within ``margin`` px of the convex
    hull of ``points`` (M, 2) (all False when M < 3 or the hull is flat)."""
    import cv2

    p = np.asarray(p, np.float64).reshape(-1, 2)
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 3 or not len(p):
        return np.zeros(len(p), bool)
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)
    if len(hull) < 3 or abs(cv2.contourArea(hull)) <= 0:
        return np.zeros(len(p), bool)
    hull = hull.reshape(-1, 1, 2)
    dist = np.array([cv2.pointPolygonTest(hull, (float(x), float(y)), True) for x, y in p])
    return dist >= -margin


def support_labels(x1, x2, planes, options: MatchOptions = MatchOptions()) -> np.ndarray:
    """The ground-truth plane each match supports (module docstring).

    Parameters
    ----------
    x1, x2 : (N, 2) matches.
    planes : list of :class:`GroundTruthPlane`.
    options : :class:`MatchOptions` (``support_px``, ``region_margin_px``).

    Returns
    -------
    (N,) int64: index into ``planes``, −1 where the match supports none.
    """
    x1 = np.asarray(x1, np.float64).reshape(-1, 2)
    x2 = np.asarray(x2, np.float64).reshape(-1, 2)
    if not planes or not len(x1):
        return np.full(len(x1), -1, np.int64)
    err = np.full((len(planes), len(x1)), np.inf)
    for k, pl in enumerate(planes):
        e = transfer_error(pl.H, x1, x2)
        e = np.where(np.isfinite(e), e, np.inf)
        inside = in_hull(x1, pl.region1, options.region_margin_px)
        err[k] = np.where(inside & (e < options.support_px), e, np.inf)
    best = np.argmin(err, axis=0)
    return np.where(np.isfinite(err[best, np.arange(len(x1))]), best, -1).astype(np.int64)


def normal_error_deg(n_found, n_true) -> float:
    """Angle (degrees) between two oriented normals; NaN when one is None."""
    if n_found is None or n_true is None:
        return math.nan
    return float(np.degrees(angle_between(np.asarray(n_found, np.float64),
                                          np.asarray(n_true, np.float64))))


def _shares(labels, planes) -> dict:
    n = max(len(labels), 1)
    out = {pl.name: float(np.sum(labels == k) / n) for k, pl in enumerate(planes)
           if np.any(labels == k)}
    none = float(np.sum(labels < 0) / n)
    if none > 0:
        out["none"] = none
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _share_text(shares: dict) -> str:
    return ", ".join(f"{k} {100 * v:.0f} %" for k, v in shares.items())


def match_planes(found, planes, options: MatchOptions = MatchOptions()) -> PairMatching:
    """Match a pair's found planes to its ground-truth planes (module docstring).

    Parameters
    ----------
    found : list of :class:`FoundPlane`.
    planes : list of :class:`GroundTruthPlane` (scored and not).
    options : :class:`MatchOptions`.

    Returns
    -------
    PairMatching (without the ``pair`` key, which the caller adds).
    """
    out = PairMatching()
    on = {}                   # found id → (gt index, share, labels)
    for f in found:
        lab = support_labels(f.x1, f.x2, planes, options)
        counts = np.bincount(lab[lab >= 0], minlength=len(planes)) if len(lab) else \
            np.zeros(len(planes), np.int64)
        k = int(np.argmax(counts)) if len(planes) else -1
        share = float(counts[k] / len(lab)) if len(lab) and k >= 0 else 0.0
        on[f.id] = (k if share > options.majority else -1, share, lab)
    best = {}                 # gt index → found plane with the most support on it
    for f in found:
        k, _, lab = on[f.id]
        if k >= 0 and (k not in best or np.sum(lab == k) > np.sum(on[best[k].id][2] == k)):
            best[k] = f
    for f in found:
        k, share, lab = on[f.id]
        shares = _shares(lab, planes)
        if k >= 0 and best[k] is f:
            if not planes[k].scored:
                out.unscored.append({"plane": f.id, "n_inliers": len(f.x1),
                                     "gt_plane": planes[k].name, "share": share})
            continue
        if k >= 0:
            kind = "split"
            reason = (f"split: a second plane on {planes[k].name} ({100 * share:.0f} % of its "
                      f"inliers), which plane {best[k].id} holds with "
                      f"{int(np.sum(on[best[k].id][2] == k))} inliers")
        elif shares.get("none", 0.0) >= 0.5:
            kind = "off-plane"
            reason = f"off-plane: most inliers on no ground-truth plane ({_share_text(shares)})"
        else:
            kind = "mixture"
            reason = f"mixture: no ground-truth plane holds the majority ({_share_text(shares)})"
        out.spurious.append({"plane": f.id, "n_inliers": len(f.x1), "reason": reason,
                             "kind": kind, "shares": shares})
    normals = [f.normal for f in found if f.normal is not None]
    for k, pl in enumerate(planes):
        if not pl.scored:
            continue
        nearest = min((normal_error_deg(n, pl.normal) for n in normals), default=math.nan)
        row = {"gt_plane": pl.name, "n_points": len(pl.corners1), "found": k in best,
               "plane": None, "n_inliers": 0, "purity": None, "normal_error_deg": None,
               "points_normal_error_deg": None, "coverage": 0.0,
               "nearest_normal_deg": nearest}
        if k in best:
            f = best[k]
            inside = points_in_triangles(pl.corners1, f.x1, f.triangles)
            row.update(plane=f.id, n_inliers=len(f.x1), purity=on[f.id][1],
                       normal_error_deg=normal_error_deg(f.normal, pl.normal),
                       points_normal_error_deg=normal_error_deg(f.normal_from_points,
                                                                pl.normal),
                       coverage=float(inside.mean()) if len(inside) else 0.0)
        out.per_plane.append(row)
    return out
