"""The geometric verification of matching on demand: is there a reliable plane?

MODS (Mishkin, Matas, Perdoch, CVIU 2015) stops escalating once a
verified model has enough support. Extreme views give tentative matches
with 2–5 % inliers, where a 4-point RANSAC over all of them misses the
plane (a ``ε⁻⁴`` sample count) and a tight cluster of repeats of a few
points — one blob found in many simulated views — fits a wrong "plane"
with as many raw inliers as the right one. Hence:

* **candidates**: ``cv2.findHomography`` (USAC_MAGSAC, seeded) on the
  ``K`` best-ranked matches for K = 50, 100, 200, 400, 800 and all of them
  (the matches come sorted by their ratio; the best-ranked hold far more
  inliers: on EVD's dum, 34 of the best 100 against 127 of 3881 — the
  ordering PROSAC exploits);
* **local optimisation** of each candidate (least-squares refits on its
  inliers, :func:`local_optimisation`);
* **score**: the *distinct* inliers (:func:`distinct_count`: inliers
  greedily counted once per :data:`DISTINCT_PX` neighbourhood in either
  image), so repeats of one point count once (a degeneracy test in the
  spirit of DEGENSAC: support that is one point is no support).

Measured on the seven EVD pairs (tilts up to 8, RootSIFT + FGINN matches;
error of the chosen H on the verified correspondences): adam 1.2, face
0.8, girl 1.9, cafe 2.9, dum 2.2, fox 5.7, cat 10.6 px, where MAGSAC over
all the matches gave 358 (cafe), 64 (dum), 21 (cat) px.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..geometry import transfer_error

__all__ = ["VERIFY_PX", "DISTINCT_PX", "SUBSET_SIZES", "Verified", "transfer_errors",
           "distinct_count", "local_optimisation", "verify_homography"]

#: The transfer error (px) of the verification homography's inliers.
VERIFY_PX = 3.0

#: Inliers closer than this (px, in either image) to one counted are the same point.
DISTINCT_PX = 8.0

#: The best-ranked subsets tried (and all the matches).
SUBSET_SIZES = (50, 100, 200, 400, 800)

#: The inlier thresholds (× the threshold) of the least-squares refits of the
#: local optimisation (:func:`local_optimisation`).
LO_FACTORS = (2.0, 1.5, 1.0, 1.0)


@dataclass(frozen=True)
class Verified:
    """The verified homography: ``H`` (None when none was found), its
    ``inliers`` mask at the threshold, ``n_inliers``, ``n_distinct`` and the
    subset ``subset`` (best-ranked matches) it was estimated on."""

    H: np.ndarray | None
    inliers: np.ndarray
    n_inliers: int
    n_distinct: int
    subset: int

    def record(self) -> dict:
        """JSON-ready summary (no arrays)."""
        return dict(inliers=self.n_inliers, distinct_inliers=self.n_distinct,
                    subset=self.subset)


def transfer_errors(H, x1, x2) -> np.ndarray:
    """Forward transfer errors ‖H x1 − x2‖ (px), inf where a point maps to
    infinity (:func:`hafpipe.geometry.transfer_error` with NaN made inf, so
    that every comparison with a threshold is False)."""
    e = transfer_error(np.asarray(H, np.float64), x1, x2)
    return np.where(np.isfinite(e), e, np.inf)


def distinct_count(x1, x2, radius: float = DISTINCT_PX) -> int:
    """Matches counted greedily (in order), each once, skipping those within
    ``radius`` px of a counted one in image 1 or in image 2."""
    n = len(x1)
    if n == 0:
        return 0
    t1, t2 = cKDTree(x1), cKDTree(x2)
    used = np.zeros(n, bool)
    count = 0
    for i in range(n):
        if used[i]:
            continue
        count += 1
        used[t1.query_ball_point(x1[i], radius)] = True
        used[t2.query_ball_point(x2[i], radius)] = True
    return count


def verify_homography(x1, x2, threshold: float = VERIFY_PX, seed: int = 0,
                      subsets=SUBSET_SIZES) -> Verified:
    """The homography of the most distinct inliers among the subset candidates.

    Parameters
    ----------
    x1, x2 : (N, 2) matches, best-ranked first.
    threshold : px, forward transfer error of an inlier.
    seed : ``cv2.setRNGSeed`` before each estimation (repeatable).
    subsets : the best-ranked subset sizes tried besides all the matches.

    Returns
    -------
    Verified — ``H`` None (0 inliers) with fewer than 4 matches or no model.
    """
    x1, x2 = np.asarray(x1, np.float64), np.asarray(x2, np.float64)
    n = len(x1)
    best = Verified(None, np.zeros(n, bool), 0, 0, 0)
    sizes = sorted({min(int(k), n) for k in subsets} | {n})
    for k in sizes:
        if k < 4:
            continue
        cv2.setRNGSeed(int(seed))
        H, _ = cv2.findHomography(x1[:k], x2[:k], cv2.USAC_MAGSAC, threshold,
                                  confidence=0.999, maxIters=10000)
        if H is None or H.shape != (3, 3) or not np.all(np.isfinite(H)):
            continue
        H, inl, d = local_optimisation(H, x1, x2, threshold)
        if d > best.n_distinct:
            best = Verified(H, inl, int(inl.sum()), d, k)
    return best


def local_optimisation(H, x1, x2, threshold: float, factors=LO_FACTORS):
    """LO-RANSAC's inner step (Chum, Matas, Kittler, DAGM 2003): least-squares
    refits of ``H`` on its inliers at ``threshold · f`` for the decreasing
    ``factors``, each kept only when it has at least as many distinct inliers
    at ``threshold``.

    Returns
    -------
    H (normalised, ``H[2, 2] = 1`` where possible), its inlier mask at
    ``threshold`` and their distinct count.
    """
    def score(G):
        inl = transfer_errors(G, x1, x2) < threshold
        return inl, distinct_count(x1[inl], x2[inl])

    H = H / H[2, 2] if H[2, 2] != 0 else H
    inl, d = score(H)
    for f in factors:
        sel = transfer_errors(H, x1, x2) < threshold * f
        if sel.sum() < 8:
            break
        G, _ = cv2.findHomography(x1[sel], x2[sel], 0)
        if G is None or not np.all(np.isfinite(G)) or G[2, 2] == 0:
            break
        G = G / G[2, 2]
        gi, gd = score(G)
        if gd >= d:
            H, inl, d = G, gi, gd
    return H, inl, d
