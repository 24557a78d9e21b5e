"""Nearest-plane assignment: the one rule both reassignments use.

:func:`assign_nearest` labels every point with the plane of smallest residual
below a threshold and drops planes left with too little support. Its two
callers differ in their residuals (the caller computes them) and in which
weak planes a round drops (the ``drop`` parameter):

* :func:`hafpipe.robust.sequential.segment_planes` — squared transfer errors
  of its normalized problem (px², threshold²), ``drop="all"``: every plane
  under ``min_support`` goes at once (the greedy search's leftovers);
* :func:`hafpipe.robust.merge.reassign_and_refit` — transfer errors in px,
  ``drop="weakest"``: only the weakest plane goes, and the others are judged
  again with its points reassigned (a merge can leave two thin planes of
  which one is rescued by the other's points).

Both behaviours are kept because each is what the published figures were
produced with (the pipeline's planes, ``docs/results/adelaide.json``):
unifying them would change those figures.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["assign_nearest", "DROP_RULES"]

#: Values of ``drop`` in :func:`assign_nearest`.
DROP_RULES = ("all", "weakest")


def assign_nearest(residuals, threshold: float, min_support: int, drop: str = "all"):
    """Labels from the residuals of K planes, weak planes dropped.

    Each point goes to the plane with the smallest residual if that is below
    ``threshold`` (same units as ``residuals``; ties: the lowest plane id).
    While some kept plane has fewer than ``min_support`` points, planes are
    dropped — all of those (``drop="all"``) or the one with fewest points
    (``"weakest"``, the lowest id among equals) — and the assignment is
    repeated over the planes kept.

    Parameters
    ----------
    residuals : (K, N) float, +inf (not NaN) where a plane cannot map a point.
    threshold : float; min_support : int; drop : one of :data:`DROP_RULES`.

    Returns
    -------
    labels : (N,) int — the original plane id (0…K−1) or −1.
    keep : list of the kept plane ids, increasing.
    """
    if drop not in DROP_RULES:
        raise InputError(f"drop must be one of {DROP_RULES}, got {drop!r}")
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
        if drop == "all":
            keep = [k for k in keep if k not in weak]
        else:
            keep.remove(min(weak, key=lambda k: counts[k]))
    return np.full(n, -1), []
