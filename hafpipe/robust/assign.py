"""Nearest-plane assignment: the one rule of both reassignments.

:func:`assign_nearest` labels every point with the plane of smallest residual
below a threshold and drops planes left with too little support, the weakest
first. Its two callers give their own residuals:

* :func:`hafpipe.robust.sequential.segment_planes` — squared transfer errors
  of its normalized problem (px², against threshold²), between refits with
  the segmentation's own solver;
* :func:`hafpipe.robust.merge.reassign_and_refit` — transfer errors in px,
  between DLT + LM refits.

The segmentation used to drop every plane under ``min_support`` at once; it
now drops the weakest first as the merge step always did (a weak plane's
points can rescue another). That changed none of the published figures:
the demo's planes, the nine run folders of ``bench normals`` and every
AdelaideRMF misclassification (5 methods × 10 sequences × 5 seeds) are
identical under both rules.
"""
from __future__ import annotations

import numpy as np

__all__ = ["assign_nearest"]


def assign_nearest(residuals, threshold: float, min_support: int):
    """Labels from the residuals of K planes, weak planes dropped weakest first.

    Each point goes to the plane with the smallest residual if that is below
    ``threshold`` (same units as ``residuals``; ties: the lowest plane id).
    While some kept plane has fewer than ``min_support`` points, the one
    with fewest (the lowest id among equals) is dropped and the points are
    assigned again over the planes kept.

    Parameters
    ----------
    residuals : (K, N) float, +inf (not NaN) where a plane cannot map a point.
    threshold : float
    min_support : int

    Returns
    -------
    labels : (N,) int — the original plane id (0…K−1) or −1.
    keep : list of the kept plane ids, increasing.
    """
    R = np.asarray(residuals)
    keep = list(range(R.shape[0]))
    n = R.shape[1]
    while keep:
        sub = R[keep]
        best = np.argmin(sub, axis=0)
        val = sub[best, np.arange(n)]
        labels = np.where(val < threshold, np.asarray(keep)[best], -1)
        counts = np.bincount(labels[labels >= 0], minlength=R.shape[0])
        weak = [k for k in keep if counts[k] < min_support]
        if not weak:
            return labels, keep
        keep.remove(min(weak, key=lambda k: counts[k]))
    return np.full(n, -1), []
