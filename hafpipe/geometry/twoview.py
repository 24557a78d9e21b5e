"""Two-view geometry shared by solvers, stages and benchmarks.

Conventions (stated once, used everywhere):

* points are rows, ``x`` of shape (..., N, 2), pixel coordinates;
* a homography maps image 1 to image 2: ``x2 ≃ H x1``;
* an affine correspondence ``A`` (2×2) is the Jacobian of x1 → x2,
  ``A[r, c] = ∂x2_r / ∂x1_c``;
* the fundamental matrix satisfies ``x2ᵀ F x1 = 0``;
* camera 2 relative to camera 1: ``X2 = R X1 + t``; a plane is
  ``nᵀ X1 = d`` in camera-1 coordinates.
"""
from __future__ import annotations

import numpy as np

from ..errors import DegenerateConfigurationError, InputError
from ..types import as_stack


def homogeneous(x: np.ndarray) -> np.ndarray:
    """Homogeneous coordinates: append a 1 to every point.

    Parameters
    ----------
    x : (..., N, 2) float

    Returns
    -------
    (..., N, 3) float64
    """
    return np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)


def apply_homography(H: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Map points through a homography.

    Parameters
    ----------
    H : (..., 3, 3)
    x : (N, 2) or (..., N, 2), broadcast against ``H``'s leading dims.

    Returns
    -------
    (..., N, 2) mapped points. Points mapped to infinity become ±inf/NaN.
    """
    y = homogeneous(x) @ np.swapaxes(H, -1, -2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return y[..., :2] / y[..., 2:3]


def transfer_error(H: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Forward transfer error ‖x2 − H(x1)‖ of each correspondence.

    Parameters
    ----------
    H : (3, 3) or (..., 3, 3)
    x1, x2 : (N, 2) or (..., N, 2) points in image 1 and image 2.

    Returns
    -------
    (..., N) float64, in pixels (inf/NaN where ``H`` maps to infinity).
    """
    return np.linalg.norm(apply_homography(H, x1) - x2, axis=-1)


def sampson_error(F: np.ndarray, h1: np.ndarray, h2: np.ndarray,
                  absolute: bool = False) -> np.ndarray:
    """Sampson (first-order geometric) distance to ``x2ᵀ F x1 = 0``.

    The squared gradient norm is floored at 1e-300 before the root, so a
    point at both epipoles gives a huge but finite value.

    Parameters
    ----------
    F : (3, 3) fundamental (or essential) matrix.
    h1, h2 : (N, 3) homogeneous points (last coordinate 1) of image 1 and 2;
        the distance is in their units (pixels, or normalized coordinates
        for an essential matrix).
    absolute : bool
        Return ``|d|`` instead of the signed distance (sign of ``x2ᵀ F x1``).

    Returns
    -------
    (N,) float64
    """
    Fx1 = h1 @ F.T
    Ftx2 = h2 @ F
    num = np.einsum("ni,ni->n", h2, Fx1)
    if absolute:
        num = np.abs(num)
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    return num / np.sqrt(np.maximum(den, 1e-300))


def optimal_correction(F: np.ndarray, x1: np.ndarray, x2: np.ndarray,
                       max_iter: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Point pairs moved onto ``x2ᵀ F x1 = 0`` at least squared distance.

    Minimises ``‖x̂1 − x1‖² + ‖x̂2 − x2‖²`` subject to ``x̂2ᵀ F x̂1 = 0``, the
    cost of optimal two-view triangulation (Hartley & Sturm 1997), by the
    iteration of Lindstrom ("Triangulation made easy", CVPR 2010): with the
    corrections ``Δ1 = λ (n1 − F̃ᵀ Δ2)``, ``Δ2 = λ (n2 − F̃ Δ1)`` (the
    stationarity conditions; ``n1``, ``n2`` the constraint's gradients at the
    measurements, ``F̃`` the upper-left 2×2 of F), λ is the root of the
    constraint's quadratic nearest zero, and the step is repeated until the
    corrections move by less than 1e-11 px (7–9 steps in the tests; the first
    two are Lindstrom's ``niter2``). Vectorised over the points: 1.5–3 µs a
    point, where ``cv2.correctMatches``' polynomial takes 35–130 µs and
    reaches a cost 1e-8–5e-4 px² higher on many points.

    It finds the stationary point the iteration reaches from the
    measurement, which for measurement noise is Hartley–Sturm's minimum
    (``tests/test_optimal_correction.py``: never a higher cost than OpenCV's
    with the epipoles outside the image, within 1e-6 px² with the epipole
    inside). A gross mismatch can end in a local minimum, or meet a
    quadratic with no real root: a pair whose correction exceeds
    :data:`GROSS_CORRECTION_PX2` is also corrected by ``cv2.correctMatches``
    and the closer of the two is kept; one that neither corrects keeps its
    measured coordinates.

    Parameters
    ----------
    F : (3, 3); x1, x2 : (N, 2) pixel coordinates.
    max_iter : int, at most this many steps.

    Returns
    -------
    x1c, x2c : (N, 2) float64.
    """
    F = np.asarray(F, dtype=np.float64)
    x1 = np.asarray(x1, dtype=np.float64)
    x2 = np.asarray(x2, dtype=np.float64)
    F = F / np.linalg.norm(F)
    Ft = F[:2, :2]                                   # x̂2ᵀ F x̂1 = c − n2·Δ2 − n1·Δ1 + Δ2ᵀ F̃ Δ1
    n1 = x2 @ F[:2, :2] + F[2, :2]                   # ∂(x2ᵀ F x1)/∂x1 = (Fᵀ x2)[:2]
    n2 = x1 @ F[:2, :2].T + F[:2, 2]                 # ∂/∂x2 = (F x1)[:2]
    c = np.einsum("ni,ni->n", homogeneous(x2), homogeneous(x1) @ F.T)
    d1, d2 = np.zeros_like(x1), np.zeros_like(x2)
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(max_iter):
            m1 = n1 - d2 @ Ft                        # n1 − F̃ᵀ Δ2
            m2 = n2 - d1 @ Ft.T                      # n2 − F̃ Δ1
            a = np.einsum("ni,ij,nj->n", m2, Ft, m1)
            b = 0.5 * (np.einsum("ni,ni->n", n1, m1) + np.einsum("ni,ni->n", n2, m2))
            # the root of a λ² − 2bλ + c nearest 0 (b > 0 near the measurement)
            lam = c / (b + np.copysign(np.sqrt(b * b - a * c), b))
            e1, e2 = lam[:, None] * m1, lam[:, None] * m2
            step = np.max(np.abs(np.concatenate([e1 - d1, e2 - d2], axis=1)), axis=1,
                          initial=0.0)
            d1, d2 = e1, e2
            if not np.any(step > 1e-11):             # (NaN steps do not hold the loop)
                break
    y1, y2 = x1 - d1, x2 - d2
    cost = np.sum(d1 * d1, axis=1) + np.sum(d2 * d2, axis=1)
    odd = np.flatnonzero(~np.isfinite(cost) | (cost > GROSS_CORRECTION_PX2))
    if len(odd):   # no real root, or a gross mismatch: OpenCV's too, the better one kept
        z1, z2 = _opencv_correction(F, x1[odd], x2[odd])
        theirs = np.sum((z1 - x1[odd]) ** 2, axis=1) + np.sum((z2 - x2[odd]) ** 2, axis=1)
        ours_failed = ~np.isfinite(cost[odd])
        take = _on_f(F, z1, z2) & (ours_failed | (theirs < cost[odd]))
        y1[odd[take]], y2[odd[take]] = z1[take], z2[take]
        keep = ours_failed & ~take                   # neither corrects it: as measured
        y1[odd[keep]], y2[odd[keep]] = x1[odd[keep]], x2[odd[keep]]
    return y1, y2


#: Corrections above this (px², squared distances summed over both images)
#: are gross mismatches, where the iteration can stop in a local minimum:
#: OpenCV's polynomial is also tried on them.
GROSS_CORRECTION_PX2 = 100.0


def _on_f(F, y1, y2) -> np.ndarray:
    """Pairs that satisfy the (normalized) epipolar constraint to rounding."""
    r = np.einsum("ni,ni->n", homogeneous(y2), homogeneous(y1) @ F.T)
    return np.isfinite(r) & (np.abs(r) < 1e-9)


def _opencv_correction(F, x1, x2):
    """``cv2.correctMatches`` point by point; a point it cannot correct
    (its ``solvePoly`` asserts for some configurations) keeps its coordinates."""
    import cv2

    y1, y2 = x1.copy(), x2.copy()
    for i in range(len(x1)):
        try:
            a, b = cv2.correctMatches(F, x1[None, i:i + 1], x2[None, i:i + 1])
        except cv2.error:
            continue
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
            y1[i], y2[i] = a.reshape(2), b.reshape(2)
    return y1, y2


def affine_from_homography(H: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """Local affine transformation of a homography at points of image 1.

    Implements the paper's eqs. 9–13: with ``s = h3ᵀ [u1, v1, 1]ᵀ`` and
    ``(u2, v2) = H(x1)``::

        a11 = (h11 − h31 u2) / s    a12 = (h12 − h32 u2) / s
        a21 = (h21 − h31 v2) / s    a22 = (h22 − h32 v2) / s

    Parameters
    ----------
    H : (3, 3) or (..., 3, 3)
    x1 : (N, 2) or (..., N, 2)

    Returns
    -------
    A : (..., N, 2, 2) with ``A[..., i, r, c] = ∂x2_r/∂x1_c`` at ``x1[i]``.

    Raises
    ------
    InputError
        H or x1 not a real numeric array of the shapes above, or H's batch
        axes not broadcastable with x1's.
    """
    H = as_stack(H, "H", (3, 3), "(3, 3) or (..., 3, 3)")
    x1 = as_stack(x1, "x1", (2,), "(N, 2) or (..., N, 2)")
    if x1.ndim < 2:
        raise InputError(f"x1 must have shape (N, 2) or (..., N, 2), got {x1.shape}")
    try:
        np.broadcast_shapes(H.shape[:-2], x1.shape[:-2])
    except ValueError:
        raise InputError(f"the batch axes of H {H.shape} and x1 {x1.shape} do not "
                         "broadcast") from None
    y = homogeneous(x1) @ np.swapaxes(H, -1, -2)  # (..., N, 3)
    s = y[..., 2]
    x2 = y[..., :2] / s[..., None]
    top = H[..., None, :2, :2]  # (..., 1, 2, 2): h_rc
    h3 = H[..., None, 2, :2]  # (..., 1, 2): h31, h32
    return (top - x2[..., :, None] * h3[..., None, :]) / s[..., None, None]


def homography_from_plane(K1, K2, R, t, n, d) -> np.ndarray:
    """Homography induced by the plane ``nᵀ X1 = d``: ``K2 (R + t nᵀ/d) K1⁻¹``.

    Parameters
    ----------
    K1, K2 : (3, 3) intrinsics of cameras 1 and 2.
    R, t : (3, 3), (3,) camera 2 relative to camera 1, ``X2 = R X1 + t``.
    n, d : (3,), float — the plane ``nᵀ X1 = d`` in camera-1 coordinates.

    Returns
    -------
    (3, 3) float64 ``H`` with ``x2 ≃ H x1``, normalized by
    :func:`normalize_homography` (``H[2, 2] = 1`` where possible).
    """
    n = np.asarray(n, dtype=np.float64).reshape(3)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    H = K2 @ (R + np.outer(t, n) / d) @ np.linalg.inv(K1)
    return normalize_homography(H)


def normalize_homography(H: np.ndarray) -> np.ndarray:
    """Fix the free scale of homographies.

    Parameters
    ----------
    H : (..., 3, 3)

    Returns
    -------
    (..., 3, 3) float64 scaled so that ``H[..., 2, 2] = 1``, or to unit
    Frobenius norm where ``|h33| ≤ 1e-12 ‖H‖``.
    """
    H = np.asarray(H, dtype=np.float64)
    h33 = H[..., 2:3, 2:3]
    fro = np.linalg.norm(H, axis=(-2, -1), keepdims=True)
    safe = np.abs(h33) > 1e-12 * fro
    return np.where(safe, H / np.where(safe, h33, 1.0), H / fro)


def skew(v) -> np.ndarray:
    """Cross-product matrix ``[v]×`` with ``[v]× w = v × w``.

    Parameters
    ----------
    v : (3,) float

    Returns
    -------
    (3, 3) float64, skew-symmetric.
    """
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def fundamental_from_pose(K1, K2, R, t) -> np.ndarray:
    """Fundamental matrix of a calibrated pair: ``F = K2⁻ᵀ [t]× R K1⁻¹``.

    Parameters
    ----------
    K1, K2 : (3, 3) intrinsics.
    R, t : (3, 3), (3,) camera 2 relative to camera 1, ``X2 = R X1 + t``.

    Returns
    -------
    (3, 3) float64 with ``x2ᵀ F x1 = 0`` and unit Frobenius norm.
    """
    F = np.linalg.inv(K2).T @ skew(t) @ R @ np.linalg.inv(K1)
    return F / np.linalg.norm(F)


def rank2(F: np.ndarray) -> np.ndarray:
    """Closest rank-2 matrix (Frobenius), unit norm.

    Parameters
    ----------
    F : (3, 3)
        An estimate of a fundamental matrix, of any rank.

    Returns
    -------
    (3, 3) float64
        ``U diag(s1, s2, 0) Vᵀ`` from the SVD ``F = U diag(s) Vᵀ``, divided by
        its Frobenius norm.
    """
    U, s, Vt = np.linalg.svd(F)
    F2 = U @ np.diag([s[0], s[1], 0.0]) @ Vt
    return F2 / np.linalg.norm(F2)


def epipole2(F: np.ndarray) -> np.ndarray:
    """Epipole of image 2: the left null vector of F (``Fᵀ e2 = 0``).

    Parameters
    ----------
    F : (3, 3)

    Returns
    -------
    (3,) float64 of unit norm (its sign is arbitrary; it may lie at infinity).
    """
    _, _, vt = np.linalg.svd(F.T)
    return vt[-1]


def similarity_normalization(x: np.ndarray) -> np.ndarray:
    """Hartley's isotropic normalization of a point set.

    Parameters
    ----------
    x : (N, 2) float

    Returns
    -------
    (3, 3) float64
        The similarity ``T`` that moves the centroid of ``x`` to the origin
        and scales the mean distance from it to √2.

    Raises
    ------
    DegenerateConfigurationError
        All points coincide (zero spread).
    """
    c = x.mean(axis=0)
    dist = np.linalg.norm(x - c, axis=1).mean()
    if not np.isfinite(dist) or dist <= 1e-12 * max(1.0, np.abs(c).max()):
        raise DegenerateConfigurationError(
            "cannot normalize: all points coincide (zero spread)"
        )
    k = np.sqrt(2.0) / dist
    return np.array([[k, 0.0, -k * c[0]], [0.0, k, -k * c[1]], [0.0, 0.0, 1.0]])


class Normalization:
    """A pair of similarity transforms (T1, T2) and the maps they induce.

    Points ``x' = T x``, homographies ``H' = T2 H T1⁻¹``, affines
    ``A' = S2 A S1⁻¹`` (``S`` the linear part of ``T``), and
    ``F' = T2⁻ᵀ F T1⁻¹`` rescaled to unit norm (the scale of F fixes the scale
    of HAF's particular solution, so it must be fixed too).

    The affine rule is the chain rule applied to ``x2' = T2 x2``,
    ``x1 = T1⁻¹ x1'``. Barath & Hajder derive it entry by entry in their
    appendix ("Normalization of Affine Transformation", eqs. 14–19, for
    axis-aligned scale + translation transforms); the ``s`` factor of their
    eq. 19 prints ``v⁽²⁾`` where ``v⁽¹⁾`` is meant (the next three lines
    have it right). ``F'`` is their section 2.4 ("Normalization"), after Hartley
    & Zisserman.
    """

    def __init__(self, T1: np.ndarray, T2: np.ndarray):
        self.T1 = T1
        self.T2 = T2
        self.k1 = T1[0, 0]
        self.k2 = T2[0, 0]

    @classmethod
    def from_points(cls, x1: np.ndarray, x2: np.ndarray) -> "Normalization":
        """Hartley's normalizations (:func:`similarity_normalization`) of both point sets."""
        return cls(similarity_normalization(x1), similarity_normalization(x2))

    @classmethod
    def identity(cls) -> "Normalization":
        """The pair of identity transforms (no normalization)."""
        return cls(np.eye(3), np.eye(3))

    def points1(self, x):
        """Image-1 points (..., 2) in normalized coordinates, ``T1 x``."""
        return x * self.k1 + self.T1[:2, 2]

    def points2(self, x):
        """Image-2 points (..., 2) in normalized coordinates, ``T2 x``."""
        return x * self.k2 + self.T2[:2, 2]

    def affines(self, A):
        """Affines (..., 2, 2) in normalized coordinates, ``S2 A S1⁻¹`` (= ``A k2/k1``)."""
        return A * (self.k2 / self.k1)

    def fundamental(self, F):
        """``F' = T2⁻ᵀ F T1⁻¹`` of unit Frobenius norm."""
        Fn = np.linalg.inv(self.T2).T @ F @ np.linalg.inv(self.T1)
        return Fn / np.linalg.norm(Fn)

    def denormalize_homography(self, Hn):
        """Back to pixels: ``H = T2⁻¹ H' T1`` (batched over leading dims).

        Parameters
        ----------
        Hn : (..., 3, 3) homographies in normalized coordinates.

        Returns
        -------
        (..., 3, 3) homographies in pixel coordinates (scale unchanged).
        """
        return np.linalg.inv(self.T2) @ Hn @ self.T1


def plane_compatible_basis(F: np.ndarray):
    """Particular solution and direction of the homographies compatible with F.

    Every homography induced by a plane satisfies ``[e2]× H = λ F`` (eq. 2).
    With ``e2`` of unit norm and ``M = −[e2]× F`` (so that ``[e2]× M = F``),
    the compatible homographies are exactly ``H = M + e2 vᵀ`` for a free
    3-vector ``v`` (Hartley & Zisserman, result 13.3). When ``e2 = (ex, ey, 1)``
    and ``M = [f2; −f1; 0]`` this is the paper's eq. 4 with ``v = h3``; the
    form used here stays valid when the epipole is at infinity.

    Parameters
    ----------
    F : (3, 3) fundamental matrix.

    Returns
    -------
    M : (3, 3) particular solution, ``[e2]× M = F``.
    e2 : (3,) unit epipole of image 2 (the direction of the family).
    """
    e2 = epipole2(F)
    M = -skew(e2) @ F
    return M, e2


def triangulate(P1, P2, x1, x2) -> np.ndarray:
    """Linear (DLT) triangulation of matched points (``cv2.triangulatePoints``).

    Parameters
    ----------
    P1, P2 : (3, 4) camera matrices.
    x1, x2 : (N, 2) matched points in image 1 and image 2.

    Returns
    -------
    (N, 3) float64 points in the frame of the cameras' world.
    """
    import cv2

    X = cv2.triangulatePoints(
        np.asarray(P1, np.float64), np.asarray(P2, np.float64),
        np.ascontiguousarray(x1.T, dtype=np.float64),
        np.ascontiguousarray(x2.T, dtype=np.float64),
    )
    return (X[:3] / X[3]).T
