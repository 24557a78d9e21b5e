"""The paper's exhaustive RHE loop, angle by angle and patch by patch (a reference)."""
from __future__ import annotations

import numpy as np

from ...errors import InputError
from ...geometry import apply_homography, homography_from_plane
from ...geometry.cameras import triangulate_optimal
from .ncc import _masked_ncc, _pair_score, _patch_grid, prepare_image
from .pencil import _pencil, _validate_calibration, _validate_pair
from .search import RHEResult, _check_options, _result

__all__ = ["rhe_bruteforce"]


def rhe_bruteforce(image1, image2, K1, K2, R, t, x1_pair, x2_pair, patch_size: int = 61,
                   step: float = np.pi / 720, min_valid: float = 0.5,
                   return_scores: bool = False) -> RHEResult:
    """Reference RHE: the paper's exhaustive search, one angle and patch at a time.

    For each α on a uniform grid of spacing ``step`` over (0, π) (the paper's
    steps 1–3): the third point ``p3 = p1 + n_α × u`` fixes the plane through
    p1, p2, p3, its homography ``H_α = K2 (R + t nᵀ/d) K1⁻¹`` is formed, and
    each of the two patches is mapped through it and correlated on its own.
    (The paper correlates through the local affine ``A_α,i`` of H_α at each
    point; both implementations here use H_α itself, exact over the patch.)
    No batching and no refinement: the answer is the best grid angle. Same
    patches, sampling and masking as :func:`rhe`, so the two agree to within
    ``step``; it exists for :mod:`hafpipe.bench.rhe_speed`.

    Parameters
    ----------
    image1, image2, K1, K2, R, t, x1_pair, x2_pair, patch_size, min_valid,
    return_scores : as in :func:`rhe`.
    step : angular spacing in radians (default 0.25°).

    Returns
    -------
    RHEResult.
    """
    import cv2

    _check_options(patch_size, 3, 0, 1, min_valid)
    if not 0 < step < np.pi / 2:
        raise InputError(f"step must be in (0, π/2), got {step}")
    img1, img2 = prepare_image(image1, "image1"), prepare_image(image2, "image2")
    K1, K2, R, t = _validate_calibration(K1, K2, R, t)
    x1, x2 = _validate_pair(x1_pair, x2_pair)
    X, x1c, _ = triangulate_optimal(K1, K2, R, t, x1, x2)
    pencil, reason = _pencil(K1, K2, R, t, X, x1c)
    if pencil is None:
        return RHEResult(ok=False, reason=reason, X=X)
    q, a, ma = _patch_grid(img1, x1c, int(patch_size))
    P = int(patch_size)
    h2, w2 = img2.shape
    qh = np.concatenate([q, np.ones(q.shape[:-1] + (1,))], axis=-1)
    rays = qh @ np.linalg.inv(K1).T
    p1, p2 = X
    u = (p2 - p1) / np.linalg.norm(p2 - p1)
    alphas = np.arange(step / 2, np.pi, step)
    ncc = np.empty((len(alphas), 2))
    for k, alpha in enumerate(alphas):
        # Step 1: the third point and the plane through p1, p2, p3.
        n_alpha = np.cos(alpha) * pencil.e_a + np.sin(alpha) * pencil.e_b
        p3 = p1 + np.cross(n_alpha, u)
        n = np.cross(p2 - p1, p3 - p1)
        n /= np.linalg.norm(n)
        d = n @ p1
        if d < 0:
            n, d = -n, -d
        H = homography_from_plane(K1, K2, R, t, n, d)
        # Step 2: similarity of each patch on its own.
        for i in range(2):
            y = apply_homography(H, q[i])
            # A pixel is usable if its ray meets the plane in front of camera 1
            # and that point is in front of camera 2: the third homogeneous
            # coordinate of H q then has the sign it has at the (valid) point.
            ok = rays[i] @ n > 0
            ok &= (qh[i] @ H[2]) * (H[2] @ np.append(x1c[i], 1.0)) > 0
            ok &= np.all(np.isfinite(y), axis=1)
            ok &= (y[:, 0] >= 0) & (y[:, 0] <= w2 - 1) & (y[:, 1] >= 0) & (y[:, 1] <= h2 - 1)
            y = np.where(ok[:, None], y, -2.0).astype(np.float32).reshape(P, P, 2)
            b = cv2.remap(img2, y[..., 0], y[..., 1], cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0).ravel()
            ncc[k, i] = float(_masked_ncc(a[i], ma[i], b, ok, min_valid))
    scores = _pair_score(ncc)
    best = int(np.argmax(scores))
    return _result(pencil, lambda _alpha: ncc[best], K1, K2, R, t, alphas[best], len(alphas),
                   alphas if return_scores else None, scores if return_scores else None)
