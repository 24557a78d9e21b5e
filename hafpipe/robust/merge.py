"""Post-processing of a multi-plane segmentation: reassignment and merging.

Sequential RANSAC (:mod:`hafpipe.robust.sequential`) finds planes greedily.
These steps make the final labelling cleaner: every point goes to its
nearest plane (within an assignment threshold that may be looser than the
search threshold), planes are refitted on their points until the labels are
stable, and planes that one homography explains and whose points interleave
(one plane split in two) are merged; with a label cost, the spatial loop
also merges two planes that one homography explains nearly as well as their
own two (:func:`spatial_reassign`, :func:`merge_cost`). Fits are DLT + LM on
all points of a plane (they are inliers by construction).
"""
from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from ..errors import HafpipeError
from ..geometry import transfer_error
from .assign import assign_nearest

log = logging.getLogger(__name__)


def _residuals(Hs, x1, x2) -> np.ndarray:
    """(K, N) transfer errors, +inf where not finite."""
    if not len(Hs):
        return np.empty((0, len(x1)))
    R = transfer_error(np.stack(Hs), x1, x2)
    return np.where(np.isfinite(R), R, np.inf)


def _fit(x1, x2, H0=None):
    """DLT + LM on all given points; ``H0`` if that fails."""
    from ..solvers.problem import estimate_homography

    try:
        return estimate_homography(x1, x2, method="dlt", refine=True)
    except HafpipeError:
        return H0


def reassign_and_refit(x1, x2, homographies, threshold, min_support, max_rounds=20):
    """Assign each point to its nearest plane, refit the planes, repeat.

    Parameters
    ----------
    x1, x2 : (N, 2) correspondences.
    homographies : sequence of (3, 3), x2 ≃ H x1.
    threshold : px — a point is an outlier if no plane maps it this close.
    min_support : planes with fewer points are dropped (the weakest first,
        its points reassigned: :func:`~hafpipe.robust.assign.assign_nearest`).
    max_rounds : cap on the rounds.

    Returns
    -------
    homographies : list of (3, 3) — the kept, refitted planes.
    labels : (N,) int — −1 outlier, k = index into ``homographies``.
    """
    Hs = [np.asarray(H, np.float64) for H in homographies]
    labels = np.full(len(x1), -1)
    for _ in range(max_rounds):
        new, keep = assign_nearest(_residuals(Hs, x1, x2), threshold, min_support)
        remap = np.full(len(Hs) + 1, -1)
        remap[keep] = np.arange(len(keep))
        new = remap[new]                       # −1 stays −1 (last entry)
        Hs = [_fit(x1[new == j], x2[new == j], Hs[k]) for j, k in enumerate(keep)]
        if np.array_equal(new, labels):
            break
        labels = new
    return Hs, labels


def mixing_index(x, labels, k=6) -> float:
    """How interleaved two point sets of an image are (0 = apart, ≈ 1 = random).

    The share of k-nearest-neighbour pairs (among the union's own points)
    with different labels, divided by ``2 p (1 − p)`` — its expectation if
    the labels were shuffled (p = share of the first label).

    Parameters
    ----------
    x : (M, 2) image positions of the union of two planes.
    labels : (M,) the two labels.
    k : neighbours per point.
    """
    x = np.asarray(x, np.float64)
    labels = np.asarray(labels)
    k = min(int(k), len(x) - 1)
    if k < 1:
        return 0.0
    _, nb = cKDTree(x).query(x, k + 1)
    mixed = np.mean(labels[nb[:, 1:]] != labels[:, None])
    p = np.mean(labels == labels[0])
    expected = 2.0 * p * (1.0 - p)
    return float(mixed / expected) if expected > 0 else 0.0


def _robust_fit(x1, x2, threshold, rounds=3):
    """LS fit on the union, then refits on the points within ``threshold``."""
    H = _fit(x1, x2)
    for _ in range(rounds):
        if H is None:
            return None
        inl = transfer_error(H, x1, x2) < threshold
        if inl.sum() < 4:
            break
        H = _fit(x1[inl], x2[inl], H)
    return H


def merge_cost(x1, x2, H_a, H_b, H_union, in_a, in_b, threshold) -> float:
    """How much worse one homography explains two planes' points than their own two do.

    The truncated quadratic cost ``Σ min(r² / t², 1)`` (an outlier costs 1)
    of the union's points under ``H_union``, minus that of plane a's points
    under ``H_a`` and plane b's under ``H_b``.

    Parameters
    ----------
    x1, x2 : (N, 2); H_a, H_b, H_union : (3, 3);
    in_a, in_b : (N,) bool, the two planes' points; threshold : px (t).

    Returns
    -------
    float, in units of one outlier (≥ 0 when the planes' own homographies
    fit their points at least as well as the union's).
    """
    t2 = float(threshold) ** 2

    def cost(H, sel):
        r = transfer_error(H, x1[sel], x2[sel])
        r2 = np.where(np.isfinite(r), r * r, np.inf)
        return float(np.minimum(r2 / t2, 1.0).sum())

    return cost(H_union, in_a | in_b) - cost(H_a, in_a) - cost(H_b, in_b)


def merge_interleaved(x1, x2, homographies, labels, threshold, min_support,
                      max_lost=0.05, min_mixing=0.5, neighbours=6, reassign_rounds=20):
    """Merge pairs of planes that one homography explains and that interleave.

    Sequential RANSAC can split one plane in two (e.g. a facade and its
    recessed windows at a tight threshold): two "planes" that a single H
    explains and whose points are spatially interleaved. A pair (a, b)
    qualifies when the homography fitted to their union (:func:`_robust_fit`)
    leaves at most ``max_lost`` of it beyond ``threshold`` and
    :func:`mixing_index` of the union is at least ``min_mixing``. The most
    interleaved qualifying pair is merged, the labels are reassigned
    (:func:`reassign_and_refit`), and the search repeats until no pair
    qualifies. Distinct planes that meet along a line are not interleaved
    (mixing near 0) and stay apart.

    Pairs that one homography explains nearly as well as their own two,
    interleaved or not, are merged by the label cost of
    :func:`spatial_reassign`.

    Returns
    -------
    homographies : list of (3, 3); labels : (N,) int (−1 outlier).
    """
    Hs = list(homographies)
    labels = np.asarray(labels)
    t = threshold
    while len(Hs) > 1:
        best = None
        for a in range(len(Hs)):
            for b in range(a + 1, len(Hs)):
                u = np.flatnonzero((labels == a) | (labels == b))
                if len(u) < 4:
                    continue
                H = _robust_fit(x1[u], x2[u], t)
                if H is None:
                    continue
                lost = np.mean(~(transfer_error(H, x1[u], x2[u]) < t))
                if lost > max_lost:
                    continue
                mix = mixing_index(x1[u], labels[u], neighbours)
                if mix >= min_mixing and (best is None or mix > best[0]):
                    best = (mix, a, b, H)
        if best is None:
            break
        _, a, b, H = best
        log.debug("merging planes %d and %d (mixing %.2f)", a, b, best[0])
        Hs = [h for j, h in enumerate(Hs) if j not in (a, b)] + [H]
        Hs, labels = reassign_and_refit(x1, x2, Hs, t, min_support, reassign_rounds)
    return Hs, labels


def cheapest_merge(x1, x2, homographies, labels, threshold, max_cost):
    """The pair of planes one homography explains most cheaply, if below ``max_cost``.

    Every pair's union is fitted (:func:`_robust_fit`) and priced by
    :func:`merge_cost`.

    Returns
    -------
    ``(cost, a, b, H)`` of the cheapest pair with cost < ``max_cost``, or None.
    """
    best = None
    labels = np.asarray(labels)
    for a in range(len(homographies)):
        for b in range(a + 1, len(homographies)):
            in_a, in_b = labels == a, labels == b
            if in_a.sum() + in_b.sum() < 4:
                continue
            H = _robust_fit(x1[in_a | in_b], x2[in_a | in_b], threshold)
            if H is None:
                continue
            c = merge_cost(x1, x2, homographies[a], homographies[b], H, in_a, in_b, threshold)
            if c < max_cost and (best is None or c < best[0]):
                best = (c, a, b, H)
    return best


def spatial_reassign(x1, x2, homographies, labels, threshold, min_support, graph, weight,
                     max_rounds=10, scale=None, label_cost=0.0, max_merges=4):
    """Spatially coherent labels and refits, alternated (PEARL's loop).

    Each round labels the points by :func:`hafpipe.robust.spatial.
    spatial_labelling` (nearest plane within ``threshold`` traded against
    disagreeing with the neighbours of ``graph``, weight ``weight``),
    started from the current labels; drops the plane with fewest points
    while one has fewer than ``min_support`` (its points then go to their
    nearest plane) and refits every plane on its points (DLT + LM). Stops
    when the labels repeat.

    Parameters
    ----------
    x1, x2 : (N, 2); homographies : sequence of (3, 3); labels : (N,) start.
    threshold : px; min_support : int;
    graph : :func:`hafpipe.robust.spatial.neighbourhood_graph` of (x1, x2);
    weight : λ (0: the labels of :func:`reassign_and_refit`);
    scale : px, the residual of unit cost (the search threshold; default
        ``threshold``).
    label_cost : 0 (off) or the cost of a plane, in units of
        ``min_support`` outliers: when the labels are stable, the pair that
        one homography explains at a :func:`merge_cost` below it
        (:func:`cheapest_merge`) becomes one plane and the rounds start
        again, up to ``max_merges`` times (the label cost of PEARL and
        Progressive-X, tried on pairs of planes).

    Returns
    -------
    homographies : list of (3, 3); labels : (N,) int (−1 outlier).
    """
    Hs = [np.asarray(H, np.float64) for H in homographies]
    labels = np.asarray(labels, np.int64)
    if weight <= 0 or len(Hs) < 2:
        return Hs, labels
    for _ in range(max_merges + 1):
        Hs, labels = _spatial_rounds(x1, x2, Hs, labels, threshold, min_support, graph,
                                     weight, max_rounds, scale)
        if label_cost <= 0 or len(Hs) < 2:
            break
        # priced at the inlier scale (the search threshold), not the assignment's
        pair = cheapest_merge(x1, x2, Hs, labels, threshold if scale is None else scale,
                              label_cost * min_support)
        if pair is None:
            break
        c, a, b, H = pair
        log.debug("spatial: merging planes %d and %d (cost %.1f)", a, b, c)
        keep = [j for j in range(len(Hs)) if j not in (a, b)]
        remap = np.full(len(Hs) + 1, -1)       # −1 stays −1 (last entry)
        remap[keep] = np.arange(len(keep))
        remap[[a, b]] = len(keep)
        Hs, labels = [Hs[j] for j in keep] + [H], remap[labels]
    return Hs, labels


def _spatial_rounds(x1, x2, Hs, labels, threshold, min_support, graph, weight, max_rounds,
                    scale):
    """The relabel / drop / refit rounds of :func:`spatial_reassign`."""
    from .spatial import spatial_labelling

    for _ in range(max_rounds):
        R = _residuals(Hs, x1, x2)
        new = spatial_labelling(R, threshold, graph, weight, labels, scale=scale)
        counts = np.bincount(new[new >= 0], minlength=len(Hs))
        while len(Hs) and counts.min() < min_support:
            k = int(np.argmin(counts))
            Hs = [h for j, h in enumerate(Hs) if j != k]
            R = np.delete(R, k, axis=0)
            new, _ = assign_nearest(R, threshold, 1)
            new = spatial_labelling(R, threshold, graph, weight, new, scale=scale)
            counts = np.bincount(new[new >= 0], minlength=len(Hs))
        Hs = [_fit(x1[new == j], x2[new == j], Hs[j]) for j in range(len(Hs))]
        if np.array_equal(new, labels):
            break
        labels = new
    return Hs, labels

