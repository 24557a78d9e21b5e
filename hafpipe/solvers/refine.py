"""Levenberg–Marquardt refinement of a homography (the paper's section 2.4).

The cost minimised is a weighted geometric error, the same for every method:

    Σ_i ‖H(x1_i) − x2_i‖² / σ_p²                      (point transfer error)
  + Σ_i ‖A(H, x1_i) − A_i‖_F² / σ_a,i²                (affine residual, HA/HAF)

where ``H(x)`` is the mapped point and ``A(H, x)`` the Jacobian of H at x
(eqs. 9–13). ``σ_p`` is the point noise (same units as the coordinates) and
``σ_a,i`` the noise of one entry of the i-th affine. DLT and 3PT use only the
first sum. For the F-constrained methods (3PT, HAF) the parameters are the
three entries of ``v`` in ``H = M + e2 vᵀ``, so the result stays compatible
with F; otherwise H has 8 degrees of freedom (a local chart orthogonal to the
starting matrix, which fixes the projective scale).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from ..geometry import affine_from_homography, apply_homography


def _residuals(H, x1, x2, A, point_w, affine_w):
    r = [((apply_homography(H, x1) - x2) * point_w[:, None]).ravel()]
    if A is not None:
        r.append(((affine_from_homography(H, x1) - A) * affine_w[:, None, None]).ravel())
    out = np.concatenate(r)
    return np.where(np.isfinite(out), out, 1e6)


def refine_homography(H0, x1, x2, A=None, basis=None, point_weight=1.0,
                      affine_weight=None, max_nfev=100):
    """Refine ``H0`` by LM on the weighted geometric cost above.

    Parameters
    ----------
    H0 : (3, 3) starting homography (x2 ≃ H0 x1).
    x1, x2 : (N, 2); A : (N, 2, 2) or None.
    basis : (M, e2) to keep H compatible with F (3PT, HAF), or None.
    point_weight : scalar or (N,) — 1/σ_p.
    affine_weight : scalar or (N,) — 1/σ_a,i; ignored when A is None.

    Returns
    -------
    H : (3, 3), the refined matrix, or ``H0`` if refinement did not lower
    the cost.
    """
    n = x1.shape[0]
    pw = np.broadcast_to(np.asarray(point_weight, dtype=np.float64), (n,))
    aw = None if A is None else np.broadcast_to(
        np.asarray(1.0 if affine_weight is None else affine_weight, dtype=np.float64), (n,))

    if basis is None:
        h0 = H0.ravel() / np.linalg.norm(H0)
        chart = np.linalg.svd(h0[None, :])[2][1:]  # (8, 9) orthonormal, ⟂ h0

        def model(p):
            return (h0 + p @ chart).reshape(3, 3)

        p0 = np.zeros(8)
    else:
        M, e = basis
        # Recover v0 with λ H0 = M + e v0ᵀ (linear in λ and v0).
        E = np.kron(e[:, None], np.eye(3))  # (9, 3): vec(e vᵀ) = E v
        G = np.concatenate([H0.reshape(9, 1), -E], axis=1)
        sol = np.linalg.lstsq(G, M.reshape(9), rcond=None)[0]
        p0 = sol[1:]

        def model(v):
            return M + np.outer(e, v)

    def fun(p):
        return _residuals(model(p), x1, x2, A, pw, aw)

    r0 = fun(p0)
    m = r0.size
    method = "lm" if m >= p0.size else "trf"
    try:
        res = least_squares(fun, p0, method=method, max_nfev=max_nfev * (p0.size + 1),
                            x_scale="jac")
    except (ValueError, np.linalg.LinAlgError):
        return H0
    if not np.all(np.isfinite(res.x)) or res.cost > 0.5 * float(r0 @ r0):
        return H0
    H = model(res.x)
    return H if np.all(np.isfinite(H)) else H0
