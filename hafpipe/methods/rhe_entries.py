"""RHE on a plane's Delaunay edges: the candidate planes and the two picks.

:func:`rhe_candidates` runs :func:`hafpipe.solvers.rhe.rhe_many` on the
plane's edges (:func:`rhe_edges`, or the input's own ``edges``) and keeps the
edges that gave a plane, with each one's RMS transfer error on the selection
points. ``rhe`` picks the candidate with the best photo-consistency over the
whole plane (:func:`hafpipe.solvers.rhe.consistency.plane_consistency` on
:data:`CONSISTENCY_PATCHES` patches spread over the plane's points; the
paper's pick, the edge's own NCC, is ``edge_ncc``), ``rhe-min`` the one with
the lowest RMS (the paper's "RHE MIN"); both report ``rhe_avg_rms_px``, the
mean of the candidates' RMS (the paper's "RHE AVG").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import HafpipeError, InputError
from ..geometry import normalize_homography, transfer_error
from ..metrics import rms_transfer_error
from .registry import Calibration, PlaneInput, PlaneResult

#: Patches of the whole-plane photo-consistency of an RHE candidate, spread
#: over the plane's points by a grid (at most one per cell).
CONSISTENCY_PATCHES = 24


def rhe_edges(x1, idx, max_edges: int, min_edge_px: float, seed=0) -> np.ndarray:
    """Point pairs for RHE: edges of a Delaunay triangulation of a thinned plane.

    The plane's full Delaunay mesh is too fine for RHE (its edges are a few
    pixels long and fix the rotation axis poorly): its points are thinned to
    about ``max_edges / 3`` on a grid first (one point per cell, the first
    in index order), triangulated, and the edges shorter than
    ``min_edge_px`` dropped; at most ``max_edges`` of them are kept (a
    seeded subsample).

    Parameters
    ----------
    x1 : (N, 2) points in image 1.
    idx : (M,) indices of the plane's points into ``x1`` (increasing).
    max_edges : int
    min_edge_px : float
    seed : seed of the subsample.

    Returns
    -------
    (E, 2) int64 indices into ``x1``, each row sorted.
    """
    from ..features.delaunay import delaunay_triangles, grid_thin

    idx = np.asarray(idx, dtype=np.int64)
    if idx.size < 3:
        return np.empty((0, 2), np.int64)
    x = x1[idx]
    target = max(4, max_edges // 3)
    lo, hi = x.min(axis=0), x.max(axis=0)
    cell = max(np.sqrt(np.prod(np.maximum(hi - lo, 1.0)) / target), 1.0)
    sub = idx[grid_thin(x, cell)]
    tri = sub[delaunay_triangles(x1[sub], max_edge_factor=3.0)]
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0).reshape(-1, 2)
    length = np.linalg.norm(x1[e[:, 0]] - x1[e[:, 1]], axis=1)
    e = e[length >= min_edge_px]
    if len(e) > max_edges:
        rng = np.random.default_rng(seed)
        e = e[np.sort(rng.choice(len(e), max_edges, replace=False))]
    return e


@dataclass(frozen=True, eq=False)
class RHECandidates:
    """The planes RHE found on one plane's edges.

    Attributes
    ----------
    results : the :class:`hafpipe.solvers.rhe.RHEResult` of the edges that
        gave a plane (``.H``, ``.score`` = NCC, ``.normal``), edge order.
    rms : (len(results),) RMS transfer error (px) of each on the selection
        points (``PlaneInput.select_x1/2``, default the input's points).
    n_edges : edges tried.
    consistency : (len(results),) each candidate's photo-consistency over
        the plane (median patch NCC, :func:`plane_spread_consistency`).
    """

    results: list
    rms: np.ndarray
    n_edges: int
    consistency: np.ndarray

    @property
    def avg_rms(self) -> float:
        """Mean RMS over the candidates (the paper's "RHE AVG")."""
        return float(np.mean(self.rms))

    @property
    def scores(self) -> np.ndarray:
        """(len(results),) the candidates' NCC scores."""
        return np.array([r.score for r in self.results], dtype=np.float64)

    def pick(self, by: str) -> int:
        """Index of the candidate chosen ``by`` "ncc" (best photo-consistency
        over the plane, :attr:`consistency`), "edge" (best NCC of its own
        edge's two patches, the paper's pick) or "rms" (lowest RMS on the
        selection points)."""
        if by == "ncc":
            return int(np.argmax(self.consistency))
        if by == "edge":
            return int(np.argmax(self.scores))
        if by == "rms":
            return int(np.argmin(self.rms))
        raise InputError(f"RHE pick: 'ncc', 'edge' or 'rms', got {by!r}")


def rhe_candidates(inp: PlaneInput, section: Mapping) -> RHECandidates:
    """RHE on every edge of the plane (cached in ``inp.shared``).

    Parameters
    ----------
    inp : :class:`PlaneInput` with ``calibration`` and ``images``; ``edges``
        or None for :func:`rhe_edges` of all its points with the section's
        ``rhe_max_edges``, ``rhe_min_edge_px``, ``seed``.
    section : the ``[estimate]`` config section (also ``rhe_patch_size``).

    Raises
    ------
    InputError
        No calibration or images.
    HafpipeError
        No edge gave a plane.
    """
    from ..solvers.rhe import rhe_many

    if "rhe" in inp.shared:
        return inp.shared["rhe"]
    cal: Calibration | None = inp.calibration
    if cal is None or inp.images is None:
        raise InputError("rhe needs calibrated cameras and the images")
    e = inp.edges
    if e is None:
        e = rhe_edges(inp.x1, np.arange(inp.n), section["rhe_max_edges"],
                      section["rhe_min_edge_px"], section["seed"])
    # Only the edges' end points need triangulating: pass those alone.
    ends, local = np.unique(e, return_inverse=True)
    res = rhe_many(inp.images[0], inp.images[1], cal.K1, cal.K2, cal.R, cal.t,
                   inp.x1[ends], inp.x2[ends], local.reshape(e.shape),
                   patch_size=section["rhe_patch_size"])
    ok = [r for r in res if r.ok]
    if not ok:
        raise HafpipeError(f"RHE: none of the {len(e)} edges gave a plane")
    sx1 = inp.x1 if inp.select_x1 is None else inp.select_x1
    sx2 = inp.x2 if inp.select_x2 is None else inp.select_x2
    rms = np.array([rms_transfer_error(r.H, sx1, sx2) for r in ok])
    consistency = plane_spread_consistency(inp.images, np.stack([r.H for r in ok]), inp.x1,
                                           section["rhe_patch_size"])
    cands = RHECandidates(ok, rms, len(e), consistency)
    inp.shared["rhe"] = cands
    return cands


def plane_spread_consistency(images, Hs, x1, patch_size: int) -> np.ndarray:
    """:func:`~hafpipe.solvers.rhe.consistency.plane_consistency` of the
    candidates ``Hs`` on :data:`CONSISTENCY_PATCHES` of the plane's points
    ``x1``, thinned on a grid over their bounding box (the first point of
    each cell, so the choice is a function of the points alone)."""
    from ..features.delaunay import grid_thin
    from ..solvers.rhe.consistency import plane_consistency

    lo, hi = x1.min(axis=0), x1.max(axis=0)
    cell = max(float(np.sqrt(np.prod(np.maximum(hi - lo, 1.0)) / CONSISTENCY_PATCHES)), 1.0)
    centres = x1[grid_thin(x1, cell)]
    return plane_consistency(images[0], images[1], Hs, centres, patch_size)


#: ``selected_by`` of an RHE estimate, per pick.
SELECTED_BY = {"ncc": "ncc over the plane", "edge": "ncc of the edge",
               "rms": "rms on the plane's points"}


def rhe_estimator(by: str):
    """``estimate()`` of an RHE pick (``by``: "ncc" for ``rhe``, "rms" for
    ``rhe-min``, see :meth:`RHECandidates.pick`). Inliers: transfer error
    below the section's threshold. ``extra``: ``n_edges``, ``n_edges_ok``,
    ``rhe_avg_rms_px``, ``edge_ncc`` (the chosen candidate's NCC on its own
    edge), ``plane_ncc`` (its photo-consistency over the plane),
    ``selected_by``."""

    def estimate(inp: PlaneInput, section: Mapping) -> PlaneResult:
        c = rhe_candidates(inp, section)
        best = c.pick(by)
        H = normalize_homography(c.results[best].H)
        inl = transfer_error(H, inp.x1, inp.x2) < section["threshold"]
        extra = {"n_edges": c.n_edges, "n_edges_ok": len(c.results),
                 "rhe_avg_rms_px": c.avg_rms, "edge_ncc": float(c.results[best].score),
                 "plane_ncc": float(c.consistency[best]),
                 "selected_by": SELECTED_BY[by]}
        return PlaneResult(H, inl, extra, details=c)

    return estimate


class RHEContext:
    """RHE inputs of a whole image pair: calibration, grey images, all matches.

    Built by :func:`hafpipe.stages.estimate.rhe_context` from a run folder,
    or directly from arrays. :meth:`plane_input` gives the
    :class:`PlaneInput` of one plane's points for the RHE entries.

    Parameters
    ----------
    calibration : :class:`Calibration`
    images : (grey1, grey2)
    x1, x2 : (N, 2) all the matches.
    section : the ``[estimate]`` config section.
    """

    def __init__(self, calibration: Calibration, images, x1, x2, section: Mapping):
        self.calibration = calibration
        self.images = tuple(images)
        self.x1, self.x2 = x1, x2
        self.section = section

    def edges(self, idx) -> np.ndarray:
        """The plane's RHE edges, indices into all the matches
        (:func:`rhe_edges` with the section's options)."""
        return rhe_edges(self.x1, idx, self.section["rhe_max_edges"],
                         self.section["rhe_min_edge_px"], self.section["seed"])

    def plane_input(self, idx, **fields) -> PlaneInput:
        """The :class:`PlaneInput` of the matches ``idx`` (increasing) with the
        calibration and images; ``fields`` override or add others (``F``,
        ``shared``, …). Its edges are :func:`rhe_edges` of the plane (the same
        edges as :meth:`edges`, renumbered)."""
        idx = np.asarray(idx)
        kw = dict(x1=self.x1[idx], x2=self.x2[idx], calibration=self.calibration,
                  images=self.images)
        kw.update(fields)
        return PlaneInput(**kw)
