"""The methods of ``hafpipe eval vgg``: their names, labels, AC sources, and
the one place each protocol turns a method name into a homography.

Dense specs (:data:`DENSE_LABELS`): the RANSAC methods, ``ha``/``haf`` once
per AC source (:data:`SOURCES`), and RHE's three picks. Sparse specs
(:data:`SPARSE_LABELS`): the non-robust solvers on k points, ``@refined``
DLT/3PT on the refined points, HA/HAF with every real or simulated
(:data:`SIMULATED`) AC source. ``--methods`` takes families
(:data:`FAMILIES`) or single specs (:func:`expand_methods`).
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import HafpipeError, InputError
from ..metrics import rms_transfer_error

__all__ = ["SOURCES", "DELAUNAY_GRID_PX", "SIMULATED", "DENSE_LABELS", "SPARSE_LABELS",
           "FAMILIES", "expand_methods", "affines", "dense_estimate", "rhe_errors",
           "sparse_estimate"]

#: AC sources for HA/HAF.
SOURCES = ("delaunay", "delaunay-grid", "asift", "refined")
#: Grid (px) of the thinned mesh of the ``delaunay-grid`` source.
DELAUNAY_GRID_PX = 32.0
#: Simulated AC sources of the sparse protocol: name → relative error σ of
#: ground-truth-plane affines (:func:`hafpipe.synthetic.perturb_affines`).
SIMULATED = {"sim1": 0.01, "sim3": 0.03}

#: Dense methods: spec → table label. ``ha``/``haf`` get one entry per source.
DENSE_LABELS = {
    "opencv": "OpenCV RSC",
    "magsac": "OpenCV USAC_MAGSAC",
    "3pt": "3PT RSC",
    **{f"{m}@{s}": f"{m.upper()} RSC ({s})" for m in ("ha", "haf") for s in SOURCES},
    "rhe-avg": "RHE AVG",
    "rhe-min": "RHE MIN",
    "rhe-ncc": "RHE NCC",
}

#: Sparse methods: spec → (label, smallest k).
SPARSE_LABELS = {
    "dlt": ("DLT", 4),
    "dlt@refined": ("DLT (refined points)", 4),
    "3pt": ("3PT", 3),
    "3pt@refined": ("3PT (refined points)", 3),
    **{f"ha@{s}": (f"HA ({s})", 2) for s in SOURCES},
    **{f"haf@{s}": (f"HAF ({s})", 1) for s in SOURCES},
    **{f"{m}@{s}": (f"{m.upper()} (simulated ACs, {100 * sig:.0f} %)", k)
       for m, k in (("ha", 2), ("haf", 1)) for s, sig in SIMULATED.items()},
}

#: Method families accepted by ``--methods`` (a family selects all its specs).
FAMILIES = ("opencv", "magsac", "dlt", "3pt", "ha", "haf", "rhe")


def expand_methods(families) -> tuple[list[str], list[str]]:
    """Dense and sparse method specs selected by families or specs.

    Parameters
    ----------
    families : names of :data:`FAMILIES` (all their specs) or single specs
        (``ha@refined``, ``rhe-min``); None selects everything.

    Returns
    -------
    (dense specs, sparse specs), each in table order.

    Raises
    ------
    InputError
        An unknown name.
    """
    if families is None:
        return list(DENSE_LABELS), list(SPARSE_LABELS)
    dense, sparse = [], []
    for f in families:
        f = f.strip()
        if f in FAMILIES:
            dense += [m for m in DENSE_LABELS if m.split("@")[0].split("-")[0] == f]
            sparse += [m for m in SPARSE_LABELS if m.split("@")[0] == f]
        elif f in DENSE_LABELS or f in SPARSE_LABELS:
            dense += [f] if f in DENSE_LABELS else []
            sparse += [f] if f in SPARSE_LABELS else []
        else:
            raise InputError(f"unknown method {f!r} (families: {', '.join(FAMILIES)}; "
                             f"or a spec such as ha@refined, rhe-min)")
    keep = lambda xs, order: [m for m in order if m in xs]  # noqa: E731
    return keep(dense, DENSE_LABELS), keep(sparse, SPARSE_LABELS)


def is_rhe(spec: str) -> bool:
    """The spec is one of RHE's picks (run per plane for all of them at once)."""
    return spec.startswith("rhe")


def source_of(spec: str) -> str:
    """The AC/point source of a spec (``"asift"`` when it names none)."""
    return spec.partition("@")[2] or "asift"


def affines(source, corr, idx, F, max_edge_factor):
    """(x2, A) of the correspondences ``idx`` for an AC source; NaN rows where none.

    Parameters
    ----------
    source : a name of :data:`SOURCES`.
    corr : :class:`hafpipe.eval.pairs.PairMatches`.
    idx : (M,) indices into it.
    F : (3, 3) the cameras' F (Delaunay ACs).
    max_edge_factor : the ``[affine]`` mesh's longest-edge factor.

    Raises
    ------
    HafpipeError
        ``refined`` without refined ACs.
    """
    from ..features.delaunay import delaunay_affines, grid_delaunay_affines, mean_per_point

    if source == "delaunay-grid":
        p, A, _ = grid_delaunay_affines(corr.x1[idx], corr.x2[idx], F, DELAUNAY_GRID_PX,
                                        max_edge_factor)
        return corr.x2[idx], mean_per_point(len(idx), p, A)[0]
    if source == "asift":
        return corr.x2[idx], corr.A[idx]
    if source == "refined":
        if corr.A_refined is None:
            raise HafpipeError("no refined ACs (refinement unavailable)")
        return corr.x2_refined[idx], corr.A_refined[idx]
    p, A, _ = delaunay_affines(corr.x1[idx], corr.x2[idx], F, max_edge_factor=max_edge_factor)
    return corr.x2[idx], mean_per_point(len(idx), p, A)[0]


def dense_estimate(spec, corr, fit, F, section, max_edge_factor):
    """One dense method's H from the fitting half ``fit`` of a plane.

    Returns
    -------
    (H, number of inliers, number of correspondences used)
    """
    from ..methods import estimate_plane

    name, _, source = spec.partition("@")
    x1, x2, A = corr.x1[fit], corr.x2[fit], None
    if name in ("ha", "haf"):
        x2, A = affines(source, corr, fit, F, max_edge_factor)
        ok = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(x2), axis=1)
        x1, x2, A = x1[ok], x2[ok], A[ok]
    H, inl = estimate_plane(name, x1, x2, A, F, section, derived=source.startswith("delaunay"))
    return H, int(np.sum(inl)), len(x1)


def rhe_errors(specs, corr, fit, all_idx, truth, plane, grey, section):
    """RHE AVG / MIN / NCC errors on the ground-truth corners.

    Returns
    -------
    ({spec: rms px}, edges that gave a plane, edges tried)
    """
    from ..solvers.rhe import rhe_many
    from ..methods import rhe_edges

    x1, x2 = corr.x1[fit], corr.x2[fit]
    edges = rhe_edges(x1, np.arange(len(fit)), section["rhe_max_edges"],
                      section["rhe_min_edge_px"], section["seed"])
    res = [r for r in rhe_many(grey[0], grey[1], truth.K1, truth.K2, truth.R, truth.t, x1, x2,
                               edges, patch_size=section["rhe_patch_size"]) if r.ok]
    if not res:
        raise HafpipeError(f"RHE: none of the {len(edges)} edges gave a plane")
    gt = np.array([rms_transfer_error(r.H, plane.x1, plane.x2) for r in res])
    own = np.array([rms_transfer_error(r.H, corr.x1[all_idx], corr.x2[all_idx]) for r in res])
    score = np.array([r.score for r in res])
    out = {"rhe-avg": float(np.mean(gt)), "rhe-min": float(gt[np.argmin(own)]),
           "rhe-ncc": float(gt[np.nanargmax(score)])}
    return {s: out[s] for s in specs}, len(res), len(edges)


def sparse_estimate(spec, x1, x2s, As, F):
    """A non-robust fit of one sparse method on the points ``x1``.

    ``x2s``/``As``: source → (k, 2) points in image 2 / (k, 2, 2) ACs.

    Raises
    ------
    HafpipeError
        Degenerate sample.
    """
    from ..solvers.problem import estimate_homography
    from ..methods import DERIVED_AFFINE_SIGMA_SCALE

    name, _, source = spec.partition("@")
    x2 = x2s[source or "asift"]
    A = As.get(source) if name in ("ha", "haf") else None
    derived = source.startswith("delaunay")
    return estimate_homography(x1, x2, A, F if name in ("3pt", "haf") else None, method=name,
                               affine_sigma_scale=DERIVED_AFFINE_SIGMA_SCALE if derived else 1.0)


def sparse_error(spec, x1, x2s, As, F, plane) -> float:
    """RMS error on the ground-truth corners of :func:`sparse_estimate` (∞ on failure)."""
    try:
        H = sparse_estimate(spec, x1, x2s, As, F)
    except HafpipeError:
        return math.inf
    e = rms_transfer_error(H, plane.x1, plane.x2)
    return e if np.isfinite(e) else math.inf
