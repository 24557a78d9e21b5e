"""Camera projection matrices in Oxford VGG ``.P`` files.

A ``.P`` file holds a 3×4 matrix ``P`` with ``x ≃ P X`` (world point X,
homogeneous pixel x), one row per line, numbers separated by whitespace;
blank lines are tolerated (some Oxford files end with one). Example,
``vgg/model_house/3D/house.000.P``::

    -667.13 15.19 -399.12 -64.17
    0.26 -664.13 -289.01 -0.76
    -0.000137 0.0340 -1.0006 0.0170

hafpipe writes them in the same layout (no comments) with exact round-trip
numbers.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..types import as_finite_array
from .matrices import read_matrix, write_matrix

__all__ = ["read_camera", "write_camera", "projection_matrix", "decompose_projection",
           "camera_centre", "check_camera", "check_camera_pair"]


def check_camera(P, name: str = "P") -> np.ndarray:
    """Validate a projection matrix: (3, 4), finite, rank 3.

    Returns
    -------
    (3, 4) float64

    Raises
    ------
    InputError
        Wrong shape, NaN/inf, or rank below 3 (no camera projects with it).
    """
    P = as_finite_array(P, name, (3, 4), what="a numeric 3×4 matrix")
    s = np.linalg.svd(P, compute_uv=False)
    if s[0] == 0 or s[2] <= 1e-12 * s[0]:
        raise InputError(f"{name} is rank-deficient (rank < 3): not a camera matrix")
    return P


def check_camera_pair(P1, P2, names=("P1", "P2")) -> tuple[np.ndarray, np.ndarray]:
    """Validate the cameras of a two-view run before any work is done.

    Each must be a finite camera (:func:`check_camera`, and ``P[:, :3]``
    invertible), and their centres must differ: two views from one point
    (e.g. the same ``.P`` file given twice) have no epipolar geometry.

    Parameters
    ----------
    P1, P2 : (3, 4) array_like
    names : (str, str)
        How the messages name them (e.g. the file names).

    Returns
    -------
    (P1, P2) : (3, 4) float64 each

    Raises
    ------
    InputError
        An invalid or infinite camera (named), or coincident camera centres
        (both named).
    """
    Ps = []
    for P, name in zip((P1, P2), names):
        P = check_camera(P, name=name)
        sv = np.linalg.svd(P[:, :3], compute_uv=False)
        if sv[-1] <= 1e-12 * sv[0]:
            raise InputError(f"{name}: P[:, :3] is singular (a camera at infinity); "
                             "hafpipe needs finite cameras")
        Ps.append(P)
    C1, C2 = (-np.linalg.solve(P[:, :3], P[:, 3]) for P in Ps)
    scale = max(1.0, float(np.linalg.norm(C1)), float(np.linalg.norm(C2)))
    if np.linalg.norm(C1 - C2) <= 1e-9 * scale:
        raise InputError(f"{names[0]} and {names[1]} have the same camera centre "
                         f"({', '.join(f'{c + 0.0:.6g}' for c in C1)}): two views from one point "
                         "determine no epipolar geometry (the same camera file twice?)")
    return Ps[0], Ps[1]


def read_camera(path) -> np.ndarray:
    """Read a 3×4 projection matrix from an Oxford-style ``.P`` text file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    P : (3, 4) float64
        ``x ≃ P X``.

    Raises
    ------
    InputError
        Missing or empty file, a row without exactly 4 numbers or not exactly
        3 rows (file and line named), non-numeric tokens, NaN/inf, or a
        rank-deficient matrix.
    """
    path = Path(path)
    P = read_matrix(path, (3, 4), "camera matrix")
    return check_camera(P, name=f"camera matrix in {path}")


def write_camera(path, P) -> Path:
    """Write ``P`` (3, 4) as an Oxford-style ``.P`` file, atomically.

    Raises
    ------
    InputError
        ``P`` is not a valid camera (see :func:`check_camera`) or the folder
        is not writable.
    """
    return write_matrix(path, check_camera(P, name=f"camera for {path}"))


def projection_matrix(K, R, t) -> np.ndarray:
    """``P = K [R | t]`` (3, 4) for a camera with ``X_cam = R X + t``."""
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(3, 1)
    return K @ np.hstack([R, t])


def camera_centre(P) -> np.ndarray:
    """Centre C (3,) of a finite camera: ``P [C; 1] = 0``."""
    P = check_camera(P)
    M = P[:, :3]
    return -np.linalg.solve(M, P[:, 3])


def decompose_projection(P) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split a finite camera ``P = λ K [R | t]``, λ > 0 (RQ decomposition of ``P[:, :3]``).

    K is upper triangular with a positive diagonal and ``K[2, 2] = 1``. The
    sign of ``P`` is kept (λ > 0), so a point X with ``(P X)₃ > 0`` has
    positive depth ``R[2] · X + t[2]``. R is orthonormal with
    ``det R = sign(det P[:, :3])``: a rotation for a world frame of the same
    handedness as the camera's, a reflection for a mirrored world frame —
    e.g. the Oxford "model house" cameras, whose points all have
    ``(P X)₃ > 0`` while ``det P[:, :3] < 0``. (The relative pose of two such
    cameras, ``R2 R1ᵀ``, is a rotation either way.)

    Returns
    -------
    K : (3, 3), R : (3, 3), t : (3,)

    Raises
    ------
    InputError
        Invalid P, or its left 3×3 block is singular (camera at infinity).
    """
    from scipy.linalg import rq

    P = check_camera(P)
    M = P[:, :3]
    if abs(np.linalg.det(M)) <= 1e-12 * np.linalg.norm(M) ** 3:
        raise InputError("P[:, :3] is singular: a camera at infinity has no K, R, t")
    K, R = rq(M)
    D = np.diag(np.sign(np.diag(K)))
    K, R = K @ D, D @ R  # D² = I: K's diagonal > 0, so det R = sign(det M)
    t = np.linalg.solve(K, P[:, 3])  # the scale of P cancels: (sK)⁻¹ (s K t) = t
    return K / K[2, 2], R, t
