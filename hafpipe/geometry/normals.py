"""Surface normals of calibrated views: from affine correspondences, from H.

Orientation convention (the one of :func:`hafpipe.synthetic.random_plane_scene`
and :func:`hafpipe.geometry.homography_from_plane`): a plane is
``nᵀ X1 = d`` in camera-1 coordinates with ``‖n‖ = 1`` and **d > 0**, i.e.
``nᵀ X > 0`` for every point X of the plane: the normal points *away* from
camera 1 (along the viewing rays, into the scene). The normal towards
camera 1 is ``−n``.

Normal from one affine correspondence
-------------------------------------
Barath, Molnár & Hajder, "Optimal surface normal from affine transformation",
VISAPP 2015, pose the problem; the derivation used here is direct. The plane
through the camera-1 point ``X`` with normal ``n`` has ``d = nᵀX`` and induces

    H(n) ∝ K2 ((nᵀX) R + t nᵀ) K1⁻¹ = Σ_k n_k G_k,
    G_k = X_k · K2 R K1⁻¹ + (K2 t)(K1⁻ᵀ e_k)ᵀ,

which is *linear* in n. Every such H maps x̂1 (the projection of X in
image 1) to x̂2 (its projection in image 2), so in the affine of eqs. 9–13
of Barath & Hajder, ``a_rc = (h_rc − h3c û2_r)/s`` with ``s = h3ᵀ x̂1``,
both the numerator and ``s`` are linear in n::

    a_rc(n) = (L_rc · n) / (m · n),   L_rc,k = G_k[r,c] − G_k[3,c] û2_r,
                                      m_k   = (G_k x̂1)_3.

Eliminating the scale gives four homogeneous equations ``C n = 0``,
``C = L − a mᵀ`` (4×3). ``method="linear"`` takes the null vector of C (SVD).
``method="optimal"`` minimises the Frobenius error of the affine itself,
``Σ (a_rc(n) − a_rc)² = ‖C n‖² / (m·n)²`` — a quotient of quadratics whose
denominator is rank one, minimised in closed form by
``n ∝ (CᵀC)⁻¹ m`` (Lagrange multiplier for ``m·n = 1``). On exact data both
give the true normal; with noisy affines (and X taken as exact) "optimal" is
the maximum-likelihood normal for i.i.d. Gaussian noise on the four affine
entries.
"""
from __future__ import annotations

import numpy as np

from ..errors import DegenerateConfigurationError, InputError
from ..types import as_affines, as_array, as_points
from .cameras import depths, triangulate_optimal

__all__ = ["normals_from_affines", "normal_from_homography", "normal_covariance",
           "normal_sigma_deg", "robust_mean_normal", "angle_between"]

NORMAL_METHODS = ("optimal", "linear")


def _project(K, X):
    """(N, 3) camera-frame points → (N, 2) pixels."""
    x = X @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return x[:, :2] / x[:, 2:3]


def _affine_system(K1, K2, R, t, X, A):
    """The linear pieces of ``a(n) = L n / (m·n)`` and ``C = L − a mᵀ``.

    Returns L (N, 4, 3), m (N, 3), C (N, 4, 3); affine rows ordered
    a11, a12, a21, a22.
    """
    K1inv = np.linalg.inv(K1)
    Hinf = K2 @ R @ K1inv                      # infinite homography K2 R K1⁻¹
    e = K2 @ t                                 # epipole of image 2 (unnormalized)
    # G[n, k] = X_k H∞ + e (K1⁻ᵀ e_k)ᵀ, shape (N, 3, 3, 3) = (N, k, r, c).
    G = X[:, :, None, None] * Hinf + (e[:, None] * K1inv[:, None, :])[None]
    x1h = np.concatenate([_project(K1, X), np.ones((len(X), 1))], axis=1)
    x2 = _project(K2, X @ R.T + t)
    m = np.einsum("nkc,nc->nk", G[:, :, 2, :], x1h)           # (N, 3): s = m·n
    # L[n, (r,c), k] = G_k[r,c] − G_k[2,c] û2_r  for r, c ∈ {0, 1}.
    L = G[:, :, :2, :2] - G[:, :, 2:3, :2] * x2[:, None, :, None]   # (N, k, r, c)
    L = np.moveaxis(L.reshape(len(X), 3, 4), 1, 2)                    # (N, 4, 3)
    C = L - A.reshape(len(X), 4)[:, :, None] * m[:, None, :]
    return L, m, C


def normals_from_affines(K1, K2, R, t, x1, x2, A, X=None, method: str = "optimal"):
    """Surface normal at each affine correspondence of a calibrated pair.

    Parameters
    ----------
    K1, K2 : (3, 3) intrinsics.
    R : (3, 3), t : (3,) — pose of camera 2, ``X2 = R X1 + t``.
    x1, x2 : (N, 2) pixel coordinates of the correspondences.
    A : (N, 2, 2) local affines, ``A[i, r, c] = ∂x2_r/∂x1_c``.
    X : (N, 3), optional
        Camera-1 coordinates of the points. By default they are triangulated
        optimally (Hartley–Sturm, :func:`hafpipe.geometry.cameras.triangulate_optimal`).
        The affine equations are written at the projections of X (the
        corrected points), where every plane through X maps image 1 to
        image 2 consistently.
    method : {"optimal", "linear"}
        "optimal": closed-form minimiser of the affine's Frobenius error
        ``‖A(n) − A‖_F`` (module docstring); "linear": null vector of the
        four homogeneous equations ``C n = 0`` (algebraic error).

    Returns
    -------
    normals : (N, 3) unit normals with ``nᵀX > 0`` (plane ``nᵀX1 = d``,
        ``d > 0``: pointing away from camera 1). Rows are NaN where X is not
        finite or not in front of both cameras, or the equations do not fix
        a plane not through camera 1's centre.

    Raises
    ------
    InputError
        Wrong shapes or non-finite inputs, unknown method.
    """
    if method not in NORMAL_METHODS:
        raise InputError(f"unknown normal method {method!r}; choose from {NORMAL_METHODS}")
    K1 = as_array(K1, (3, 3), "K1")
    K2 = as_array(K2, (3, 3), "K2")
    R = as_array(R, (3, 3), "R")
    t = as_array(t, (3,), "t")
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", n=len(x1))
    A = as_affines(A, len(x1))
    N = len(x1)
    if X is None:
        X, _, _ = triangulate_optimal(K1, K2, R, t, x1, x2)
    else:
        X = np.asarray(X, dtype=np.float64)
        if X.shape != (N, 3):
            raise InputError(f"X must have shape ({N}, 3), got {X.shape}")
    z1, z2 = depths(R, t, X)
    valid = np.all(np.isfinite(X), axis=1) & (z1 > 0) & (z2 > 0)
    out = np.full((N, 3), np.nan)
    if not np.any(valid):
        return out
    Xv = X[valid]
    _, m, C = _affine_system(K1, K2, R, t, Xv, A[valid])
    # Scale each system to O(1) so the singular-value tests below are relative.
    scale = np.linalg.norm(C, axis=(1, 2), keepdims=True)
    scale = np.where(scale > 0, scale, 1.0)
    C = C / scale
    _, sv, vt = np.linalg.svd(C, full_matrices=False)       # (n, 3), (n, 3, 3)
    if method == "linear":
        n = vt[:, -1, :]
    else:
        # (CᵀC)⁻¹ m = V Σ⁻² Vᵀ m, rescaled by σ_min² so that an exactly singular
        # system (noise-free data) returns its null vector instead of inf.
        s2 = sv ** 2
        s2min = s2[:, -1:]
        w = np.where(s2 > 0, s2min / np.where(s2 > 0, s2, 1.0), 1.0)
        coef = w * np.einsum("nkj,nj->nk", vt, m)           # (n, 3) in the V basis
        n = np.einsum("nkj,nk->nj", vt, coef)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(norm > 0, norm, 1.0)
    # Orientation d = nᵀX > 0. A plane with nᵀX ≈ 0 passes through camera 1's
    # centre: it is seen edge-on there and does not induce a homography.
    nX = np.einsum("nj,nj->n", n, Xv)
    ok = (norm[:, 0] > 0) & (np.abs(nX) > 1e-9 * np.linalg.norm(Xv, axis=1))
    n = n * np.where(nX < 0, -1.0, 1.0)[:, None]
    n[~ok] = np.nan
    out[valid] = n
    return out


def normal_from_homography(H, K1, K2, R, t):
    """Plane ``nᵀ X1 = d`` inducing H for a known relative pose.

    ``K2⁻¹ H K1 = λ (R + t nᵀ/d)`` for an unknown scale λ. With ``w = n/d``
    and ``μ = λ w`` the relation ``K2⁻¹ H K1 = λ R + t μᵀ`` is linear in the
    four unknowns ``(λ, μ)``: nine equations solved in least squares (exact
    for a plane-induced H). Then ``w = μ/λ``, ``d = 1/‖w‖``, ``n = w/‖w‖``.

    Parameters
    ----------
    H : (3, 3) homography, ``x2 ≃ H x1``, any scale.
    K1, K2 : (3, 3); R : (3, 3); t : (3,) with ``X2 = R X1 + t``.

    Returns
    -------
    n : (3,) unit normal, d : float > 0 (in the units of t).

    Raises
    ------
    InputError
        Bad shapes or values.
    DegenerateConfigurationError
        ``t = 0`` (no parallax: H does not depend on the plane), H not
        compatible with the pose (λ ≈ 0, e.g. a rank-one H), or a plane at
        infinity (``n/d ≈ 0``).
    """
    H = as_array(H, (3, 3), "H")
    K1 = as_array(K1, (3, 3), "K1")
    K2 = as_array(K2, (3, 3), "K2")
    R = as_array(R, (3, 3), "R")
    t = as_array(t, (3,), "t")
    tn = np.linalg.norm(t)
    if tn <= 1e-12:
        raise DegenerateConfigurationError("t = 0: a pure rotation does not determine the plane")
    Hn = np.linalg.solve(K2, H @ K1)
    Hn = Hn / np.linalg.norm(Hn)
    # vec(λ R + t μᵀ) = [vec R | vec(t e1ᵀ) | vec(t e2ᵀ) | vec(t e3ᵀ)] (λ, μ).
    B = np.empty((9, 4))
    B[:, 0] = R.ravel()
    for k in range(3):
        B[:, k + 1] = np.outer(t, np.eye(3)[k]).ravel()
    z, *_ = np.linalg.lstsq(B, Hn.ravel(), rcond=None)
    lam, mu = z[0], z[1:]
    if abs(lam) <= 1e-9:
        raise DegenerateConfigurationError(
            "H is not of the form λ(R + t nᵀ/d) for this pose (λ ≈ 0)")
    w = mu / lam
    if np.linalg.norm(w) * tn <= 1e-12:
        raise DegenerateConfigurationError("the plane is at infinity (H = K2 R K1⁻¹)")
    d = 1.0 / np.linalg.norm(w)
    return w * d, float(d)


#: Central-difference step of :func:`normal_covariance`, in units of the σ of
#: each principal axis of the covariance.
NORMAL_DIFF_STEP = 1e-3


def normal_covariance(H, cov, K1, K2, R, t, step: float = NORMAL_DIFF_STEP):
    """First-order covariance of the normal of :func:`normal_from_homography`.

    The map ``u ↦ n`` (``u = vec H/‖H‖_F``) is linearised by central
    differences along the principal axes of ``cov``. The entries of a pixel
    H differ in scale by orders of magnitude, so the axes are those of the
    correlation matrix: ``cov = D C D`` (``D = diag √cov_ii``),
    ``C = Σ_k λ_k c_k c_kᵀ``, ``g_k = √λ_k D c_k``; then
    ``∂n/∂g_k ≈ (n(u + ε g_k) − n(u − ε g_k)) / 2ε`` (ε = ``step``, a fraction
    of one σ along the axis) and ``Σ_n = Σ_k (∂n/∂g_k)(∂n/∂g_k)ᵀ``: at most 18
    evaluations of ``n``, no derivative of the least squares by hand. K1, K2,
    R, t are taken as exact. Σ_n is tangent to the sphere at n (rank ≤ 2).

    Parameters
    ----------
    H : (3, 3) homography, any scale (the estimate).
    cov : (9, 9) covariance of ``u = vec(H)/‖H‖_F`` (sign with ``u[8] ≥ 0``; the
        map is even in u, so the sign convention does not matter).
    K1, K2, R, t : as :func:`normal_from_homography`.
    step : ε, in σ along each axis.

    Returns
    -------
    n : (3,) unit normal, d : float, cov_n : (3, 3).

    Raises
    ------
    InputError, DegenerateConfigurationError
        As :func:`normal_from_homography` (at H or a perturbed H).
    """
    cov = as_array(cov, (9, 9), "cov")
    u = as_array(H, (3, 3), "H").ravel()
    u = u / np.linalg.norm(u)
    n0, d = normal_from_homography(u.reshape(3, 3), K1, K2, R, t)
    cov_n = np.zeros((3, 3))
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    live = sd > 0
    if not np.any(live):
        return n0, d, cov_n
    D = sd[live]
    C = cov[np.ix_(live, live)] / np.outer(D, D)
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    for lam, c in zip(w, V.T):
        if not lam > 1e-12 * w[-1]:
            continue
        g = np.zeros(9)
        g[live] = np.sqrt(lam) * D * c
        eps = max(step, 1e-10 / np.linalg.norm(g))
        plus = normal_from_homography((u + eps * g).reshape(3, 3), K1, K2, R, t)[0]
        minus = normal_from_homography((u - eps * g).reshape(3, 3), K1, K2, R, t)[0]
        dn = (plus - minus) / (2.0 * eps)
        cov_n += np.outer(dn, dn)
    return n0, d, cov_n


def normal_sigma_deg(cov_n) -> float:
    """The RMS angular σ of a normal in degrees: ``√trace(Σ_n)`` (Σ_n tangent to
    the sphere, radians²), the expected RMS of the angle to the true normal."""
    return float(np.degrees(np.sqrt(max(float(np.trace(np.asarray(cov_n))), 0.0))))


def angle_between(n1, n2) -> np.ndarray:
    """Angle between directions (signs matter: n and −n are π apart).

    Computed as ``atan2(‖n1 × n2‖, n1 · n2)``, accurate at small and large
    angles; the inputs need not be unit vectors.

    Parameters
    ----------
    n1, n2 : (..., 3) float, broadcast against each other.

    Returns
    -------
    (...,) float64 angles in radians, in [0, π].
    """
    n1 = np.asarray(n1, dtype=np.float64)
    n2 = np.asarray(n2, dtype=np.float64)
    c = np.linalg.norm(np.cross(n1, n2), axis=-1)
    return np.arctan2(c, np.sum(n1 * n2, axis=-1))


def _sphere_median(V, w, m, max_iter, tol):
    """Intrinsic Weiszfeld iterations from m (see :func:`robust_mean_normal`)."""
    for _ in range(max_iter):
        c = np.clip(V @ m, -1.0, 1.0)
        theta = np.arccos(c)
        sin = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        # log_m(n) = θ (n − cos θ m)/sin θ; θ/sin θ → 1 as θ → 0.
        ratio = np.where(sin > 1e-12, theta / np.maximum(sin, 1e-300), 1.0)
        logs = (V - c[:, None] * m) * ratio[:, None]
        wt = w / np.maximum(theta, 1e-12)
        step = (wt @ logs) / wt.sum()
        ls = np.linalg.norm(step)
        if ls < tol:
            break
        m = np.cos(ls) * m + np.sin(ls) * step / ls
        m /= np.linalg.norm(m)
    return m


def _weighted_median(values, w):
    order = np.argsort(values)
    cw = np.cumsum(w[order])
    return float(values[order][np.searchsorted(cw, 0.5 * cw[-1])])


#: Tukey biweight tuning constant (95 % efficiency for Gaussian residuals).
TUKEY_C = 4.685


def robust_mean_normal(normals, weights=None, max_iter: int = 100, tol: float = 1e-12):
    """Robust mean of unit normals on the sphere (median start, Tukey M-estimate).

    1. Weighted geometric median by the intrinsic Weiszfeld iteration
       (Fletcher, Venkatasubramanian & Joshi, "The geometric median on
       Riemannian manifolds", NeuroImage 2009): at the estimate m each normal
       is mapped to the tangent plane by the log map (a vector of length θ_i,
       its angle to m) and m moves by the exp map along
       ``Σ (w_i/θ_i) log_m(n_i) / Σ (w_i/θ_i)``; it minimises ``Σ w_i θ_i``
       (breakdown point 1/2).
    2. From there, iteratively reweighted means with Tukey's biweight on θ_i,
       scale ``1.4826 · median θ`` (a robust σ of the angles): outliers get
       weight zero, inliers nearly the mean's efficiency, which removes the
       median's residual pull towards a group of outliers.

    Normals are directions, not axes: n and −n differ (see the module's
    orientation convention).

    Parameters
    ----------
    normals : (N, 3); rows are normalized, non-finite or zero rows ignored.
    weights : (N,) non-negative, optional (default all 1).
    max_iter, tol : iteration limits of each stage (tol in radians).

    Returns
    -------
    n : (3,) unit robust mean normal.
    spread : float — weighted median of the angles θ_i to n, in radians.

    Raises
    ------
    InputError
        No usable normal, bad shapes, negative weights.
    """
    V = np.asarray(normals, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(f"normals must have shape (N, 3), got {V.shape}")
    w = np.ones(len(V)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(V),):
        raise InputError(f"weights must have shape ({len(V)},), got {w.shape}")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise InputError("weights must be finite and non-negative")
    norm = np.linalg.norm(V, axis=1)
    keep = np.all(np.isfinite(V), axis=1) & (norm > 0) & (w > 0)
    if not np.any(keep):
        raise InputError("no finite, non-zero normal with positive weight")
    V, w = V[keep] / norm[keep, None], w[keep]
    s = w @ V
    if np.linalg.norm(s) > 1e-9 * w.sum():
        m = s / np.linalg.norm(s)
    else:   # symmetric configuration: start from the best data point
        m = V[np.argmax(V @ s)]
    m = _sphere_median(V, w, m, max_iter, tol)
    sigma = 1.4826 * _weighted_median(angle_between(V, m[None, :]), w)
    if sigma > 0:
        for _ in range(max_iter):
            r = angle_between(V, m[None, :]) / (TUKEY_C * sigma)
            wt = w * np.where(r < 1.0, (1.0 - r * r) ** 2, 0.0)
            # For the small angles of inliers the normalized weighted mean is
            # the Fréchet mean to O(θ³).
            new = wt @ V
            new /= np.linalg.norm(new)
            done = angle_between(new, m) < tol
            m = new
            if done:
                break
    return m, _weighted_median(angle_between(V, m[None, :]), w)
