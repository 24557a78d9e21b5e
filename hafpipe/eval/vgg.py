"""``hafpipe eval vgg`` — the real-data protocol of Barath & Hajder (section 4.2)
on calibrated Oxford VGG multi-view sequences (e.g. Model House).

Ground truth
------------
The sequence's 3D points (``*.p3d``) are segmented into planes by sequential
RANSAC in 3D (:func:`fit_world_planes`: the generic
:func:`hafpipe.robust.ransac.ransac` around :class:`PointPlaneEstimator`,
threshold relative to the scene scale, least-squares refit, every point
reassigned to its nearest plane at the end). A plane must differ in
orientation from every plane found before it by ``plane_min_angle_deg``:
the leftovers of a large plane (window recesses, frames) otherwise form
"ghost" planes that cut it at a shallow angle. For each consecutive pair of
views with images, a plane's *ground-truth corner matches* are the Harris
corners (``*.corners``, via the nview table) of its 3D points seen in both
views whose reprojection through P is within ``corner_max_reprojection_px``
in each; planes with fewer than ``min_corners`` of them are skipped for that
pair. Its ground-truth homography (:func:`plane_homography`) is
``H = K2 (R + t n1ᵀ/d1) K1⁻¹`` with the world plane moved into camera-1
coordinates (``n1 = R1 n``, ``d1 = d + n1ᵀ t1``, valid for the mirrored
world frame of Model House too, where R1 is a reflection). It maps the
projections of points *on* the plane exactly (checked to 1e-6 px on every
plane, :data:`CONSISTENCY_TOL_PX`); its RMS transfer error on the corner
matches is the *floor*: what the corners' noise and the plane's departure
from the 3D points leave to any plane-induced homography. ``fit floor`` is
the error of a DLT fitted to the corner matches themselves, the least any
homography can reach on them.

Correspondences
---------------
Each pair is matched by the pipeline's matcher (ASIFT, ``[match]`` of the
config preset), cached in ``<cache>/<v1>-<v2>.matches.npz``; photometrically
refined ACs (:func:`hafpipe.features.refine_affine.refine_affines`, the
"refined" source: refined A and refined x2) are cached beside them when the
module is available. A correspondence belongs to a ground-truth plane when
that plane's H maps x1 within ``select_px`` of x2, it satisfies the
cameras' F within ``epipolar_px`` (Sampson distance), and no other plane maps
it closer. The ground-truth H is used **only** for this selection; every
estimate is scored on the ground-truth corner matches, never on the
correspondences it was fitted to. F, K, R, t come from the P matrices.

Protocols
---------
*Dense* (the paper's): a seeded 50 % split of a plane's correspondences
fits H by each method — OpenCV RSC (``cv2.RANSAC``), OpenCV USAC_MAGSAC,
3PT RSC, HA RSC and HAF RSC with each AC source (``delaunay``: the paper's
3PT-per-Delaunay-triangle affines of the fitting half, averaged per point;
``asift``; ``refined``), and RHE on the Delaunay edges of the fitting half
(:func:`hafpipe.methods.rhe_edges`): AVG is the mean error over
edges, MIN the error of the edge whose H has the lowest RMS on all the
plane's correspondences (the paper's choice, made without the ground truth),
NCC that of the best photo-consistency. Error: RMS transfer error on the
plane's ground-truth corner matches.

*Sparse*: k = 2, 3, 4, 6, 10 correspondences drawn at random (``draws`` per
k and plane, seeded) among the plane's correspondences that have every AC
source; HA and HAF from the k ACs (each source), 3PT (k ≥ 3) and DLT (k ≥ 4)
from the same k points, all non-robust (:func:`hafpipe.estimate_homography`,
Delaunay affines with ``affine_sigma_scale`` =
:data:`hafpipe.methods.DERIVED_AFFINE_SIGMA_SCALE`, 3). ``@refined``
variants of DLT and 3PT use the refined points of the refined ACs, so that HA/HAF
``@refined`` can be compared on equal points. The simulated sources
(:data:`SIMULATED`: ``sim1``, ``sim3``) give HA/HAF the ground-truth plane's
affines with 1 % / 3 % relative error on the matched points: the accuracy
the methods would reach with ACs that good, the yardstick for the real
sources. The Delaunay ACs of a sparse draw are those of the plane's full
mesh: they carry information from the neighbours of the k points. A failed
(degenerate) estimate counts as an infinite error; tables give the median
over all draws of all planes, and the median *excess over the floor*
``√max(rms² − floor², 0)`` per draw (the estimate's own share of the error
if it and the ground truth's were independent; near the floor plain ratios
between methods tend to 1).

Outputs (:func:`run`): ``vgg.md``, ``vgg.csv`` (long format: one row per
floor, dense estimate and sparse draw) and, with ``--json``, a document with
``per_plane``, ``relative_to_opencv``, ``floor_px``, ``sparse`` and
``sparse_excess`` (method → {k → median px}).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import click
import numpy as np

from ..errors import HafpipeError, InputError
from ..geometry import affine_from_homography, homography_from_plane, transfer_error
from ..metrics import rms_transfer_error
from ..synthetic import perturb_affines
from .. import report
from ..cli.eval import config_option, report_options
from .pairs import PairMatches, pair_matches

log = logging.getLogger(__name__)


#: The ground-truth H must map projections of on-plane points this well (px).
CONSISTENCY_TOL_PX = 1e-6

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

DEFAULT_KS = (2, 3, 4, 6, 10)


@dataclass(frozen=True)
class VGGOptions:
    """Every setting of the evaluation (the CLI exposes the common ones).

    Attributes
    ----------
    plane_threshold : 3D inlier distance of a ground-truth plane, as a
        fraction of the scene scale (median distance of the 3D points to
        their median).
    plane_min_points : smallest plane, in 3D points.
    plane_min_angle_deg : a plane must differ in orientation from every
        earlier one by at least this (rejects ghost planes).
    max_planes : most planes accepted.
    plane_iterations, plane_confidence : the 3D RANSAC's cap and confidence.
    corner_max_reprojection_px : a corner match is ground truth when its 3D
        point reprojects within this in both views.
    min_corners : ground-truth corner matches a plane needs in a pair.
    select_px : transfer error under the ground-truth H (px) of a
        correspondence selected on a plane.
    epipolar_px : Sampson distance to the cameras' F (px) of a selected
        correspondence.
    min_correspondences : correspondences a plane needs to be evaluated.
    fit_fraction : share of a plane's correspondences that fits H (dense).
    ks : sparse sample sizes.
    draws : sparse draws per k and plane.
    seed : seed of the split, the draws and the 3D RANSAC.
    """

    plane_threshold: float = 0.03
    plane_min_points: int = 20
    plane_min_angle_deg: float = 20.0
    max_planes: int = 6
    plane_iterations: int = 5000
    plane_confidence: float = 0.9999
    corner_max_reprojection_px: float = 3.0
    min_corners: int = 12
    select_px: float = 2.5
    epipolar_px: float = 2.0
    min_correspondences: int = 20
    fit_fraction: float = 0.5
    ks: tuple = DEFAULT_KS
    draws: int = 20
    seed: int = 0


# --------------------------------------------------------------------------
# ground-truth planes in 3D
# --------------------------------------------------------------------------
def scene_scale(X: np.ndarray) -> float:
    """Median distance of the points (N, 3) to their coordinate-wise median."""
    X = np.asarray(X, dtype=np.float64)
    return float(np.median(np.linalg.norm(X - np.median(X, axis=0), axis=1)))


def _fit_plane(X: np.ndarray):
    """Least-squares plane (orthogonal regression) of points (M ≥ 3, 3) → (4,) or None."""
    if len(X) < 3:
        return None
    c = X.mean(axis=0)
    _, s, vt = np.linalg.svd(X - c, full_matrices=False)
    if s[1] <= 1e-12 * max(s[0], 1e-300):  # collinear
        return None
    n = vt[-1]
    return np.append(n, -n @ c)


class PointPlaneEstimator:
    """Planes ``nᵀX = d`` through 3D points, for :func:`hafpipe.robust.ransac.ransac`.

    A model is the (4,) vector ``(n, −d)`` with ‖n‖ = 1; the residual of a
    point is its signed distance ``nᵀX − d`` (squared by :meth:`residuals`).
    """

    sample_size = 3

    def __init__(self, X):
        self.X = np.asarray(X, dtype=np.float64)
        self.n = len(self.X)
        self._Xh = np.column_stack([self.X, np.ones(self.n)])
        span = np.ptp(self.X, axis=0).max() if self.n else 1.0
        self._eps = 1e-12 * max(span, 1e-300) ** 2

    def solve(self, idx):
        """Planes through the (B, 3) samples → (B, 4) models, ok (B,)."""
        P = self.X[np.asarray(idx)]
        nrm = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
        norm = np.linalg.norm(nrm, axis=1)
        ok = norm > self._eps
        nrm = nrm / np.where(ok, norm, 1.0)[:, None]
        d = np.einsum("bi,bi->b", nrm, P[:, 0])
        return np.column_stack([nrm, -d]), ok

    def residuals(self, models, out=None):
        """Squared point-to-plane distances (B, N)."""
        r = np.asarray(models) @ self._Xh.T
        if out is None:
            return r * r
        np.multiply(r, r, out=out)
        return out

    def refine(self, inliers, model=None, final=False):
        """Least-squares plane of the masked points, or None."""
        return _fit_plane(self.X[np.asarray(inliers, bool)])


@dataclass(frozen=True, eq=False)
class WorldPlane:
    """A ground-truth plane ``nᵀ X = d`` in world (``.p3d``) coordinates.

    Attributes
    ----------
    n : (3,) unit normal; d : float (≥ 0).
    points : (M,) indices of its 3D points (rows of ``.p3d``).
    rms : RMS distance of its points to it (world units).
    """

    n: np.ndarray
    d: float
    points: np.ndarray
    rms: float


def fit_world_planes(X, options: VGGOptions = VGGOptions()) -> list[WorldPlane]:
    """Planes of a 3D point cloud by sequential RANSAC (see the module docstring).

    Parameters
    ----------
    X : (N, 3) world points.
    options : uses ``plane_threshold`` (× :func:`scene_scale`),
        ``plane_min_points``, ``plane_min_angle_deg``, ``max_planes``,
        ``plane_iterations``, ``plane_confidence``, ``seed``.

    Returns
    -------
    list of :class:`WorldPlane`, largest first; each point on at most one.
    """
    from ..robust.ransac import ransac

    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3 or not np.all(np.isfinite(X)):
        raise InputError(f"3D points must be a finite (N, 3) array, got shape {X.shape}")
    thr = options.plane_threshold * scene_scale(X)
    if not thr > 0:
        raise InputError("the 3D points have no spread: cannot fit planes")
    pool = np.arange(len(X))
    models = []
    cos_min = math.cos(math.radians(options.plane_min_angle_deg))
    for attempt in range(3 * options.max_planes):
        if len(models) >= options.max_planes or len(pool) < options.plane_min_points:
            break
        r = ransac(PointPlaneEstimator(X[pool]), thr, confidence=options.plane_confidence,
                   max_iterations=options.plane_iterations, seed=(options.seed, attempt),
                   min_support=options.plane_min_points)
        if not r.success:
            break
        model = np.asarray(r.model)
        inl = pool[np.asarray(r.inliers, bool)]
        pool = np.setdiff1d(pool, inl)
        if any(abs(model[:3] @ m[:3]) > cos_min for m in models):
            log.debug("3D plane of %d points rejected: within %.0f° of an earlier plane",
                      len(inl), options.plane_min_angle_deg)
            continue
        models.append(model)
    if not models:
        return []
    # Every point to its nearest plane within the threshold, then refit.
    dist = np.abs(np.column_stack([X, np.ones(len(X))]) @ np.array(models).T)
    near = np.argmin(dist, axis=1)
    near[dist[np.arange(len(X)), near] >= thr] = -1
    planes = []
    for k in range(len(models)):
        idx = np.flatnonzero(near == k)
        m = _fit_plane(X[idx]) if len(idx) >= options.plane_min_points else None
        if m is None:
            continue
        if m[3] > 0:  # n·X = d with d ≥ 0
            m = -m
        res = X[idx] @ m[:3] + m[3]
        planes.append(WorldPlane(n=m[:3], d=float(-m[3]), points=idx,
                                 rms=float(np.sqrt(np.mean(res ** 2)))))
    planes.sort(key=lambda p: -len(p.points))
    return planes


# --------------------------------------------------------------------------
# ground truth of a view pair
# --------------------------------------------------------------------------
def plane_homography(cam1, cam2, n, d) -> np.ndarray:
    """Homography (image 1 → image 2) of the world plane ``nᵀ X = d``.

    With ``X1 = R1 X + t1`` (R1 orthogonal: a rotation, or a reflection for
    a mirrored world frame), ``X = R1ᵀ (X1 − t1)``, so the plane is
    ``n1ᵀ X1 = d1`` with ``n1 = R1 n`` and ``d1 = d + n1ᵀ t1``; then
    ``H = K2 (R + t n1ᵀ/d1) K1⁻¹`` with the relative pose ``X2 = R X1 + t``.

    Parameters
    ----------
    cam1, cam2 : :class:`hafpipe.geometry.cameras.Camera`.
    n : (3,) world normal; d : float.

    Returns
    -------
    H : (3, 3), ``H[2, 2] = 1``.
    """
    from ..geometry.cameras import relative_pose

    n = np.asarray(n, dtype=np.float64)
    n1 = cam1.R @ n
    d1 = float(d + n1 @ cam1.t)
    if abs(d1) < 1e-12 * max(1.0, np.linalg.norm(cam1.t)):
        raise InputError("the plane passes through the first camera's centre")
    R, t = relative_pose(cam1, cam2)
    return homography_from_plane(cam1.K, cam2.K, R, t, n1, d1)


@dataclass(frozen=True, eq=False)
class PlaneTruth:
    """One ground-truth plane in one view pair.

    Attributes
    ----------
    index : index of the :class:`WorldPlane`; name : ``"P<index>"``.
    H : (3, 3) ground-truth homography.
    x1, x2 : (M, 2) ground-truth corner matches.
    points : (M,) their 3D point indices.
    floor_px : RMS transfer error of H on the corner matches.
    fit_floor_px : RMS error of a DLT fitted to the corner matches.
    consistency_px : max error of H on the projections of on-plane points.
    """

    index: int
    name: str
    H: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    points: np.ndarray
    floor_px: float
    fit_floor_px: float
    consistency_px: float


@dataclass(frozen=True, eq=False)
class PairTruth:
    """Calibration and ground-truth planes of a view pair (``X2 = R X1 + t``)."""

    name: str
    view1: object
    view2: object
    K1: np.ndarray
    K2: np.ndarray
    R: np.ndarray
    t: np.ndarray
    F: np.ndarray
    planes: list


def pair_truth(seq, view1, view2, planes, X, table, options: VGGOptions = VGGOptions(),
               cameras=None) -> PairTruth:
    """Ground truth of the pair (view1, view2) for every world plane.

    Parameters
    ----------
    seq : :class:`hafpipe.datasets.vgg.Sequence`.
    view1, view2 : its views (with P and corners).
    planes : list of :class:`WorldPlane`.
    X : (N, 3) the 3D points; table : the nview table (N, views).
    cameras : optional (Camera, Camera), else decomposed from the P files.

    Returns
    -------
    PairTruth (planes with fewer than ``options.min_corners`` corner matches
    are left out).

    Raises
    ------
    InputError
        Missing P or corners, inconsistent tables.
    HafpipeError
        A ground-truth H that does not map on-plane points exactly (a
        camera/frame inconsistency, never expected).
    """
    from ..geometry.cameras import camera_from_P, fundamental_from_cameras, relative_pose

    cam1, cam2 = cameras or (camera_from_P(seq.projection(view1)),
                             camera_from_P(seq.projection(view2)))
    R, t = relative_pose(cam1, cam2)
    F = fundamental_from_cameras(cam1, cam2)
    c1, c2 = seq.corners(view1), seq.corners(view2)
    tr1 = seq.corner_tracks(view1, table, corners=c1)
    tr2 = seq.corner_tracks(view2, table, corners=c2)
    _check_rows(seq, tr1, X)
    out = []
    for k, pl in enumerate(planes):
        ids = pl.points[(tr1[pl.points] >= 0) & (tr2[pl.points] >= 0)]
        x1, x2 = c1[tr1[ids]], c2[tr2[ids]]
        e1 = np.linalg.norm(cam1.project(X[ids]) - x1, axis=1)
        e2 = np.linalg.norm(cam2.project(X[ids]) - x2, axis=1)
        keep = (e1 <= options.corner_max_reprojection_px) & (e2 <= options.corner_max_reprojection_px)
        ids, x1, x2 = ids[keep], x1[keep], x2[keep]
        if len(ids) < options.min_corners:
            continue
        H = plane_homography(cam1, cam2, pl.n, pl.d)
        Xp = X[ids] - np.outer(X[ids] @ pl.n - pl.d, pl.n)   # onto the plane
        consistency = float(transfer_error(H, cam1.project(Xp), cam2.project(Xp)).max())
        if not consistency <= CONSISTENCY_TOL_PX:
            raise HafpipeError(f"pair {view1.id}-{view2.id}, plane {k}: the ground-truth H "
                               f"misses on-plane points by {consistency:.2e} px")
        out.append(PlaneTruth(index=k, name=f"P{k}", H=H, x1=x1, x2=x2, points=ids,
                              floor_px=rms_transfer_error(H, x1, x2),
                              fit_floor_px=_dlt_rms(x1, x2), consistency_px=consistency))
    return PairTruth(name=f"{view1.id}-{view2.id}", view1=view1, view2=view2, K1=cam1.K,
                     K2=cam2.K, R=R, t=t, F=F, planes=out)


def _check_rows(seq, table, X) -> None:
    """InputError unless the nview table has one row per 3D point."""
    if len(table) != len(X):
        raise InputError(f"{seq.nview}: {len(table)} rows but {len(X)} 3D points in {seq.p3d}")


def _dlt_rms(x1, x2) -> float:
    from ..solvers.problem import estimate_homography

    try:
        return rms_transfer_error(estimate_homography(x1, x2, method="dlt"), x1, x2)
    except HafpipeError:
        return float("nan")


# --------------------------------------------------------------------------
# correspondences (cached)
# --------------------------------------------------------------------------
#: The pipeline's correspondences of a pair (ASIFT matches, refined ACs).
PairCorrespondences = PairMatches


def pair_correspondences(view1, view2, match_config: dict, cache_dir=None,
                         refine: bool = True, images=None) -> PairCorrespondences:
    """ASIFT correspondences of a pair and their refined ACs, cached as npz
    (:func:`hafpipe.eval.pairs.pair_matches`)."""
    return pair_matches(view1.image, view2.image, match_config, cache_dir,
                        f"{view1.id}-{view2.id}", refine=refine, images=images)


def select_on_planes(truth: PairTruth, x1, x2, options: VGGOptions = VGGOptions()):
    """Indices of the correspondences on each ground-truth plane of a pair.

    A correspondence is on a plane when the plane's ground-truth H maps x1
    within ``select_px`` of x2, its Sampson distance to F is below
    ``epipolar_px``, and no other plane maps it closer.

    Returns
    -------
    list of (M_k,) int arrays, one per ``truth.planes``.
    """
    from ..stages.fundamental import sampson_distance

    if not truth.planes or len(x1) == 0:
        return [np.zeros(0, np.int64) for _ in truth.planes]
    err = np.stack([transfer_error(p.H, x1, x2) for p in truth.planes])  # (K, N)
    err = np.where(np.isfinite(err), err, np.inf)
    best = np.argmin(err, axis=0)
    ok = (err[best, np.arange(len(x1))] < options.select_px)
    ok &= sampson_distance(truth.F, x1, x2) < options.epipolar_px
    return [np.flatnonzero(ok & (best == k)) for k in range(len(truth.planes))]


# --------------------------------------------------------------------------
# methods
# --------------------------------------------------------------------------
def expand_methods(families) -> tuple[list[str], list[str]]:
    """Dense and sparse method specs selected by families or specs.

    ``families``: names of :data:`FAMILIES` (all their specs) or single specs
    (``ha@refined``, ``rhe-min``); None selects everything.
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


def _affines(source, corr: PairCorrespondences, idx, F, max_edge_factor):
    """(x2, A) of the correspondences ``idx`` for an AC source; NaN rows where none."""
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


def _dense_one(spec, corr, fit, truth, plane, section, max_edge_factor):
    """RMS error (px) on the ground-truth corners of one dense method, and its inlier count."""
    from ..methods import estimate_plane

    name, _, source = spec.partition("@")
    x1, x2, A = corr.x1[fit], corr.x2[fit], None
    if name in ("ha", "haf"):
        x2, A = _affines(source, corr, fit, truth.F, max_edge_factor)
        ok = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(x2), axis=1)
        x1, x2, A = x1[ok], x2[ok], A[ok]
    H, inl = estimate_plane(name, x1, x2, A, truth.F, section,
                            derived=source.startswith("delaunay"))
    return rms_transfer_error(H, plane.x1, plane.x2), int(np.sum(inl)), len(x1)


def _rhe(specs, corr, fit, all_idx, truth, plane, grey, section):
    """RHE AVG / MIN / NCC errors on the ground-truth corners (dict spec → rms)."""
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


def _sparse_one(spec, x1, x2s, As, F, plane):
    """RMS error on the ground-truth corners of a non-robust fit on the points ``x1``."""
    from ..solvers.problem import estimate_homography
    from ..methods import DERIVED_AFFINE_SIGMA_SCALE

    name, _, source = spec.partition("@")
    x2 = x2s[source or "asift"]
    A = As.get(source) if name in ("ha", "haf") else None
    derived = source.startswith("delaunay")
    try:
        H = estimate_homography(x1, x2, A, F if name in ("3pt", "haf") else None, method=name,
                                affine_sigma_scale=DERIVED_AFFINE_SIGMA_SCALE if derived else 1.0)
    except HafpipeError:
        return math.inf
    e = rms_transfer_error(H, plane.x1, plane.x2)
    return e if np.isfinite(e) else math.inf


# --------------------------------------------------------------------------
# the evaluation
# --------------------------------------------------------------------------
@dataclass
class VGGResult:
    """Everything measured; :func:`markdown` and :func:`json_summary` format it."""

    sequence: str
    command: str
    planes3d: list
    plane_rows: list = field(default_factory=list)  # per pair and plane: counts, floors
    dense: list = field(default_factory=list)       # {pair, plane, method, rms_px, …}
    sparse: list = field(default_factory=list)      # {pair, plane, method, k, draw, rms_px}
    dense_methods: list = field(default_factory=list)
    sparse_methods: list = field(default_factory=list)
    ks: tuple = DEFAULT_KS
    draws: int = 20
    seconds: dict = field(default_factory=dict)
    options: VGGOptions | None = None
    config: str | None = None


def evaluate(directory, config=None, pairs: int | None = None, methods=None,
             options: VGGOptions = VGGOptions(), cache_dir=None, command: str = "",
             correspondences=None) -> VGGResult:
    """Run both protocols on a VGG sequence.

    Parameters
    ----------
    directory : sequence folder (:func:`hafpipe.datasets.vgg.read_sequence`).
    config : preset name or TOML path (:func:`hafpipe.config.load_config`).
    pairs : evaluate only the first this many consecutive pairs.
    methods : families/specs (:func:`expand_methods`), None for all.
    options : :class:`VGGOptions`.
    cache_dir : folder of the match caches (None: no cache).
    command : the command line recorded in the report.
    correspondences : optional ``f(view1, view2) -> PairCorrespondences``
        replacing the matcher (tests).

    Returns
    -------
    VGGResult
    """
    from ..geometry.cameras import camera_from_P
    from ..config import load_config
    from ..datasets.vgg import read_sequence
    from ..io import images as img_io

    t_start = time.perf_counter()
    cfg = load_config(config)
    section = dict(cfg["estimate"])
    max_edge_factor = cfg["affine"]["max_edge_factor"]
    dense_specs, sparse_specs = expand_methods(methods)
    seq = read_sequence(directory)
    view_pairs = seq.pairs()
    if not view_pairs:
        raise InputError(f"{directory}: no consecutive pair of views with images and .P files")
    if any(v.P is None for pair in view_pairs for v in pair):
        raise InputError(f"{directory}: no projection matrices (.P): the VGG evaluation "
                         "needs a calibrated sequence")
    if pairs is not None:
        view_pairs = view_pairs[:pairs]
    X, table = seq.points3d(), seq.track_table()
    _check_rows(seq, table, X)
    planes3d = fit_world_planes(X, options)
    if not planes3d:
        raise InputError(f"{directory}: no plane of ≥ {options.plane_min_points} 3D points")
    log.info("%d ground-truth planes: %s", len(planes3d),
             ", ".join(f"P{k} ({len(p.points)} pts)" for k, p in enumerate(planes3d)))
    need_refined = any(s.endswith("@refined") for s in dense_specs + sparse_specs)
    result = VGGResult(sequence=seq.name, command=command, planes3d=planes3d,
                       dense_methods=dense_specs, sparse_methods=sparse_specs,
                       ks=tuple(options.ks), draws=options.draws, options=options,
                       config=None if config is None else str(config))
    rhe_specs = [s for s in dense_specs if s.startswith("rhe")]
    timing = {"match": 0.0, "refine": 0.0, "dense": 0.0, "rhe": 0.0, "sparse": 0.0}
    cameras = {}   # view id → Camera: each P file decomposed once

    def camera(view):
        if view.id not in cameras:
            cameras[view.id] = camera_from_P(seq.projection(view))
        return cameras[view.id]

    for ip, (v1, v2) in enumerate(view_pairs):
        truth = pair_truth(seq, v1, v2, planes3d, X, table, options,
                           cameras=(camera(v1), camera(v2)))
        if not truth.planes:
            log.warning("pair %s: no plane with %d ground-truth corners", truth.name,
                        options.min_corners)
            continue
        # Only RHE needs the images here (the matcher reads them itself when
        # its cache misses).
        grey = ((img_io.read_image(v1.image)[0], img_io.read_image(v2.image)[0])
                if rhe_specs else None)
        if correspondences is not None:
            corr = correspondences(v1, v2)
        else:
            corr = pair_correspondences(v1, v2, cfg["match"], cache_dir, refine=need_refined,
                                        images=grey)
        for k in ("match", "refine"):
            timing[k] += corr.seconds.get(k, 0.0)
        selected = select_on_planes(truth, corr.x1, corr.x2, options)
        for ipl, (plane, idx) in enumerate(zip(truth.planes, selected)):
            row = {"pair": truth.name, "plane": plane.name, "n_corners": len(plane.x1),
                   "n_correspondences": len(idx), "floor_px": plane.floor_px,
                   "fit_floor_px": plane.fit_floor_px, "consistency_px": plane.consistency_px,
                   "evaluated": len(idx) >= options.min_correspondences}
            result.plane_rows.append(row)
            if not row["evaluated"]:
                log.warning("pair %s, %s: only %d correspondences, skipped", truth.name,
                            plane.name, len(idx))
                continue
            rng = np.random.default_rng((options.seed, ip, plane.index))
            n_fit = max(int(round(options.fit_fraction * len(idx))), 4)
            fit = np.sort(rng.choice(idx, min(n_fit, len(idx)), replace=False))
            t0 = time.perf_counter()
            for spec in dense_specs:
                if spec.startswith("rhe"):
                    continue
                rec = {"pair": truth.name, "plane": plane.name, "method": spec,
                       "label": DENSE_LABELS[spec], "n_fit": len(fit)}
                t1 = time.perf_counter()
                try:
                    rec["rms_px"], rec["n_inliers"], rec["n_used"] = _dense_one(
                        spec, corr, fit, truth, plane, section, max_edge_factor)
                except HafpipeError as exc:
                    rec["rms_px"], rec["error"] = math.nan, str(exc)
                    log.warning("pair %s, %s, %s: %s", truth.name, plane.name, spec, exc)
                rec["seconds"] = time.perf_counter() - t1
                result.dense.append(rec)
            timing["dense"] += time.perf_counter() - t0
            if rhe_specs:
                t0 = time.perf_counter()
                try:
                    errs, n_ok, n_edges = _rhe(rhe_specs, corr, fit, idx, truth, plane, grey,
                                               section)
                    extra = {"n_edges": n_edges, "n_edges_ok": n_ok}
                except HafpipeError as exc:
                    errs, extra = {s: math.nan for s in rhe_specs}, {"error": str(exc)}
                for s in rhe_specs:
                    result.dense.append({"pair": truth.name, "plane": plane.name, "method": s,
                                         "label": DENSE_LABELS[s], "n_fit": len(fit),
                                         "rms_px": errs[s], **extra})
                timing["rhe"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            result.sparse += _sparse_plane(sparse_specs, corr, idx, truth, plane, options,
                                           (options.seed, ip, plane.index), max_edge_factor)
            timing["sparse"] += time.perf_counter() - t0
    timing["total"] = time.perf_counter() - t_start
    result.seconds = timing
    return result


def _sparse_plane(specs, corr, idx, truth, plane, options, seed, max_edge_factor):
    """Sparse draws on one plane → list of row dicts."""
    if not specs:
        return []
    sources = {s.partition("@")[2] for s in specs if "@" in s}
    x2s, As = {"asift": corr.x2[idx]}, {}
    sim = sorted(sources & SIMULATED.keys())
    if sim:
        # One standard-normal draw per plane, scaled to each σ (common random numbers).
        noise = np.random.default_rng((*seed, 0, 0)).standard_normal((len(idx), 2, 2))
        A_gt = affine_from_homography(plane.H, corr.x1[idx])
        for s in sim:
            x2s[s], As[s] = x2s["asift"], perturb_affines(A_gt, SIMULATED[s], noise)
    for s in sorted(sources - SIMULATED.keys()):
        try:
            x2s[s], As[s] = _affines(s, corr, idx, truth.F, max_edge_factor)
        except HafpipeError as exc:
            log.warning("sparse: %s ACs unavailable: %s", s, exc)
    specs = [s for s in specs if (s.partition("@")[2] or "asift") in x2s]
    usable = np.all(np.isfinite(corr.A[idx]), axis=(1, 2))
    for s in As:
        usable &= np.all(np.isfinite(As[s]), axis=(1, 2)) & np.all(np.isfinite(x2s[s]), axis=1)
    cand = np.flatnonzero(usable)
    rows = []
    for k in options.ks:
        if len(cand) < k:
            continue
        rng = np.random.default_rng((*seed, k))
        for draw in range(options.draws):
            pick = cand[rng.choice(len(cand), k, replace=False)]
            x1 = corr.x1[idx][pick]
            x2d = {s: v[pick] for s, v in x2s.items()}
            Ad = {s: v[pick] for s, v in As.items()}
            for spec in specs:
                if k < SPARSE_LABELS[spec][1]:
                    continue
                rows.append({"pair": truth.name, "plane": plane.name, "method": spec,
                             "label": SPARSE_LABELS[spec][0], "k": k, "draw": draw,
                             "rms_px": _sparse_one(spec, x1, x2d, Ad, truth.F, plane)})
    return rows


# --------------------------------------------------------------------------
# summaries and report
# --------------------------------------------------------------------------
def dense_timing(result) -> dict:
    """method → (median seconds, median over planes of its time / OpenCV RSC's)."""
    return report.median_times(((r["method"], (r["pair"], r["plane"]), r["seconds"])
                                for r in result.dense if "seconds" in r),
                               result.dense_methods)


def _dense_by_plane(result: VGGResult) -> dict:
    """{(pair, plane): {method: rms}}."""
    out: dict = {}
    for r in result.dense:
        out.setdefault((r["pair"], r["plane"]), {})[r["method"]] = r["rms_px"]
    return out


def relative_to(result: VGGResult, reference: str) -> dict:
    """method → mean over planes of rms / rms_reference (planes where both are finite)."""
    by_plane = _dense_by_plane(result)
    out = {}
    for m in result.dense_methods:
        ratios = [v[m] / v[reference] for v in by_plane.values()
                  if reference in v and m in v and np.isfinite(v[m]) and np.isfinite(v[reference])
                  and v[reference] > 0]
        out[m] = float(np.mean(ratios)) if ratios else math.nan
    return out


def floors(result: VGGResult) -> dict:
    """{(pair, plane): floor_px} of the evaluated planes."""
    return {(r["pair"], r["plane"]): r["floor_px"] for r in result.plane_rows if r["evaluated"]}


def sparse_medians(result: VGGResult, excess: bool = False):
    """method → {k: median rms over all draws (failures = ∞)}, and failure counts.

    With ``excess`` each draw's error is first reduced to its excess over the
    plane's floor, ``√max(rms² − floor², 0)`` — the part of the error due to
    the estimate if it and the ground truth's own error were independent (an
    approximation, for reading ratios between methods near the floor).
    """
    fl = floors(result)   # sparse draws exist on evaluated planes only
    med, fails = {}, {}
    for m in result.sparse_methods:
        for k in result.ks:
            rows = [r for r in result.sparse if r["method"] == m and r["k"] == k]
            if not rows:
                continue
            v = np.array([r["rms_px"] for r in rows], dtype=np.float64)
            if excess:
                f = np.array([fl[(r["pair"], r["plane"])] for r in rows])
                with np.errstate(invalid="ignore"):
                    v = np.where(np.isfinite(v), np.sqrt(np.maximum(v ** 2 - f ** 2, 0.0)), v)
            med.setdefault(m, {})[k] = float(np.median(v))
            fails.setdefault(m, {})[k] = int(np.sum(~np.isfinite(v)))
    return med, fails


def sparse_ratios(med: dict) -> list[tuple[str, str, dict]]:
    """(numerator, denominator, {k: ratio of medians}) of HA/DLT and HAF/3PT per source."""
    out = []
    for num_family, den in (("ha", "dlt"), ("haf", "3pt")):
        for s in (*SOURCES, *SIMULATED):
            num = f"{num_family}@{s}"
            for d in ([den, f"{den}@refined"] if s == "refined" else [den]):
                if num in med and d in med:
                    r = {k: med[num][k] / med[d][k] for k in med[num] if k in med[d]
                         and med[d][k] > 0}
                    if r:
                        out.append((num, d, r))
    return out


def json_summary(result: VGGResult) -> dict:
    """The ``--json`` document (keys per_plane, relative_to_opencv, floor_px, sparse)."""
    fl = floors(result)
    med, _ = sparse_medians(result)
    return {
        "per_plane": [{"pair": r["pair"], "plane": r["plane"], "method": r["method"],
                       "rms_px": r["rms_px"]} for r in result.dense],
        "relative_to_opencv": relative_to(result, "opencv") if "opencv" in result.dense_methods
        else {},
        "floor_px": float(np.mean(list(fl.values()))) if fl else math.nan,
        "sparse": {m: {str(k): v for k, v in ks.items()} for m, ks in med.items()},
        "sparse_excess": {m: {str(k): v for k, v in ks.items()}
                          for m, ks in sparse_medians(result, excess=True)[0].items()},
    }


def csv_rows(result: VGGResult) -> list[dict]:
    """Long-format rows: every dense estimate, every sparse draw, every floor."""
    rows = []
    for r in result.plane_rows:
        for kind in ("floor_px", "fit_floor_px"):
            rows.append({"protocol": "truth", "pair": r["pair"], "plane": r["plane"],
                         "method": kind.replace("_px", ""), "k": None, "draw": None,
                         "rms_px": r[kind], "n": r["n_corners"]})
    for r in result.dense:
        rows.append({"protocol": "dense", "pair": r["pair"], "plane": r["plane"],
                     "method": r["method"], "k": None, "draw": None, "rms_px": r["rms_px"],
                     "n": r.get("n_fit")})
    for r in result.sparse:
        rows.append({"protocol": "sparse", "pair": r["pair"], "plane": r["plane"],
                     "method": r["method"], "k": r["k"], "draw": r["draw"],
                     "rms_px": r["rms_px"], "n": r["k"]})
    return rows


def markdown(result: VGGResult) -> str:
    """The report: planes, dense per plane, dense summary, sparse medians."""
    f = report.fmt
    lines = [f"# VGG real-data evaluation: {result.sequence} (Barath & Hajder, section 4.2)\n",
             report.run_header(result.command)]
    t = result.seconds
    lines.append(f"Time: {t.get('total', 0):.0f} s (matching {t.get('match', 0):.0f} s, "
                 f"refinement {t.get('refine', 0):.0f} s, dense {t.get('dense', 0):.0f} s, "
                 f"RHE {t.get('rhe', 0):.0f} s, sparse {t.get('sparse', 0):.0f} s; "
                 "cached matches cost nothing).\n")
    o = result.options
    if o is not None:
        lines.append(f"Settings: config `{result.config or 'default'}`; 3D plane threshold "
                     f"{o.plane_threshold:g} × scene scale, ≥ {o.plane_min_points} points, "
                     f"≥ {o.plane_min_angle_deg:g}° apart; GT corners reprojected within "
                     f"{o.corner_max_reprojection_px:g} px, ≥ {o.min_corners} per plane and "
                     f"pair; selection: GT-H transfer < {o.select_px:g} px and Sampson "
                     f"< {o.epipolar_px:g} px; fit share {o.fit_fraction:g}; seed {o.seed}.\n")
    lines.append("Protocol: see the docstring of `hafpipe/eval/vgg.py`. Ground-truth planes "
                 "come from the 3D points; a plane's ground-truth H selects the pipeline's "
                 "correspondences on it (and only that); every error is the RMS transfer "
                 "error (px) on the plane's ground-truth corner matches, which no method "
                 "sees. Floor: the ground-truth H's own error on them; fit floor: a DLT "
                 "fitted to the corner matches themselves.\n")
    lines.append("## Ground-truth planes\n")
    lines.append(report.markdown_table(
        ["plane", "3D points", "normal (world)", "d", "RMS distance"],
        [[f"P{k}", len(p.points), "(" + ", ".join(f"{v:+.3f}" for v in p.n) + ")",
          f"{p.d:.3f}", f"{p.rms:.4f}"] for k, p in enumerate(result.planes3d)]))
    lines.append("\n" + report.markdown_table(
        ["pair", "plane", "GT corners", "correspondences", "floor (px)", "fit floor (px)",
         "evaluated"],
        [[r["pair"], r["plane"], r["n_corners"], r["n_correspondences"], f(r["floor_px"]),
          f(r["fit_floor_px"]), "yes" if r["evaluated"] else "no"] for r in result.plane_rows]))
    by_plane = _dense_by_plane(result)
    keys = list(by_plane)
    if keys:
        lines.append("\n## Dense: RMS error (px) per plane\n")
        fl = floors(result)
        rows = [[DENSE_LABELS[m]] + [f(by_plane[key].get(m)) for key in keys]
                for m in result.dense_methods]
        rows.append(["*floor (GT H)*"] + [f(fl.get(key)) for key in keys])
        lines.append(report.markdown_table(["method"] + [f"{p} {q}" for p, q in keys], rows))
        lines.append("\n## Dense: summary over planes\n")
        rel_cv = relative_to(result, "opencv") if "opencv" in result.dense_methods else {}
        rel_mg = relative_to(result, "magsac") if "magsac" in result.dense_methods else {}
        rows = []
        for m in result.dense_methods:
            v = [by_plane[key].get(m, math.nan) for key in keys]
            rel_fl = [a / fl[key] for a, key in zip(v, keys) if np.isfinite(a) and key in fl]
            rows.append([DENSE_LABELS[m], f(np.nanmean(v) if np.isfinite(v).any() else None),
                         f"{100 * rel_cv[m]:.0f} %" if np.isfinite(rel_cv.get(m, math.nan))
                         else "—",
                         f"{100 * rel_mg[m]:.0f} %" if np.isfinite(rel_mg.get(m, math.nan))
                         else "—",
                         f(np.mean(rel_fl), 2) if rel_fl else "—",
                         f"{int(np.isfinite(v).sum())}/{len(keys)}"])
        fv = list(fl.values())
        rows.append(["*floor (GT H)*", f(np.mean(fv)), "", "", "1.00", f"{len(fv)}/{len(keys)}"])
        lines.append(report.markdown_table(
            ["method", "mean RMS (px)", "vs OpenCV RSC", "vs MAGSAC", "× floor", "planes"], rows))
        lines.append("\n\"vs\" columns: mean over planes of the per-plane ratio (the paper's "
                     "Table 3: 3PT 79 %, HA 67 %, HAF 66 %, RHE AVG 119 %, RHE MIN 57 % of "
                     "OpenCV).\n")
        timing = dense_timing(result)
        if timing:
            lines.append("\n## Dense: time per estimate (same run, same data)\n")
            lines.append("Median over planes of one estimate's wall time, and the median over "
                         "planes of its ratio to OpenCV RSC on the same plane (RHE, timed per "
                         "plane for all its edges at once, is left out).\n")
            lines.append(report.markdown_table(
                ["method", "median ms", "× OpenCV RSC"],
                [[DENSE_LABELS[m], f(1e3 * t, 2), f(r, 2)] for m, (t, r) in timing.items()]))
    med, fails = sparse_medians(result)
    if med:
        lines.append(f"\n## Sparse: median RMS error (px) from k correspondences "
                     f"({result.draws} draws per k and plane)\n")
        rows = []
        for m in result.sparse_methods:
            if m not in med:
                continue
            cells = []
            for k in result.ks:
                if k not in med[m]:
                    cells.append("")
                    continue
                c = f(med[m][k])
                if fails[m][k]:
                    c += f" ({fails[m][k]} failed)"
                cells.append(c)
            rows.append([SPARSE_LABELS[m][0]] + cells)
        lines.append(report.markdown_table(["method"] + [f"k={k}" for k in result.ks], rows))
        lines.append("\nFailures (degenerate samples) count as an infinite error in the "
                     "median. Delaunay ACs of a draw come from the plane's full mesh. "
                     "\"refined points\": the points of the refined ACs (x2 moved by the "
                     "photometric refinement), the points HA/HAF (refined) use. "
                     "\"simulated ACs, σ\": the ground-truth plane H's affines at the "
                     "points, each entry perturbed by N(0, (σ‖A‖/2)²), on the matched "
                     "(ASIFT) points that DLT and 3PT use: what HA/HAF would reach with ACs "
                     "of that relative error on these planes and points.\n")
        exc, _ = sparse_medians(result, excess=True)
        lines.append("\n### Sparse: median excess over the floor, √max(rms² − floor², 0) (px)\n")
        lines.append(report.markdown_table(
            ["method"] + [f"k={k}" for k in result.ks],
            [[SPARSE_LABELS[m][0]] + [f(exc[m].get(k)) if k in exc[m] else "" for k in result.ks]
             for m in result.sparse_methods if m in exc]))
        lines.append("\nThe ground-truth corners are themselves ~floor px off any plane-induced "
                     "H, so every error tends to the floor as k grows; the excess approximates "
                     "the estimate's own share (independence assumed).\n")
        ratios = sparse_ratios(med)
        if ratios:
            lines.append("\n### Sparse: ratios of the medians\n")
            rows = [[f"{SPARSE_LABELS[a][0]} / {SPARSE_LABELS[b][0]}"]
                    + [f(r.get(k), 2) if k in r else "" for k in result.ks]
                    for a, b, r in ratios]
            ratios_x = dict(((a, b), r) for a, b, r in sparse_ratios(exc))
            rows += [[f"{SPARSE_LABELS[a][0]} / {SPARSE_LABELS[b][0]}, excess"]
                     + [f(r.get(k), 2) if k in r else "" for k in result.ks]
                     for (a, b), r in ratios_x.items()]
            lines.append(report.markdown_table(["ratio"] + [f"k={k}" for k in result.ks], rows))
    return "\n".join(lines)


def command_line(directory, out_dir, config, pairs, draws, seed, methods, json_path) -> str:
    """The ``hafpipe eval vgg`` command equivalent to the given parameters."""
    parts = ["hafpipe eval vgg", str(directory), "--out", str(out_dir)]
    if config:
        parts += ["--config", str(config)]
    if pairs:
        parts += ["--pairs", str(pairs)]
    parts += ["--draws", str(draws), "--seed", str(seed)]
    if methods:
        parts += ["--methods", ",".join(methods)]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", config=None, pairs=None, draws=20, seed=0,
        methods=None, json_path=None, cache_dir=None, options: VGGOptions | None = None,
        correspondences=None) -> Path:
    """Evaluate a sequence and write ``vgg.md``, ``vgg.csv`` (and the JSON).

    Parameters
    ----------
    directory : the sequence folder.
    out_dir : output folder; the match caches go to ``<out_dir>/cache/vgg-<name>``
        unless ``cache_dir`` is given.
    config, pairs, methods : see :func:`evaluate`.
    draws, seed : sparse draws per k and plane; seed of every draw.
    json_path : also write the JSON summary there.
    options : :class:`VGGOptions` (``draws`` and ``seed`` override its fields).
    correspondences : see :func:`evaluate`.

    Returns
    -------
    Path of ``vgg.md``.
    """
    if draws < 1:
        raise InputError(f"--draws must be at least 1, got {draws}")
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"sequence directory not found: {directory}")
    options = replace(options or VGGOptions(), draws=int(draws), seed=int(seed))
    out = Path(out_dir)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache" / f"vgg-{directory.name}"
    cmd = command_line(directory, out_dir, config, pairs, draws, seed, methods, json_path)
    result = evaluate(directory, config=config, pairs=pairs, methods=methods, options=options,
                      cache_dir=cache, command=cmd, correspondences=correspondences)
    paths = report.write_report(out, "vgg", markdown(result), csv_rows(result),
                                json_summary(result) if json_path else None, json_path)
    return paths["md"]


class MethodList(click.ParamType):
    """Comma-separated method families or specs (see :data:`FAMILIES`)."""

    name = "methods"

    def convert(self, value, param, ctx):
        if isinstance(value, (list, tuple)):
            return list(value)
        items = [v.strip() for v in str(value).split(",") if v.strip()]
        try:
            expand_methods(items)
        except InputError as exc:
            self.fail(str(exc), param, ctx)
        return items


@click.command("vgg")
@report_options("Also write the JSON summary to this file.")
@config_option
@click.option("--pairs", type=click.IntRange(min=1), default=None,
              help="Evaluate only the first N consecutive pairs.")
@click.option("--draws", type=click.IntRange(min=1), default=20, show_default=True,
              help="Sparse draws per k and plane.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the 50 % split, the sparse draws and the 3D plane RANSAC.")
@click.option("--methods", type=MethodList(), default=None,
              help=f"Comma-separated families ({', '.join(FAMILIES)}) or specs "
                   "(ha@refined, haf@sim3 for simulated 3 % ACs, rhe-min, …); default all.")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Folder of the match caches [default: OUT/cache/vgg-NAME].")
def vgg_command(directory, out_dir, json_path, config, pairs, draws, seed, methods, cache_dir):
    """The paper's real-data protocol (section 4.2) on a calibrated VGG sequence.

    Ground-truth planes from the 3D points; dense (50 % split, RANSAC
    methods, RHE) and sparse (k = 2…10 correspondences) protocols; writes
    vgg.md and vgg.csv into --out.
    """
    md = run(directory, out_dir, config=config, pairs=pairs, draws=draws, seed=seed,
             methods=methods, json_path=json_path, cache_dir=cache_dir)
    click.echo(f"wrote {md}")
