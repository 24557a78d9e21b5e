"""The camera and plane model shared by the synthetic scene generators.

Both :func:`hafpipe.synthetic.planes.random_plane_scene` (random plane
scenes) and :mod:`hafpipe.synthetic.rendered` (the building corner of
``data_samples/``) place pinhole cameras with :func:`look_at` and
:func:`intrinsics`, project with :func:`hafpipe.io.cameras.projection_matrix`
and :func:`project`, take camera 2 relative to camera 1 with
:func:`two_view_pose` (:func:`hafpipe.geometry.cameras.relative_pose` of bare
poses) and express a world plane in camera-1 coordinates with
:func:`plane_in_camera`; its
homography is :func:`hafpipe.geometry.homography_from_plane`
(``H = K2 (R + t nᵀ/d) K1⁻¹``).

Conventions: world → camera ``X_cam = R X + t`` (camera centre ``−Rᵀ t``);
camera axes x right, y down, z forward; pixel centres at integer
coordinates; camera 2 relative to camera 1 ``X2 = R X1 + t``; planes
``nᵀ X1 = d`` with ‖n‖ = 1 and d ≥ 0.
"""
from __future__ import annotations

import numpy as np

from ..geometry.cameras import Camera, relative_pose

__all__ = ["look_at", "intrinsics", "default_intrinsics", "project", "two_view_pose",
           "plane_in_camera"]


def look_at(centre, target, roll, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Rotation R (world → camera) of a camera at ``centre`` looking at ``target``.

    Parameters
    ----------
    centre, target : (3,) float
        Camera centre and the point it looks at (world frame).
    roll : float
        Radians, about the viewing axis z.
    up : (3,) float
        World direction that the camera's x axis is kept perpendicular to
        (``x = z × up``; with the default and a world whose Y is up, image y
        points down). When z is parallel to it, ``(1, 0, 0)`` is used.

    Returns
    -------
    (3, 3) float64
        Rows: the camera's x (right), y (down) and z (forward) axes in world
        coordinates, then rotated by ``roll`` about z.
    """
    z = np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, (1.0, 0.0, 0.0))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return Rz @ R


def intrinsics(f: float, cx: float, cy: float) -> np.ndarray:
    """Pinhole intrinsics ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]`` (square pixels, no skew).

    Parameters
    ----------
    f : float
        Focal length in pixels.
    cx, cy : float
        Principal point in pixels.

    Returns
    -------
    (3, 3) float64
    """
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def default_intrinsics(f=800.0, width=800, height=600) -> np.ndarray:
    """Intrinsics with the principal point at the image centre ``(width/2, height/2)``.

    Parameters
    ----------
    f : float
        Focal length in pixels.
    width, height : int
        Image size in pixels.

    Returns
    -------
    (3, 3) float64, see :func:`intrinsics`.
    """
    return intrinsics(f, width / 2.0, height / 2.0)


def project(P, X) -> np.ndarray:
    """Project (N, 3) world points with a 3×4 matrix.

    Parameters
    ----------
    P : (3, 4) camera matrix
    X : (N, 3) points

    Returns
    -------
    (N, 2) pixel coordinates.
    """
    x = np.hstack([X, np.ones((len(X), 1))]) @ P.T
    return x[:, :2] / x[:, 2:3]


def two_view_pose(R1, t1, R2, t2) -> tuple[np.ndarray, np.ndarray]:
    """Camera 2 relative to camera 1 from both world poses.

    :func:`hafpipe.geometry.cameras.relative_pose` (the one implementation)
    of two cameras given by their poses alone.

    Parameters
    ----------
    R1, t1 : (3, 3), (3,)
        Camera 1, ``X1 = R1 X + t1``.
    R2, t2 : (3, 3), (3,)
        Camera 2, ``X2 = R2 X + t2``.

    Returns
    -------
    R : (3, 3)
        ``R2 R1ᵀ``.
    t : (3,)
        ``t2 − R t1``, so that ``X2 = R X1 + t``.
    """
    eye = np.eye(3)
    return relative_pose(Camera(eye, R1, t1), Camera(eye, R2, t2))


def plane_in_camera(R, t, normal, point=None) -> tuple[np.ndarray, float]:
    """A world plane in the coordinates of a camera ``X_cam = R X + t``.

    Parameters
    ----------
    R, t : (3, 3), (3,)
        The camera's pose.
    normal : (3,)
        Unit normal of the plane (world frame).
    point : (3,), optional
        A point of the plane (world frame); default the origin.

    Returns
    -------
    n : (3,)
        ``±R normal``, signed so that d ≥ 0.
    d : float
        Distance of the camera centre from the plane: ``nᵀ X_cam = d`` on it.
    """
    n = R @ normal
    d = float(n @ (t if point is None else R @ point + t))
    if d < 0:
        n, d = -n, -d
    return n, d
