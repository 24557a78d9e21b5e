"""Affine correspondences consistent with the epipolar geometry.

Barath, Matas & Hajder, "Accurate closed-form estimation of local affine
transformations consistent with the epipolar geometry", BMVC 2016.

With ``x2ᵀ F x1 = 0`` (x homogeneous), the epipolar line of x1 in image 2 is
``l2 = F x1`` and that of x2 in image 1 is ``l1 = Fᵀ x2``. Moving x1 by a
small dx must move x2 by ``A dx`` along the epipolar geometry:
``(x2 + A dx)ᵀ F (x1 + dx) = 0`` to first order, for every dx, gives the two
linear constraints on the AC (the third coordinate of dx is 0)::

    Aᵀ l2[:2] = −l1[:2]                                          (1)

(checked to 1e-15 on exact data in ``tests/test_epipolar.py``). They fix the
component of each column of A along the normal ``n = l2[:2]/‖l2[:2]‖`` of
the epipolar line in image 2; the components along the line stay free
(an AC has 4 DOF, 2 of which are determined by F and the point pair).

:func:`correct_affines` first moves the point pair onto the epipolar
geometry (the optimal correction of Hartley & Sturm's triangulation),
then projects A onto the affine subspace (1) of R⁴ — in the Frobenius norm
(closed form ``A' = A − n rᵀ``, ``r = Aᵀ n + l1[:2]/‖l2[:2]‖``) or in the
Mahalanobis norm of a given covariance of vec(A).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry import homogeneous, optimal_correction
from ..types import as_affines, as_matrix3, as_points

__all__ = ["epipolar_lines", "affine_epipolar_residual", "correct_points", "correct_affines"]


def _inputs(F, x1, x2, A=None):
    F = as_matrix3(F, "F")
    F = F / np.linalg.norm(F)            # (1) is homogeneous in F; fix the scale for stability
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", n=x1.shape[0])
    if A is None:
        return F, x1, x2
    return F, x1, x2, as_affines(A, x1.shape[0], "A")


def epipolar_lines(F, x1, x2):
    """Epipolar lines ``l1 = Fᵀ x2`` (in image 1) and ``l2 = F x1`` (in image 2).

    Parameters
    ----------
    F : (3, 3), x2ᵀ F x1 = 0.
    x1, x2 : (N, 2).

    Returns
    -------
    l1, l2 : (N, 3) homogeneous lines (not normalized).
    """
    F, x1, x2 = _inputs(F, x1, x2)
    return homogeneous(x2) @ F, homogeneous(x1) @ F.T


def affine_epipolar_residual(F, x1, x2, A) -> np.ndarray:
    """Violation of eq. (1): ``r = Aᵀ n + l1[:2] / ‖l2[:2]‖``, n = l2[:2]/‖l2[:2]‖.

    ``‖r‖`` is the Frobenius distance from A to the closest AC consistent
    with F at this point pair (dimensionless, like A).

    Parameters
    ----------
    F : (3, 3); x1, x2 : (N, 2); A : (N, 2, 2) Jacobians ∂x2/∂x1.

    Returns
    -------
    r : (N, 2); NaN where x1 is at the epipole (l2[:2] = 0).
    """
    F, x1, x2, A = _inputs(F, x1, x2, A)
    l1, l2 = homogeneous(x2) @ F, homogeneous(x1) @ F.T
    norm = np.linalg.norm(l2[:, :2], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = l2[:, :2] / norm[:, None]
        return np.einsum("nrc,nr->nc", A, n) + l1[:, :2] / norm[:, None]


def correct_points(F, x1, x2):
    """Optimal point correction (Hartley & Sturm's cost).

    Returns the pair closest to (x1, x2) in the sum of squared distances that
    satisfies ``x2ᵀ F x1 = 0`` exactly
    (:func:`hafpipe.geometry.twoview.optimal_correction`).

    Parameters
    ----------
    F : (3, 3); x1, x2 : (N, 2).

    Returns
    -------
    x1c, x2c : (N, 2) float64; a pair that cannot be corrected keeps its
    measured coordinates.
    """
    F, x1, x2 = _inputs(F, x1, x2)
    return optimal_correction(F, x1, x2)


def correct_affines(F, x1, x2, A, *, points: bool = True, cov=None):
    """The closest point pairs and ACs consistent with the fundamental matrix.

    Step 1 (``points=True``): :func:`correct_points`. Step 2: the closest A
    satisfying the two linear constraints (1) at the (corrected) pair::

        minimize (a − a0)ᵀ Σ⁻¹ (a − a0)   subject to   C a = d,
        a = vec(A) = (a11, a12, a21, a22),
        C = [[l2x, 0, l2y, 0], [0, l2x, 0, l2y]],   d = −l1[:2],

    solved in closed form: ``a = a0 − Σ Cᵀ (C Σ Cᵀ)⁻¹ (C a0 − d)``. With
    Σ = I (Frobenius norm) ``C Cᵀ = ‖l2[:2]‖² I`` and this is
    ``A = A0 − n rᵀ`` (see :func:`affine_epipolar_residual`).

    Parameters
    ----------
    F : (3, 3), x2ᵀ F x1 = 0.
    x1, x2 : (N, 2) pixel coordinates.
    A : (N, 2, 2) Jacobians ∂x2/∂x1.
    points : bool
        Correct the point pairs first (otherwise A is projected at the given
        pair, which may itself violate the epipolar constraint).
    cov : (4, 4) or (N, 4, 4), optional
        Covariance of vec(A) (row-major), e.g. ``RefinedACs.cov_A``, for a
        Mahalanobis projection; None = Frobenius. Rows with a non-finite or
        singular covariance fall back to Frobenius.

    Returns
    -------
    x1c, x2c : (N, 2); Ac : (N, 2, 2). ACs at the epipole (l2[:2] = 0, where
    (1) says nothing) are returned unchanged.
    """
    F, x1, x2, A = _inputs(F, x1, x2, A)
    n = x1.shape[0]
    x1c, x2c = correct_points(F, x1, x2) if points else (x1.copy(), x2.copy())
    l1, l2 = homogeneous(x2c) @ F, homogeneous(x1c) @ F.T
    nl = np.linalg.norm(l2[:, :2], axis=1)
    # x1 at the epipole: ‖l2[:2]‖ is zero relative to the image scale.
    scale = np.linalg.norm(homogeneous(x1c), axis=1)
    usable = nl > 1e-12 * scale * np.abs(F).max()
    a0 = A.reshape(n, 4)
    C = np.zeros((n, 2, 4))
    C[:, 0, 0] = C[:, 1, 1] = l2[:, 0]
    C[:, 0, 2] = C[:, 1, 3] = l2[:, 1]
    C[~usable] = 0.0
    viol = np.einsum("nij,nj->ni", C, a0) + l1[:, :2]          # C a0 − d
    if cov is None:
        S = np.broadcast_to(np.eye(4), (n, 4, 4))
    else:
        S = np.asarray(cov, dtype=np.float64)
        if S.shape == (4, 4):
            S = np.broadcast_to(S, (n, 4, 4))
        if S.shape != (n, 4, 4):
            raise InputError(f"cov must have shape (4, 4) or ({n}, 4, 4), got {S.shape}")
        sym = 0.5 * (S + S.transpose(0, 2, 1))
        with np.errstate(invalid="ignore"):
            ok = np.all(np.isfinite(sym), axis=(1, 2))
            ok[ok] &= np.linalg.eigvalsh(sym[ok])[:, 0] > 0
        S = np.where(ok[:, None, None], sym, np.eye(4))
    SCt = S @ C.transpose(0, 2, 1)                               # (n, 4, 2)
    G = C @ SCt                                                  # C Σ Cᵀ (n, 2, 2)
    G[~usable] = np.eye(2)
    a = a0 - np.einsum("nij,nj->ni", SCt, np.linalg.solve(G, viol[..., None])[..., 0])
    a[~usable] = a0[~usable]
    return x1c, x2c, a.reshape(n, 2, 2)
