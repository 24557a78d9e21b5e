"""The pencil of planes through two triangulated points: a 1-DoF parametrisation.

With ``u = (p2 − p1)/‖p2 − p1‖``, ``e_a = (p1 × p2)/‖p1 × p2‖`` and
``e_b = u × e_a`` oriented so that ``e_bᵀ p1 > 0``::

    n_α = cos α · e_a + sin α · e_b,    d_α = n_αᵀ p1 = sin α · e_bᵀ p1,
    H_α ∝ cos α · G_a + sin α · G_b,
    G_a = K2 t e_aᵀ K1⁻¹,   G_b = K2 ((e_bᵀp1) R + t e_bᵀ) K1⁻¹,

α ∈ (0, π) (see :mod:`hafpipe.solvers.rhe`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import DegenerateConfigurationError
from ...geometry import homography_from_plane
from ...geometry.cameras import depths, triangulate_optimal
from ...types import as_array, as_points

__all__ = ["homography_of_angle"]


@dataclass(frozen=True)
class _Pencil:
    """Planes through segment p1p2: ``n_α = cos α e_a + sin α e_b``."""

    X: np.ndarray        # (2, 3) p1, p2
    x1: np.ndarray       # (2, 2) their projections in image 1
    e_a: np.ndarray
    e_b: np.ndarray
    Ga: np.ndarray       # (3, 3): H_α ∝ cos α Ga + sin α Gb
    Gb: np.ndarray

    def plane(self, alpha):
        n = np.cos(alpha) * self.e_a + np.sin(alpha) * self.e_b
        return n, float(n @ self.X[0])

    def homography(self, K1, K2, R, t, alpha):
        n, d = self.plane(alpha)
        return homography_from_plane(K1, K2, R, t, n, d), n, d


def _pencil(K1, K2, R, t, X, x1c, rel_tol=1e-6):
    """Build the pencil, or return the reason why the pair is degenerate."""
    p1, p2 = X
    if not np.all(np.isfinite(X)):
        return None, "a point triangulates to infinity (no parallax)"
    z1, z2 = depths(R, t, X)
    if np.any(z1 <= 0) or np.any(z2 <= 0):
        return None, "a triangulated point is behind a camera"
    scale = max(np.linalg.norm(p1), np.linalg.norm(p2))
    seg = p2 - p1
    if np.linalg.norm(seg) <= rel_tol * scale:
        return None, "the two points coincide"
    u = seg / np.linalg.norm(seg)
    c = np.cross(p1, p2)
    if np.linalg.norm(c) <= rel_tol * scale ** 2:
        return None, "the segment points at camera 1 (all its planes are seen edge-on)"
    C2 = -R.T @ t
    if np.linalg.norm(np.cross(p1 - C2, p2 - C2)) <= rel_tol * scale ** 2:
        return None, "the segment points at camera 2 (all its planes are seen edge-on)"
    e_a = c / np.linalg.norm(c)
    e_b = np.cross(u, e_a)
    if e_b @ p1 < 0:
        e_b = -e_b
    K1inv = np.linalg.inv(K1)
    Ga = K2 @ np.outer(t, e_a) @ K1inv
    Gb = K2 @ ((e_b @ p1) * R + np.outer(t, e_b)) @ K1inv
    return _Pencil(X=X, x1=x1c, e_a=e_a, e_b=e_b, Ga=Ga, Gb=Gb), None


# ---------------------------------------------------------------------------
# Patches and masked NCC
# ---------------------------------------------------------------------------


def _validate_pair(x1_pair, x2_pair):
    x1 = as_points(x1_pair, "x1_pair", n=2)
    x2 = as_points(x2_pair, "x2_pair", n=2)
    return x1, x2


def _validate_calibration(K1, K2, R, t):
    return (as_array(K1, (3, 3), "K1"), as_array(K2, (3, 3), "K2"),
            as_array(R, (3, 3), "R"), as_array(t, (3,), "t"))


def homography_of_angle(K1, K2, R, t, x1_pair, x2_pair, alpha):
    """``(H_α, n_α, d_α)`` of the pencil through two correspondences at angle α.

    Parameters
    ----------
    K1, K2, R, t, x1_pair, x2_pair : as in :func:`rhe`.
    alpha : float, radians (module docstring's parametrisation).

    Raises
    ------
    DegenerateConfigurationError
        The pair does not span a pencil of observable planes.
    """
    K1, K2, R, t = _validate_calibration(K1, K2, R, t)
    x1, x2 = _validate_pair(x1_pair, x2_pair)
    X, x1c, _ = triangulate_optimal(K1, K2, R, t, x1, x2)
    pencil, reason = _pencil(K1, K2, R, t, X, x1c)
    if pencil is None:
        raise DegenerateConfigurationError(reason)
    H, n, d = pencil.homography(K1, K2, R, t, float(alpha))
    return H, n, d
