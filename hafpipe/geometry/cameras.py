"""Calibrated cameras: intrinsics/extrinsics, relative pose, F, triangulation.

Conventions (those of :mod:`hafpipe.geometry`):

* a camera maps world points to pixels by ``x ≃ P X`` with
  ``P = K [R | t]``: ``X_cam = R X_world + t``, ``R`` a rotation
  (det +1; det −1 only for a mirrored world frame), ``K`` upper triangular
  with positive focal lengths and ``K[2, 2] = 1``; the centre is
  ``C = −Rᵀ t``; the sign of a given P is meaningful — visible points have
  ``(P X)_3 > 0`` — unless points are given to fix it;
* camera 2 relative to camera 1: ``X2 = R X1 + t`` (camera-1 coordinates to
  camera-2 coordinates), so the pair is ``P1 = K1 [I | 0]``,
  ``P2 = K2 [R | t]`` in the camera-1 frame;
* the fundamental matrix satisfies ``x2ᵀ F x1 = 0`` and equals
  ``K2⁻ᵀ [t]× R K1⁻¹`` (unit Frobenius norm; sign as that formula) —
  :func:`fundamental_from_cameras` from two projection matrices,
  :func:`fundamental_from_pose` (re-exported from :mod:`hafpipe.geometry`)
  from ``K1, K2, R, t``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..errors import DegenerateConfigurationError, InputError
from ..types import as_array, as_points
from .twoview import (fundamental_from_pose, homogeneous, optimal_correction, sampson_error, skew,
                      triangulate)

__all__ = [
    "Camera", "camera_from_P", "relative_pose", "fundamental_from_cameras",
    "fundamental_from_pose", "PoseEstimate", "pose_from_essential",
    "pair_projections", "triangulate_optimal", "depths",
    "centred_intrinsics",
]

# Tolerances used when validating user-given matrices.
_ROTATION_TOL = 1e-6      # ‖RᵀR − I‖ and |det R − 1|
_REPRODUCE_TOL = 1e-8     # relative Frobenius error of P after decomposition


def _check_intrinsics(K: np.ndarray, name: str = "K") -> None:
    if abs(K[1, 0]) + abs(K[2, 0]) + abs(K[2, 1]) > 1e-12 * np.abs(K).max():
        raise InputError(f"{name} must be upper triangular, got\n{K}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(f"{name} must have positive focal lengths, got {K[0, 0]}, {K[1, 1]}")
    if abs(K[2, 2] - 1.0) > 1e-12:
        raise InputError(f"{name}[2, 2] must be 1, got {K[2, 2]}")


def _check_orthogonal(R: np.ndarray, name: str = "R") -> None:
    err = np.linalg.norm(R.T @ R - np.eye(3))
    if err > _ROTATION_TOL or abs(abs(np.linalg.det(R)) - 1.0) > _ROTATION_TOL:
        raise InputError(f"{name} is not a rotation or reflection (‖RᵀR − I‖ = {err:.2e}, "
                         f"det = {np.linalg.det(R):.6f})")


@dataclass(frozen=True)
class Camera:
    """A finite projective camera ``P = K [R | t]`` (world → pixels).

    Attributes
    ----------
    K : (3, 3) upper-triangular intrinsics, positive focal lengths, ``K[2,2] = 1``.
    R : (3, 3) orthogonal, world → camera: a rotation (det +1), or a
        reflection (det −1) when the world frame is mirrored with respect to
        the camera frames (see :func:`camera_from_P`).
    t : (3,) translation: ``X_cam = R X_world + t``; a point is in front of
        the camera iff its depth ``(R X + t)_3 > 0``.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self):
        K = as_array(self.K, (3, 3), "K")
        R = as_array(self.R, (3, 3), "R")
        t = as_array(self.t, (3,), "t")
        _check_intrinsics(K)
        _check_orthogonal(R)
        for name, v in (("K", K), ("R", R), ("t", t)):
            v = v.copy()              # never freeze the caller's array
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix ``K [R | t]``."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def mirrored(self) -> bool:
        """True if the world frame is mirrored (``det R = −1``)."""
        return bool(np.linalg.det(self.R) < 0)

    @property
    def centre(self) -> np.ndarray:
        """(3,) camera centre in world coordinates, ``C = −Rᵀ t``."""
        return -self.R.T @ self.t

    def to_camera(self, X) -> np.ndarray:
        """World points (N, 3) → camera coordinates (N, 3): ``R X + t``."""
        return np.asarray(X, dtype=np.float64) @ self.R.T + self.t

    def project(self, X) -> np.ndarray:
        """Project world points (N, 3) to pixels (N, 2)."""
        Xc = self.to_camera(X) @ self.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            return Xc[:, :2] / Xc[:, 2:3]


def camera_from_P(P, points=None, tol: float = _REPRODUCE_TOL) -> Camera:
    """Decompose a finite projection matrix into ``K [R | t]``.

    ``P`` is defined up to a non-zero scale λ: ``P = λ K [R | t]``. Its
    magnitude is irrelevant; its sign decides which side of the camera is
    "in front" (``(P X)_3 = λ · depth``), and cannot be read off P alone:

    * with ``points`` (world points the camera sees), the sign is chosen so
      that most of them have positive depth (cheirality);
    * without, the sign of ``P`` is taken as meaningful (λ > 0: visible
      points have ``(P X)_3 > 0``), the convention of multi-view data sets.

    The RQ decomposition of ``P[:, :3]`` (``cv2.decomposeProjectionMatrix``)
    gives ``K R`` up to a diagonal ±1 ambiguity, resolved by making the
    focal lengths positive (``K ← K D``, ``R ← D R``, ``D = diag(sign diag
    K)``). Then ``det R = sign(λ³ det P[:, :3])``: R is a rotation, or a
    reflection when the world frame is mirrored with respect to the camera
    (e.g. the Oxford "Model House" cameras: ``det P[:, :3] < 0`` while every
    point has ``(P X)_3 > 0``). Flipping P's sign to force ``det > 0`` would
    put such scenes behind their cameras. Finally ``K`` is divided by
    ``K[2,2] = λ`` and ``t = K⁻¹ p4 / λ``.

    Parameters
    ----------
    P : (3, 4) projection matrix, any non-zero scale.
    points : (N, 3) world points in front of the camera, optional.
    tol : relative Frobenius tolerance for the check that ``K [R | t]``
        reproduces ``P`` up to a positive scale.

    Returns
    -------
    Camera with ``Camera.P = P / λ``, λ > 0 after the sign choice.

    Raises
    ------
    InputError
        Wrong shape, non-finite entries, or a singular left 3×3 block (a
        camera at infinity, which has no ``K [R | t]`` form).
    """
    import cv2

    P = as_array(P, (3, 4), "P")
    scale = np.linalg.norm(P)
    if scale == 0:
        raise InputError("P is all zeros")
    P = P / scale
    M = P[:, :3]
    # A scale-free singularity test on the singular values of M.
    sv = np.linalg.svd(M, compute_uv=False)
    if sv[-1] <= 1e-12 * sv[0]:
        raise InputError("P[:, :3] is singular: not a finite camera "
                         f"(singular values {sv})")
    if points is not None:
        X = np.asarray(points, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 3 or len(X) == 0 or not np.all(np.isfinite(X)):
            raise InputError(f"points must be a finite (N, 3) array, got shape {X.shape}")
        w = X @ P[2, :3] + P[2, 3]            # λ · depth of each point
        if np.count_nonzero(w < 0) > np.count_nonzero(w > 0):
            P = -P
    K, R, _C, *_ = cv2.decomposeProjectionMatrix(P)
    # M = K R; −M decomposes as K (−R) with the same K. decomposeProjectionMatrix
    # may return K with negative diagonal entries: fold their signs into R.
    D = np.diag(np.sign(np.diag(K)))
    K, R = K @ D, D @ R
    lam = K[2, 2]                      # P = λ K' [R | t] with K'[2,2] = 1, λ > 0
    K = K / lam
    K[1, 0] = K[2, 0] = K[2, 1] = 0.0  # exact zeros below the diagonal
    K[2, 2] = 1.0
    t = np.linalg.solve(K, P[:, 3]) / lam
    cam = Camera(K, R, t)
    Pr = cam.P
    rel = np.linalg.norm(Pr / np.linalg.norm(Pr) - P / np.linalg.norm(P))
    if not rel <= tol:
        raise InputError(f"decomposition of P does not reproduce it (relative error {rel:.2e})")
    return cam


def _camera(c, name) -> Camera:
    return c if isinstance(c, Camera) else camera_from_P(as_array(c, (3, 4), name))


def relative_pose(cam1, cam2) -> tuple[np.ndarray, np.ndarray]:
    """Pose of camera 2 relative to camera 1.

    With ``X1 = R1 Xw + t1`` and ``X2 = R2 Xw + t2``:
    ``X2 = R X1 + t`` for ``R = R2 R1ᵀ``, ``t = t2 − R t1``. R is a rotation
    whenever both cameras agree on the handedness of the world frame (both
    R_i rotations, or both reflections).

    Parameters
    ----------
    cam1, cam2 : Camera or (3, 4) projection matrices (sign meaningful, see
        :func:`camera_from_P`).

    Returns
    -------
    R : (3, 3) rotation, t : (3,)

    Raises
    ------
    InputError
        One camera mirrored and the other not (no rotation relates them).
    """
    c1, c2 = _camera(cam1, "P1"), _camera(cam2, "P2")
    if c1.mirrored != c2.mirrored:
        raise InputError("the cameras disagree on the handedness of the world frame "
                         "(det R1 ≠ det R2); check the signs of the projection matrices")
    R = c2.R @ c1.R.T
    return R, c2.t - R @ c1.t


def fundamental_from_cameras(P1, P2) -> np.ndarray:
    """Fundamental matrix of two finite cameras, ``x2ᵀ F x1 = 0``.

    Hartley & Zisserman (2003), eq. 9.1 / result 9.9: ``F = [e2]× M2 M1⁻¹``
    with ``M_i = P_i[:, :3]``, ``e2 = P2 C1`` and ``C1 = (−M1⁻¹ p1₄, 1)`` the
    centre of camera 1. When the signs of the P are meaningful (visible
    points have ``(P X)_3 > 0``, as in :func:`camera_from_P`), the result is
    ``K2⁻ᵀ [t]× R K1⁻¹`` of their relative pose times a positive factor;
    it is returned with unit Frobenius norm.

    Parameters
    ----------
    P1, P2 : (3, 4) projection matrices or :class:`Camera`.

    Returns
    -------
    F : (3, 3), unit Frobenius norm.

    Raises
    ------
    InputError
        Non-finite or non-finite-camera matrices.
    DegenerateConfigurationError
        Coincident camera centres (no epipolar geometry).
    """
    Ps = []
    for P, name in ((P1, "P1"), (P2, "P2")):
        P = P.P if isinstance(P, Camera) else as_array(P, (3, 4), name)
        sv = np.linalg.svd(P[:, :3], compute_uv=False)
        if sv[-1] <= 1e-12 * sv[0]:
            raise InputError(f"{name}[:, :3] is singular: not a finite camera")
        Ps.append(P / np.linalg.norm(P))
    P1, P2 = Ps
    M1, M2 = P1[:, :3], P2[:, :3]
    C1 = np.append(-np.linalg.solve(M1, P1[:, 3]), 1.0)
    C2 = np.append(-np.linalg.solve(M2, P2[:, 3]), 1.0)
    baseline = np.linalg.norm(C1[:3] - C2[:3])
    if baseline <= 1e-12 * max(1.0, np.linalg.norm(C1[:3]), np.linalg.norm(C2[:3])):
        raise DegenerateConfigurationError("camera centres coincide: F is undefined")
    e2 = P2 @ C1
    F = skew(e2) @ M2 @ np.linalg.inv(M1)
    return F / np.linalg.norm(F)


def centred_intrinsics(f: float, width: int, height: int) -> np.ndarray:
    """``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]`` with the principal point at
    the image centre, ``((width − 1)/2, (height − 1)/2)`` (pixel centres at
    integers): square pixels, no skew, the usual guess for a photo.

    Parameters
    ----------
    f : float
        Focal length in pixels (> 0).
    width, height : int
        Image size in pixels.

    Returns
    -------
    (3, 3) float64
    """
    if not (np.isfinite(f) and f > 0):
        raise InputError(f"a focal length must be a positive number of pixels, got {f}")
    return np.array([[float(f), 0.0, (width - 1) / 2.0], [0.0, float(f), (height - 1) / 2.0],
                     [0.0, 0.0, 1.0]])


def pair_projections(K1, K2, R, t) -> tuple[np.ndarray, np.ndarray]:
    """Camera matrices of a calibrated pair with camera 1 as the world frame.

    Parameters
    ----------
    K1, K2 : (3, 3) intrinsics.
    R, t : (3, 3), (3,) camera 2 relative to camera 1, ``X2 = R X1 + t``.

    Returns
    -------
    P1, P2 : (3, 4) float64, ``K1 [I | 0]`` and ``K2 [R | t]``.

    Raises
    ------
    InputError
        A matrix has the wrong shape or is not finite.
    """
    K1 = as_array(K1, (3, 3), "K1")
    K2 = as_array(K2, (3, 3), "K2")
    R = as_array(R, (3, 3), "R")
    t = as_array(t, (3,), "t")
    return (K1 @ np.hstack([np.eye(3), np.zeros((3, 1))]),
            K2 @ np.hstack([R, t[:, None]]))


def depths(R, t, X) -> tuple[np.ndarray, np.ndarray]:
    """Depths of camera-1 points in camera 1 and in camera 2.

    Parameters
    ----------
    R, t : (3, 3), (3,) camera 2 relative to camera 1, ``X2 = R X1 + t``.
    X : (N, 3) points in camera-1 coordinates.

    Returns
    -------
    z1, z2 : (N,) float64, the z coordinates of ``X1`` and ``X2``
        (positive in front of the camera).
    """
    X = np.asarray(X, dtype=np.float64)
    return X[:, 2], X @ np.asarray(R)[2] + np.asarray(t).reshape(3)[2]


def triangulate_optimal(K1, K2, R, t, x1, x2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Optimal two-view triangulation in the camera-1 frame.

    Hartley & Sturm (1997): each pair moves to the nearest pair (in squared
    pixels) that satisfies ``x2ᵀ F x1 = 0`` exactly
    (:func:`hafpipe.geometry.twoview.optimal_correction`); the corrected rays
    then intersect, and :func:`hafpipe.geometry.triangulate` (linear,
    ``cv2.triangulatePoints``) returns their intersection.

    Parameters
    ----------
    K1, K2 : (3, 3); R : (3, 3); t : (3,) — ``X2 = R X1 + t``.
    x1, x2 : (N, 2) pixel coordinates.

    Returns
    -------
    X : (N, 3) points in camera-1 coordinates (NaN rows for points at
        infinity).
    x1c, x2c : (N, 2) corrected pixel coordinates (the projections of ``X``);
        a pair that cannot be corrected keeps its measured coordinates.
    """
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", n=len(x1))
    P1, P2 = pair_projections(K1, K2, R, t)
    if len(x1) == 0:
        return np.zeros((0, 3)), x1.copy(), x2.copy()
    F = fundamental_from_pose(K1, K2, R, t)
    x1c, x2c = optimal_correction(F, x1, x2)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = triangulate(P1, P2, x1c, x2c)
    X[~np.all(np.isfinite(X), axis=1)] = np.nan
    return X, x1c, x2c


class PoseEstimate(NamedTuple):
    """Relative pose from an essential matrix (``X2 = R X1 + t``).

    ``t`` has unit norm: two views fix the translation only up to scale
    (and the sign chosen by the cheirality test of ``recoverPose``).
    """

    R: np.ndarray         # (3, 3)
    t: np.ndarray         # (3,), ‖t‖ = 1
    E: np.ndarray         # (3, 3) essential matrix, x̂2ᵀ E x̂1 = 0 in normalized coordinates
    inliers: np.ndarray   # (N,) bool: RANSAC inlier and in front of both cameras


def _rodrigues(w):
    """Rotation exp([w]×) (Rodrigues' formula)."""
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3) + skew(w)
    k = skew(w / th)
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * (k @ k)


def _refine_pose(R, t, n1h, n2h):
    """Gauss–Newton/LM on the Sampson error over R (3 dof) and t/‖t‖ (2 dof)."""
    from scipy.optimize import least_squares

    t = t / np.linalg.norm(t)
    # Tangent basis of the unit sphere at t.
    _, _, vt = np.linalg.svd(t[None, :])
    B = vt[1:].T

    def pose(p):
        tt = t + B @ p[3:]
        return _rodrigues(p[:3]) @ R, tt / np.linalg.norm(tt)

    def res(p):
        Rp, tp = pose(p)
        return sampson_error(skew(tp) @ Rp, n1h, n2h)

    sol = least_squares(res, np.zeros(5), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return pose(sol.x)


def pose_from_essential(K1, K2, x1, x2, threshold: float = 1.0,
                        confidence: float = 0.999, refine: bool = True) -> PoseEstimate:
    """Relative pose from matched points of two calibrated cameras.

    Points are normalized by their own intrinsics (``x̂ = K⁻¹ x``), so the two
    cameras may differ; ``cv2.findEssentialMat`` (five-point solver inside
    OpenCV's USAC with local optimization, ``cv2.USAC_ACCURATE``: several
    times more accurate than plain ``cv2.RANSAC``, which returns an
    unrefined minimal-sample model) estimates ``E`` with ``x̂2ᵀ E x̂1 = 0``
    and ``cv2.recoverPose`` picks the one of its four ``(R, t)``
    decompositions that puts the points in front of both cameras. With
    ``refine`` the pose is then polished by Levenberg–Marquardt on the
    Sampson error of the inliers (5 parameters: a rotation increment and
    the direction of t), and the inliers recomputed.

    Parameters
    ----------
    K1, K2 : (3, 3) intrinsics.
    x1, x2 : (N, 2) pixel coordinates, N ≥ 5.
    threshold : RANSAC threshold in pixels (converted to normalized units
        with the mean focal length of both cameras).
    confidence : RANSAC confidence.
    refine : polish the pose on the inliers (Sampson error).

    Returns
    -------
    PoseEstimate ``(R, t, E, inliers)``; ``t`` is a unit vector — the
    baseline length is not observable from two views.

    Raises
    ------
    InputError
        Fewer than 5 correspondences, bad shapes or values.
    DegenerateConfigurationError
        No essential matrix found, or no point passes the cheirality test.
    """
    import cv2

    K1 = as_array(K1, (3, 3), "K1")
    K2 = as_array(K2, (3, 3), "K2")
    _check_intrinsics(K1, "K1")
    _check_intrinsics(K2, "K2")
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", n=len(x1))
    if len(x1) < 5:
        raise InputError(f"the essential matrix needs at least 5 correspondences, got {len(x1)}")
    n1 = (homogeneous(x1) @ np.linalg.inv(K1).T)[:, :2]
    n2 = (homogeneous(x2) @ np.linalg.inv(K2).T)[:, :2]
    focal = np.mean([K1[0, 0], K1[1, 1], K2[0, 0], K2[1, 1]])
    E, mask = cv2.findEssentialMat(n1, n2, np.eye(3), method=cv2.USAC_ACCURATE,
                                   prob=confidence, threshold=threshold / focal)
    if E is None or E.size < 9:
        raise DegenerateConfigurationError("no essential matrix fits the correspondences")
    best = None
    # Fewer than ~7 points may leave several candidate E stacked row-wise.
    for k in range(E.shape[0] // 3):
        Ek = E[3 * k:3 * k + 3]
        n_good, R, t, m = cv2.recoverPose(Ek, n1, n2, np.eye(3), mask=mask.copy())
        if best is None or n_good > best[0]:
            best = (n_good, R, t, m, Ek)
    n_good, R, t, m, Ek = best
    if n_good == 0:
        raise DegenerateConfigurationError("no correspondence lies in front of both cameras")
    t = t.reshape(3)
    inl = m.reshape(-1) > 0
    if refine and inl.sum() >= 6:
        R, t = _refine_pose(R, t, homogeneous(n1[inl]), homogeneous(n2[inl]))
        Ek = skew(t) @ R
        # Inliers of the refined model: Sampson distance and cheirality.
        d = np.abs(sampson_error(Ek, homogeneous(n1), homogeneous(n2))) * focal
        _, R2, t2, m2 = cv2.recoverPose(Ek, n1, n2, np.eye(3),
                                        mask=(d <= threshold).astype(np.uint8)[:, None])
        if np.allclose(R2, R, atol=1e-6):
            inl = m2.reshape(-1) > 0
    return PoseEstimate(R=R, t=t / np.linalg.norm(t), E=Ek / np.linalg.norm(Ek), inliers=inl)
