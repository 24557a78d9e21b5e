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

from ..geometry import affine_from_homography, apply_homography
from ..scratch import scratch
from . import kernels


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

    from scipy.optimize import least_squares  # here: scipy.optimize costs ≈ 0.5 s to import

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
    _, P = _chart(H, basis)
    if kernels.use_kernels():
        x2k, Ak, has_A, pwk, awk = _kernel_args(x2, A, pw, aw)
        cost, N, _, r2p, Np, _ = kernels.normal_equations(
            _c(H / np.linalg.norm(H)), X, x2k, Ak, has_A, pwk, awk, _c(P), True)
        return _factors(r2p, cost, Np, N, pw, aw)
    r, J = _terms(H / np.linalg.norm(H), X, x2, A, pw, aw)
    Jp = J[:, :2].reshape(-1, 9) @ P
    Jall = J.reshape(-1, 9) @ P
    return _factors(float(np.sum(r[:, :2] ** 2)), float(np.sum(r ** 2)), Jp.T @ Jp,
                    Jall.T @ Jall, pw, aw)


def _factors(r2_point, r2_all, N_point, N, pw, aw):
    """Variance factors from the group sums (see :func:`variance_factors`).

    The redundancy of a group is its number of live terms minus its share of
    the fit, ``Σ_{i∈g} h_ii = trace(N⁻¹ N_g)`` (N the normal matrix in the
    parameters, N_g its part from group g), so no per-term hat values are needed.
    """
    try:
        N_inv = np.linalg.pinv(N)
    except np.linalg.LinAlgError:
        return None, None
    share_point = float(np.trace(N_inv @ N_point))
    share_all = float(np.trace(N_inv @ N))
    m_point = 2.0 * np.count_nonzero(pw > 0)
    red_point = m_point - share_point
    f_point = r2_point / red_point if red_point > 0.5 else None
    if aw is None:
        return f_point, None
    red_aff = 4.0 * np.count_nonzero(aw > 0) - (share_all - share_point)
    f_aff = (r2_all - r2_point) / red_aff if red_aff > 0.5 else None
    return f_point, f_aff


def lm_refine(H0, x1, x2, A=None, basis=None, point_weight=1.0, affine_weight=None,
              max_iterations=30, rtol=1e-10, factors=False):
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
    factors : also return the :func:`variance_factors` at the result, from
        the Jacobian LM has already computed there.

    Returns
    -------
    H : (3, 3), or (H, (f_point, f_affine)) with ``factors``
    """
    n = x1.shape[0]
    X = np.column_stack([x1, np.ones(n)])
    pw, aw = _broadcast_weights(n, A, point_weight, affine_weight)
    base, P = _chart(H0, basis)
    if kernels.use_kernels():
        return _lm_compiled(H0, X, x2, A, pw, aw, base, P, max_iterations, rtol, factors)
    R = 2 if A is None else 6
    r = scratch.get("lm_r", (n, R))
    J = scratch.get("lm_J", (n, R, 9))
    J[...] = 0.0

    Jm, rv = J.reshape(-1, 9), r.reshape(-1)

    def evaluate(x):
        _terms((base + P @ x).reshape(3, 3), X, x2, A, pw, aw, r, J)
        # normal equations in h (9×9), then in the parameters: Pᵀ JᵀJ P, Pᵀ Jᵀr
        out = (float(rv @ rv), P.T @ (Jm.T @ Jm) @ P, P.T @ (Jm.T @ rv))
        if factors:   # the point terms' own sums, for the variance factors
            Jpt = J[:, :2].reshape(-1, 9)          # a copy: J[:, :2] is not contiguous
            out += (float(np.sum(r[:, :2] ** 2)), P.T @ (Jpt.T @ Jpt) @ P)
        return out

    def result(x, state):
        H = (base + P @ x).reshape(3, 3)
        if not factors:
            return H
        cost, JtJ, _, r2_point, N_point = state
        return H, _factors(r2_point, cost, N_point, JtJ, pw, aw)

    x = np.zeros(P.shape[1])
    state = evaluate(x)
    cost0, JtJ, g = state[:3]
    if not np.isfinite(cost0):
        return (H0, (None, None)) if factors else H0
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
        new = evaluate(x + step)
        if np.isfinite(new[0]) and new[0] < cost:
            x, state = x + step, new
            cost, JtJ, g = state[:3]
            lam = max(lam / 10.0, 1e-12)
        else:
            lam *= 10.0
            if lam > 1e8:
                break
    if not cost < cost0 or not np.all(np.isfinite(base + P @ x)):
        # no improvement (or a non-finite step): H0, with its own factors
        if not factors:
            return H0
        x0 = np.zeros(P.shape[1])
        return H0, result(x0, state if not np.any(x) else evaluate(x0))[1]
    return result(x, state)


def _kernel_args(x2, A, pw, aw):
    """The arrays of a kernel call: C-contiguous, writable float64 (numba
    compiles one variant per layout; read-only or broadcast views would add
    variants), with placeholders for the affine ones when ``A`` is None."""
    x2, pw = _c(x2), _c(pw)
    if A is None:
        return x2, np.zeros((1, 2, 2)), False, pw, pw
    return x2, _c(A), True, pw, _c(aw)


def _c(a):
    a = np.ascontiguousarray(a, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _lm_compiled(H0, X, x2, A, pw, aw, base, P, max_iterations, rtol, factors):
    """:func:`lm_refine` by :func:`hafpipe.solvers.kernels.lm_loop` (same results)."""
    x2k, Ak, has_A, pwk, awk = _kernel_args(x2, A, pw, aw)
    Pk = _c(P)
    x, cost0, cost, N, r2p, Np, status = kernels.lm_loop(
        _c(base), Pk, X, x2k, Ak, has_A, pwk, awk, int(max_iterations), float(rtol),
        bool(factors))
    if status == 1:
        return (H0, (None, None)) if factors else H0
    h = base + P @ x
    if not cost < cost0 or not np.all(np.isfinite(h)):
        if not factors:
            return H0
        if np.any(x):   # the sums at the start, not at the rejected x
            cost, N, _, r2p, Np, _ = kernels.normal_equations(
                _c(base).reshape(3, 3), X, x2k, Ak, has_A, pwk, awk, Pk, True)
        return H0, _factors(r2p, cost, Np, N, pw, aw)
    H = h.reshape(3, 3)
    if not factors:
        return H
    return H, _factors(r2p, cost, Np, N, pw, aw)
