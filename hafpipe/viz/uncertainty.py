"""The predicted transfer uncertainty of each plane's H, as ellipses on image 2.

At a thinned subset of each plane's points ``x1`` the transferred point
``H(x1)`` is drawn with the 1σ ellipse of its 2 × 2 covariance
(:meth:`hafpipe.solvers.covariance.HomographyCovariance.transfer_covariance`),
magnified by one factor for the whole picture — the predicted σ of a plane
fitted to hundreds of matches is a few hundredths of a pixel — which the
legend states (``1σ × k``). An F-compatible H (3PT, HAF) moves a point only
along its epipolar line: its ellipses are segments.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError
from .captions import draw_legend
from .colors import darker, plane_color_bgr
from .drawing import _SHIFT, _fix, _image_points_labels

__all__ = ["draw_transfer_ellipses", "ellipse_magnification", "ELLIPSE_TARGET_PX"]

#: Display size (px) the median 1σ semi-major axis is magnified to.
ELLIPSE_TARGET_PX = 8.0


def ellipse_magnification(covs, target_px: float = ELLIPSE_TARGET_PX) -> float:
    """The factor k of the 1-2-5 series (…, 10, 20, 50, 100, …) that brings the
    median 1σ semi-major axis of ``covs`` (N, 2, 2) nearest ``target_px``
    without exceeding it (at least 1)."""
    covs = np.asarray(covs, dtype=np.float64).reshape(-1, 2, 2)
    if not len(covs):
        return 1.0
    major = np.sqrt(np.maximum(np.linalg.eigvalsh(covs)[:, -1], 0.0))
    med = float(np.median(major))
    if not med > 0:
        return 1.0
    raw = target_px / med
    if raw <= 1.0:
        return 1.0
    e = np.floor(np.log10(raw))
    choices = [m * 10.0 ** e for m in (1, 2, 5, 10)]
    return float(max(c for c in choices if c <= raw))


def draw_transfer_ellipses(img, x2, covs, labels=None, scale: float | None = None,
                           legend: bool = True) -> tuple[np.ndarray, float]:
    """Draw the magnified 1σ ellipses of the transferred points on a copy of ``img``.

    Parameters
    ----------
    img : image 2 (any image :func:`hafpipe.viz.as_bgr_image` accepts).
    x2 : (N, 2) the transferred points ``H(x1)`` (pixels of ``img``).
    covs : (N, 2, 2) their covariance (px² of ``img``).
    labels : (N,) plane ids (the colours), optional.
    scale : the magnification k; None: :func:`ellipse_magnification`.
    legend : add the legend "1σ ellipses × k".

    Returns
    -------
    (image, k) — the drawing (H, W, 3) uint8 and the magnification used.

    Raises
    ------
    InputError
        Bad shapes.
    """
    out, x2, lab = _image_points_labels(img, x2, labels)
    covs = np.asarray(covs, dtype=np.float64)
    if covs.shape != (len(x2), 2, 2):
        raise InputError(f"covs must have shape ({len(x2)}, 2, 2), got {covs.shape}")
    k = ellipse_magnification(covs) if scale is None else float(scale)
    w, V = np.linalg.eigh(0.5 * (covs + np.swapaxes(covs, 1, 2)))
    thick = max(1, int(round(min(out.shape[:2]) / 500)))
    for p, (lo, hi), v, label in zip(x2, np.sqrt(np.maximum(w, 0.0)) * k, V, lab):
        if not np.all(np.isfinite(p)):
            continue
        angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])))   # the major axis
        axes = (int(round(hi * (1 << _SHIFT))), int(round(lo * (1 << _SHIFT))))
        color = plane_color_bgr(int(label))
        cv2.ellipse(out, _fix(p), axes, angle, 0, 360, darker(color, 0.5), thick + 1,
                    cv2.LINE_AA, _SHIFT)
        cv2.ellipse(out, _fix(p), axes, angle, 0, 360, color, thick, cv2.LINE_AA, _SHIFT)
    if legend:
        out = draw_legend(out, [(None, f"predicted 1 sigma transfer ellipses x {k:g}")],
                          avoid=x2)
    return out, k
