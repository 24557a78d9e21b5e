"""Measurements of ``hafpipe bench affine`` on one image pair.

The protocol is that of :mod:`hafpipe.bench.affine`: :func:`evaluate_pair`
computes the AC sources of a pair's correct matches, their accuracy against
the true Jacobians, the homographies of every method with every source and
the refinement timings.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import HafpipeError
from ..features.delaunay import (delaunay_affines, delaunay_triangles, grid_thin,
                                 mean_per_point)
from ..features.epipolar import correct_affines
from ..features.refine_affine import refine_affines
from ..geometry import affine_from_homography, apply_homography
from ..io.images import read_image
from ..metrics import (mean_transfer_error, mean_transfer_vs_truth, relative_affine_error,
                       rms_transfer_error)
from .affine_pairs import Pair, TruePlane, cached_matches
from .common import timed

__all__ = ["SOURCES", "ACCURACY_SOURCES", "CORRECT_PX", "SourceACs", "PairResult",
           "METHODS", "triangle_affines", "plane_methods", "evaluate_pair"]

#: AC sources, in report order (``delaunay`` is ``delaunay/3pt`` with F,
#: ``delaunay/affine`` without).
SOURCES = ("asift", "delaunay", "refined", "refined+epi")

#: Sources of the accuracy table: :data:`SOURCES` and ``delaunay-grid``, the
#: Delaunay source on the correct matches thinned to one per
#: :data:`DELAUNAY_GRID_PX` cell (accuracy only: it has ACs at few points).
ACCURACY_SOURCES = ("asift", "delaunay", "delaunay-grid", "refined", "refined+epi")

#: Cell size (px of image 1) of the thinned Delaunay variant.
DELAUNAY_GRID_PX = 32.0

#: Pixels: a match is correct when its transfer error under the true H is below this.
CORRECT_PX = 3.0

#: ``sparse`` setting: points per draw and seeded draws per plane.
SPARSE_POINTS = 16
SPARSE_DRAWS = 10

#: A plane enters the homography part with at least this many common points.
MIN_PLANE_POINTS = 20

#: ECC is timed on at most this many ACs per pair (it is slow).
ECC_TIMING_ACS = 200

#: Registry methods of the homography part (see :func:`plane_methods`).
METHODS = ("opencv", "magsac", "3pt", "ha", "haf")


def triangle_affines(x1: np.ndarray, x2: np.ndarray, max_edge_factor: float = 4.0):
    """Each Delaunay triangle's own affine map, fitted exactly to its 3 vertices.

    The F-free counterpart of :func:`~hafpipe.features.delaunay.delaunay_affines`
    for single-plane pairs: with edge matrices ``D_i = [x_i,b − x_i,a,
    x_i,c − x_i,a]`` (2×2, columns) the map is ``A = D2 D1⁻¹``, the same at
    the three vertices.

    Parameters
    ----------
    x1, x2 : (N, 2).
    max_edge_factor : see :func:`~hafpipe.features.delaunay.delaunay_triangles`.

    Returns
    -------
    point : (M,) vertex index of each AC; A : (M, 2, 2); triangle : (M,).
    """
    tri = delaunay_triangles(x1, max_edge_factor)
    if len(tri) == 0:
        return np.empty(0, np.int64), np.empty((0, 2, 2)), np.empty(0, np.int64)
    D1 = np.swapaxes(x1[tri[:, 1:]] - x1[tri[:, :1]], 1, 2)
    D2 = np.swapaxes(x2[tri[:, 1:]] - x2[tri[:, :1]], 1, 2)
    det = np.linalg.det(D1)
    ok = np.abs(det) > 1e-9 * np.einsum("nij,nij->n", D1, D1)
    ids = np.nonzero(ok)[0]
    A = D2[ids] @ np.linalg.inv(D1[ids])
    return tri[ids].ravel(), np.repeat(A, 3, axis=0), np.repeat(ids, 3)


def _delaunay_source(x1, x2, plane, n_planes, F, max_edge_factor) -> np.ndarray:
    """Per-point Delaunay ACs of each plane's points (N, 2, 2), NaN where none.

    With F: the paper's 3PT-per-triangle affines
    (:func:`~hafpipe.features.delaunay.delaunay_affines`); without:
    :func:`triangle_affines`. Several ACs of a point are averaged.
    """
    out = np.full((len(x1), 2, 2), np.nan)
    for k in range(n_planes):
        idx = np.nonzero(plane == k)[0]
        if len(idx) < 3:
            continue
        if F is not None:
            p, A, _ = delaunay_affines(x1[idx], x2[idx], F, max_edge_factor=max_edge_factor)
        else:
            p, A, _ = triangle_affines(x1[idx], x2[idx], max_edge_factor)
        if len(p):
            out[idx] = mean_per_point(len(idx), p, A)[0]
    return out


@dataclass
class SourceACs:
    """One source's ACs of a pair's matches (NaN rows where it has none)."""

    name: str
    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    derived: bool = False

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: the match has an AC of this source (a finite A)."""
        return np.all(np.isfinite(self.A), axis=(1, 2))


@dataclass
class PairResult:
    """Everything measured on one pair (see :func:`evaluate_pair`)."""

    pair: Pair
    accuracy: list[dict]
    homography: list[dict]
    speed: dict
    notes: list[str]


def _quantile(v, q):
    return float(np.percentile(v, q)) if len(v) else math.nan


def _plane_error(plane: TruePlane, H: np.ndarray, x1_fit: np.ndarray) -> float:
    """The homography error of the module docstring, in pixels."""
    if plane.check is None:
        return mean_transfer_vs_truth(H, plane.H, x1_fit)
    error = rms_transfer_error if plane.check_stat == "rms" else mean_transfer_error
    return error(H, *plane.check)


def plane_methods(has_F: bool, sources, methods=METHODS) -> list:
    """The :class:`~hafpipe.methods.MethodSpec` list of the homography part.

    Each registry method of ``methods`` once, an AC method once per AC
    source (``ha@asift``, …); methods that need F only where it is known,
    methods that need a calibration or images (RHE) never.
    """
    from ..methods import MethodSpec, get_method, parse_method

    out = []
    for name in methods:
        m = get_method(name)
        if (m.needs_F and not has_F) or m.needs_calibration or m.needs_images:
            continue
        if m.needs_acs:
            out += [parse_method(MethodSpec(m.name, s), ac_sources=SOURCES) for s in sources]
        else:
            out.append(parse_method(m.name))
    return out


def _estimate(spec, acs: dict, idx, F, section):
    """Run one method on the common points ``idx``; returns H or raises HafpipeError.

    Methods without ACs get the matches as detected (the ``asift`` rows);
    AC methods the source's points and ACs (refined ACs bring their refined
    x2, epipolar-corrected ones their corrected x1 and x2).
    """
    from ..methods import PlaneInput

    s = acs[spec.source or "asift"]
    A = s.A[idx] if spec.source else None
    inp = PlaneInput(s.x1[idx], s.x2[idx], A, F, derived=bool(spec.source) and s.derived)
    return spec.method.run(inp, section).H


def evaluate_pair(pair: Pair, cfg: dict, cache_dir=None, sparse_points=SPARSE_POINTS,
                  sparse_draws=SPARSE_DRAWS, seed=0, ecc_n=ECC_TIMING_ACS,
                  log_fn=None, methods=METHODS) -> PairResult:
    """All measurements on one pair: AC accuracy, homographies, speed.

    Parameters
    ----------
    pair : Pair.
    cfg : resolved configuration (:func:`hafpipe.config.load_config`): its
        ``match``, ``affine`` (patch radius, NCC threshold, Delaunay edge
        factor) and ``estimate`` sections are used.
    cache_dir : folder of the match cache, or None (no cache).
    sparse_points, sparse_draws : the ``sparse`` setting (0 draws = skip).
    seed : seed of the sparse draws.
    ecc_n : ACs refined with ECC for its timing (0 = skip).
    log_fn : callable taking a progress line, or None.
    methods : registry method names of the homography part (:func:`plane_methods`).

    Returns
    -------
    PairResult with rows (dicts) for the accuracy and homography tables and
    one speed row.
    """
    say = log_fn or (lambda msg: None)
    notes: list[str] = []
    g1, g2 = read_image(pair.image1)[0], read_image(pair.image2)[0]
    m, match_s, cached = cached_matches(pair, cfg["match"], cache_dir, (g1, g2))
    say(f"{pair.label}: {len(m)} matches ({'cached' if cached else f'{match_s:.1f} s'})")
    n = len(m)
    x1, x2 = m.x1, m.x2
    plane = pair.assign(x1, x2) if n else np.zeros(0, np.int64)
    Hs = np.stack([p.H for p in pair.planes])
    err = np.full(n, np.inf)
    on = plane >= 0
    err[on] = np.linalg.norm(apply_homography(Hs[plane[on]], x1[on][:, None, :])[:, 0]
                             - x2[on], axis=1)
    correct = err < CORRECT_PX
    ci = np.nonzero(correct)[0]
    has_F = pair.F is not None
    aff = cfg["affine"]

    # --- sources, on the correct matches (rows = ci)
    xc1, xc2, pc = x1[ci], x2[ci], plane[ci]
    acs = {"asift": SourceACs("asift", xc1, xc2, m.A[ci])}
    dl_name = "delaunay/3pt" if has_F else "delaunay/affine"
    acs["delaunay"] = SourceACs(dl_name, xc1, xc2,
                                _delaunay_source(xc1, xc2, pc, len(pair.planes), pair.F,
                                                 aff["max_edge_factor"]), derived=True)
    # Accuracy only: the same on a grid-thinned subset (triangles of a useful size).
    grid = np.zeros(len(ci), bool)
    # The best-ratio match (matches are sorted) per pixel-aligned cell and plane.
    grid[grid_thin(xc1, DELAUNAY_GRID_PX, pc, origin=(0.0, 0.0))] = True
    A_grid = np.full((len(ci), 2, 2), np.nan)
    A_grid[grid] = _delaunay_source(xc1[grid], xc2[grid], pc[grid], len(pair.planes), pair.F,
                                    aff["max_edge_factor"])
    extra = {"delaunay-grid": SourceACs(f"{dl_name} {DELAUNAY_GRID_PX:g} px grid",
                                        xc1, xc2, A_grid, derived=True)}

    radius = aff["refine_patch_radius"]
    wall = cpu = math.nan
    if len(ci):
        r, wall, cpu = timed(lambda: refine_affines(g1, g2, xc1, xc2, m.A[ci], radius,
                                                    min_ncc=aff["refine_min_ncc"]))
        acc = np.asarray(r.accepted, bool)
        A_ref = np.where(acc[:, None, None], r.A, np.nan)
        x2_ref = np.where(acc[:, None], r.x2, np.nan)
    else:
        acc = np.zeros(0, bool)
        A_ref, x2_ref = np.zeros((0, 2, 2)), np.zeros((0, 2))
    acs["refined"] = SourceACs("refined", xc1, x2_ref, A_ref)
    if has_F:
        x1e, x2e, Ae = (np.full_like(a, np.nan) for a in (xc1, xc2, A_ref))
        if acc.any():
            x1e[acc], x2e[acc], Ae[acc] = correct_affines(pair.F, xc1[acc], x2_ref[acc],
                                                          A_ref[acc])
        acs["refined+epi"] = SourceACs("refined+epi", x1e, x2e, Ae)
    sources = [s for s in SOURCES if s in acs]

    # --- ECC timing on a subset (speed only)
    ecc_ms = ecc_cpu_ms = math.nan
    if ecc_n and len(ci):
        sub = np.random.default_rng(seed).permutation(len(ci))[:ecc_n]
        _, w, c = timed(lambda: refine_affines(g1, g2, xc1[sub], xc2[sub], m.A[ci][sub], radius,
                                               method="ecc", min_ncc=aff["refine_min_ncc"]))
        ecc_ms, ecc_cpu_ms = 1e3 * w / len(sub), 1e3 * c / len(sub)

    # --- 1. accuracy: J at each source's own x1 (epipolar correction moves it)
    accuracy = []
    for s in ACCURACY_SOURCES:
        a = acs.get(s, extra.get(s))
        if a is None:
            continue
        ok = a.valid
        J = affine_from_homography(Hs[pc[ok]], a.x1[ok][:, None, :])[:, 0]
        e = relative_affine_error(a.A[ok], J)
        share = float(acc.mean()) if s.startswith("refined") and len(ci) else math.nan
        accuracy.append({
            "section": "accuracy", "dataset": pair.dataset, "pair": pair.name,
            "source": a.name, "n_matches": n, "n_correct": len(ci), "n_acs": int(ok.sum()),
            "accepted_share": share,
            "err_median": _quantile(e, 50), "err_p90": _quantile(e, 90)})
        say(f"  {a.name:>16}: {ok.sum():6d} ACs, median {accuracy[-1]['err_median']:.4f}, "
            f"p90 {accuracy[-1]['err_p90']:.4f}")

    # --- 2. homographies: per plane, on the points every source has an AC for
    section = cfg["estimate"]
    common = np.logical_and.reduce([acs[s].valid for s in sources])
    specs = plane_methods(has_F, sources, methods)
    homog = []
    for k, tp in enumerate(pair.planes):
        idx_all = np.nonzero(common & (pc == k))[0]
        if len(idx_all) < MIN_PLANE_POINTS:
            notes.append(f"{pair.label} {tp.name}: {len(idx_all)} common points "
                         f"(< {MIN_PLANE_POINTS}), left out of the homography tables")
            continue
        rng = np.random.default_rng([seed, k])
        draws = [("all", idx_all)]
        if sparse_draws and sparse_points and len(idx_all) > sparse_points:
            draws += [("sparse", np.sort(rng.choice(idx_all, sparse_points, replace=False)))
                      for _ in range(sparse_draws)]
        errs: dict[tuple[str, str], list[float]] = {}
        fails: dict[tuple[str, str], int] = {}
        for setting, idx in draws:
            for spec in specs:
                key = (setting, str(spec))
                try:
                    H = _estimate(spec, acs, idx, pair.F, section)
                    errs.setdefault(key, []).append(_plane_error(tp, H, xc1[idx]))
                except HafpipeError:
                    fails[key] = fails.get(key, 0) + 1
                    errs.setdefault(key, [])
            if tp.check is not None and tp.check_stat == "rms":
                errs.setdefault((setting, "true H"), []).append(_plane_error(tp, tp.H, xc1[idx]))
        for (setting, label), v in errs.items():
            homog.append({
                "section": "homography", "dataset": pair.dataset, "pair": pair.name,
                "plane": tp.name, "setting": setting, "method": label,
                "n_points": len(idx_all) if setting == "all" else sparse_points,
                "n_draws": len(v) + fails.get((setting, label), 0),
                "n_failed": fails.get((setting, label), 0),
                # A failed estimate counts as an infinite error in the median.
                "error_px": float(np.median(v + [math.inf] * fails.get((setting, label), 0)))
                if v or fails.get((setting, label), 0) else math.nan,
                "error_mean_px": float(np.mean(v)) if v else math.nan,
                "error_kind": ("rms corners" if tp.check_stat == "rms" else "mean validation")
                if tp.check is not None else "mean vs true H"})

    speed = {"section": "speed", "dataset": pair.dataset, "pair": pair.name,
             "n_acs": len(ci), "accepted_share": float(acc.mean()) if len(ci) else math.nan,
             "lk_ms_per_ac_wall": 1e3 * wall / max(len(ci), 1),
             "lk_ms_per_ac_cpu": 1e3 * cpu / max(len(ci), 1),
             "ecc_ms_per_ac_wall": ecc_ms, "ecc_ms_per_ac_cpu": ecc_cpu_ms,
             "match_seconds": match_s}
    return PairResult(pair, accuracy, homog, speed, notes)
