"""Shared pieces of the cv2 drawings: input checks, sub-pixel points, text sizes.

Every drawing of :mod:`hafpipe.viz` draws on a *copy* of its input image
(converted to colour BGR uint8 by :func:`as_bgr_image`, cv2's order) with
anti-aliased lines at sub-pixel coordinates (``shift = _SHIFT`` bits).
Points are rows of pixel coordinates ``(u, v)``.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError
from ..types import as_points
from .colors import plane_color_bgr

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_SHIFT = 4                      # sub-pixel bits for cv2 drawing (1/16 px)
_ONE = 1 << _SHIFT
_OUTLIER_BGR = plane_color_bgr(-1)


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


def _image_points_labels(img, x, labels):
    """The checked inputs of a labelled-point drawing: ``as_bgr_image(img)``,
    ``x`` as (N, 2) points and ``labels`` as (N,) plane ids."""
    out = as_bgr_image(img)
    x = as_points(x, "x")
    return out, x, _as_labels(labels, len(x))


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


def _fix(p) -> tuple[int, int]:
    """Sub-pixel point for cv2 drawing with ``shift=_SHIFT``."""
    return (int(round(float(p[0]) * _ONE)), int(round(float(p[1]) * _ONE)))


def _fixed_points(x) -> list[tuple[int, int]]:
    """:func:`_fix` of every row of ``x`` (the same rounding, half to even), at once."""
    return [tuple(p) for p in np.round(np.asarray(x, np.float64) * _ONE).astype(np.int64).tolist()]


def _text_style(shape) -> tuple[float, int]:
    """Font scale and thickness readable at this image size (small, not shouting)."""
    short = min(shape[0], shape[1])
    scale = float(np.clip(short / 1100.0, 0.38, 1.0))
    return scale, (1 if scale < 0.75 else 2)


def _dot_radius(shape) -> int:
    return int(max(2, round(min(shape[0], shape[1]) / 260.0)))
