"""Stage ``affine``: affine correspondences for every plane, from each source.

Sources (``affine.sources``):

* ``delaunay`` — the paper's: Delaunay triangles of each plane's points, the
  3PT homography of each triangle, its affine at each vertex (one AC per
  incident triangle, so several per point); with ``affine.delaunay_grid_px``
  > 0 the mesh is built on the points thinned to that grid instead, and each
  point gets the affine of its coarse triangle's homography (far more
  accurate on dense matches). In a planar scene whose F came from the
  matches (``fundamental.model = planar``: F is not determined, and 3PT
  needs it), each plane point's local affine fit on its 8 nearest
  neighbours of the same plane instead (quality NaN);
* ``asift`` — the local affine frames recovered from ASIFT's simulated views
  (one per match; about 17 % median error);
* ``refined`` — photometric refinement of the best initial AC of each point
  (ASIFT frame, else the mean Delaunay affine) on a patch sized from the
  keypoint's scale, with its NCC as quality; then (``affine.epipolar``) the
  closest AC consistent with F (Barath, Matas & Hajder, BMVC 2016).

The file lists ACs as rows: the match they belong to, A, the point in image
2 (photometrically refined for ``refined`` rows, the match's own otherwise:
the original stays in matches.npz), the source id and a quality score (NCC
for refined ACs, 1 − relative spread for Delaunay, NaN where none). Each plane's Delaunay triangles are saved for rendering.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from ..errors import InputError
from ..features.delaunay import (delaunay_affines, delaunay_triangles, grid_delaunay_affines,
                                 mean_per_point, neighbour_affines)
from ..io import images as img_io
from ..io.runfiles import AffineSet
from ..methods import AC_SOURCES
from . import fundamental as fundamental_stage
from . import match as match_stage
from . import segment as segment_stage

log = logging.getLogger(__name__)
#: The AC sources, in the order of their ids in ``affines.npz``
#: (:data:`hafpipe.methods.AC_SOURCES`, their one list).
SOURCES = AC_SOURCES


def run(job) -> AffineSet:
    """The ACs of every plane point from each of ``affine.sources``.

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        ``cfg["affine"]``; reads ``inputs.json`` (images, for refined ACs),
        ``matches.npz``, ``fundamental.npz`` and ``planes.npz``.

    Returns
    -------
    AffineSet
        For ``affines.npz``.
    """
    cfg, ws = job.cfg, job.ws
    section = cfg["affine"]
    for s in section["sources"]:
        if s not in SOURCES:
            raise InputError(f"affine.sources: unknown source {s!r} (known: {', '.join(SOURCES)})")
    m = match_stage.load(ws)
    f = fundamental_stage.load(ws)
    planes = segment_stage.load(ws)
    labels = planes.labels
    n = len(labels)
    rows = {"point": [], "A": [], "source": [], "quality": [], "x2": []}
    tri_all, tri_plane = [], []

    def add(point, A, source, quality, x2=None):
        rows["x2"].append(m.x2[point] if x2 is None else np.asarray(x2, np.float64))
        rows["point"].append(np.asarray(point, np.int64))
        rows["A"].append(np.asarray(A, np.float64).reshape(-1, 2, 2))
        rows["source"].append(np.full(len(point), SOURCES.index(source), np.int64))
        rows["quality"].append(np.asarray(quality, np.float64))

    dl_mean = np.full((n, 2, 2), np.nan)
    # A planar scene whose F came from the matches: F is not determined, and
    # the Delaunay ACs (3PT with F per triangle) would inherit its error.
    # Then each plane point's AC is the local affine fit on its nearest
    # neighbours of the same plane instead (no F).
    use_f = not f.f_undetermined
    if not use_f and "delaunay" in section["sources"]:
        log.info("affine: planar scene, F not determined by the matches: 'delaunay' ACs are "
                 "local affine fits on each point's plane neighbours (3PT needs F)")
    for k in range(len(planes)):
        idx = np.nonzero(labels == k)[0]
        tri = delaunay_triangles(m.x1[idx], section["max_edge_factor"])
        tri_all.append(idx[tri])
        tri_plane.append(np.full(len(tri), k, np.int64))
        if not use_f and ("delaunay" in section["sources"] or "refined" in section["sources"]):
            A = neighbour_affines(m.x1[idx], m.x2[idx])
            ok = np.all(np.isfinite(A), axis=(1, 2))
            dl_mean[idx] = A
            if "delaunay" in section["sources"]:
                add(idx[ok], A[ok], "delaunay", np.full(int(ok.sum()), np.nan))
        elif "delaunay" in section["sources"] or "refined" in section["sources"]:
            if section["delaunay_grid_px"] > 0:
                p, A, _ = grid_delaunay_affines(m.x1[idx], m.x2[idx], f.F,
                                                section["delaunay_grid_px"],
                                                section["max_edge_factor"])
            else:
                p, A, _ = delaunay_affines(m.x1[idx], m.x2[idx], f.F, tri)
            mean, count = mean_per_point(len(idx), p, A)
            dl_mean[idx] = mean
            if "delaunay" in section["sources"]:
                # Quality: agreement of the point's triangles (1 − relative spread).
                dev = np.linalg.norm(A - mean[p], axis=(1, 2)) / np.maximum(
                    np.linalg.norm(mean[p], axis=(1, 2)), 1e-12)
                add(idx[p], A, "delaunay", np.clip(1.0 - dev, 0.0, 1.0))
    on_plane = np.nonzero(labels >= 0)[0]
    asift_ok = np.all(np.isfinite(m.A[on_plane]), axis=(1, 2))
    if "asift" in section["sources"]:
        add(on_plane[asift_ok], m.A[on_plane[asift_ok]], "asift",
            np.full(int(asift_ok.sum()), np.nan))
    if "refined" in section["sources"]:
        add(*_refined(ws, m, f.F if use_f else None, on_plane, dl_mean, cfg, job.progress))
    empty = {"A": (0, 2, 2), "x2": (0, 2)}
    arrays = {k: (np.concatenate(v) if v else np.empty(empty.get(k, (0,))))
              for k, v in rows.items()}
    triangles = np.concatenate(tri_all) if tri_all else np.empty((0, 3), np.int64)
    triangle_plane = np.concatenate(tri_plane) if tri_plane else np.empty(0, np.int64)
    counts = {s: int(np.sum(arrays["source"] == i)) for i, s in enumerate(SOURCES)}
    log.info("affine: %s", ", ".join(f"{s} {c}" for s, c in counts.items() if c))
    return AffineSet(triangles=triangles, triangle_plane=triangle_plane, source_names=SOURCES,
                     **arrays)


def _refined(ws, m, F, on_plane, dl_mean, cfg, progress=None):
    """Photometric refinement of one initial AC per plane point (F: for ``affine.epipolar``;
    None in a planar scene whose F the matches do not determine: no epipolar correction)."""
    from ..features.refine_affine import refine_affines

    from ..features.refine_options import RefineOptions
    from ..memory import check_memory, refine_bytes

    inputs = match_stage.load_inputs(ws)
    opts = RefineOptions()
    side = 2 * min(opts.max_samples, math.ceil(cfg["affine"]["refine_radius_max"])) + 1
    need = match_stage.decode_need(inputs) + refine_bytes(
        match_stage.image_shapes(inputs), len(on_plane), side, opts.block_size)
    check_memory("affine", need, cfg, f"refining {len(on_plane)} ACs on the full-resolution "
                 "images", "affine.sources (without refined)")
    g1 = img_io.read_grey(inputs.image_path(1))
    g2 = img_io.read_grey(inputs.image_path(2))
    A0 = m.A[on_plane].copy()
    bad = ~np.all(np.isfinite(A0), axis=(1, 2))
    A0[bad] = dl_mean[on_plane][bad]
    ok = np.all(np.isfinite(A0), axis=(1, 2))
    idx = on_plane[ok]
    section = cfg["affine"]
    radius = patch_radius(m.size1[idx], section)
    r = refine_affines(g1, g2, m.x1[idx], m.x2[idx], A0[ok], patch_radius=radius,
                       min_ncc=section["refine_min_ncc"], progress=progress)
    keep = np.asarray(r.accepted, bool)
    idx, A, x2, ncc = idx[keep], r.A[keep], r.x2[keep], np.asarray(r.ncc)[keep]
    if section["epipolar"] and len(idx) and F is not None:
        # Closest ACs consistent with F at the (refined) pairs (BMVC 2016).
        from ..features.epipolar import correct_affines

        A = correct_affines(F, m.x1[idx], x2, A, points=False)[2]
    return idx, A, "refined", ncc, x2


def patch_radius(size1: np.ndarray, section: dict) -> np.ndarray:
    """Refinement patch half-size of each AC.

    Parameters
    ----------
    size1 : (N,) float64
        Keypoint diameters in image 1 (NaN or ≤ 0: unknown).
    section : dict
        ``[affine]``: ``refine_radius_scale``, ``refine_radius_min``,
        ``refine_radius_max``, ``refine_patch_radius``.

    Returns
    -------
    (N,) float64
        ``refine_radius_scale`` × the diameter, clipped to
        [``refine_radius_min``, ``refine_radius_max``];
        ``refine_patch_radius`` where the diameter is unknown or the scale 0.
    """
    r = np.full(len(size1), float(section["refine_patch_radius"]))
    k = section["refine_radius_scale"]
    known = np.isfinite(size1) & (size1 > 0)
    if k > 0:
        r[known] = np.clip(k * size1[known], section["refine_radius_min"],
                           section["refine_radius_max"])
    return r


def load(ws) -> AffineSet:
    """``affines.npz`` of the run folder ``ws``."""
    return AffineSet.load(ws.verified("affine"))


def select(aff, source: str, n: int):
    """Per-match ACs of one source.

    Parameters
    ----------
    aff : AffineSet
        ``affines.npz`` (or a mapping with its fields).
    source : str
        One of :data:`SOURCES`.
    n : int
        Number of matches.

    Returns
    -------
    A : (n, 2, 2) float64
        NaN where the source has none; several ACs of one point (Delaunay)
        are averaged.
    quality : (n,) float64
        Mean quality of the point's ACs, NaN where none is rated (ASIFT).
    x2 : (n, 2) float64
        The ACs' points in image 2 (refined for the refined source), NaN
        where none.
    """
    sid = SOURCES.index(source)
    rows = aff["source"] == sid
    A, _ = mean_per_point(n, aff["point"][rows], aff["A"][rows])
    x2 = np.full((n, 2), np.nan)
    x2[aff["point"][rows]] = aff["x2"][rows]
    # Mean quality over a point's rows that have one (NaN: none, e.g. ASIFT).
    qv, pt = aff["quality"][rows], aff["point"][rows]
    rated = np.isfinite(qv)
    cnt = np.bincount(pt[rated], minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.bincount(pt[rated], weights=qv[rated], minlength=n) / cnt
    q[cnt == 0] = np.nan
    return A, q, x2
