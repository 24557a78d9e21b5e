"""Image overlays: matches, per-plane Delaunay meshes and surface normals.

Everything here is a pure function of arrays that draws on a *copy* of the
input image (converted to colour BGR uint8, cv2's order) and returns it; lines
are anti-aliased and drawn with sub-pixel coordinates. Colours come from
:mod:`hafpipe.viz.colors` (plane ``k`` → palette entry ``k``, negative labels
→ grey outliers). These are the pictures of the paper's Figs. 4–6: Delaunay
meshes of each plane's points in colour (Fig. 4 top) and the reconstructed
surface normals drawn as arrows at the plane points in both images (Fig. 4
bottom, Figs. 5–6).

Conventions: points are rows of pixel coordinates ``(u, v)``; camera 2
relative to camera 1 is ``X2 = R X1 + t``; 3D points and normals are given in
camera-1 coordinates.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from ..errors import InputError
from ..types import as_matrix3, as_points
from .colors import darker, plane_color_bgr

__all__ = [
    "as_bgr_image", "side_by_side", "draw_legend", "caption_strip", "plane_caption",
    "draw_matches", "delaunay_triangles", "draw_plane_meshes",
    "grid_thin", "project_normal_arrows", "draw_normals", "normals_overlay_pair",
]

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_SHIFT = 4                      # sub-pixel bits for cv2 drawing (1/16 px)
_ONE = 1 << _SHIFT
_OUTLIER_BGR = plane_color_bgr(-1)


# --------------------------------------------------------------------------- inputs
def as_bgr_image(img, name: str = "img") -> np.ndarray:
    """A colour BGR uint8 copy of an image.

    Parameters
    ----------
    img : (H, W), (H, W, 1), (H, W, 3) BGR or (H, W, 4) BGRA array
        uint8 as is; bool as 0/255; floats in [0, 1] are scaled by 255 (other
        floats are clipped to [0, 255]); uint16 is scaled by 255/65535.
    name : str
        Used in error messages.

    Returns
    -------
    (H, W, 3) uint8, a new array.
    """
    if not isinstance(img, np.ndarray):
        raise InputError(f"{name} must be a numpy image array, got {type(img).__name__}")
    a = img
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise InputError(f"{name} must have shape (H, W), (H, W, 3) or (H, W, 4), "
                         f"got {img.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise InputError(f"{name} is empty, shape {img.shape}")
    if a.dtype == np.uint8:
        a = a.copy()
    elif a.dtype == bool:
        a = a.astype(np.uint8) * 255
    elif a.dtype == np.uint16:
        a = (a.astype(np.float64) * (255.0 / 65535.0) + 0.5).astype(np.uint8)
    elif np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer):
        f = np.nan_to_num(a.astype(np.float64))
        if np.issubdtype(a.dtype, np.floating) and f.size and f.max() <= 1.0:
            f = f * 255.0
        a = np.clip(f + 0.5, 0, 255).astype(np.uint8)
    else:
        raise InputError(f"{name} has unsupported dtype {img.dtype}")
    if a.ndim == 2:
        return cv2.cvtColor(a, cv2.COLOR_GRAY2BGR)
    if a.shape[2] == 4:
        return cv2.cvtColor(a, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(a)


def _as_labels(labels, n: int, name: str = "labels") -> np.ndarray:
    """(N,) int64 plane ids; ``None`` means every point is plane 0."""
    if labels is None:
        return np.zeros(n, np.int64)
    a = np.asarray(labels)
    if a.ndim != 1 or a.shape[0] != n:
        raise InputError(f"{name} must have shape ({n},), got {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise InputError(f"{name} must be integer plane ids (negative = outlier)")
    return a.astype(np.int64)


def _as_points3(X, n: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric (N, 3) array: {exc}") from None
    if a.shape != (n, 3):
        raise InputError(f"{name} must have shape ({n}, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf")
    return a


def _as_vector3(v, name: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric 3-vector: {exc}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be a finite 3-vector, got shape {np.shape(v)}")
    return a


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise InputError(f"{name} contains a zero-length normal")
    return v / norm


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


def _fix(p) -> tuple[int, int]:
    """Sub-pixel point for cv2 drawing with ``shift=_SHIFT``."""
    return (int(round(float(p[0]) * _ONE)), int(round(float(p[1]) * _ONE)))


def _text_style(shape) -> tuple[float, int]:
    """Font scale and thickness readable at this image size (small, not shouting)."""
    short = min(shape[0], shape[1])
    scale = float(np.clip(short / 1100.0, 0.38, 1.0))
    return scale, (1 if scale < 0.75 else 2)


def _dot_radius(shape) -> int:
    return int(max(2, round(min(shape[0], shape[1]) / 260.0)))


# --------------------------------------------------------------------------- layout
_LAYOUTS = {"horizontal": (1, 0), "vertical": (0, 1)}


def side_by_side(img1, img2, layout: str = "horizontal",
                 background=(32, 32, 32)) -> tuple[np.ndarray, np.ndarray]:
    """Two images of possibly different sizes on one canvas.

    Parameters
    ----------
    img1, img2 : images accepted by :func:`as_bgr_image`
    layout : {"horizontal", "vertical"}
        Image 2 right of (or below) image 1, both aligned to the top-left.
    background : BGR colour of the padding.

    Returns
    -------
    canvas : (H, W, 3) uint8
        ``H = max(h1, h2), W = w1 + w2`` (horizontal) or
        ``H = h1 + h2, W = max(w1, w2)`` (vertical).
    offset : (2,) float64
        Where image 2's pixel (0, 0) is on the canvas, ``(du, dv)``: add it to
        image-2 coordinates.
    """
    if layout not in _LAYOUTS:
        raise InputError(f"layout must be one of {sorted(_LAYOUTS)}, got {layout!r}")
    a, b = as_bgr_image(img1, "img1"), as_bgr_image(img2, "img2")
    (h1, w1), (h2, w2) = a.shape[:2], b.shape[:2]
    horizontal, _ = _LAYOUTS[layout]
    if horizontal:
        canvas = np.empty((max(h1, h2), w1 + w2, 3), np.uint8)
        offset = np.array([w1, 0.0])
    else:
        canvas = np.empty((h1 + h2, max(w1, w2), 3), np.uint8)
        offset = np.array([0.0, h1])
    canvas[:] = background
    canvas[:h1, :w1] = a
    du, dv = int(offset[0]), int(offset[1])
    canvas[dv:dv + h2, du:du + w2] = b
    return canvas, offset


# --------------------------------------------------------------------------- captions
def draw_legend(img, entries: Sequence[tuple[tuple[int, int, int] | None, str]],
                corner: str = "auto", scale: float | None = None,
                alpha: float = 0.8, avoid=None) -> np.ndarray:
    """A small legend box: one line per entry, a colour swatch then text.

    Parameters
    ----------
    img : image accepted by :func:`as_bgr_image`
    entries : sequence of ``(bgr or None, text)``
        ``None`` draws the line without a swatch (a note). Text is ASCII plus
        Latin-1 symbols such as ``°`` (cv2's Hershey fonts).
    corner : {"auto", "top-left", "top-right", "bottom-left", "bottom-right"}
        ``"auto"``: the corner whose box covers the fewest ``avoid`` points
        (top-left on ties or without points).
    scale : float, optional
        Font scale; by default chosen from the image size.
    alpha : float
        Opacity of the white box behind the text.
    avoid : (M, 2) float, optional
        Pixel positions the legend should not hide (for ``corner="auto"``).

    Returns
    -------
    (H, W, 3) uint8, a new image.
    """
    out = as_bgr_image(img)
    if not entries:
        return out
    corners = {"top-left": (0, 0), "top-right": (1, 0),
               "bottom-left": (0, 1), "bottom-right": (1, 1)}
    if corner not in corners and corner != "auto":
        raise InputError(f"corner must be 'auto' or one of {sorted(corners)}, got {corner!r}")
    fscale, thick = _text_style(out.shape) if scale is None else (scale, 1 if scale < 0.75 else 2)
    sizes = [cv2.getTextSize(text, _FONT, fscale, thick) for _, text in entries]
    th = max(s[0][1] + s[1] for s in sizes)          # line height incl. descender
    pad = max(3, th // 3)
    sw = th                                           # swatch side
    width = max(s[0][0] for s in sizes) + sw + 3 * pad
    height = len(entries) * (th + pad) + pad
    m = pad

    def origin(name):
        right, bottom = corners[name]
        return (max(0, out.shape[1] - width - m if right else m),
                max(0, out.shape[0] - height - m if bottom else m))

    if corner == "auto":
        pts = np.zeros((0, 2)) if avoid is None else np.asarray(avoid, float).reshape(-1, 2)

        def covered(name):
            ox, oy = origin(name)
            return int(np.sum((pts[:, 0] >= ox) & (pts[:, 0] <= ox + width)
                              & (pts[:, 1] >= oy) & (pts[:, 1] <= oy + height)))

        corner = min(corners, key=covered)        # dict order: top-left first on ties
    x0, y0 = origin(corner)
    x1, y1 = min(out.shape[1], x0 + width), min(out.shape[0], y0 + height)
    box = out[y0:y1, x0:x1]
    box[:] = (box * (1 - alpha) + 255 * alpha).astype(np.uint8)
    cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (160, 160, 160), 1, cv2.LINE_AA)
    for i, ((color, text), ((_tw, tth), base)) in enumerate(zip(entries, sizes)):
        top = y0 + pad + i * (th + pad)
        if color is not None:
            c = tuple(int(v) for v in color)
            cv2.rectangle(out, (x0 + pad, top), (x0 + pad + sw - 1, top + sw - 1), c, -1)
            cv2.rectangle(out, (x0 + pad, top), (x0 + pad + sw - 1, top + sw - 1),
                          darker(c, 0.5), 1)
        tx = x0 + 2 * pad + sw
        ty = top + (th + tth) // 2 - base // 2
        cv2.putText(out, text, (tx, ty), _FONT, fscale, (20, 20, 20), thick, cv2.LINE_AA)
    return out


def caption_strip(img, entries: Sequence[tuple[tuple[int, int, int] | None, str]],
                  position: str = "bottom", scale: float | None = None) -> np.ndarray:
    """The image with a white caption strip added below (or above) it.

    For composite figures where a legend would hide data: the entries flow
    left to right and wrap to as many lines as needed.

    Parameters
    ----------
    img : image accepted by :func:`as_bgr_image`
    entries : sequence of ``(bgr or None, text)``, as for :func:`draw_legend`
    position : {"bottom", "top"}
    scale : float, optional
        Font scale; by default chosen from the image size.

    Returns
    -------
    (H + strip height, W, 3) uint8
    """
    out = as_bgr_image(img)
    if position not in ("bottom", "top"):
        raise InputError(f"position must be 'bottom' or 'top', got {position!r}")
    if not entries:
        return out
    fscale, thick = _text_style(out.shape) if scale is None else (scale, 1 if scale < 0.75 else 2)
    sizes = [cv2.getTextSize(text, _FONT, fscale, thick) for _, text in entries]
    th = max(sz[0][1] + sz[1] for sz in sizes)
    pad = max(4, th // 2)
    W = out.shape[1]
    # flow layout: (x, line) per entry
    places, x, line = [], pad, 0
    for (color, _), ((tw, _), _) in zip(entries, sizes):
        wd = tw + (th + pad // 2 if color is not None else 0)
        if x > pad and x + wd > W - pad:
            x, line = pad, line + 1
        places.append((x, line))
        x += wd + 2 * pad
    strip = np.full(((line + 1) * (th + pad) + pad, W, 3), 255, np.uint8)
    for (color, text), ((_tw, tth), base), (x, ln) in zip(entries, sizes, places):
        top = pad + ln * (th + pad)
        if color is not None:
            c = tuple(int(v) for v in color)
            cv2.rectangle(strip, (x, top), (x + th - 1, top + th - 1), c, -1)
            cv2.rectangle(strip, (x, top), (x + th - 1, top + th - 1), darker(c, 0.5), 1)
            x += th + pad // 2
        cv2.putText(strip, text, (x, top + (th + tth) // 2 - base // 2), _FONT, fscale,
                    (20, 20, 20), thick, cv2.LINE_AA)
    cv2.line(strip, (0, 0 if position == "bottom" else strip.shape[0] - 1),
             (W - 1, 0 if position == "bottom" else strip.shape[0] - 1), (170, 170, 170), 1)
    return np.vstack([out, strip] if position == "bottom" else [strip, out])


def _fmt_normal(n: np.ndarray) -> str:
    return "n=({:+.2f},{:+.2f},{:+.2f})".format(*n)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two planes (unsigned normals), in [0, 90] degrees."""
    c = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))


def plane_caption(labels, normals_per_plane: Mapping[int, np.ndarray] | None = None,
                  true_normals: Mapping[int, np.ndarray] | None = None,
                  max_pairs: int = 3, outliers: bool = True,
                  drawn: int | None = None) -> list[tuple[tuple[int, int, int] | None, str]]:
    """Legend entries per plane: id, inlier count, normal and normal angles.

    Parameters
    ----------
    labels : (N,) int
        Plane id per point, negative for outliers.
    normals_per_plane : mapping id → (3,), optional
        Normals (camera-1 frame). Adds ``n=(…)`` to each plane's line and, for
        up to ``max_pairs`` pairs of planes, a line ``angle(p0,p1) = 89.7°``
        (angle between the planes, as the paper reports for perpendicular
        walls).
    true_normals : mapping id → (3,), optional
        Adds the angular error to ground truth, ``err 0.4°``.
    max_pairs : int
    outliers : bool
        Add an ``outliers: n`` line when there are any.
    drawn : int, optional
        Add a ``showing m of N`` note (subsampled drawings).

    Returns
    -------
    list of ``(bgr or None, text)`` for :func:`draw_legend`.
    """
    labels = np.asarray(labels).astype(np.int64).ravel()
    normals = {} if normals_per_plane is None else {
        int(k): _as_vector3(v, f"normals_per_plane[{k}]") for k, v in normals_per_plane.items()}
    entries: list = []
    ids = [int(k) for k in np.unique(labels[labels >= 0])]
    for k in ids:
        text = f"plane {k}: {int(np.sum(labels == k))} pts"
        if k in normals:
            text += "  " + _fmt_normal(normals[k] / np.linalg.norm(normals[k]))
            if true_normals is not None and k in true_normals:
                text += f"  err {_angle_err(normals[k], true_normals[k]):.1f}°"
        entries.append((plane_color_bgr(k), text))
    n_out = int(np.sum(labels < 0))
    if outliers and n_out:
        entries.append((_OUTLIER_BGR, f"outliers: {n_out}"))
    with_n = [k for k in ids if k in normals]
    pairs = [(a, b) for i, a in enumerate(with_n) for b in with_n[i + 1:]][:max_pairs]
    for a, b in pairs:
        entries.append((None, f"angle(p{a},p{b}) = {_angle_deg(normals[a], normals[b]):.1f}°"))
    if drawn is not None and drawn < len(labels):
        entries.append((None, f"showing {drawn} of {len(labels)}"))
    return entries


def _angle_err(n: np.ndarray, ref) -> float:
    """Angle between a normal and its reference, sign-agnostic, in degrees."""
    return _angle_deg(np.asarray(n, float), _as_vector3(ref, "true_normals"))


# --------------------------------------------------------------------------- matches
def _subsample(labels: np.ndarray, max_items: int | None, seed: int) -> np.ndarray:
    """Indices of at most ``max_items`` items, each label keeping its share."""
    n = len(labels)
    if max_items is None or n <= max_items:
        return np.arange(n)
    if max_items < 1:
        raise InputError(f"max_lines must be ≥ 1, got {max_items}")
    rng = np.random.default_rng(seed)
    keep = []
    ids, counts = np.unique(labels, return_counts=True)
    quota = np.maximum(1, np.floor(counts * (max_items / n))).astype(int)
    for k, q in zip(ids, quota):
        idx = np.flatnonzero(labels == k)
        keep.append(rng.choice(idx, size=min(q, len(idx)), replace=False))
    return np.sort(np.concatenate(keep))


def draw_matches(img1, img2, x1, x2, labels=None, max_lines: int | None = 400,
                 seed: int = 0, layout: str = "horizontal", legend: bool = True) -> np.ndarray:
    """Point correspondences on the two images side by side, coloured by plane.

    Lines join ``x1[i]`` in image 1 to ``x2[i]`` in image 2; both ends get a
    dot. Planes are drawn in their palette colour over the outliers, which are
    grey, thin and half transparent. A legend gives the count per plane.

    Parameters
    ----------
    img1, img2 : images accepted by :func:`as_bgr_image`, sizes may differ
    x1, x2 : (N, 2) float
        Pixel coordinates in image 1 and image 2.
    labels : (N,) int, optional
        Plane id per correspondence (negative: outlier). ``None``: all one colour.
    max_lines : int or None
        Draw at most this many correspondences (a seeded random subset that
        keeps each plane's share); ``None`` draws all.
    seed : int
        Seed of the subset.
    layout : {"horizontal", "vertical"}
        See :func:`side_by_side`.
    legend : bool

    Returns
    -------
    (max(h1, h2), w1 + w2, 3) uint8 for the horizontal layout; image 2's
    pixel (0, 0) is at column ``w1``.
    """
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", len(x1))
    lab = _as_labels(labels, len(x1))
    canvas, offset = side_by_side(img1, img2, layout)
    y2 = x2 + offset
    keep = _subsample(lab, max_lines, seed)
    r = _dot_radius(canvas.shape)
    thick = max(1, round(min(canvas.shape[:2]) / 700))
    out_idx = keep[lab[keep] < 0]
    in_idx = keep[lab[keep] >= 0]
    if len(out_idx):
        layer = canvas.copy()
        for i in out_idx:
            cv2.line(layer, _fix(x1[i]), _fix(y2[i]), _OUTLIER_BGR, 1, cv2.LINE_AA, _SHIFT)
        canvas = cv2.addWeighted(layer, 0.55, canvas, 0.45, 0.0)
        for i in out_idx:
            for p in (x1[i], y2[i]):
                cv2.circle(canvas, _fix(p), max(1, r - 1) * _ONE, _OUTLIER_BGR, -1,
                           cv2.LINE_AA, _SHIFT)
    if len(in_idx):
        layer = canvas.copy()
        for i in in_idx:
            cv2.line(layer, _fix(x1[i]), _fix(y2[i]), plane_color_bgr(lab[i]), thick,
                     cv2.LINE_AA, _SHIFT)
        canvas = cv2.addWeighted(layer, 0.8, canvas, 0.2, 0.0)
        for i in in_idx:
            c = plane_color_bgr(lab[i])
            for p in (x1[i], y2[i]):
                cv2.circle(canvas, _fix(p), (r + 1) * _ONE, darker(c, 0.35), -1,
                           cv2.LINE_AA, _SHIFT)
                cv2.circle(canvas, _fix(p), r * _ONE, c, -1, cv2.LINE_AA, _SHIFT)
    if legend:
        if labels is None:
            entries = [(plane_color_bgr(0), f"matches: {len(x1)}")]
            if len(keep) < len(x1):
                entries.append((None, f"showing {len(keep)} of {len(x1)}"))
        else:
            entries = plane_caption(lab, drawn=len(keep))
        canvas = draw_legend(canvas, entries, avoid=np.vstack([x1[keep], y2[keep]]))
    return canvas


# --------------------------------------------------------------------------- meshes
def delaunay_triangles(points, max_edge_factor: float = 4.0, max_edge: float | None = None,
                       exclude=None, measure=None) -> np.ndarray:
    """Delaunay triangulation of one plane's 2D points, without the slivers.

    The Delaunay triangulation covers the convex hull, so a non-convex point
    set gets long, thin triangles across its gaps and along its hull. A
    triangle is dropped when its longest edge exceeds ``max_edge`` (default:
    ``max_edge_factor`` × the median edge length of the triangulation), when
    it is degenerate, or when it contains one of the ``exclude`` points
    (points of other planes: the mesh of a plane must not cover them).

    Parameters
    ----------
    points : (M, 2) float
    max_edge_factor : float
    max_edge : float, optional
        Absolute edge threshold (overrides ``max_edge_factor``).
    exclude : (K, 2) float, optional
    measure : (M, 2) float, optional
        Coordinates in which edge lengths are measured for the filter
        (default: ``points``). E.g. triangulate a 3D plane in its own
        coordinates but judge edges in the image, where point density does
        not fall off with depth.

    Returns
    -------
    (T, 3) int64 indices into ``points``; empty (0, 3) when fewer than three
    points or all collinear.
    """
    from scipy.spatial import Delaunay, QhullError

    p = as_points(points, "points")
    empty = np.zeros((0, 3), np.int64)
    if len(np.unique(p, axis=0)) < 3:
        return empty
    try:
        tri = Delaunay(p)
    except (QhullError, ValueError):
        return empty
    simp = tri.simplices.astype(np.int64)
    if not len(simp):
        return empty
    m = p if measure is None else as_points(measure, "measure", len(p))
    a, b, c = m[simp[:, 0]], m[simp[:, 1]], m[simp[:, 2]]
    edges = np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                      np.linalg.norm(a - c, axis=1)], axis=1)
    if max_edge is None:
        # each interior edge is shared by two triangles; the median is robust to that
        max_edge = max_edge_factor * float(np.median(edges))
    area2 = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    keep = (edges.max(axis=1) <= max_edge) & (area2 > 1e-9 * max(max_edge, 1e-12) ** 2)
    if exclude is not None:
        ex = np.asarray(exclude, dtype=np.float64).reshape(-1, 2)
        ex = ex[np.all(np.isfinite(ex), axis=1)]
        if len(ex):
            hit = tri.find_simplex(ex)
            keep[np.unique(hit[hit >= 0])] = False
    return simp[keep]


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
        not in the mapping are triangulated with :func:`delaunay_triangles`
        (excluding triangles that cover other planes' points).
    alpha : float
        Opacity of the fill.
    max_edge_factor : float
        See :func:`delaunay_triangles`.
    draw_points, legend : bool

    Returns
    -------
    (H, W, 3) uint8
    """
    out = as_bgr_image(img)
    x = as_points(x, "x")
    lab = _as_labels(labels, len(x))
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
            meshes[k] = idx[delaunay_triangles(x[idx], max_edge_factor, exclude=others)]
    fill = out.copy()
    for k, t in meshes.items():
        if len(t):
            polys = [np.round(x[tri] * _ONE).astype(np.int32) for tri in t]
            cv2.fillPoly(fill, polys, plane_color_bgr(k), cv2.LINE_AA, _SHIFT)
    # blend only where something was filled, so the rest of the photo is untouched
    mask = np.any(fill != out, axis=2)
    out[mask] = (fill[mask] * alpha + out[mask] * (1.0 - alpha) + 0.5).astype(np.uint8)
    thick = max(1, round(min(out.shape[:2]) / 800))
    for k, t in meshes.items():
        if len(t):
            polys = [np.round(x[tri] * _ONE).astype(np.int32) for tri in t]
            cv2.polylines(out, polys, True, plane_color_bgr(k), thick, cv2.LINE_AA, _SHIFT)
    if draw_points:
        r = max(1, _dot_radius(out.shape) - 1)
        for i in np.flatnonzero(lab < 0):
            cv2.circle(out, _fix(x[i]), max(1, r - 1) * _ONE, _OUTLIER_BGR, -1, cv2.LINE_AA,
                       _SHIFT)
        for i in np.flatnonzero(lab >= 0):
            c = plane_color_bgr(lab[i])
            cv2.circle(out, _fix(x[i]), (r + 1) * _ONE, darker(c, 0.35), -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(out, _fix(x[i]), r * _ONE, c, -1, cv2.LINE_AA, _SHIFT)
    if legend:
        entries = [(plane_color_bgr(k), f"plane {k}: {int(np.sum(lab == k))} pts, "
                    f"{len(meshes[k])} triangles") for k in ids]
        n_out = int(np.sum(lab < 0))
        if n_out:
            entries.append((_OUTLIER_BGR, f"outliers: {n_out}"))
        out = draw_legend(out, entries, avoid=x[lab >= 0])
    return out


# --------------------------------------------------------------------------- normals
def grid_thin(x, step: float, labels=None) -> np.ndarray:
    """Indices of a readable subset: at most one point per ``step``×``step`` cell.

    Per cell (and per plane, so that overlapping planes each keep theirs) the
    point nearest the cell centre is kept, which spreads arrows evenly.

    Parameters
    ----------
    x : (N, 2) float
    step : float
        Cell size in pixels (> 0).
    labels : (N,) int, optional
        Thin each plane separately; negative labels are dropped.

    Returns
    -------
    (M,) int64 sorted indices into ``x``.
    """
    x = as_points(x, "x")
    if not step > 0:
        raise InputError(f"step must be > 0, got {step}")
    lab = _as_labels(labels, len(x))
    keep = []
    for k in np.unique(lab[lab >= 0]):
        idx = np.flatnonzero(lab == k)
        cell = np.floor(x[idx] / step)
        dist = np.linalg.norm(x[idx] - (cell + 0.5) * step, axis=1)
        order = np.lexsort((dist, cell[:, 1], cell[:, 0]))
        cs = cell[order]
        first = np.ones(len(order), bool)
        first[1:] = np.any(cs[1:] != cs[:-1], axis=1)
        keep.append(idx[order[first]])
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, np.int64)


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

    Arrows are computed by :func:`project_normal_arrows` and thinned by
    :func:`grid_thin` to one per ``step``×``step`` cell per plane. Each has a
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
    out = as_bgr_image(img)
    x = as_points(x, "x")
    lab = _as_labels(labels, len(x))
    arrows = _arrows(x, normals, K, R, t, X, labels, length, length_fraction, face_camera)
    return _draw_arrows(out, x, lab, arrows, step, draw_points, legend, keep)


def _draw_arrows(out, x, lab, arrows, step, draw_points, legend, keep) -> np.ndarray:
    """The drawing of :func:`draw_normals` on ``out`` (modified), given ``_arrows(…)``."""
    base, tip, valid, n_oriented, _ = arrows
    if keep is None:
        step = max(out.shape[:2]) / 14.0 if step is None else step
        keep = grid_thin(x, step, lab)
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
    keep = grid_thin(x1, step, lab)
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
