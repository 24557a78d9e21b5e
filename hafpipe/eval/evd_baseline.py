"""The peer of ``hafpipe eval evd``: OpenCV's own ASIFT in ten lines.

``cv2.AffineFeature`` over ``cv2.SIFT`` (OpenCV's defaults: tilts up to
``maxTilt = 5`` levels, roll step 72°/t) on both grey images, FLANN
KD-tree k = 2 matching with Lowe's ratio 0.8, then
``cv2.findHomography(…, cv2.USAC_MAGSAC, 3 px)``: what a user with a
wide-baseline pair writes without hafpipe (the issue's baseline).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["BaselineResult", "BASELINE_NAME", "opencv_asift_magsac"]

#: The name of the baseline in the reports.
BASELINE_NAME = "OpenCV ASIFT + FLANN 0.8 + USAC_MAGSAC"


@dataclass(frozen=True)
class BaselineResult:
    """One pair's baseline: H (A → B, None when none was found), the
    tentative matches, MAGSAC's inliers and the wall time (detection,
    matching and estimation)."""

    H: np.ndarray | None
    n_matches: int
    n_inliers: int
    seconds: float


def opencv_asift_magsac(grey_a, grey_b, ratio: float = 0.8, threshold: float = 3.0,
                        seed: int = 0) -> BaselineResult:
    """OpenCV ASIFT + FLANN ratio test + USAC_MAGSAC on one pair.

    Parameters
    ----------
    grey_a, grey_b : (H, W) uint8 images A and B.
    ratio : Lowe's ratio.
    threshold : MAGSAC's inlier threshold (px).
    seed : ``cv2.setRNGSeed`` before FLANN and MAGSAC (repeatable runs).

    Returns
    -------
    BaselineResult
    """
    t0 = time.perf_counter()
    cv2.setRNGSeed(int(seed))
    asift = cv2.AffineFeature.create(cv2.SIFT.create())
    ka, da = asift.detectAndCompute(grey_a, None)
    kb, db = asift.detectAndCompute(grey_b, None)
    H, n_matches, n_inliers = None, 0, 0
    if da is not None and db is not None and len(ka) >= 2 and len(kb) >= 2:
        flann = cv2.FlannBasedMatcher(dict(algorithm=1, trees=5), dict(checks=50))
        knn = flann.knnMatch(da.astype(np.float32), db.astype(np.float32), k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
        n_matches = len(good)
        if n_matches >= 4:
            xa = np.float64([ka[m.queryIdx].pt for m in good])
            xb = np.float64([kb[m.trainIdx].pt for m in good])
            H, mask = cv2.findHomography(xa, xb, cv2.USAC_MAGSAC, threshold, confidence=0.999,
                                         maxIters=10000)
            if H is not None and H.shape == (3, 3) and np.all(np.isfinite(H)):
                n_inliers = int(mask.sum())
            else:
                H = None
    return BaselineResult(H=H, n_matches=n_matches, n_inliers=n_inliers,
                          seconds=time.perf_counter() - t0)
