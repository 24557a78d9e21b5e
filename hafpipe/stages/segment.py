"""Stage ``segment``: sequential-RANSAC plane segmentation.

Each match is assigned to one plane or to the outliers (label −1). Plane
hypotheses come from the HA 2-AC solver by default (fewest samples, so the
most robust to outliers); the ACs are the matcher's (ASIFT frames), or, when
the matches carry none, local affine fits on each point's neighbours.
Then (``segment.merge``) every match is reassigned to its nearest plane
within ``assign_threshold`` (0: the search threshold), planes are refitted
until stable, and planes that one homography explains and whose points
interleave (a plane split in two) are merged (:mod:`hafpipe.robust.merge`).
Then (``segment.spatial_weight`` > 0) the labels are made spatially
coherent: a graph cut with a Potts term on the k-NN graph of the
correspondences in both images (:mod:`hafpipe.robust.spatial`), alternated
with refits, moves points near a plane boundary to the plane of their
neighbours; ``segment.min_coherence`` > 0 has the search reject or regrow a
hypothesis whose inliers are not one region; ``segment.merge_label_cost`` > 0
makes each plane pay a label cost: two planes that one homography explains
at less than ``merge_label_cost × min_support`` outliers' worth of extra cost
become one (:func:`hafpipe.robust.merge.spatial_reassign`; a strip of a
facade whose own H tilted to take a few points of the roof above it is that
facade). Planes are numbered by decreasing support.

The candidates are F's inliers (``segment.use_fundamental_inliers``), except
in a planar scene whose F came from the matches (``fundamental.npz``
``model = "planar"``, not from the cameras): F is not determined there, so
every match is searched, without F (``min_support_fraction`` then applies to
the matches F or the dominant H explains, ``evidence.n_consistent``).
"""
from __future__ import annotations

import logging

import numpy as np

from ..errors import DegenerateConfigurationError, InputError, NoPlaneError
from ..features.delaunay import neighbour_affines
from ..io.runfiles import Planes
from ..progress import step
from ..robust.merge import merge_interleaved, reassign_and_refit, spatial_reassign
from ..robust.sequential import segment_planes
from ..robust.spatial import neighbourhood_graph
from ..solvers import SOLVERS
from . import fundamental as fundamental_stage
from . import match as match_stage

log = logging.getLogger(__name__)


def segmentation_affines(m) -> np.ndarray:
    """The ACs used for plane hypotheses: matcher frames, else local fits.

    Parameters
    ----------
    m : MatchSet
        The matches (``A`` NaN where the matcher gave no frame).

    Returns
    -------
    (N, 2, 2) float64
        ``m.A``, with the missing frames replaced by affine fits on each
        point's neighbours (:func:`~hafpipe.features.delaunay.neighbour_affines`).
    """
    A = m.A
    missing = ~np.all(np.isfinite(A), axis=(1, 2))
    if missing.any():
        A = A.copy()
        A[missing] = neighbour_affines(m.x1, m.x2)[missing]
    return A


def run(job) -> Planes:
    """Segment the matches into planes (sequential RANSAC, then merging).

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        ``cfg["segment"]``; reads ``matches.npz`` and ``fundamental.npz``;
        ``job.progress`` hears of each plane search.

    Returns
    -------
    Planes
        For ``planes.npz``.

    Raises
    ------
    NoPlaneError
        Fewer candidates (matches consistent with F, with a usable AC) than
        the smallest plane, degenerate candidates (all points coincide), or
        no plane found: the pair has no common plane (CLI exit code 3).
    """
    section = job.cfg["segment"]
    progress = job.progress
    m = match_stage.load(job.ws)
    # Thresholds in the pixels of the images as matched (MatchSet.pixel_scale).
    section = {**section, "threshold": m.threshold(section["threshold"]),
               "assign_threshold": m.threshold(section["assign_threshold"])}
    f = fundamental_stage.load(job.ws)
    n = len(m.x1)
    candidates = np.arange(n)
    planar = f.f_undetermined      # one plane and F from the matches: F means nothing
    solver = SOLVERS.get(section["method"])
    if planar and solver is not None and solver.uses_fundamental:
        raise InputError(f"segment.method {section['method']} needs F, which a planar scene "
                         "does not determine (fundamental.model = planar): use ha or dlt, or "
                         "give the cameras")
    if section["use_fundamental_inliers"] and not planar:
        candidates = np.nonzero(f.inliers)[0]
    # The share is of the geometrically consistent matches: F's inliers, or in
    # a planar scene the matches F or the dominant H explains.
    consistent = len(candidates)
    if planar and f.evidence and f.evidence.get("n_consistent") is not None:
        consistent = int(f.evidence["n_consistent"])
    A = segmentation_affines(m) if solver is not None and solver.uses_affines else None
    min_support = max(int(section["min_support"]),
                      int(np.ceil(section["min_support_fraction"] * consistent)))
    if planar:
        log.info("segment: planar scene, F not determined: searching all %d matches", n)
    if len(candidates) < min_support:
        raise NoPlaneError(
            f"only {len(candidates)} matches consistent with F: fewer than the "
            f"smallest plane ({min_support}); no plane found")
    # Drop candidates whose AC is unusable for the chosen solver.
    if A is not None:
        usable = np.all(np.isfinite(A[candidates]), axis=(1, 2))
        candidates = candidates[usable]
        if len(candidates) < min_support:
            raise NoPlaneError(
                f"only {len(candidates)} matches consistent with F have an affine frame "
                f"(matcher's or local fit): fewer than the smallest plane ({min_support}); "
                "no plane found")
    try:
        result = search(m, candidates, A, None if planar else f.F, section, min_support,
                        progress)
    except DegenerateConfigurationError as exc:
        raise NoPlaneError(f"no plane found: the matches are degenerate ({exc})") from None
    Hs, lab = list(result.homographies), np.asarray(result.labels)
    if not Hs:
        raise NoPlaneError("no plane found: no hypothesis reached the minimum support "
                           f"of {min_support} matches")
    if section["merge"]:
        # Nearest-plane reassignment (at assign_threshold) and merging of
        # planes split in two (see hafpipe.robust.merge).
        xc1, xc2 = m.x1[candidates], m.x2[candidates]
        t_assign = section["assign_threshold"] or section["threshold"]
        Hs, lab = reassign_and_refit(xc1, xc2, Hs, t_assign, min_support)
        Hs, lab = merge_interleaved(xc1, xc2, Hs, lab, t_assign, min_support,
                                    min_mixing=section["merge_min_mixing"])
    if len(Hs) > 1 and section["spatial_weight"] > 0:
        # Spatially coherent labels (graph cut with a Potts term) and refits.
        xc1, xc2 = m.x1[candidates], m.x2[candidates]
        t_assign = section["assign_threshold"] or section["threshold"]
        G = neighbourhood_graph(xc1, xc2, section["spatial_neighbours"])
        Hs, lab = spatial_reassign(xc1, xc2, Hs, lab, t_assign, min_support, G,
                                   section["spatial_weight"], scale=section["threshold"],
                                   label_cost=section["merge_label_cost"])
    if not len(Hs):  # the refit can drop every plane below min_support
        raise NoPlaneError("no plane found: no plane kept the minimum support "
                           f"of {min_support} matches after reassignment")
    # Renumber planes by decreasing support.
    H_all = np.asarray(Hs, dtype=np.float64).reshape(-1, 3, 3)
    sizes = np.bincount(lab[lab >= 0], minlength=len(H_all))
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    labels = np.full(n, -1, dtype=np.int64)
    labels[candidates] = np.where(lab >= 0, rank[np.maximum(lab, 0)], -1)
    H = H_all[order]
    log.info("segment: %d planes, sizes %s", len(H), np.bincount(labels[labels >= 0]).tolist())
    return Planes(labels=labels, H=H, min_support=min_support)


def search(m, candidates, A, F, section, min_support, progress):
    """Sequential RANSAC (:func:`~hafpipe.robust.sequential.segment_planes`) on the candidates.

    Parameters
    ----------
    m : MatchSet
    candidates : (K,) int
        Indices of the matches searched.
    A : (N, 2, 2) float64 or None
        ACs of all matches (None: the solver uses none).
    F : (3, 3) float64
    section : dict
        ``cfg["segment"]``.
    min_support : int
    progress : callable or None
        ``progress(text)`` per plane search; a :class:`hafpipe.progress.
        Progress` also hears ``step(planes found, segment.max_planes,
        "segment", "plane")`` (the total becomes the planes found when the
        search stops earlier).

    Returns
    -------
    The result of ``segment_planes`` (``homographies``, ``labels``).
    """
    found, most = [0], section["max_planes"]

    def report(attempt, r, left):
        progress(f"plane search {attempt}: {left} matches left")
        found[0] += bool(r.success)
        step(progress, found[0], most, "segment", "plane")

    if progress is not None:
        step(progress, 0, most, "segment", "plane")
    result = segment_planes(
        m.x1[candidates], m.x2[candidates],
        affines=None if A is None else A[candidates],
        F=F, method=section["method"], threshold=section["threshold"],
        min_support=min_support, max_planes=most,
        max_iterations=section["max_iterations"], confidence=section["confidence"],
        seed=section["seed"], min_coherence=section["min_coherence"],
        neighbours=section["spatial_neighbours"],
        progress=None if progress is None else report)
    if progress is not None and found[0] < most:   # the search ended before max_planes
        step(progress, found[0], found[0], "segment", "plane")
    return result


def load(ws) -> Planes:
    """``planes.npz`` of the run folder ``ws``."""
    return Planes.load(ws.verified("segment"))
