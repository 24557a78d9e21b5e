"""Sequential RANSAC: several planes from one set of correspondences.

A loop around :func:`hafpipe.robust.ransac.ransac` with the same
:class:`~hafpipe.robust.homography.HomographyEstimator` restricted to the
correspondences not yet explained (Vincent & Laganière 2001; the paper's
section 4.2 finds its planes this way): find the dominant plane, remove its
inliers, repeat. The greedy order lets an early plane take points that fit a
later one better, so at the end every correspondence is reassigned to the
plane with the smallest transfer error below the threshold, planes that fall
below ``min_support`` are dropped (and their points reassigned;
the weakest first, :func:`hafpipe.robust.assign.assign_nearest`), planes whose
point set changed are refitted on it, and assignment and refit alternate
until the labels are stable (at most a few rounds).

A plane is also a region: with ``min_coherence`` > 0 each hypothesis that
RANSAC accepts must have its inliers mostly in one connected part of the
k-NN graph of all correspondences in both images
(:mod:`hafpipe.robust.spatial`); one that does not — a homography that maps
points scattered over several planes — is refitted on its largest part and
its inliers taken again (:func:`_coherent`), or, if no coherent part of
``min_support`` remains, counts as a failed run.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import InputError
from ..solvers.problem import prepare
from .assign import assign_nearest
from .homography import HomographyEstimator
from .ransac import RansacResult, check_parameters, ransac

__all__ = ["Plane", "SegmentationResult", "segment_planes", "coincident"]


@dataclass(frozen=True, eq=False)
class Plane:
    """One plane of a segmentation.

    Attributes
    ----------
    H : (3, 3) homography in pixels, x2 ≃ H x1, ``H[2, 2] = 1``.
    inliers : (M,) int — indices of the correspondences labelled with this
        plane (after reassignment).
    support : int — inliers when RANSAC found the plane (before reassignment).
    iterations : int — RANSAC iterations of the run that found it.
    """

    H: np.ndarray
    inliers: np.ndarray
    support: int
    iterations: int

    def __post_init__(self):
        self.H.setflags(write=False)
        self.inliers.setflags(write=False)


@dataclass(frozen=True, eq=False)
class SegmentationResult:
    """Planes found by :func:`segment_planes`.

    Attributes
    ----------
    planes : tuple of :class:`Plane`, in the order they were found.
    labels : (N,) int — ``-1`` outlier, ``k`` the index of the plane in
        ``planes``; each correspondence has at most one plane.
    attempts : int — RANSAC runs (successful or not).
    stop_reason : str — which stopping rule ended the search.
    threshold : float — inlier threshold in pixels.
    """

    planes: tuple
    labels: np.ndarray
    attempts: int
    stop_reason: str
    threshold: float

    def __post_init__(self):
        self.labels.setflags(write=False)

    @property
    def n_planes(self) -> int:
        return len(self.planes)

    @property
    def homographies(self) -> np.ndarray:
        """(K, 3, 3) the planes' homographies in pixels."""
        return np.array([p.H for p in self.planes]).reshape(-1, 3, 3)


ProgressCallback = Callable[[int, RansacResult, int], None]


def segment_planes(x1, x2, affines=None, F=None, method="ha", threshold=2.0,
                   min_support=20, max_planes=8, seed=0, *, confidence=0.999,
                   max_iterations=10000, refine=True, point_sigma=None, affine_sigma=None,
                   affine_weights=None, affine_sigma_scale=1.0, max_failures=2,
                   scoring: str = "msac", max_threshold: float | None = None,
                   min_coherence: float = 0.0, neighbours: int = 16,
                   progress: ProgressCallback | None = None) -> SegmentationResult:
    """Multi-plane segmentation by sequential RANSAC.

    Parameters
    ----------
    x1, x2 : (N, 2) pixel coordinates.
    affines : (N, 2, 2) ``∂x2/∂x1``, for "ha" and "haf".
    F : (3, 3) with ``x2ᵀ F x1 = 0``, for "3pt" and "haf".
    method : minimal solver, "dlt" | "3pt" | "ha" | "haf".
    threshold : inlier threshold on the transfer error in pixels.
    min_support : correspondences a plane needs (found and after
        reassignment).
    max_planes : stop after this many planes.
    seed : the RANSAC runs use independent streams spawned from it.
    confidence, max_iterations, refine, point_sigma, affine_sigma,
    affine_weights, affine_sigma_scale : as in
        :func:`~hafpipe.robust.homography.ransac_homography` (``point_sigma``
        defaults to ``threshold / 2``).
    max_failures : stop after this many consecutive RANSAC runs without a
        plane of ``min_support``.
    scoring : "msac" (default here, unlike ``ransac_homography``'s
        "magsac": the segmentation stage and the AdelaideRMF figures use
        MSAC) or "magsac"; see :func:`~hafpipe.robust.ransac.ransac`.
    max_threshold : "magsac" only, as in :func:`~hafpipe.robust.ransac.ransac`.
    min_coherence : 0 (off) or the share of a found plane's inliers that its
        largest connected part in the ``neighbours``-NN graph of all
        correspondences (:mod:`hafpipe.robust.spatial`) must hold; a plane
        short of it is grown again from that part (:func:`_coherent`).
    neighbours : k of that graph.
    progress : optional ``progress(attempt, result, n_remaining)`` called
        after each RANSAC run (``result`` masks refer to the remaining
        correspondences of that run).

    Returns
    -------
    SegmentationResult

    Notes
    -----
    Stopping rules, checked before each run: ``max_planes`` planes found;
    fewer than ``min_support`` correspondences left; ``max_failures``
    consecutive failures. Normalization and weights are computed once from
    all correspondences; the automatic affine-σ estimate of one plane's
    final fit (the estimator's ``weighting``) is handed to the next runs'
    local optimisation and to the final refits.

    Raises
    ------
    InputError
        Bad inputs or parameters (see ``ransac_homography``).
    """
    check_parameters(threshold, confidence, max_iterations)
    for name, v in (("min_support", min_support), ("max_planes", max_planes),
                    ("max_failures", max_failures)):
        if int(v) != v or v < 1:
            raise InputError(f"{name} must be a positive integer, got {v}")
    if point_sigma is None:
        point_sigma = threshold / 2.0
    problem = prepare(x1, x2, affines, F, method, True, point_sigma, affine_sigma,
                      affine_weights, affine_sigma_scale=affine_sigma_scale)
    n = problem.n
    px1, px2 = np.asarray(x1, np.float64), np.asarray(x2, np.float64)   # pixels
    t2 = float(threshold) ** 2
    # one independent stream per possible run (successes + allowed failures)
    n_runs = max_planes + max_failures * (max_planes + 1)
    streams = iter(np.random.SeedSequence(seed).spawn(n_runs))

    found = []       # (normalized H, global inlier indices, support, iterations)
    remaining = np.arange(n)
    failures = attempts = 0
    weighting = problem.initial      # handed from run to run (see Notes)
    graph = None
    if min_coherence > 0:
        from .spatial import neighbourhood_graph

        graph = neighbourhood_graph(px1, px2, neighbours)
    while True:
        if len(found) >= max_planes:
            stop = f"max_planes ({max_planes}) reached"
            break
        if remaining.size < min_support:
            stop = f"{remaining.size} correspondences left, fewer than min_support ({min_support})"
            break
        if failures >= max_failures:
            stop = f"{failures} consecutive RANSAC runs found no plane"
            break
        est = HomographyEstimator(problem, active=remaining, lm=refine, weighting=weighting)
        res = ransac(est, threshold, confidence, max_iterations, next(streams),
                     min_support=min_support, scoring=scoring, max_threshold=max_threshold)
        weighting = est.weighting
        attempts += 1
        if progress is not None:
            progress(attempts, res, int(remaining.size))
        if not res.success:
            failures += 1
            continue
        model, inliers = res.model, res.inliers
        if graph is not None:
            model, inliers = _coherent(est, model, inliers, remaining, graph, t2,
                                       min_coherence, min_support)
            if model is None:        # no coherent region of min_support: not a plane
                failures += 1
                continue
        members = remaining[inliers]
        if coincident(px1[members], px2[members], threshold):
            # Many matches of one point (e.g. a repeated keypoint matched from
            # everywhere): a rank-deficient H, not a plane. Its points leave
            # the search, and the run counts as a failure.
            failures += 1
            remaining = remaining[~inliers]
            continue
        failures = 0
        found.append((model, remaining[inliers], int(inliers.sum()), res.iterations))
        remaining = remaining[~inliers]

    labels = np.full(n, -1)
    planes = []
    if found:
        est_all = HomographyEstimator(problem, lm=refine, weighting=weighting)
        models = np.array([f[0] for f in found])
        sets = [np.sort(f[1]) for f in found]
        labels, keep = _reassign(est_all, models, sets, t2, min_support, max_rounds=5)
        for k in keep:
            planes.append(Plane(H=est_all.to_pixels(models[k]),
                                inliers=np.flatnonzero(labels == k),
                                support=int(found[k][2]), iterations=int(found[k][3])))
        relabel = np.full(len(found) + 1, -1)
        relabel[np.asarray(keep, dtype=int)] = np.arange(len(keep))
        labels = relabel[labels]          # -1 indexes the last entry, which stays -1
    return SegmentationResult(planes=tuple(planes), labels=labels, attempts=attempts,
                              stop_reason=stop, threshold=float(threshold))


def coincident(x1, x2, threshold) -> bool:
    """Whether a point set is one point in either image (no plane's support).

    Parameters
    ----------
    x1, x2 : (M, 2) the inliers of a hypothesis in image 1 and image 2.
    threshold : pixels.

    Returns
    -------
    bool
        True when, in image 1 or image 2, the RMS distance of the points to
        their centroid is at most ``threshold``: the points coincide within
        the inlier threshold, so the "plane" is a many-to-one set of matches
        with a (near) rank-deficient homography.
    """
    for x in (np.asarray(x1, np.float64), np.asarray(x2, np.float64)):
        if len(x) == 0:
            return True
        spread = np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1)))
        if not np.isfinite(spread) or spread <= threshold:
            return True
    return False


def _coherent(est, model, inliers, remaining, graph, t2, min_coherence, min_support,
              rounds=5):
    """A found plane made spatially coherent: (model, inliers) or (None, None).

    A plane is a region: its inliers' largest connected part in ``graph``
    (:func:`hafpipe.robust.spatial.coherent_parts`, over the remaining
    correspondences' global indices) must hold ``min_coherence`` of them.
    Otherwise the homography is refitted on that part alone (the
    estimator's weighted linear solve) and its inliers among the remaining
    correspondences are taken again, up to ``rounds`` times: a hypothesis
    that mixes a true plane with points it maps by accident elsewhere moves
    to that plane's own H. If the part falls below ``min_support``, there is
    no plane. After the rounds, the largest part alone is the plane.
    """
    from .spatial import coherent_parts

    for _ in range(rounds):
        parts = coherent_parts(remaining[inliers], graph)
        if not parts:
            return None, None
        if len(parts[0]) >= min_coherence * inliers.sum():
            # coherent; a refit of an earlier round may have lost support
            return (model, inliers) if inliers.sum() >= min_support else (None, None)
        seed = np.isin(remaining, parts[0])
        if seed.sum() < min_support:
            return None, None
        H = est.refine(seed, model, final=False)
        if H is None:
            return None, None
        r2 = est.residuals(H[None])[0]
        model, inliers = H, np.where(np.isfinite(r2), r2, np.inf) < t2
    parts = coherent_parts(remaining[inliers], graph)
    if not parts or len(parts[0]) < min_support:
        return None, None
    return model, np.isin(remaining, parts[0])


def _reassign(est, models, sets, t2, min_support, max_rounds):
    """Alternate assignment (:func:`~hafpipe.robust.assign.assign_nearest`)
    and refits until labels are stable.

    ``models`` (K, 3, 3) normalized, updated in place; ``sets`` the point
    sets the models were last fitted to. A plane whose set changed is
    refitted on exactly its new set (``refine(final=True)``), which can move
    points near plane intersections again, hence the rounds.
    """
    labels, keep = None, []
    for _ in range(max_rounds):
        r2 = est.residuals(models)
        r2 = np.where(np.isfinite(r2), r2, np.inf)
        new_labels, keep = assign_nearest(r2, t2, min_support)
        if labels is not None and np.array_equal(new_labels, labels):
            break
        labels = new_labels
        changed = False
        for k in keep:
            members = np.flatnonzero(labels == k)
            if np.array_equal(members, sets[k]):
                continue
            H2 = est.refine(labels == k, models[k], final=True)
            if H2 is not None:
                models[k] = H2
            sets[k] = members
            changed = True
        if not changed:
            break
    return labels, keep

