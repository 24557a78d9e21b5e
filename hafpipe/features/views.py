"""ASIFT's simulated views and the local affine frames of their keypoints.

A simulated view with tilt ``t`` and roll ``φ`` is the image rotated by ``φ``
and compressed by ``1/t`` along the rotated x axis; its pose (original →
view) has the linear part ``L = diag(1/t, 1) · R(φ)``. A keypoint of size
``s`` and angle ``θ`` in the view has, in the original image, the local
affine frame ``F = L⁻¹ · (s/2) · R(θ)`` (see :mod:`hafpipe.features.asift`).
:func:`view_offsets` gives the systematic offset of OpenCV's keypoint
positions in each view.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["view_params", "keypoint_frames", "view_offsets", "SIFT_OFFSET"]


def view_params(n_tilts: int = 5, tilt_step: float = math.sqrt(2.0),
                roll_step: float = 72.0) -> tuple[np.ndarray, np.ndarray]:
    """Tilts and rolls of ASIFT's simulated views, in OpenCV's order.

    The rule of ``cv2.AffineFeature``'s constructor (with ``minTilt = 0``):
    view 0 is the image itself (t = 1, φ = 0); then for k = 1 … ``n_tilts``,
    ``t = tilt_step**k`` and φ = 0, Δ, 2Δ, … < 180° with Δ = ``roll_step``/t.
    Computed in float32 as OpenCV does, so that the list is the same one the
    constructor builds; the detection sets one view of these arrays per call
    with ``setViewParams`` (``getViewParams`` returns nothing from Python), so
    each keypoint's view is the index of the call that found it.

    Parameters
    ----------
    n_tilts : int
        Tilt levels above 1 (OpenCV's ``maxTilt``).
    tilt_step : float
        Ratio of consecutive tilts.
    roll_step : float
        Degrees; the roll step at tilt t is ``roll_step / t``.

    Returns
    -------
    tilts, rolls : (V,) float64 — tilt factors and roll angles in degrees.
    """
    f32 = np.float32
    tilts, rolls = [1.0], [0.0]
    tilt = f32(1.0)
    for _ in range(int(n_tilts)):
        tilt = f32(tilt * f32(tilt_step))
        step = f32(f32(roll_step) / tilt)
        n_roll = int(math.floor(f32(180.0) / step))
        if f32(n_roll * step) == f32(180.0):
            n_roll -= 1
        for j in range(n_roll + 1):
            tilts.append(float(tilt))
            rolls.append(float(f32(step * f32(j))))
    return np.array(tilts), np.array(rolls)


def _rotation(deg: np.ndarray) -> np.ndarray:
    """(…,) angles in degrees → (…, 2, 2) rotations [[c, −s], [s, c]]."""
    r = np.deg2rad(deg)
    c, s = np.cos(r), np.sin(r)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def keypoint_frames(size: np.ndarray, angle: np.ndarray, tilt: np.ndarray,
                    roll: np.ndarray) -> np.ndarray:
    """Local affine frames of keypoints, in the original image.

    ``F = L⁻¹ · (size/2) · R(angle)`` with ``L = diag(1/tilt, 1) · R(roll)``
    the linear part of the simulated view's pose (original → view); see the
    module docstring. For plain SIFT (tilt 1, roll 0) this is the similarity
    ``(size/2) · R(angle)``.

    Parameters
    ----------
    size, angle : (N,) — ``kp.size`` (diameter, view pixels) and ``kp.angle``
        (degrees, in the view).
    tilt, roll : (N,) — tilt factor and roll (degrees) of each keypoint's view.

    Returns
    -------
    F : (N, 2, 2) — maps the canonical unit disc to the keypoint's region;
        ``F[i] @ [1, 0]`` is its reference direction, scaled by its radius.
    """
    size = np.asarray(size, dtype=np.float64)
    n = size.shape[0]
    in_view = 0.5 * size[:, None, None] * _rotation(np.asarray(angle, np.float64))
    # L⁻¹ = R(roll)ᵀ · diag(tilt, 1): stretch the view's x back by the tilt,
    # then undo the roll.
    stretch = np.zeros((n, 2, 2))
    stretch[:, 0, 0] = np.asarray(tilt, np.float64)
    stretch[:, 1, 1] = 1.0
    unroll = np.swapaxes(_rotation(np.asarray(roll, np.float64)), -1, -2)
    return unroll @ stretch @ in_view


#: OpenCV's SIFT doubles the image (``INTER_LINEAR_EXACT``, which aligns pixel
#: centres: x_dbl = 2·x + ½) but maps keypoints back by halving, so every
#: ``kp.pt`` of SIFT is (+¼, +¼) px off in the image SIFT ran on (measured on
#: blobs at known positions, OpenCV 5.1; ``tests/test_asift.py`` checks it).
SIFT_OFFSET = 0.25


def view_offsets(tilts: np.ndarray, rolls: np.ndarray, n_columns: int = 4096) -> np.ndarray:
    """Systematic offset of OpenCV's ``kp.pt`` in each simulated view.

    Two biases, both in the view's own axes (x along the tilt direction):

    * SIFT's (+¼, +¼) (:data:`SIFT_OFFSET`), mapped to the original image by
      ``L⁻¹ = R(−φ) · diag(t, 1)``: ``(¼·t, ¼)``;
    * the tilt's subsampling: ``resize(…, fx=1/t, INTER_NEAREST)`` fills view
      column ``k`` from rotated column ``⌊k·t⌋ = k·t − frac(k·t)``, while the
      pose maps it back to ``k·t``: content at rotated column ``X`` comes back
      at ``X + mean(frac(k·t))`` — ≈ ½ px for irrational tilts, and ≈ 1 px for
      "2" and "4", which are just below the integer in float32 (1.9999999:
      ``⌊2k − ε⌋ = 2k − 1``).

    Parameters
    ----------
    tilts, rolls : (V,) views (rolls in degrees), as from :func:`view_params`.
    n_columns : columns averaged over for the subsampling bias.

    Returns
    -------
    (V, 2) offsets in original-image pixels: true position = ``kp.pt − offset``.
    """
    tilts = np.asarray(tilts, np.float64)
    k = np.arange(1, n_columns, dtype=np.float64)
    # OpenCV samples with its float32 tilt, as a double.
    t32 = tilts.astype(np.float32).astype(np.float64)
    sub = np.where(t32 == 1.0, 0.0, np.mod(k[None, :] * t32[:, None], 1.0).mean(axis=1))
    in_rotated = np.stack([SIFT_OFFSET * tilts + sub, np.full_like(tilts, SIFT_OFFSET)], -1)
    unroll = np.swapaxes(_rotation(np.asarray(rolls, np.float64)), -1, -2)
    return (unroll @ in_rotated[:, :, None])[:, :, 0]
