"""Photo-consistency of whole candidate planes: the pick among RHE's planes.

Each RHE edge chooses its plane by the NCC of the two patches around its
own end points (:mod:`.search`). That score says how well the plane fits
those two patches, not the plane the edge lies on: a poorly textured or
repetitive patch correlates well under a wrong plane, and the candidate
with the highest edge score is then far off (on VGG planes, tens of
pixels). :func:`plane_consistency` scores a candidate H on patches spread
over the whole plane instead: the median over the patches of the masked NCC
of image 1's patch with image 2 sampled through H. A wrong plane misaligns
most patches, and the median ignores the few that correlate by chance.
"""
from __future__ import annotations

import cv2
import numpy as np

from ...errors import InputError
from .ncc import INVALID_SCORE, _ncc_from_sums, prepare_image

__all__ = ["plane_consistency"]

#: cv2.remap needs maps with fewer than SHRT_MAX rows.
_REMAP_MAX_ROWS = 32000
#: Largest candidates × patches × pixels sampled in one call (memory).
_MAX_SAMPLES = 4_000_000
#: Samples per patch side at most: a larger patch is sampled every
#: ``ceil(patch_size / PATCH_SAMPLES)`` pixels (its footprint kept).
PATCH_SAMPLES = 21


def plane_consistency(image1, image2, Hs, points, patch_size: int = 61,
                      min_valid: float = 0.5) -> np.ndarray:
    """Median patch NCC over ``points`` of each homography in ``Hs``.

    Parameters
    ----------
    image1, image2 : (H, W) grey images.
    Hs : (E, 3, 3) candidate homographies, ``x2 ≃ H x1`` in pixels.
    points : (K, 2) patch centres in image 1 (rounded to the pixel grid).
    patch_size : side of the square patches (px, ≥ 3), sampled every
        ``ceil(patch_size / PATCH_SAMPLES)`` pixels.
    min_valid : a patch counts when at least this share of its pixels is
        inside both images (and in front of the plane's mapping, ``w > 0``);
        a candidate with fewer than half its patches counting scores
        :data:`~hafpipe.solvers.rhe.INVALID_SCORE`.

    Returns
    -------
    (E,) float64 scores in [−1, 1], higher is more consistent.

    Raises
    ------
    InputError
        Bad images, shapes or options.
    """
    img1 = prepare_image(image1, "image1")
    img2 = prepare_image(image2, "image2")
    Hs = np.asarray(Hs, np.float64)
    pts = np.asarray(points, np.float64)
    if Hs.ndim != 3 or Hs.shape[1:] != (3, 3):
        raise InputError(f"Hs must be (E, 3, 3), got shape {Hs.shape}")
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
        raise InputError(f"points must be (K, 2) with K ≥ 1, got shape {pts.shape}")
    if int(patch_size) != patch_size or patch_size < 3:
        raise InputError(f"patch_size must be an integer ≥ 3, got {patch_size}")
    r = int(patch_size) // 2
    o = np.arange(-r, int(patch_size) - r, -(-int(patch_size) // PATCH_SAMPLES))
    ou, ov = np.meshgrid(o, o)
    q = np.rint(pts)[:, None, :] + np.stack([ou.ravel(), ov.ravel()], axis=1)[None]  # (K, M, 2)
    h1, w1 = img1.shape
    inside1 = (q[..., 0] >= 0) & (q[..., 0] < w1) & (q[..., 1] >= 0) & (q[..., 1] < h1)
    qi = q.astype(np.int64)
    a = img1[np.clip(qi[..., 1], 0, h1 - 1), np.clip(qi[..., 0], 0, w1 - 1)]
    # NCC is invariant to an offset per patch: centring on image 1's patch
    # mean keeps the float32 sums well conditioned.
    mu = (a * inside1).sum(-1, keepdims=True) / np.maximum(inside1.sum(-1, keepdims=True), 1)
    a = np.where(inside1, a - mu, 0.0).astype(np.float32)
    K, M = inside1.shape
    Q = np.concatenate([q.reshape(-1, 2), np.ones((K * M, 1))], axis=1).T        # (3, K·M)
    h2, w2 = img2.shape
    scores = np.full(len(Hs), INVALID_SCORE)
    per_call = max(1, min(_REMAP_MAX_ROWS // K, _MAX_SAMPLES // (K * M)))
    for start in range(0, len(Hs), per_call):
        Y = Hs[start:start + per_call] @ Q                                      # (e, 3, K·M)
        w = Y[:, 2]
        ok_w = w > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(ok_w, Y[:, 0] / w, -1.0)
            v = np.where(ok_w, Y[:, 1] / w, -1.0)
        inside2 = ok_w & (u >= 0) & (u <= w2 - 1) & (v >= 0) & (v <= h2 - 1)
        e = Y.shape[0]
        b = cv2.remap(img2, u.reshape(e * K, M).astype(np.float32),
                      v.reshape(e * K, M).astype(np.float32), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        b = b.reshape(e, K, M) - mu.astype(np.float32)
        m = (inside2.reshape(e, K, M) & inside1).astype(np.float32)
        am, bm = a * m, b * m
        ncc = _ncc_from_sums(m.sum(-1), am.sum(-1), bm.sum(-1), (am * bm).sum(-1),
                             (am * a).sum(-1), (bm * bm).sum(-1), min_valid * M)     # (e, K)
        valid = ncc > INVALID_SCORE
        for j in range(e):
            if np.count_nonzero(valid[j]) * 2 >= K:
                scores[start + j] = float(np.median(ncc[j][valid[j]]))
    return scores
