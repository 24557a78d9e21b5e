"""A fixed palette for plane ids, shared by the image overlays and the 3D scene.

Plane ``k`` (``k >= 0``) gets ``PALETTE_RGB[k % len(PALETTE_RGB)]``; every
negative label (outliers, unassigned points) gets :data:`OUTLIER_RGB`. The
palette is the first colours of Sasha Trubetskoy's "20 distinct colours",
reordered so that the first few planes (the usual case: two or three walls)
are red, green and blue, which stay distinguishable on photographs and for
most colour-vision deficiencies. No grey is in the palette, so outliers never
look like a plane.

cv2 draws in BGR order, trimesh and pyvista take RGB: use the ``*_bgr`` or the
``*_rgb`` functions accordingly.
"""
from __future__ import annotations

import numpy as np

#: RGB colours of planes 0, 1, 2, … (cycled beyond the end).
PALETTE_RGB: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75),    # red
    (60, 180, 75),    # green
    (0, 130, 200),    # blue
    (245, 130, 48),   # orange
    (145, 30, 180),   # purple
    (255, 225, 25),   # yellow
    (70, 240, 240),   # cyan
    (240, 50, 230),   # magenta
    (0, 128, 128),    # teal
    (170, 110, 40),   # brown
    (128, 0, 0),      # maroon
    (210, 245, 60),   # lime
)

#: RGB colour of outliers (any negative label).
OUTLIER_RGB: tuple[int, int, int] = (150, 150, 150)


def plane_color_rgb(label: int) -> tuple[int, int, int]:
    """RGB colour (0–255 ints) of one plane id; grey for a negative id."""
    label = int(label)
    if label < 0:
        return OUTLIER_RGB
    return PALETTE_RGB[label % len(PALETTE_RGB)]


def plane_color_bgr(label: int) -> tuple[int, int, int]:
    """BGR colour (0–255 ints, cv2 order) of one plane id; grey for a negative id."""
    r, g, b = plane_color_rgb(label)
    return (b, g, r)


def label_colors_rgb(labels, alpha: int | None = None) -> np.ndarray:
    """Per-element RGB(A) colours of an array of plane ids.

    Parameters
    ----------
    labels : (N,) int
        Plane ids; negative means outlier.
    alpha : int, optional
        If given (0–255), a fourth channel with this value is appended.

    Returns
    -------
    (N, 3) or (N, 4) uint8
    """
    labels = np.asarray(labels).astype(np.int64).ravel()
    table = np.array(PALETTE_RGB, dtype=np.uint8)
    out = table[np.mod(labels, len(table))]
    out[labels < 0] = OUTLIER_RGB
    if alpha is not None:
        out = np.hstack([out, np.full((len(out), 1), alpha, np.uint8)])
    return out


def label_colors_bgr(labels) -> np.ndarray:
    """Per-element BGR colours, (N, 3) uint8, of an array of plane ids."""
    return label_colors_rgb(labels)[:, ::-1].copy()


def darker(color, factor: float = 0.6) -> tuple[int, int, int]:
    """The same hue, darker (each channel × ``factor``): for edges and outlines."""
    return tuple(int(round(c * factor)) for c in color)
