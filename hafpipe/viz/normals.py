"""Surface normals drawn as arrows at the plane points (the paper's Fig. 4 bottom, Figs. 5–6).

Conventions: camera 2 relative to camera 1 is ``X2 = R X1 + t``; 3D points
and normals are given in camera-1 coordinates. The arrows are thinned with
:func:`hafpipe.features.delaunay.grid_thin` (per plane, a pixel-aligned grid,
the point nearest each square's centre).
"""
from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from ..errors import InputError
from ..features.delaunay import grid_thin
from ..types import as_matrix3, as_points
from .captions import _LAYOUTS, caption_strip, draw_legend, plane_caption, side_by_side
from .colors import darker, plane_color_bgr
from .drawing import (_ONE, _SHIFT, _as_labels, _as_points3, _as_vector3, _dot_radius, _fix,
                      _image_points_labels, _unit, as_bgr_image)


def _arrow_subset(x, step: float, labels) -> np.ndarray:
    """The points that get an arrow: one per ``step``×``step`` pixel square and plane.

    :func:`hafpipe.features.delaunay.grid_thin` on a grid aligned with the
    image origin, keeping the point nearest each square's centre (which
    spreads the arrows evenly); negative labels get none.

    Parameters
    ----------
    x : (N, 2) float
        Pixel coordinates.
    step : float
        Square side in pixels (> 0).
    labels : (N,) int
        Plane ids (negative: outlier).

    Returns
    -------
    (M,) int64 sorted indices into ``x``.

    Raises
    ------
    InputError
        ``step`` is not positive (checked here so that the message names the
        caller's parameter, not grid_thin's ``cell``).
    """
    if not step > 0:
        raise InputError(f"step must be > 0, got {step}")
    return grid_thin(x, step, labels, origin=(0.0, 0.0), pick="centre")


def _per_plane_normals(normals, labels: np.ndarray) -> dict[int, np.ndarray]:
    """Unit normal of each plane id from a (3,) vector or an id → (3,) mapping."""
    if isinstance(normals, Mapping):
        return {int(k): _unit(_as_vector3(v, f"normals[{k}]"), "normals")
                for k, v in normals.items()}
    n = _unit(_as_vector3(normals, "normals"), "normals")
    return {int(k): n for k in np.unique(labels[labels >= 0])}


def _per_point_normals(normals, labels: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals (NaN rows where a point gets no arrow).

    ``normals`` is a (3,) vector (one plane), an (N, 3) array (one normal per
    point) or a mapping plane id → (3,). Outliers (negative labels) get NaN.
    """
    n = len(labels)
    out = np.full((n, 3), np.nan)
    arr = None if isinstance(normals, Mapping) else np.asarray(normals, dtype=np.float64)
    if arr is not None and arr.ndim == 2:
        if arr.shape != (n, 3):
            raise InputError(f"normals must have shape (3,), ({n}, 3) or be a mapping "
                             f"plane id → (3,), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError("normals contains NaN or inf")
        out[:] = _unit(arr, "normals")
    else:
        for k, v in _per_plane_normals(normals, labels).items():
            out[labels == k] = v
    out[labels < 0] = np.nan
    return out


def _flip_to_camera(n: np.ndarray, P: np.ndarray, lab: np.ndarray, per_point: bool) -> np.ndarray:
    """Mask of normals to flip so they point toward the camera (nᵀ X < 0).

    ``P`` are the points (or viewing rays) in the same camera frame as ``n``;
    per plane the majority (median sign) decides, unless ``per_point``.
    """
    s = np.einsum("ij,ij->i", n, P)
    if per_point:
        return s > 0
    flip = np.zeros(len(n), bool)
    for k in np.unique(lab[lab >= 0]):
        m = (lab == k) & np.isfinite(s)
        if np.any(m):
            flip[lab == k] = np.median(s[m]) > 0
    return flip


def project_normal_arrows(x, normals, K, R=None, t=None, X=None, labels=None,
                          length: float | None = None, length_fraction: float = 0.05,
                          face_camera: bool = True):
    """Image arrows of surface normals: the projection of ``X → X + L·n``.

    In the frame of the camera that took the image (camera 1 if ``R`` is
    None, otherwise camera 2 with ``X2 = R X1 + t`` and ``n2 = R n1``), the 3D
    segment from ``X`` to ``X + L·n`` is projected with ``K``. The arrow is
    anchored at the measured point: ``base = x``, ``tip = x + π(X + L n) −
    π(X)`` (so on exact data ``tip = π(X + L n)``).

    Without ``X`` each point is put on its viewing ray at depth 1
    (``X = K⁻¹ [x, 1]``) and ``L = length_fraction``; the projected direction
    is exact (projection is invariant to scaling ``X`` and ``L`` together),
    only the relative lengths between points differ from a constant 3D length.

    Parameters
    ----------
    x : (N, 2) float
        Pixel coordinates of the points in this image.
    normals : (3,), (N, 3) or mapping plane id → (3,)
        Unit (or any non-zero) normals in camera-1 coordinates.
    K : (3, 3)
        Intrinsics of the camera of this image.
    R, t : (3, 3), (3,), optional
        Pose of camera 2 relative to camera 1; give them for image 2. ``t``
        is needed only with ``X``.
    X : (N, 3) float, optional
        3D points in camera-1 coordinates.
    labels : (N,) int, optional
        Plane ids; negative labels get no arrow. Needed when ``normals`` is
        a mapping.
    length : float, optional
        Arrow length in scene units; default ``length_fraction`` × the median
        depth of ``X`` in camera 1 (the same for both images).
    length_fraction : float
    face_camera : bool
        Flip each plane's normals to point toward camera 1 (by majority over
        the plane's points), as a reconstructed normal's sign is arbitrary.

    Returns
    -------
    base : (N, 2) float64
    tip : (N, 2) float64
    valid : (N,) bool
        False for points without a normal or behind the camera.
    """
    base, tip, valid, _, _ = _arrows(x, normals, K, R, t, X, labels, length, length_fraction,
                                     face_camera)
    return base, tip, valid


def _arrows(x, normals, K, R, t, X, labels, length, length_fraction, face_camera):
    """:func:`project_normal_arrows` plus the (N, 3) oriented camera-1 normals and L."""
    x = as_points(x, "x")
    n = len(x)
    K = as_matrix3(K, "K")
    if isinstance(normals, Mapping) and labels is None:
        raise InputError("labels are needed when normals is a mapping plane id → normal")
    lab = _as_labels(labels, n)
    n1 = _per_point_normals(normals, lab)
    per_point = not isinstance(normals, Mapping) and np.ndim(normals) == 2 and labels is None
    if R is not None:
        R = as_matrix3(R, "R")
    if X is not None:
        X1 = _as_points3(X, n, "X")
        if R is not None and t is None:
            raise InputError("t is needed with R and X (X2 = R X1 + t)")
        tt = None if t is None else _as_vector3(t, "t")
    else:
        X1 = None
    if abs(np.linalg.det(K)) < 1e-12 * max(1.0, np.abs(K).max()) ** 3:
        raise InputError("K is singular")
    if length is not None:
        try:
            length = float(length)
        except (TypeError, ValueError):
            raise InputError(f"length must be a positive number, got {length!r}") from None
    Kinv = np.linalg.inv(K)
    rays = np.hstack([x, np.ones((n, 1))]) @ Kinv.T            # depth-1 points, this camera
    if face_camera:
        if X1 is not None:
            flip = _flip_to_camera(n1, X1, lab, per_point)
        else:
            # no 3D points: decide in this camera's frame (both cameras see the same side)
            flip = _flip_to_camera(n1 if R is None else n1 @ R.T, rays, lab, per_point)
        n1[flip] *= -1
    if X1 is not None:
        if length is None:
            depth = X1[:, 2][np.isfinite(n1[:, 0])]
            depth = depth[depth > 0]
            if not len(depth):
                depth = X1[:, 2][X1[:, 2] > 0]
            length = length_fraction * (float(np.median(depth)) if len(depth) else 1.0)
        Xc = X1 if R is None else X1 @ R.T + tt
    else:
        if length is None:
            length = length_fraction
        Xc = rays
    nc = n1 if R is None else n1 @ R.T
    if not (np.isfinite(length) and length > 0):
        raise InputError(f"length must be a positive number, got {length}")
    tip3 = Xc + length * nc
    eps = 1e-9
    valid = np.isfinite(nc[:, 0]) & (Xc[:, 2] > eps) & (np.nan_to_num(tip3[:, 2]) > eps)
    with np.errstate(divide="ignore", invalid="ignore"):
        pb = Xc @ K.T
        pt = tip3 @ K.T
        d = pt[:, :2] / pt[:, 2:3] - pb[:, :2] / pb[:, 2:3]
    tip = x + np.where(valid[:, None], d, 0.0)
    return x.copy(), tip, valid, n1, float(length)


def draw_normals(img, x, normals, K, R=None, t=None, X=None, labels=None,
                 length: float | None = None, step: float | None = None,
                 length_fraction: float = 0.05, face_camera: bool = True,
                 draw_points: bool = True, legend: bool = True, keep=None) -> np.ndarray:
    """Surface normals drawn as arrows at the plane points (paper Figs. 4–6).

    Arrows are computed by :func:`project_normal_arrows` and thinned to one
    per ``step``×``step`` pixel square per plane (the point nearest the
    square's centre, :func:`hafpipe.features.delaunay.grid_thin`). Each has a
    dark outline so it reads on any photograph, a dot at its base, and its
    plane's colour. All plane points are drawn as small dots underneath.

    Parameters
    ----------
    img : image accepted by :func:`as_bgr_image`
    x, normals, K, R, t, X, labels, length, length_fraction, face_camera
        See :func:`project_normal_arrows`. Give ``R`` (and ``t`` with ``X``)
        when ``img`` is image 2.
    step : float, optional
        Thinning cell in pixels; default ``max(H, W) / 14``.
    draw_points, legend : bool
    keep : (M,) int, optional
        Indices of the points that get an arrow (overrides ``step``), e.g. the
        same subset in both images.

    Returns
    -------
    (H, W, 3) uint8
    """
    out, x, lab = _image_points_labels(img, x, labels)
    arrows = _arrows(x, normals, K, R, t, X, labels, length, length_fraction, face_camera)
    return _draw_arrows(out, x, lab, arrows, step, draw_points, legend, keep)


def _draw_arrows(out, x, lab, arrows, step, draw_points, legend, keep) -> np.ndarray:
    """The drawing of :func:`draw_normals` on ``out`` (modified), given ``_arrows(…)``."""
    base, tip, valid, n_oriented, _ = arrows
    if keep is None:
        step = max(out.shape[:2]) / 14.0 if step is None else step
        keep = _arrow_subset(x, step, lab)
    else:
        keep = np.asarray(keep, dtype=np.int64).ravel()
        if keep.size and (keep.min() < 0 or keep.max() >= len(x)):
            raise InputError(f"keep indexes outside x (N={len(x)})")
    keep = keep[valid[keep]]
    if draw_points:
        r = max(1, _dot_radius(out.shape) - 1)
        for i in np.flatnonzero(lab >= 0):
            cv2.circle(out, _fix(x[i]), r * _ONE, plane_color_bgr(lab[i]), -1, cv2.LINE_AA,
                       _SHIFT)
    thick = max(2, round(min(out.shape[:2]) / 300))
    head = 3.0 * thick + 4.0                              # arrow head in pixels
    # outlines first, so that no outline covers a neighbouring arrow's colour
    for i in keep:
        length_px = float(np.linalg.norm(tip[i] - base[i]))
        if length_px < 1.0:
            continue
        tl = float(np.clip(head / length_px, 0.08, 0.5))
        cv2.arrowedLine(out, _fix(base[i]), _fix(tip[i]), darker(plane_color_bgr(lab[i]), 0.3),
                        thick + 2, cv2.LINE_AA, _SHIFT, tl)
    for i in keep:
        c = plane_color_bgr(lab[i])
        length_px = float(np.linalg.norm(tip[i] - base[i]))
        if length_px >= 1.0:
            tl = float(np.clip(head / length_px, 0.08, 0.5))
            cv2.arrowedLine(out, _fix(base[i]), _fix(tip[i]), c, thick, cv2.LINE_AA, _SHIFT, tl)
        cv2.circle(out, _fix(base[i]), (thick + 1) * _ONE, darker(c, 0.3), -1, cv2.LINE_AA,
                   _SHIFT)
        cv2.circle(out, _fix(base[i]), thick * _ONE, c, -1, cv2.LINE_AA, _SHIFT)
    if legend:
        entries = plane_caption(lab, _mean_normals(n_oriented, lab), outliers=False)
        behind = int(np.sum(~valid & np.isfinite(n_oriented[:, 0])))
        if behind:
            entries.append((None, f"{behind} points behind the camera: no arrow"))
        out = draw_legend(out, entries,
                          avoid=np.vstack([base[keep], tip[keep], x[lab >= 0]]))
    return out


def _mean_normals(n: np.ndarray, lab: np.ndarray) -> dict[int, np.ndarray]:
    """One unit normal per plane (sign-consistent mean of its points' normals)."""
    out = {}
    for k in np.unique(lab[lab >= 0]):
        m = n[(lab == k) & np.isfinite(n[:, 0])]
        if not len(m):
            continue
        m = m * np.where(m @ m[0] < 0, -1.0, 1.0)[:, None]
        v = m.mean(axis=0)
        out[int(k)] = v / max(np.linalg.norm(v), 1e-12)
    return out


def normals_overlay_pair(img1, img2, x1, x2, normals, K, R, t=None, X=None, labels=None,
                         K2=None, length: float | None = None, step: float | None = None,
                         length_fraction: float = 0.05, layout: str = "horizontal",
                         true_normals: Mapping[int, np.ndarray] | None = None,
                         legend: bool = True) -> np.ndarray:
    """Normals as arrows at the same plane points in both images, on one canvas.

    The same points (thinned in image 1) get an arrow in both images and the
    arrows have the same 3D length, so the two views can be compared
    directly, as in the paper's Figs. 5–6 (which use ``layout="vertical"``:
    first image on top).

    Parameters
    ----------
    img1, img2 : images accepted by :func:`as_bgr_image`
    x1, x2 : (N, 2) float
        The plane points in image 1 and image 2.
    normals : (3,), (N, 3) or mapping plane id → (3,)
        Camera-1 coordinates.
    K : (3, 3)
        Intrinsics of camera 1 (and of camera 2 unless ``K2`` is given).
    R, t : (3, 3), (3,)
        Camera 2 relative to camera 1, ``X2 = R X1 + t`` (``t`` needed with ``X``).
    X : (N, 3) float, optional
        The 3D points, camera-1 coordinates.
    labels : (N,) int, optional
    K2 : (3, 3), optional
    length, step, length_fraction
        See :func:`draw_normals`; ``length`` defaults to ``length_fraction`` ×
        the median camera-1 depth of ``X`` (computed once, used in both images).
    layout : {"horizontal", "vertical"}
    true_normals : mapping id → (3,), optional
        Ground truth for the caption (angular error per plane).
    legend : bool
        Add a caption strip below the images (:func:`caption_strip`) with each
        plane's id, point count, normal and the angles between the planes.

    Returns
    -------
    (H, W, 3) uint8: the :func:`side_by_side` canvas, taller by the caption
    strip when ``legend``.
    """
    if layout not in _LAYOUTS:
        raise InputError(f"layout must be one of {sorted(_LAYOUTS)}, got {layout!r}")
    a, b = as_bgr_image(img1, "img1"), as_bgr_image(img2, "img2")
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", len(x1))
    lab = _as_labels(labels, len(x1))
    K2 = K if K2 is None else K2
    # one 3D length for both images (from camera-1 depths), one subset of points
    # (the arrows with the computed length are those with the length given as None)
    arrows1 = _arrows(x1, normals, K, None, None, X, labels, length, length_fraction, True)
    _, _, valid1, n_oriented, length = arrows1
    arrows2 = _arrows(x2, normals, K2, R, t, X, labels, length, length_fraction, True)
    valid2 = arrows2[2]
    step = max(a.shape[:2]) / 14.0 if step is None else step
    keep = _arrow_subset(x1, step, lab)
    o1 = _draw_arrows(a, x1, lab, arrows1, None, True, False, keep)
    o2 = _draw_arrows(b, x2, lab, arrows2, None, True, False, keep)
    canvas, _ = side_by_side(o1, o2, layout)
    if legend:
        entries = plane_caption(lab, _mean_normals(n_oriented, lab), true_normals,
                                outliers=False)
        has_n = np.isfinite(n_oriented[:, 0])
        for i, v in ((1, valid1), (2, valid2)):
            if np.any(has_n & ~v):
                entries.append((None, f"image {i}: {int(np.sum(has_n & ~v))} points "
                                      f"behind the camera, no arrow"))
        canvas = caption_strip(canvas, entries)
    return canvas
