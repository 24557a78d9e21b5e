"""Ground truth of calibrated Oxford VGG sequences (e.g. Model House): planes
from the 3D points, and per view pair their homographies and corner matches.

Planes
------
The sequence's 3D points (``*.p3d``) are segmented into planes by sequential
RANSAC in 3D (:func:`fit_world_planes`: the generic
:func:`hafpipe.robust.ransac.ransac` around :class:`PointPlaneEstimator`,
threshold relative to the scene scale, least-squares refit, every point
reassigned to its nearest plane at the end). A plane must differ in
orientation from every plane found before it by ``plane_min_angle_deg``:
the leftovers of a large plane (window recesses, frames) otherwise form
"ghost" planes that cut it at a shallow angle.

Pairs
-----
For each consecutive pair of views with images, a plane's *ground-truth
corner matches* are the Harris corners (``*.corners``, via the nview table)
of its 3D points seen in both views whose reprojection through P is within
``corner_max_reprojection_px`` in each; planes with fewer than
``min_corners`` of them are skipped for that pair (:func:`pair_truth`). Its
ground-truth homography (:func:`plane_homography`) is
``H = K2 (R + t n1ᵀ/d1) K1⁻¹`` with the world plane moved into camera-1
coordinates (``n1 = R1 n``, ``d1 = d + n1ᵀ t1``, valid for the mirrored
world frame of Model House too, where R1 is a reflection). It maps the
projections of points *on* the plane exactly (checked to 1e-6 px on every
plane, :data:`CONSISTENCY_TOL_PX`); its RMS transfer error on the corner
matches is the *floor*: what the corners' noise and the plane's departure
from the 3D points leave to any plane-induced homography. ``fit floor`` is
the error of a DLT fitted to the corner matches themselves, the least any
homography can reach on them. F, K, R, t come from the P matrices.

:func:`read_truth` does all of it for a sequence folder and hands out the
pairs with their truth (:meth:`SequenceTruth.pairs`).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import HafpipeError, InputError
from ..geometry import homography_from_plane, transfer_error
from ..metrics import rms_transfer_error

log = logging.getLogger(__name__)

__all__ = ["CONSISTENCY_TOL_PX", "TruthOptions", "PointPlaneEstimator", "WorldPlane",
           "PlaneTruth", "PairTruth", "SequenceTruth", "scene_scale", "fit_world_planes",
           "plane_in_camera", "plane_homography", "pair_truth", "read_truth"]

#: The ground-truth H must map projections of on-plane points this well (px).
CONSISTENCY_TOL_PX = 1e-6


@dataclass(frozen=True)
class TruthOptions:
    """Settings of the ground truth.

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
    seed : seed of the 3D RANSAC.
    """

    plane_threshold: float = 0.03
    plane_min_points: int = 20
    plane_min_angle_deg: float = 20.0
    max_planes: int = 6
    plane_iterations: int = 5000
    plane_confidence: float = 0.9999
    corner_max_reprojection_px: float = 3.0
    min_corners: int = 12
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


def fit_world_planes(X, options: TruthOptions = TruthOptions()) -> list[WorldPlane]:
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
def plane_in_camera(cam, n, d, orient: bool = True) -> tuple[np.ndarray, float]:
    """The world plane ``nᵀ X = d`` in a camera's coordinates: ``n_cᵀ X_c = d_c``.

    ``X_c = R X + t`` with R orthogonal (a reflection for a mirrored world
    frame, ``det P[:, :3] < 0``, Model House): ``n_c = R n``,
    ``d_c = d + n_cᵀ t`` — no cross product, whose sign a reflection flips.

    Parameters
    ----------
    cam : :class:`hafpipe.geometry.cameras.Camera`.
    n : (3,) world normal; d : float.
    orient : flip the result to ``d_c > 0`` (normal pointing away from the
        camera, the pipeline's ``normals.json`` convention).

    Returns
    -------
    n_c : (3,) unit normal, d_c : float.

    Raises
    ------
    InputError
        The plane passes through the camera's centre.
    """
    n = np.asarray(n, dtype=np.float64)
    norm = float(np.linalg.norm(n))
    if not norm > 0:
        raise InputError("the plane's normal is zero")
    if abs(norm - 1.0) > 1e-12:     # a unit normal is used as given (bit for bit)
        n, d = n / norm, d / norm
    n_c = cam.R @ n
    d_c = float(d + n_c @ cam.t)
    if abs(d_c) < 1e-12 * max(1.0, float(np.linalg.norm(cam.t))):
        raise InputError("the plane passes through the camera's centre")
    if orient and d_c < 0:
        n_c, d_c = -n_c, -d_c
    return n_c, d_c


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

    n1, d1 = plane_in_camera(cam1, n, d, orient=False)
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


def pair_truth(seq, view1, view2, planes, X, table, options: TruthOptions = TruthOptions(),
               cameras=None) -> PairTruth:
    """Ground truth of the pair (view1, view2) for every world plane.

    Parameters
    ----------
    seq : :class:`hafpipe.datasets.vgg.Sequence`.
    view1, view2 : its views (with P and corners).
    planes : list of :class:`WorldPlane`.
    X : (N, 3) the 3D points; table : the nview table (N, views).
    options : uses ``corner_max_reprojection_px`` and ``min_corners``.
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
# a whole sequence
# --------------------------------------------------------------------------
@dataclass(eq=False)
class SequenceTruth:
    """A calibrated sequence with its ground-truth planes (:func:`read_truth`).

    Attributes
    ----------
    sequence : :class:`hafpipe.datasets.vgg.Sequence`.
    X : (N, 3) its 3D points; table : (N, views) its nview table.
    planes : list of :class:`WorldPlane`, largest first.
    view_pairs : the consecutive (view1, view2) pairs evaluated.
    options : the :class:`TruthOptions` used.
    """

    sequence: object
    X: np.ndarray
    table: np.ndarray
    planes: list
    view_pairs: list
    options: TruthOptions
    _cameras: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        """The sequence's name (its folder name)."""
        return self.sequence.name

    def camera(self, view):
        """The view's :class:`~hafpipe.geometry.cameras.Camera` (each P file decomposed once)."""
        from ..geometry.cameras import camera_from_P

        if view.id not in self._cameras:
            self._cameras[view.id] = camera_from_P(self.sequence.projection(view))
        return self._cameras[view.id]

    def pair(self, view1, view2) -> PairTruth:
        """The :class:`PairTruth` of two views (:func:`pair_truth`)."""
        return pair_truth(self.sequence, view1, view2, self.planes, self.X, self.table,
                          self.options, cameras=(self.camera(view1), self.camera(view2)))

    def pairs(self):
        """Iterate over the :class:`PairTruth` of every pair of :attr:`view_pairs`."""
        for v1, v2 in self.view_pairs:
            yield self.pair(v1, v2)


def read_truth(directory, options: TruthOptions = TruthOptions(),
               pairs: int | None = None) -> SequenceTruth:
    """A calibrated VGG sequence with its ground-truth planes.

    Parameters
    ----------
    directory : sequence folder (:func:`hafpipe.datasets.vgg.read_sequence`),
        or a :class:`~hafpipe.datasets.vgg.Sequence` already read.
    options : :class:`TruthOptions` (or any object with its attributes).
    pairs : keep only the first this many consecutive pairs.

    Returns
    -------
    SequenceTruth

    Raises
    ------
    InputError
        No consecutive pair with images and P files, no P files, no 3D
        points, tracks or corners (one message naming everything missing and
        the files looked for), no plane of ``plane_min_points`` points.
    """
    from .vgg import LOOKED_FOR, Sequence, read_sequence

    seq = directory if isinstance(directory, Sequence) else read_sequence(directory)
    where = seq.root if isinstance(directory, Sequence) else directory
    view_pairs = seq.pairs()
    if not view_pairs:
        raise InputError(f"{where}: no consecutive pair of views with images and .P files")
    if any(v.P is None for pair in view_pairs for v in pair):
        raise InputError(f"{where}: no projection matrices (looked for {LOOKED_FOR['P']}): "
                         "the VGG evaluation needs a calibrated sequence")
    if pairs is not None:
        view_pairs = view_pairs[:pairs]
    missing = seq.missing([v for pair in view_pairs for v in pair])
    if missing:
        raise InputError(f"{where}: incomplete VGG sequence: {'; '.join(missing)}")
    X, table = seq.points3d(), seq.track_table()
    _check_rows(seq, table, X)
    planes = fit_world_planes(X, options)
    if not planes:
        raise InputError(f"{where}: no plane of ≥ {options.plane_min_points} 3D points")
    log.info("%d ground-truth planes: %s", len(planes),
             ", ".join(f"P{k} ({len(p.points)} pts)" for k, p in enumerate(planes)))
    return SequenceTruth(sequence=seq, X=X, table=table, planes=planes, view_pairs=view_pairs,
                         options=options)
