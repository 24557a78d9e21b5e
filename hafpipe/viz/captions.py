"""Layout and captions: two images on one canvas, legends, caption strips.

:func:`plane_caption` gives the legend entries per plane (id, inlier count,
normal, angles between the planes) that :func:`draw_legend` (a box on the
image) or :func:`caption_strip` (a white strip below it) draw.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from ..errors import InputError
from .colors import darker, plane_color_bgr
from .drawing import _FONT, _OUTLIER_BGR, _as_vector3, _text_style, as_bgr_image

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
