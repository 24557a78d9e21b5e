"""Stage ``estimate``: the homography of every plane by every requested method.

A method is named ``NAME`` or ``NAME@SOURCE`` (e.g. ``ha@refined``):

=========  ==========================================================
opencv     ``cv2.findHomography(…, RANSAC)`` (4-point, LM-refined)
magsac     ``cv2.findHomography(…, USAC_MAGSAC)``
dlt        hafpipe RANSAC with the normalized DLT (4 points)
3pt        hafpipe RANSAC with 3PT (3 points + F)
ha         hafpipe RANSAC with HA (2 ACs)
haf        hafpipe RANSAC with HAF (1 AC + F)
rhe        RHE on the plane's Delaunay edges (calibrated runs): the edge
           whose H has the best photo-consistency (NCC)
rhe-min    RHE: the edge whose H has the lowest RMS transfer error on the
           plane's points (the paper's "RHE MIN")
=========  ==========================================================

The RHE entries also report ``rhe_avg_rms_px``, the mean over edges of the
per-edge RMS error (the paper's "RHE AVG"), and the number of edges. The
edges are those of a Delaunay triangulation of the plane's points thinned
on a grid to about ``estimate.rhe_max_edges / 3`` (the full mesh of a dense
plane has edges of a few pixels, which fix the plane poorly), at least
``rhe_min_edge_px`` long.

``SOURCE`` picks the ACs for ha/haf (``delaunay``, ``asift``, ``refined``);
without it ``estimate.affine_source`` decides (``auto``: refined, else
asift, else delaunay). Each method runs on the plane's points from the
segmentation; its H maps image 1 to image 2 and is reported with its inlier
count and the RMS transfer error over all of the plane's points.

hafpipe's RANSAC scores models by ``estimate.scoring``: ``magsac`` (default,
MAGSAC++'s σ-marginalised loss with re-weighted fits, residuals up to
``magsac_cutoff × threshold`` weighing in) or ``msac`` (truncated quadratic,
least squares on the inliers); see :mod:`hafpipe.robust.loss`. Either way a
point is an inlier when its transfer error is below ``estimate.threshold``.
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

import cv2
import numpy as np

from ..errors import HafpipeError, InputError
from ..geometry import normalize_homography, transfer_error
from ..io import schema
from ..pipeline import Workspace, skip_or_log
from ..robust.loss import make_loss
from ..robust.ransac import ransac_homography
from . import affine as affine_stage
from . import fundamental as fundamental_stage
from . import match as match_stage
from . import segment as segment_stage

log = logging.getLogger(__name__)
FORMAT_VERSION = 1
KIND = "hafpipe.estimates"
OPENCV = {"opencv": cv2.RANSAC, "magsac": cv2.USAC_MAGSAC}
OURS = ("dlt", "3pt", "ha", "haf")
RHE = ("rhe", "rhe-min")
METHODS = tuple(OPENCV) + OURS + RHE


def parse_method(spec: str):
    name, _, source = spec.partition("@")
    if name not in METHODS:
        raise InputError(f"estimate.methods: unknown method {name!r} (known: {', '.join(METHODS)})")
    if source and (name not in ("ha", "haf") or source not in affine_stage.SOURCES):
        raise InputError(f"estimate.methods: {spec!r}: an AC source ({', '.join(affine_stage.SOURCES)}) "
                         "applies to ha and haf only")
    return name, source or None


def resolve_source(aff: dict, wanted: str | None, default: str) -> str | None:
    """The AC source to use: the one asked for, or the best one present."""
    present = {affine_stage.SOURCES[i] for i in np.unique(aff["source"])}
    choice = wanted or default
    if choice != "auto":
        return choice if choice in present else None
    for s in ("refined", "asift", "delaunay"):
        if s in present:
            return s
    return None


#: Inflation of the estimated affine σ for ACs derived from the points
#: (Delaunay/3PT): their errors are correlated with the point noise, see
#: :mod:`hafpipe.solvers.problem`. √(points per affine), about 3.
DERIVED_AFFINE_SIGMA_SCALE = 3.0


def scoring_options(section) -> dict:
    """The ``scoring`` / ``max_threshold`` arguments of :func:`ransac_homography`
    from the ``[estimate]`` section, validated (InputError on a bad value)."""
    opts = {"scoring": section["scoring"],
            "max_threshold": section["magsac_cutoff"] * section["threshold"]}
    make_loss(opts["scoring"], section["threshold"], opts["max_threshold"])
    return opts


def estimate_plane(method, x1, x2, A, F, section, derived=False, quality=None, scoring=None):
    """One method on one plane's points; returns (H, inlier mask).

    ``derived``: the ACs were computed from the points (Delaunay/3PT), so
    their estimated σ is inflated by :data:`DERIVED_AFFINE_SIGMA_SCALE`.
    ``quality``: (N,) per-AC weights of the affine rows, or None.
    ``scoring``: :func:`scoring_options` of ``section`` if already computed.
    """
    if method in OPENCV:
        H, mask = cv2.findHomography(x1, x2, OPENCV[method], section["threshold"],
                                     maxIters=section["max_iterations"],
                                     confidence=section["confidence"])
        if H is None:
            raise HafpipeError(f"{method} found no homography")
        return normalize_homography(H), mask.ravel().astype(bool)
    r = ransac_homography(x1, x2, affines=A, F=F, method=method,
                          threshold=section["threshold"], confidence=section["confidence"],
                          max_iterations=section["max_iterations"], seed=section["seed"],
                          refine=section["refine"], normalize=section["normalize"],
                          affine_weights=quality,
                          affine_sigma_scale=DERIVED_AFFINE_SIGMA_SCALE if derived else 1.0,
                          **(scoring or scoring_options(section)))
    return r.H, np.asarray(r.inliers, bool)


def run(cfg: dict, ws: Workspace, overwrite: bool = False) -> Path:
    section = cfg["estimate"]
    specs = [parse_method(s) for s in section["methods"]]
    scoring = scoring_options(section)
    fp = ws.fingerprint("estimate", cfg, ("match", "fundamental", "segment", "affine"),
                        FORMAT_VERSION)
    out = ws.path("estimate")
    if skip_or_log(ws, "estimate", fp, overwrite):
        return out
    m = match_stage.load(ws)
    f = fundamental_stage.load(ws)
    F = f["F"]
    planes = segment_stage.load(ws)
    aff = affine_stage.load(ws)
    n = len(m["x1"])
    t_start = time.perf_counter()
    rhe_ctx = _RHEContext(ws, cfg, f, m) if any(name in RHE for name, _ in specs) else None
    by_source = {}
    records = []
    for k in range(len(planes["H"])):
        idx = np.nonzero(planes["labels"] == k)[0]
        x1, x2 = m["x1"][idx], m["x2"][idx]
        rec = {"id": k, "n_inliers": int(len(idx)), "inliers": idx.tolist(), "methods": {}}
        for (name, wanted), spec in zip(specs, section["methods"]):
            entry = {"affine_source": None}
            t0 = time.perf_counter()
            try:
                A = None
                sel = np.ones(len(idx), bool)
                if name in ("ha", "haf"):
                    source = resolve_source(aff, wanted, section["affine_source"])
                    if source is None:
                        raise HafpipeError(f"no {wanted or 'affine'} ACs available")
                    if source not in by_source:
                        by_source[source] = affine_stage.select(aff, source, n)
                    A, q, x2_src = (a[idx] for a in by_source[source])
                    sel = np.all(np.isfinite(A), axis=(1, 2))
                    A = A[sel]
                    quality = None
                    if section["quality_weights"]:
                        q = q[sel]
                        quality = np.where(np.isfinite(q), np.clip(q, 0.0, 1.0), 1.0)
                    entry["affine_source"] = source
                if name in RHE:
                    H, inl, extra = rhe_ctx.plane(k, idx, name)
                    entry.update(extra)
                elif A is not None:
                    # Refined ACs come with refined points in image 2.
                    H, inl = estimate_plane(name, x1[sel], x2_src[sel], A, F, section,
                                            derived=source == "delaunay", quality=quality,
                                            scoring=scoring)
                else:
                    H, inl = estimate_plane(name, x1, x2, None, F, section, scoring=scoring)
                err = transfer_error(H, x1, x2)
                entry.update(H=H.tolist(), n_inliers=int(inl.sum()),
                             rms_px=float(np.sqrt(np.mean(err ** 2))),
                             median_px=float(np.median(err)))
            except HafpipeError as exc:
                entry.update(H=None, error=str(exc))
                log.warning("estimate: plane %d, %s: %s", k, spec, exc)
            entry["seconds"] = time.perf_counter() - t0
            rec["methods"][spec] = entry
        records.append(rec)
    schema.save_json(out, KIND, FORMAT_VERSION, {
        "fingerprint": fp, "planes": records,
        "seconds": time.perf_counter() - t_start})
    return out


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
    idx : (M,) indices of the plane's points into ``x1``.
    max_edges : int; min_edge_px : float; seed : of the subsample.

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


class _RHEContext:
    """RHE over the Delaunay edges of each plane, computed once for rhe and rhe-min.

    ``f``, ``m``: fundamental.npz and matches.npz if already loaded (read from
    ``ws`` otherwise).
    """

    def __init__(self, ws, cfg, f=None, m=None):
        from ..io import images as img_io

        self.section = cfg["estimate"]
        if f is None:
            f = fundamental_stage.load(ws)
        if not bool(f["calibrated"]):
            raise InputError("estimate: rhe needs calibrated cameras (--cameras P1 P2)")
        self.K1, self.K2, self.R, self.t = f["K1"], f["K2"], f["R"], f["t"]
        inputs = match_stage.load_inputs(ws)
        self.g1 = img_io.read_image(inputs["image1"]["path"])[0]
        self.g2 = img_io.read_image(inputs["image2"]["path"])[0]
        if m is None:
            m = match_stage.load(ws)
        self.x1, self.x2 = m["x1"], m["x2"]
        self.cache = {}

    def edges(self, idx):
        """The plane's RHE edges (:func:`rhe_edges` with this stage's options)."""
        return rhe_edges(self.x1, idx, self.section["rhe_max_edges"],
                         self.section["rhe_min_edge_px"], self.section["seed"])

    def plane(self, k, idx, name):
        from ..solvers.rhe import rhe_many

        if k not in self.cache:
            e = self.edges(idx)
            # Only the edges' end points need triangulating: pass those alone.
            ends, local = np.unique(e, return_inverse=True)
            res = rhe_many(self.g1, self.g2, self.K1, self.K2, self.R, self.t,
                           self.x1[ends], self.x2[ends], local.reshape(e.shape),
                           patch_size=self.section["rhe_patch_size"])
            ok = [r for r in res if r.ok]
            if not ok:
                raise HafpipeError(f"RHE: none of the {len(e)} edges gave a plane")
            x1, x2 = self.x1[idx], self.x2[idx]
            rms = np.array([np.sqrt(np.mean(transfer_error(r.H, x1, x2) ** 2)) for r in ok])
            self.cache[k] = (ok, rms, len(e))
        ok, rms, n_edges = self.cache[k]
        best = int(np.argmax([r.score for r in ok])) if name == "rhe" else int(np.argmin(rms))
        H = normalize_homography(ok[best].H)
        inl = transfer_error(H, self.x1[idx], self.x2[idx]) < self.section["threshold"]
        extra = {"n_edges": n_edges, "n_edges_ok": len(ok),
                 "rhe_avg_rms_px": float(np.mean(rms)), "edge_ncc": float(ok[best].score),
                 "selected_by": "ncc" if name == "rhe" else "rms on the plane's points"}
        return H, inl, extra


def load(ws: Workspace) -> dict:
    return schema.load_json(ws.require("estimate"), KIND, FORMAT_VERSION)


def best_method(rec: dict, prefer=("haf", "ha", "3pt", "magsac", "opencv", "dlt", "rhe-min"),
                sources=("refined", "asift", "delaunay")) -> str | None:
    """The method whose H a downstream stage uses by default for a plane.

    The first method of ``prefer`` that produced an H; among its AC-source
    variants the one whose ACs were the best available (``sources`` order,
    judged by the source actually used).
    """
    rank = {s: i for i, s in enumerate(sources)}
    for p in prefer:
        cands = [(rank.get(e.get("affine_source"), len(rank)), spec)
                 for spec, e in rec["methods"].items()
                 if spec.split("@")[0] == p and e.get("H") is not None]
        if cands:
            return min(cands)[1]
    return None
