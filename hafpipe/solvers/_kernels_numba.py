"""The numba kernels behind :mod:`hafpipe.solvers.kernels` (imported on first use;
see that module for what they compute and how they are switched)."""
from __future__ import annotations

import numpy as np
from numba import njit

from ._linear import QR_FIRST_ROWS, RANK_TOL

_BIG = 1e6          # the residual of a point mapped to infinity (refine._residuals)

_JIT = dict(cache=True, nogil=True, error_model="numpy")


# --------------------------------------------------------------------------
# normal equations of the weighted geometric cost
# --------------------------------------------------------------------------
@njit(**_JIT)
def _accumulate(H, X, x2, A, has_A, pw, aw, M, b, Mp, want_point):
    """Σ over terms of j jᵀ (M, 9×9), j r (b, 9); the point terms' Σ j jᵀ in Mp.

    Returns (cost, r2_point, max |r|) with non-finite residuals counted as
    ``_BIG`` and their Jacobian rows as zero (as :func:`refine._terms`);
    max |r| is inf when a residual was non-finite.
    """
    n = X.shape[0]
    for i in range(9):
        b[i] = 0.0
        for j in range(9):
            M[i, j] = 0.0
            Mp[i, j] = 0.0
    cost = 0.0
    r2p = 0.0
    rmax = 0.0
    val = np.empty(6)
    b_unused = np.zeros(9)
    for t in range(n):
        x0, x1_, x2_ = X[t, 0], X[t, 1], X[t, 2]
        q0 = H[0, 0] * x0 + H[0, 1] * x1_ + H[0, 2] * x2_
        q1 = H[1, 0] * x0 + H[1, 1] * x1_ + H[1, 2] * x2_
        q2 = H[2, 0] * x0 + H[2, 1] * x1_ + H[2, 2] * x2_
        inv_s = 1.0 / q2
        p0 = q0 * inv_s
        p1 = q1 * inv_s
        xs0, xs1, xs2 = x0 * inv_s, x1_ * inv_s, x2_ * inv_s
        w = pw[t]
        R = 6 if has_A else 2
        for k in range(R):
            if k < 2:
                pk = p0 if k == 0 else p1
                r = (pk - x2[t, k]) * w
                base = 3 * k
                val[0] = xs0 * w
                val[1] = xs1 * w
                val[2] = xs2 * w
                val[3] = -pk * val[0]
                val[4] = -pk * val[1]
                val[5] = -pk * val[2]
            else:
                kk = k - 2
                rr = kk // 2
                c = kk % 2
                prr = p0 if rr == 0 else p1
                h3c = H[2, c]
                a = (H[rr, c] - h3c * prr) * inv_s
                wa = aw[t]
                r = (a - A[t, rr, c]) * wa
                f = wa * inv_s
                base = 3 * rr
                val[0] = -h3c * f * xs0
                val[1] = -h3c * f * xs1
                val[2] = -h3c * f * xs2
                val[c] += f
                g = (h3c * prr * inv_s - a) * wa
                val[3] = g * xs0
                val[4] = g * xs1
                val[5] = g * xs2
                val[3 + c] -= prr * f
            if not np.isfinite(r):
                cost += _BIG * _BIG
                if k < 2:
                    r2p += _BIG * _BIG
                rmax = np.inf
                continue
            ar = abs(r)
            if ar > rmax:
                rmax = ar
            cost += r * r
            _add_term(M, b, base, val, r)
            if k < 2:
                r2p += r * r
                if want_point:
                    _add_term(Mp, b_unused, base, val, 0.0)
    # only the upper triangle was accumulated (row ≤ column): mirror it
    for i in range(9):
        for j in range(i):
            M[i, j] = M[j, i]
            Mp[i, j] = Mp[j, i]
    return cost, r2p, rmax


@njit(**_JIT)
def _add_term(M, b, base, val, r):
    """M += j jᵀ (upper triangle), b += j r for the term whose Jacobian row j has
    ``val[0:3]`` at columns base..base+2 and ``val[3:6]`` at columns 6..8."""
    for u in range(3):
        vu = val[u]
        b[base + u] += vu * r
        b[6 + u] += val[3 + u] * r
        for v in range(u, 3):
            M[base + u, base + v] += vu * val[v]
            M[6 + u, 6 + v] += val[3 + u] * val[3 + v]
        for v in range(3):
            M[base + u, 6 + v] += vu * val[3 + v]


@njit(**_JIT)
def _project(P, M, out):
    """out = Pᵀ M P (p × p)."""
    p = P.shape[1]
    tmp = np.zeros((9, p))
    for i in range(9):
        for j in range(p):
            s = 0.0
            for k in range(9):
                s += M[i, k] * P[k, j]
            tmp[i, j] = s
    for i in range(p):
        for j in range(p):
            s = 0.0
            for k in range(9):
                s += P[k, i] * tmp[k, j]
            out[i, j] = s


@njit(**_JIT)
def _project_vec(P, b, out):
    p = P.shape[1]
    for i in range(p):
        s = 0.0
        for k in range(9):
            s += P[k, i] * b[k]
        out[i] = s


@njit(**_JIT)
def _normal_at(x, base, P, X, x2, A, has_A, pw, aw, want_point, N, g, Np, M, b, Mp, H):
    """The normal equations at parameters x (vec H = base + P x) into N, g, Np."""
    p = P.shape[1]
    for i in range(9):
        s = base[i]
        for j in range(p):
            s += P[i, j] * x[j]
        H[i // 3, i % 3] = s
    cost, r2p, rmax = _accumulate(H, X, x2, A, has_A, pw, aw, M, b, Mp, want_point)
    _project(P, M, N)
    _project_vec(P, b, g)
    if want_point:
        _project(P, Mp, Np)
    return cost, r2p, rmax


@njit(**_JIT)
def normal_equations(H, X, x2, A, has_A, pw, aw, P, want_point):
    """(cost, N = PᵀJᵀJP, g = PᵀJᵀr, r2_point, N_point, max |r|) at ``H``.

    ``X`` (n, 3) homogeneous image-1 points, ``x2`` (n, 2), ``A`` (n, 2, 2)
    (any (n, 2, 2) array when ``has_A`` is False), ``pw``, ``aw`` (n,)
    weights, ``P`` (9, p) the parametrisation's directions. ``N_point`` is
    zero unless ``want_point``.
    """
    p = P.shape[1]
    M = np.empty((9, 9))
    Mp = np.empty((9, 9))
    b = np.empty(9)
    N = np.empty((p, p))
    Np = np.zeros((p, p))
    g = np.empty(p)
    cost, r2p, rmax = _accumulate(H, X, x2, A, has_A, pw, aw, M, b, Mp, want_point)
    _project(P, M, N)
    _project_vec(P, b, g)
    if want_point:
        _project(P, Mp, Np)
    return cost, N, g, r2p, Np, rmax


@njit(**_JIT)
def _lu_solve(Mat, rhs, out):
    """Solve Mat out = rhs by LU with partial pivoting (LAPACK gesv's algorithm).
    False when a pivot is exactly zero (numpy raises LinAlgError there)."""
    p = Mat.shape[0]
    a = Mat.copy()
    y = rhs.copy()
    for k in range(p):
        piv = k
        best = abs(a[k, k])
        for i in range(k + 1, p):
            v = abs(a[i, k])
            if v > best:
                best = v
                piv = i
        if a[piv, k] == 0.0:
            return False
        if piv != k:
            for j in range(p):
                tmp = a[k, j]
                a[k, j] = a[piv, j]
                a[piv, j] = tmp
            tmp = y[k]
            y[k] = y[piv]
            y[piv] = tmp
        for i in range(k + 1, p):
            f = a[i, k] / a[k, k]
            a[i, k] = f
            for j in range(k + 1, p):
                a[i, j] -= f * a[k, j]
            y[i] -= f * y[k]
    for i in range(p - 1, -1, -1):
        s = y[i]
        for j in range(i + 1, p):
            s -= a[i, j] * out[j]
        out[i] = s / a[i, i]
    return True


@njit(**_JIT)
def lm_loop(base, P, X, x2, A, has_A, pw, aw, max_iterations, rtol, want_point):
    """The Levenberg–Marquardt loop of :func:`hafpipe.solvers.refine.lm_refine`.

    Returns (x, cost0, cost, N, r2_point, N_point, status): the parameters
    reached (vec H = base + P x), the starting and final cost, the normal
    matrix, the point terms' sums at x (N_point zero unless
    ``want_point``), and status 0 (done), 1 (non-finite starting cost).
    """
    p = P.shape[1]
    M = np.empty((9, 9))
    Mp = np.empty((9, 9))
    b = np.empty(9)
    H = np.empty((3, 3))
    x = np.zeros(p)
    N = np.empty((p, p))
    Np = np.zeros((p, p))
    g = np.empty(p)
    N2 = np.empty((p, p))
    Np2 = np.zeros((p, p))
    g2 = np.empty(p)
    cost0, r2p, _ = _normal_at(x, base, P, X, x2, A, has_A, pw, aw, want_point,
                               N, g, Np, M, b, Mp, H)
    if not np.isfinite(cost0):
        return x, cost0, cost0, N, r2p, Np, 1
    cost = cost0
    lam = 1e-3
    step = np.empty(p)
    Ad = np.empty((p, p))
    neg_g = np.empty(p)
    xn = np.empty(p)
    for _ in range(max_iterations):
        tr = 0.0
        for i in range(p):
            tr += N[i, i]
        floor = 1e-12 * max(1.0, tr)
        for i in range(p):
            for j in range(p):
                Ad[i, j] = N[i, j]
            Ad[i, i] += lam * max(N[i, i], floor)
            neg_g[i] = -g[i]
        if not _lu_solve(Ad, neg_g, step):
            break
        gs = 0.0
        sNs = 0.0
        for i in range(p):
            gs += g[i] * step[i]
            t = 0.0
            for j in range(p):
                t += N[i, j] * step[j]
            sNs += step[i] * t
        predicted = -gs - 0.5 * sNs
        if not predicted > rtol * cost:
            break
        for i in range(p):
            xn[i] = x[i] + step[i]
        c2, r2p2, _ = _normal_at(xn, base, P, X, x2, A, has_A, pw, aw, want_point,
                                 N2, g2, Np2, M, b, Mp, H)
        if np.isfinite(c2) and c2 < cost:
            x[:] = xn
            cost = c2
            r2p = r2p2
            N[:, :] = N2
            g[:] = g2
            Np[:, :] = Np2
            lam = max(lam / 10.0, 1e-12)
        else:
            lam *= 10.0
            if lam > 1e8:
                break
    return x, cost0, cost, N, r2p, Np, 0


# --------------------------------------------------------------------------
# the variance-component σ estimate
# --------------------------------------------------------------------------
_EPS = np.finfo(np.float64).eps


@njit(**_JIT)
def _chart_k(H, has_basis, Mb, e):
    """(base (9,), P (9, p)) of :func:`hafpipe.solvers.refine._chart` (same LAPACK calls)."""
    if not has_basis:
        h = H.copy().reshape(9)
        h0 = h / np.sqrt(np.sum(h * h))
        vt = np.linalg.svd(h0.reshape(1, 9))[2]
        return h0, np.ascontiguousarray(vt[1:].T)
    E = np.zeros((9, 3))
    for i in range(3):
        for j in range(3):
            E[3 * i + j, j] = e[i]
    G = np.empty((9, 4))
    for i in range(9):
        G[i, 0] = H[i // 3, i % 3]
        for j in range(3):
            G[i, 1 + j] = -E[i, j]
    mv = Mb.copy().reshape(9)
    v0 = np.linalg.lstsq(G, mv, rcond=9 * _EPS)[0][1:]
    return mv + E @ v0, E


@njit(**_JIT)
def _factors_k(r2_point, r2_all, N_point, N, pw, aw, has_A):
    """:func:`hafpipe.solvers.refine._factors`; NaN for None."""
    N_inv = np.linalg.pinv(N)
    share_point = np.trace(N_inv @ N_point)
    share_all = np.trace(N_inv @ N)
    m_point = 2.0 * np.count_nonzero(pw > 0)
    red_point = m_point - share_point
    f_point = r2_point / red_point if red_point > 0.5 else np.nan
    if not has_A:
        return f_point, np.nan
    red_aff = 4.0 * np.count_nonzero(aw > 0) - (share_all - share_point)
    f_aff = (r2_all - r2_point) / red_aff if red_aff > 0.5 else np.nan
    return f_point, f_aff


@njit(**_JIT)
def _lm_factors(H0, has_basis, Mb, e, X, x2, A, pw, aw, max_iterations):
    """``lm_refine(H0, …, factors=True)`` with affines: (H, f_point, f_affine), NaN for None."""
    base, P = _chart_k(H0, has_basis, Mb, e)
    x, cost0, cost, N, r2p, Np, status = lm_loop(base, P, X, x2, A, True, pw, aw,
                                                 max_iterations, 1e-10, True)
    if status == 1:
        return H0, np.nan, np.nan
    h = base + P @ x
    if not cost < cost0 or not np.all(np.isfinite(h)):
        if np.any(x != 0.0):
            cost, N, _, r2p, Np, _ = normal_equations(base.copy().reshape(3, 3), X, x2, A, True,
                                                      pw, aw, P, True)
        fp, fa = _factors_k(r2p, cost, Np, N, pw, aw, True)
        return H0, fp, fa
    fp, fa = _factors_k(r2p, cost, Np, N, pw, aw, True)
    return h.reshape(3, 3), fp, fa


@njit(**_JIT)
def vce_loop(H, has_basis, Mb, e, x1, x2, A, scale, pw, unit, sigma, iterations, lo, hi,
             exact, t_dof, t_model):
    """The iteration of :meth:`hafpipe.solvers.problem.Problem.variance_component_sigma`.

    Returns (ok, H, σ_rel, ω (n,), affine scale² σ²·f_a of the last step);
    ok False where the reference returns None (no redundancy, noise-free
    data). ``scale`` (n,) the ACs' ‖A‖_F/2 (of the affine residuals).
    """
    n = x1.shape[0]
    X = np.empty((n, 3))
    for t in range(n):
        X[t, 0] = x1[t, 0]
        X[t, 1] = x1[t, 1]
        X[t, 2] = 1.0
    omega = np.ones(n)
    w = np.empty(n)
    aff_scale2 = np.nan
    for it in range(iterations):
        for t in range(n):
            w[t] = unit[t] * np.sqrt(omega[t]) / sigma
        H, fp, fa = _lm_factors(H, has_basis, Mb, e, X, x2, A, pw, w,
                                30 if it == iterations - 1 else 1)
        if np.isnan(fp) or np.isnan(fa) or not (fp > exact and fa > exact):
            return False, H, sigma, omega, aff_scale2
        aff_scale2 = sigma ** 2 * fa
        if t_model:
            r2 = affine_residuals2(H, x1, A, scale)
            for t in range(n):
                omega[t] = (t_dof + 4.0) / (t_dof + r2[t] / aff_scale2)
        sigma = min(max(sigma * np.sqrt(fa / fp), lo), hi)
    return True, H, sigma, omega, aff_scale2


# --------------------------------------------------------------------------
# scoring: transfer errors and the robust loss in one pass
# --------------------------------------------------------------------------
#: Loss kinds of :func:`score_transfer` (see :meth:`hafpipe.robust.loss.Loss.kernel_spec`).
LOSS_MSAC, LOSS_TABLE = 0, 1


@njit(**_JIT)
def _transfer2(h, X1, u2, v2, inv_k2, t):
    """The squared transfer error (px²) of point ``t`` under the normalized ``h``."""
    x, y, z = X1[0, t], X1[1, t], X1[2, t]
    w = inv_k2 / (h[2, 0] * x + h[2, 1] * y + h[2, 2] * z)
    du = (h[0, 0] * x + h[0, 1] * y + h[0, 2] * z) * w - u2[t]
    dv = (h[1, 0] * x + h[1, 1] * y + h[1, 2] * z) * w - v2[t]
    return du * du + dv * dv


@njit(**_JIT)
def _table_slot(r2, inv_t2, m):
    """The cell ``i`` of a loss table of ``m`` cells on [0, 1] that holds
    ``r2 / t2`` (< 1), and the position ``sx`` ∈ [0, 1) inside it."""
    sx = r2 * inv_t2 * m
    i = int(sx)
    if i > m - 1:
        i = m - 1
    return i, sx - i


@njit(**_JIT)
def score_transfer(models, X1, u2, v2, inv_k2, kind, t2, table, out):
    """Loss rows (B, N) into ``out`` and their sums (B,) of squared transfer errors.

    ``models`` (B, 3, 3) normalized homographies, ``X1`` (3, N) homogeneous
    image-1 points, ``u2``, ``v2`` the image-2 targets divided by k2 (as
    :meth:`hafpipe.robust.homography.HomographyEstimator.residuals`), so the
    error is in pixels. ``kind`` LOSS_MSAC: ``min(r², t2)`` (NaN → t2);
    LOSS_TABLE: ``t2 · table(r²/t2)`` below t2 (linear interpolation on the
    uniform grid of [0, 1], as ``loss._lookup``), t2 at and beyond it.
    """
    B = models.shape[0]
    n = X1.shape[1]
    m = table.shape[0] - 1
    inv_t2 = 1.0 / t2
    sums = np.empty(B)
    for bi in range(B):
        h = models[bi]
        acc = 0.0
        for t in range(n):
            r2 = _transfer2(h, X1, u2, v2, inv_k2, t)
            if kind == LOSS_MSAC:
                c = r2 if r2 < t2 else t2
            elif r2 < t2:
                i, sx = _table_slot(r2, inv_t2, m)
                lo = table[i]
                c = (lo + sx * (table[i + 1] - lo)) * t2
            else:
                c = t2
            out[bi, t] = c
            acc += c
        sums[bi] = acc
    return sums


# --------------------------------------------------------------------------
# affine residuals
# --------------------------------------------------------------------------
@njit(**_JIT)
def affine_residuals2(H, x1, A, scale):
    """Σ_rc ((A(H, x1_i) − A_i)_rc / scale_i)² (n,) — ``Problem._affine_residuals2``."""
    n = x1.shape[0]
    out = np.empty(n)
    for t in range(n):
        u, v = x1[t, 0], x1[t, 1]
        s = H[2, 0] * u + H[2, 1] * v + H[2, 2]
        y0 = (H[0, 0] * u + H[0, 1] * v + H[0, 2]) / s
        y1 = (H[1, 0] * u + H[1, 1] * v + H[1, 2]) / s
        acc = 0.0
        for r in range(2):
            yr = y0 if r == 0 else y1
            for c in range(2):
                a = (H[r, c] - yr * H[2, c]) / s
                d = (a - A[t, r, c]) / scale[t]
                acc += d * d
        out[t] = acc
    return out


# --------------------------------------------------------------------------
# the linear solves of the solvers (dlt, 3pt, ha, haf) on index sets
# --------------------------------------------------------------------------
#: Solver kinds of :func:`linear_solve` (see :data:`hafpipe.solvers.kernels.SOLVE_KINDS`).
SOLVE_DLT, SOLVE_3PT, SOLVE_HA, SOLVE_HAF = 0, 1, 2, 3
_RANK_TOL = RANK_TOL            # (numba reads module globals as constants)
_QR_FIRST_ROWS = QR_FIRST_ROWS


@njit(**_JIT)
def _rows(kind, x1, x2, A, pw, aw, ids, scale, has_scale, B):
    """The weighted design matrix of one index set into B (m, 9), in the row
    order of ``_linear.flatten_rows(point rows, affine rows)``; returns m."""
    k = ids.shape[0]
    use_A = kind == SOLVE_HA or kind == SOLVE_HAF
    for i in range(k):
        t = ids[i]
        u1, v1 = x1[t, 0], x1[t, 1]
        u2, v2 = x2[t, 0], x2[t, 1]
        w = pw[t] * scale[i] if has_scale else pw[t]
        r = 2 * i
        B[r, 0] = u1 * w
        B[r, 1] = v1 * w
        B[r, 2] = w
        B[r, 3] = 0.0
        B[r, 4] = 0.0
        B[r, 5] = 0.0
        B[r, 6] = -u1 * u2 * w
        B[r, 7] = -v1 * u2 * w
        B[r, 8] = -u2 * w
        r += 1
        B[r, 0] = 0.0
        B[r, 1] = 0.0
        B[r, 2] = 0.0
        B[r, 3] = u1 * w
        B[r, 4] = v1 * w
        B[r, 5] = w
        B[r, 6] = -u1 * v2 * w
        B[r, 7] = -v1 * v2 * w
        B[r, 8] = -v2 * w
    m = 2 * k
    if not use_A:
        return m
    for i in range(k):
        t = ids[i]
        u1, v1 = x1[t, 0], x1[t, 1]
        w = aw[t] * scale[i] if has_scale else aw[t]
        for q in range(4):
            rr = q // 2
            c = q % 2
            a = A[t, rr, c]
            row = m + 4 * i + q
            for j in range(9):
                B[row, j] = 0.0
            B[row, 3 * rr + c] = 1.0
            B[row, 6] = -a * u1
            B[row, 7] = -a * v1
            B[row, 8] = -a
            B[row, 6 + c] -= x2[t, rr]
            for j in range(9):
                B[row, j] *= w
    return m + 4 * k


@njit(**_JIT)
def _det3(H):
    return (H[0, 0] * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1])
            - H[0, 1] * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
            + H[0, 2] * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0]))


@njit(**_JIT)
def _nonsingular_k(H, x1, ids):
    """``_linear._nonsingular(H, x1[ids])``."""
    k = ids.shape[0]
    cx = 0.0
    cy = 0.0
    for i in range(k):
        cx += x1[ids[i], 0]
        cy += x1[ids[i], 1]
    cx /= k
    cy /= k
    y0 = H[0, 0] * cx + H[0, 1] * cy + H[0, 2]
    y1 = H[1, 0] * cx + H[1, 1] * cy + H[1, 2]
    s = H[2, 0] * cx + H[2, 1] * cy + H[2, 2]
    n2 = 0.0
    for r in range(2):
        yr = y0 if r == 0 else y1
        for c in range(2):
            v = s * H[r, c] - yr * H[2, c]
            n2 += v * v
    q = abs(_det3(H)) * abs(s) / n2
    return np.isfinite(q) and q > 1e-12


@njit(**_JIT)
def _qr_r(B, m):
    """The R factor (p × p) of the Householder QR of B[:m] (m ≥ p columns),
    LAPACK's unblocked ``dgeqr2`` (``dlarfg`` + ``dlarf``) in serial code:
    the threaded LAPACK of tall QRs stalls on a loaded machine. B is overwritten."""
    p = B.shape[1]
    w = np.empty(p)
    for j in range(p):
        alpha = B[j, j]
        xn = 0.0
        for i in range(j + 1, m):
            xn += B[i, j] * B[i, j]
        if xn == 0.0:
            continue                      # tau = 0: H_j = I
        xn = np.sqrt(xn)
        beta = -np.copysign(np.hypot(alpha, xn), alpha)
        tau = (beta - alpha) / beta
        f = 1.0 / (alpha - beta)
        for i in range(j + 1, m):
            B[i, j] *= f
        B[j, j] = beta
        # B[j:, j+1:] -= tau v (vᵀ B[j:, j+1:]), v = (1, B[j+1:, j])
        for c in range(j + 1, p):
            w[c] = B[j, c]
        for i in range(j + 1, m):
            vi = B[i, j]
            for c in range(j + 1, p):
                w[c] += vi * B[i, c]
        for c in range(j + 1, p):
            w[c] *= tau
            B[j, c] -= w[c]
        for i in range(j + 1, m):
            vi = B[i, j]
            for c in range(j + 1, p):
                B[i, c] -= vi * w[c]
    R = np.zeros((p, p))
    for i in range(p):
        for c in range(i, p):
            R[i, c] = B[i, c]
    return R


@njit(**_JIT)
def _jacobi_svd(A, m, sv, V):
    """Singular values (descending, into sv (n,)) and right singular vectors
    (the columns of V (n, n), in the same order) of A[:m] (m × n), by one-sided
    Jacobi rotations (Hestenes 1958; serial, a few µs at these sizes, where
    LAPACK's call overhead is tens). A is overwritten by A V."""
    n = A.shape[1]
    for i in range(n):
        for j in range(n):
            V[i, j] = 0.0
        V[i, i] = 1.0
    # a pair is orthogonal at the rounding of its dot products (LAPACK's
    # dgesvj uses √m·ε; m·ε is reached in fewer sweeps at these sizes)
    tol = max(m, 1) * _EPS
    for _sweep in range(30):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(m):
                    ap = A[i, p]
                    aq = A[i, q]
                    alpha += ap * ap
                    beta += aq * aq
                    gamma += ap * aq
                if gamma == 0.0 or abs(gamma) <= tol * np.sqrt(alpha * beta):
                    continue
                zeta = (beta - alpha) / (2.0 * gamma)
                t = np.copysign(1.0, zeta) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                # A rotation by less than ε (a null column against a live
                # one: never "orthogonal" by the test above) is applied but
                # does not keep the sweeps going.
                if abs(t) > _EPS:
                    rotated = True
                c = 1.0 / np.sqrt(1.0 + t * t)
                s = c * t
                for i in range(m):
                    ap = A[i, p]
                    aq = A[i, q]
                    A[i, p] = c * ap - s * aq
                    A[i, q] = s * ap + c * aq
                for i in range(n):
                    vp = V[i, p]
                    vq = V[i, q]
                    V[i, p] = c * vp - s * vq
                    V[i, q] = s * vp + c * vq
        if not rotated:
            break
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += A[i, j] * A[i, j]
        sv[j] = np.sqrt(acc)
    # selection sort, descending, with V's columns (and A's)
    for j in range(n - 1):
        best = j
        for l in range(j + 1, n):
            if sv[l] > sv[best]:
                best = l
        if best != j:
            tmp = sv[j]
            sv[j] = sv[best]
            sv[best] = tmp
            for i in range(n):
                tmp = V[i, j]
                V[i, j] = V[i, best]
                V[i, best] = tmp
            for i in range(m):
                tmp = A[i, j]
                A[i, j] = A[i, best]
                A[i, best] = tmp


@njit(**_JIT)
def _solve_one(kind, x1, x2, A, pw, aw, ids, scale, has_scale, Mb, e, B, Hout):
    """One weighted linear solve of ``kind`` on x[ids] into Hout (3, 3); ok."""
    m = _rows(kind, x1, x2, A, pw, aw, ids, scale, has_scale, B)
    if kind == SOLVE_DLT or kind == SOLVE_HA:
        if m < 9:
            for r in range(m, 9):
                for j in range(9):
                    B[r, j] = 0.0
            m = 9
        sv = np.empty(9)
        V = np.empty((9, 9))
        if m > _QR_FIRST_ROWS:
            # tall: the 9 × 9 R of B = QR has B's singular values and vectors
            _jacobi_svd(_qr_r(B, m), 9, sv, V)
        else:
            _jacobi_svd(B, m, sv, V)
        ok = sv[7] > _RANK_TOL * sv[0]
        for j in range(9):
            Hout[j // 3, j % 3] = V[j, 8]
    else:
        C = np.empty((m, 3))
        d = np.empty(m)
        for r in range(m):
            for j in range(3):
                C[r, j] = B[r, j] * e[0] + B[r, 3 + j] * e[1] + B[r, 6 + j] * e[2]
            s = 0.0
            for j in range(9):
                s += B[r, j] * Mb[j // 3, j % 3]
            d[r] = -s
        sv = np.empty(3)
        V = np.empty((3, 3))
        _jacobi_svd(C, m, sv, V)           # C ← C V = U Σ
        ok = sv[2] > _RANK_TOL * sv[0]
        coef = np.zeros(3)
        if ok:
            for i in range(3):
                s = 0.0
                for r in range(m):
                    s += C[r, i] * d[r]     # (U Σ)ᵀ d / σ² = Uᵀ d / σ
                coef[i] = s / (sv[i] * sv[i])
        for j in range(3):
            v = 0.0
            for i in range(3):
                v += V[j, i] * coef[i]
            for i in range(3):
                Hout[i, j] = Mb[i, j] + e[i] * v
    if ok:
        ok = _nonsingular_k(Hout, x1, ids)
    return ok


@njit(**_JIT)
def linear_solve(kind, x1, x2, A, pw, aw, idx, scale, has_scale, Mb, e):
    """The solver ``kind``'s weighted linear solve of each index set (B, k).

    ``x1``, ``x2`` (n, 2), ``A`` (n, 2, 2) (any for the point solvers),
    ``pw``, ``aw`` (n,) row weights (aw any for the point solvers), ``idx``
    (B, k) indices, ``scale`` (k,) per-member factors of both row weights
    (with ``has_scale``), ``Mb``, ``e`` the F-compatible basis (3PT, HAF).
    Returns (H (B, 3, 3), ok (B,)) as ``Problem.solve``.
    """
    nb, k = idx.shape
    rows = 6 * k if (kind == SOLVE_HA or kind == SOLVE_HAF) else 2 * k
    B = np.empty((max(rows, 9), 9))
    H = np.empty((nb, 3, 3))
    ok = np.empty(nb, np.bool_)
    for b in range(nb):
        ok[b] = _solve_one(kind, x1, x2, A, pw, aw, idx[b], scale, has_scale, Mb, e, B, H[b])
    return H, ok


@njit(**_JIT)
def evaluate_transfer(h, X1, u2, v2, inv_k2, kind, t2, rho, wtab, inlier_t2):
    """One model's squared transfer errors, loss row, IRLS weights and their sums.

    ``h`` (3, 3) normalized homography, the rest as :func:`score_transfer`;
    ``rho``, ``wtab`` the loss and weight tables (LOSS_TABLE; unused for
    LOSS_MSAC, whose weight is 1 below the cut-off). Returns (r2 (N,),
    loss (N,), weights (N,), Σ loss, inliers r2 < inlier_t2) — what
    ``residuals``, ``loss.cost_`` and ``loss.weights`` give.
    """
    n = X1.shape[1]
    m = rho.shape[0] - 1
    inv_t2 = 1.0 / t2
    raw = np.empty(n)
    cost = np.empty(n)
    wts = np.empty(n)
    acc = 0.0
    n_in = 0
    for t in range(n):
        r2 = _transfer2(h, X1, u2, v2, inv_k2, t)
        raw[t] = r2
        if r2 < inlier_t2:
            n_in += 1
        if kind == LOSS_MSAC:
            c = r2 if r2 < t2 else t2
            wt = 1.0 if r2 < t2 else 0.0
        elif r2 < t2:
            i, sx = _table_slot(r2, inv_t2, m)
            lo = rho[i]
            c = (lo + sx * (rho[i + 1] - lo)) * t2
            lo = wtab[i]
            wt = lo + sx * (wtab[i + 1] - lo)
        else:
            c = t2
            wt = 0.0
        cost[t] = c
        wts[t] = wt
        acc += c
    return raw, cost, wts, acc, n_in


@njit(**_JIT)
def _gather(x1, x2, A, has_A, pw, aw, idx, scale, has_scale):
    """The rows ``idx`` of the problem's arrays as the LM and covariance kernels
    take them: X (n, 3) homogeneous, y (n, 2), A (n, 2, 2) and the point and
    affine weights, times ``scale`` when ``has_scale`` (placeholders of one
    row without affines)."""
    n = idx.shape[0]
    X = np.empty((n, 3))
    y = np.empty((n, 2))
    Ak = np.empty((n if has_A else 1, 2, 2))
    pk = np.empty(n)
    ak = np.empty(n if has_A else 1)
    for i in range(n):
        t = idx[i]
        X[i, 0] = x1[t, 0]
        X[i, 1] = x1[t, 1]
        X[i, 2] = 1.0
        y[i, 0] = x2[t, 0]
        y[i, 1] = x2[t, 1]
        pk[i] = pw[t] * scale[i] if has_scale else pw[t]
        if has_A:
            ak[i] = aw[t] * scale[i] if has_scale else aw[t]
            for r in range(2):
                for c in range(2):
                    Ak[i, r, c] = A[t, r, c]
    if not has_A:
        Ak[0, 0, 0] = 0.0
        ak[0] = 0.0
    return X, y, Ak, pk, ak


@njit(**_JIT)
def lm_refine_on(H0, has_basis, Mb, e, x1, x2, A, has_A, pw, aw, idx, scale, has_scale,
                 max_iterations, rtol):
    """``lm_refine(H0, x1[idx], x2[idx], A[idx], basis, pw[idx]·scale, aw[idx]·scale)``
    (no factors): the chart at H0, the LM loop, and H0 back unless the cost
    dropped. Returns H (3, 3)."""
    X, y, Ak, pk, ak = _gather(x1, x2, A, has_A, pw, aw, idx, scale, has_scale)
    base, P = _chart_k(H0, has_basis, Mb, e)
    x, cost0, cost, N, r2p, Np, status = lm_loop(base, P, X, y, Ak, has_A, pk,
                                                 pk if not has_A else ak,
                                                 max_iterations, rtol, False)
    if status == 1:
        return H0.copy()
    h = base + P @ x
    if not cost < cost0 or not np.all(np.isfinite(h)):
        return H0.copy()
    return h.reshape(3, 3)


@njit(**_JIT)
def covariance_core(Hn, has_basis, Mb, e, x1, x2, A, has_A, pw, aw, idx):
    """The numerics of :func:`hafpipe.solvers.covariance.fit_covariance` on
    x[idx] at the normalized ``Hn``: (status, base (9,), P (9, p), N⁻¹ (p, p),
    r2_point, r2_all, f_point (NaN for None)); status 0 ok, 1 a point mapped
    to infinity (max |r| ≥ 1e6), 2 a singular normal matrix."""
    X, y, Ak, pk, ak = _gather(x1, x2, A, has_A, pw, aw, idx, pw, False)
    H1 = Hn / np.sqrt(np.sum(Hn * Hn))
    base, P = _chart_k(H1, has_basis, Mb, e)
    p = P.shape[1]
    Hb = base.copy().reshape(3, 3)
    r2_all, N, _, r2_point, Np, rmax = normal_equations(Hb, X, y, Ak, has_A, pk,
                                                        ak if has_A else pk, P, True)
    empty = np.zeros((p, p))
    if not rmax < 1e6:
        return 1, base, P, empty, r2_point, r2_all, np.nan
    w = np.linalg.eigvalsh(N)
    if not w[0] > 1e-12 * max(w[p - 1], 1e-300):
        return 2, base, P, empty, r2_point, r2_all, np.nan
    N_inv = np.linalg.inv(N)
    f_point, _ = _factors_k(r2_point, r2_all, Np, N, pk, ak if has_A else pk, has_A)
    return 0, base, P, N_inv, r2_point, r2_all, f_point
