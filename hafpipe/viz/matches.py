"""Point correspondences on the two images side by side, coloured by plane."""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError
from ..types import as_points
from .captions import draw_legend, plane_caption, side_by_side
from .colors import darker, plane_color_bgr
from .drawing import _ONE, _OUTLIER_BGR, _SHIFT, _as_labels, _dot_radius, _fix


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
