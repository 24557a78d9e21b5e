"""Each plane's Delaunay mesh drawn on image 1 (the paper's Fig. 4, top).

The triangles come from :func:`hafpipe.features.delaunay.delaunay_triangles`
(with ``drop_degenerate=True`` and the other planes' points excluded) unless
the caller gives them.
"""
from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from ..errors import InputError
from ..features.delaunay import delaunay_triangles
from .captions import draw_legend
from .colors import darker, plane_color_bgr
from .drawing import _ONE, _OUTLIER_BGR, _SHIFT, _dot_radius, _fixed_points, _image_points_labels


def draw_plane_meshes(img, x, labels, triangles_per_plane: Mapping[int, np.ndarray] | None = None,
                      alpha: float = 0.35, max_edge_factor: float = 4.0,
                      draw_points: bool = True, legend: bool = True) -> np.ndarray:
    """Each plane's Delaunay mesh in its colour: translucent fill, edges, points.

    As in the paper's Fig. 4 (top). Planes with fewer than three points get
    their points only; outliers are small grey dots.

    Parameters
    ----------
    img : image accepted by :func:`as_bgr_image`
    x : (N, 2) float
        Pixel coordinates of all points.
    labels : (N,) int
        Plane id per point (negative: outlier).
    triangles_per_plane : mapping id → (T, 3) int, optional
        Triangles as indices into the rows of ``x`` (global indices). Planes
        not in the mapping are triangulated with
        :func:`hafpipe.features.delaunay.delaunay_triangles` (dropping
        degenerate triangles and those that cover other planes' points).
    alpha : float
        Opacity of the fill.
    max_edge_factor : float
        See :func:`hafpipe.features.delaunay.delaunay_triangles`.
    draw_points, legend : bool

    Returns
    -------
    (H, W, 3) uint8
    """
    out, x, lab = _image_points_labels(img, x, labels)
    if not 0.0 <= alpha <= 1.0:
        raise InputError(f"alpha must be in [0, 1], got {alpha}")
    given = {} if triangles_per_plane is None else dict(triangles_per_plane)
    ids = [int(k) for k in np.unique(lab[lab >= 0])]
    meshes: dict[int, np.ndarray] = {}
    for k in ids:
        if k in given:
            t = np.asarray(given[k])
            if t.size == 0:
                t = np.zeros((0, 3), np.int64)
            if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
                raise InputError(f"triangles_per_plane[{k}] must be (T, 3) integer indices, "
                                 f"got shape {t.shape} dtype {t.dtype}")
            if t.size and (t.min() < 0 or t.max() >= len(x)):
                raise InputError(f"triangles_per_plane[{k}] indexes outside x (N={len(x)})")
            meshes[k] = t.astype(np.int64)
        else:
            idx = np.flatnonzero(lab == k)
            others = x[(lab >= 0) & (lab != k)]
            meshes[k] = idx[delaunay_triangles(x[idx], max_edge_factor, exclude=others,
                                                   drop_degenerate=True)]
    fill = out.copy()
    # Triangles as fixed-point int32 vertices, (T, 3, 2) per plane, once.
    polys = {k: list(np.round(x[t] * _ONE).astype(np.int32)) for k, t in meshes.items()
             if len(t)}
    for k, pk in polys.items():
        cv2.fillPoly(fill, pk, plane_color_bgr(k), cv2.LINE_AA, _SHIFT)
    # blend only where something was filled, so the rest of the photo is untouched
    mask = np.any(fill != out, axis=2)
    out[mask] = (fill[mask] * alpha + out[mask] * (1.0 - alpha) + 0.5).astype(np.uint8)
    thick = max(1, round(min(out.shape[:2]) / 800))
    for k, pk in polys.items():
        cv2.polylines(out, pk, True, plane_color_bgr(k), thick, cv2.LINE_AA, _SHIFT)
    if draw_points:
        r = max(1, _dot_radius(out.shape) - 1)
        fixed = _fixed_points(x)
        for i in np.flatnonzero(lab < 0):
            cv2.circle(out, fixed[i], max(1, r - 1) * _ONE, _OUTLIER_BGR, -1, cv2.LINE_AA,
                       _SHIFT)
        colours = {k: (plane_color_bgr(k), darker(plane_color_bgr(k), 0.35)) for k in ids}
        for i in np.flatnonzero(lab >= 0):
            c, edge = colours[int(lab[i])]
            cv2.circle(out, fixed[i], (r + 1) * _ONE, edge, -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(out, fixed[i], r * _ONE, c, -1, cv2.LINE_AA, _SHIFT)
    if legend:
        entries = [(plane_color_bgr(k), f"plane {k}: {int(np.sum(lab == k))} pts, "
                    f"{len(meshes[k])} triangles") for k in ids]
        n_out = int(np.sum(lab < 0))
        if n_out:
            entries.append((_OUTLIER_BGR, f"outliers: {n_out}"))
        out = draw_legend(out, entries, avoid=x[lab >= 0])
    return out
