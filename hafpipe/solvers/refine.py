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

Two minimisers of that one cost: :func:`refine_homography`
(``scipy.optimize.least_squares``, the reference, used by
:func:`hafpipe.estimate_homography`) and :func:`lm_refine` (the same
Levenberg–Marquardt with an analytic Jacobian and no scipy overhead, used in
RANSAC's final fit; tests pin the two to each other).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from ..geometry import affine_from_homography, apply_homography
from ..scratch import scratch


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


# --------------------------------------------------------------------------
# Levenberg–Marquardt with an analytic Jacobian
# --------------------------------------------------------------------------
def _terms(H, X, x2, A, pw, aw, r=None, J=None):
    """Weighted residuals r (n, R) and their Jacobian J (n, R, 9) w.r.t. vec(H).

    The cost of :mod:`hafpipe.solvers.refine` (R = 2 point + 4 affine terms
    per correspondence). With ``q = H x``, ``s = q3``, ``p = (q1, q2)/s``:
    ``∂p_r/∂h_r = x/s``, ``∂p_r/∂h_3 = −p_r x/s``, and for the Jacobian entry
    ``a_rc = (h_rc − h_3c p_r)/s`` (eqs. 9–13)::

        ∂a_rc/∂h_r  = −h_3c x/s² + e_c/s
        ∂a_rc/∂h_3  = (h_3c p_r/s − a_rc) x/s − p_r e_c/s

    ``r``, ``J``: optional output buffers; only the structurally non-zero
    entries of ``J`` are written, so a buffer must start zeroed (and keeps
    its zeros from call to call).
    """
    n = X.shape[0]
    R = 2 if A is None else 6
    if r is None:
        r, J = np.empty((n, R)), np.zeros((n, R, 9))
    q = X @ H.T
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv_s = 1.0 / q[:, 2]
        p = q[:, :2] * inv_s[:, None]                      # (n, 2) mapped points
        Xs = X * inv_s[:, None]                            # x / s
        np.subtract(p, x2, out=r[:, :2])
        r[:, :2] *= pw[:, None]
        Xw = Xs * pw[:, None]
        for k in range(2):
            J[:, k, 3 * k:3 * k + 3] = Xw
            np.multiply(-p[:, k:k + 1], Xw, out=J[:, k, 6:9])
        if A is not None:
            for k, (rr, c) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
                a = (H[rr, c] - H[2, c] * p[:, rr]) * inv_s
                r[:, 2 + k] = (a - A[:, rr, c]) * aw
                Jk = J[:, 2 + k]
                f = aw * inv_s
                np.multiply((-H[2, c] * f)[:, None], Xs, out=Jk[:, 3 * rr:3 * rr + 3])
                Jk[:, 3 * rr + c] += f
                np.multiply(((H[2, c] * p[:, rr] * inv_s - a) * aw)[:, None], Xs,
                            out=Jk[:, 6:9])
                Jk[:, 6 + c] -= p[:, rr] * f
    bad = ~np.isfinite(r)
    if bad.any():  # as in refine._residuals: a point at infinity costs 1e6
        r[bad] = 1e6
        J[bad] = 0.0
    return r, J


def _broadcast_weights(n, A, point_weight, affine_weight):
    pw = np.broadcast_to(np.asarray(point_weight, dtype=np.float64), (n,))
    aw = None if A is None else np.broadcast_to(
        np.asarray(1.0 if affine_weight is None else affine_weight, dtype=np.float64), (n,))
    return pw, aw


def _chart(H0, basis):
    """(base (9,), P (9, p)): vec(H) = base + P x is the parametrisation at ``H0``
    (an 8-dof chart orthogonal to it, or ``H = M + e2 vᵀ`` with ``basis``)."""
    if basis is None:
        h0 = H0.ravel() / np.linalg.norm(H0)
        return h0, np.linalg.svd(h0[None, :])[2][1:].T    # (9, 8) ⟂ h0
    M, e = basis
    E = np.kron(e[:, None], np.eye(3))                    # vec(e vᵀ) = E v
    G = np.concatenate([H0.reshape(9, 1), -E], axis=1)
    v0 = np.linalg.lstsq(G, M.reshape(9), rcond=None)[0][1:]
    return M.reshape(9) + E @ v0, E


def variance_factors(H, x1, x2, A, basis=None, point_weight=1.0, affine_weight=None):
    """Variance-component factors of the point and affine terms at ``H``.

    For the weighted cost of this module linearised at ``H`` (ideally its
    minimiser), each group g (point terms, affine terms) gets

        f_g = Σ_{i∈g} r_i² / Σ_{i∈g} (1 − h_ii),

    with ``r`` the weighted residuals and ``h_ii`` the diagonal of the hat
    matrix ``J (JᵀJ)⁻¹ Jᵀ`` of the weighted Jacobian (Förstner 1979's
    estimate of the variance factors: ``1 − h_ii`` is the redundancy of a
    term, so the few-correspondence case is not biased by the fit absorbing
    part of the noise). ``f_g = 1`` when the weights are right; the noise of
    group g is √f_g times the assumed one.

    Returns
    -------
    (f_point, f_affine) : floats; ``f_affine`` None without affines; either
    None when its group has (almost) no redundancy.
    """
    n = x1.shape[0]
    pw, aw = _broadcast_weights(n, A, point_weight, affine_weight)
    X = np.column_stack([x1, np.ones(n)])
    r, J = _terms(H / np.linalg.norm(H), X, x2, A, pw, aw)
    _, P = _chart(H, basis)
    R = r.shape[1]
    Jp = (J.reshape(-1, 9) @ P)                           # (n·R, p)
    try:
        N_inv = np.linalg.pinv(Jp.T @ Jp)
    except np.linalg.LinAlgError:
        return None, None
    h = np.einsum("ij,jk,ik->i", Jp, N_inv, Jp).reshape(n, R)
    live = np.ones((n, R), bool)
    live[:, :2] = (pw > 0)[:, None]
    if R > 2:
        live[:, 2:] = (aw > 0)[:, None]
    red = np.where(live, 1.0 - h, 0.0)
    r2 = np.where(live, r ** 2, 0.0)

    def factor(cols):
        rd = red[:, cols].sum()
        return float(r2[:, cols].sum() / rd) if rd > 0.5 else None
    return factor(slice(0, 2)), (factor(slice(2, R)) if R > 2 else None)


def lm_refine(H0, x1, x2, A=None, basis=None, point_weight=1.0, affine_weight=None,
              max_iterations=30, rtol=1e-10):
    """Levenberg–Marquardt on the cost of :func:`hafpipe.solvers.refine_homography`.

    Same cost, parametrisation (an 8-dof chart orthogonal to ``H0``, or
    ``H = M + e2 vᵀ`` with ``basis``) and contract (returns ``H0`` unless
    the cost drops) as ``refine_homography``, with an analytic Jacobian and
    no scipy overhead: a few iterations on hundreds of ACs take about a
    millisecond instead of several.

    Parameters
    ----------
    H0 : (3, 3); x1, x2 : (n, 2); A : (n, 2, 2) or None.
    basis : (M, e2) or None.
    point_weight, affine_weight : scalar or (n,) — 1/σ of each term.
    max_iterations : int
    rtol : converged when the decrease a Gauss–Newton step predicts (from
        the current Jacobian) is below ``rtol·cost``.

    Returns
    -------
    H : (3, 3)
    """
    n = x1.shape[0]
    X = np.column_stack([x1, np.ones(n)])
    pw, aw = _broadcast_weights(n, A, point_weight, affine_weight)
    base, P = _chart(H0, basis)
    R = 2 if A is None else 6
    r = scratch.get("lm_r", (n, R))
    J = scratch.get("lm_J", (n, R, 9))
    J[...] = 0.0

    Jm, rv = J.reshape(-1, 9), r.reshape(-1)

    def evaluate(x):
        _terms((base + P @ x).reshape(3, 3), X, x2, A, pw, aw, r, J)
        # normal equations in h (9×9), then in the parameters: Pᵀ JᵀJ P, Pᵀ Jᵀr
        return float(rv @ rv), P.T @ (Jm.T @ Jm) @ P, P.T @ (Jm.T @ rv)

    x = np.zeros(P.shape[1])
    cost0, JtJ, g = evaluate(x)
    if not np.isfinite(cost0):
        return H0
    cost, lam = cost0, 1e-3
    for _ in range(max_iterations):
        D = np.diag(np.maximum(np.diag(JtJ), 1e-12 * max(1.0, JtJ.trace())))
        try:
            step = np.linalg.solve(JtJ + lam * D, -g)
        except np.linalg.LinAlgError:
            break
        # decrease the quadratic model predicts for this step
        predicted = -(g @ step) - 0.5 * (step @ JtJ @ step)
        if not predicted > rtol * cost:
            break
        c_new, JtJ_new, g_new = evaluate(x + step)
        if np.isfinite(c_new) and c_new < cost:
            x, cost, JtJ, g = x + step, c_new, JtJ_new, g_new
            lam = max(lam / 10.0, 1e-12)
        else:
            lam *= 10.0
            if lam > 1e8:
                break
    if not cost < cost0:
        return H0
    H = (base + P @ x).reshape(3, 3)
    return H if np.all(np.isfinite(H)) else H0
