"""First-order covariance of a fitted homography (Gauss–Newton at the estimate).

The cost is the weighted geometric error that the final fits minimise
(:mod:`hafpipe.solvers.refine`): point transfer terms ``(H(x1) − x2)/σ_p``
and, for HA/HAF, affine terms ``(A(H, x1) − A)/σ_a,i`` with the affine σ of
the fit's :class:`~hafpipe.solvers.weighting.AffineWeighting` (variance
components, outlier gate, t weights). At the estimate, with ``J`` the
Jacobian of the weighted residuals with respect to the parameters ``θ`` of
the fit's own gauge,

    Σ_θ = σ̂₀² (JᵀJ)⁻¹,

the covariance of a weighted least-squares estimate, linearised.

Parameters (gauge)
------------------
* DLT, HA (and any point method such as OpenCV's): the 8-dof chart
  orthogonal to the (normalized-coordinate) estimate that LM uses,
  ``vec H = h₀ + P θ`` with ``P`` (9 × 8) orthonormal and ``⟂ h₀`` — i.e. the
  tangent space of ``‖h‖ = 1``.
* 3PT, HAF: the F-compatible family ``H = M + e₂ vᵀ`` (eq. 4;
  :func:`hafpipe.geometry.plane_compatible_basis`) in its three parameters
  ``v``: H is F-consistent by construction, so its covariance has rank 3
  and lies inside that family; F itself is taken as exact.

Variance factor σ̂₀²
-------------------
The a posteriori variance factor of the **point** terms (Förstner's
estimate ``Σ r_p² / (m_p − tr(N⁻¹N_p))`` of
:func:`hafpipe.solvers.refine.variance_factors`: the redundancy of the point
group from the hat matrix). The points fix the scale because the affine σ is
itself estimated relative to them (and deliberately inflated for derived
ACs), so the joint factor would understate the noise. When the point terms
have no redundancy (HAF from one or two ACs) the joint factor is used, and
without any redundancy σ̂₀ = 1 (the a priori σ: the fit's ``point_sigma``).

Output
------
:class:`HomographyCovariance` holds the 9 × 9 covariance of the pixel H
scaled to unit Frobenius norm (``u = vec H / ‖H‖_F``, sign with ``u₉ > 0``):
normalization and scale are propagated exactly (``H = T₂⁻¹ H' T₁`` is linear,
``u = g/‖g‖`` has Jacobian ``(I − uuᵀ)/‖g‖``). Its rank is the number of
parameters (8, or 3 in the F family). It gives the 2 × 2 covariance of a
transferred point (:meth:`~HomographyCovariance.transfer_covariance`) and,
through :func:`hafpipe.geometry.normals.normal_covariance`, of the normal.

Cost: one Jacobian of the inlier terms and one p × p solve (p ≤ 8).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .refine import _broadcast_weights, _c, _chart, _factors, _terms

__all__ = ["HomographyCovariance", "fit_covariance", "homography_covariance",
           "transfer_covariance", "transfer_jacobian", "unit_vector",
           "GAUGES"]

#: The parameterisations a covariance is computed in (``HomographyCovariance.gauge``).
GAUGES = ("chart8", "family3")


@dataclass(frozen=True, eq=False)
class HomographyCovariance:
    """First-order covariance of one homography estimate (see the module docstring).

    Attributes
    ----------
    H : (3, 3) the estimate in pixels, ``H[2, 2] = 1``.
    cov : (9, 9) covariance of ``u = vec(H)/‖H‖_F`` (row-major, sign with
        ``u[8] > 0``), in pixel coordinates.
    gauge : "chart8" (8 parameters, the tangent space of ‖h‖ = 1) or
        "family3" (the 3 parameters v of the F-compatible ``H = M + e₂ vᵀ``).
    dof : 8 or 3, the rank of ``cov``.
    sigma0 : σ̂₀, the a posteriori standard-deviation factor (1: the a priori
        σ_p was right); the covariance is proportional to σ̂₀².
    sigma0_from : "points", "all terms" or "a priori" — the residuals σ̂₀
        was estimated from.
    redundancy : number of live residual terms minus ``dof``.
    n_points, n_affines : correspondences and live affines (non-zero affine
        weight) in the fit.
    point_sigma : the a priori σ_p (px) of the fit's point terms.
    """

    H: np.ndarray
    cov: np.ndarray
    gauge: str
    dof: int
    sigma0: float
    sigma0_from: str
    redundancy: float
    n_points: int
    n_affines: int
    point_sigma: float

    @property
    def unit(self) -> np.ndarray:
        """``u = vec(H)/‖H‖_F`` (9,), the vector :attr:`cov` is the covariance of."""
        return unit_vector(self.H)

    def factor(self) -> np.ndarray:
        """G (9, dof) with ``G Gᵀ = cov`` (its principal axes, σ-scaled)."""
        w, V = np.linalg.eigh(0.5 * (self.cov + self.cov.T))
        keep = np.argsort(w)[::-1][:self.dof]
        return V[:, keep] * np.sqrt(np.maximum(w[keep], 0.0))

    def transfer_covariance(self, x) -> np.ndarray:
        """Covariance (N, 2, 2) in px² of the transferred points ``H(x)``.

        Parameters
        ----------
        x : (N, 2) image-1 pixel coordinates.
        """
        return transfer_covariance(self.H, self.cov, x)

    def transfer_sigma(self, x) -> np.ndarray:
        """RMS 2-D transfer σ (N,) in px: ``√trace`` of :meth:`transfer_covariance`
        (the expected RMS of ``‖H(x) − H_true(x)‖``)."""
        C = self.transfer_covariance(x)
        return np.sqrt(np.maximum(C[:, 0, 0] + C[:, 1, 1], 0.0))

    def summary(self, x) -> dict:
        """``{"median", "max"}`` of :meth:`transfer_sigma` at the points ``x`` (px)."""
        s = self.transfer_sigma(x) if len(x) else np.array([np.nan])
        return {"median": float(np.median(s)), "max": float(np.max(s))}

    def to_json(self) -> dict:
        """The JSON fields of an estimate: ``cov`` (9 × 9 lists) and its description."""
        return {"cov": self.cov.tolist(), "cov_gauge": self.gauge, "cov_dof": int(self.dof),
                "cov_sigma0": float(self.sigma0), "cov_sigma0_from": self.sigma0_from}


def unit_vector(H) -> np.ndarray:
    """``vec(H)/‖H‖_F`` (9,) with a non-negative last entry."""
    u = np.asarray(H, dtype=np.float64).reshape(9)
    u = u / np.linalg.norm(u)
    return -u if u[8] < 0 else u


def transfer_covariance(H, cov, x) -> np.ndarray:
    """Covariance (N, 2, 2) in px² of the points ``H(x)`` of (N, 2) ``x``, given
    the (9, 9) covariance ``cov`` of ``vec(H)/‖H‖_F`` (as stored in
    ``estimates.json``'s ``cov``)."""
    Jx = transfer_jacobian(unit_vector(H).reshape(3, 3), x)          # (N, 2, 9)
    return np.einsum("nai,ij,nbj->nab", Jx, np.asarray(cov, dtype=np.float64), Jx)


def transfer_jacobian(H, x) -> np.ndarray:
    """``∂H(x)/∂vec(H)`` (N, 2, 9) of the mapped points of (N, 2) ``x``."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 2)
    X = np.column_stack([x, np.ones(len(x))])
    q = X @ np.asarray(H, dtype=np.float64).T
    s = q[:, 2]
    p = q[:, :2] / s[:, None]
    Xs = X / s[:, None]
    J = np.zeros((len(x), 2, 9))
    for k in range(2):
        J[:, k, 3 * k:3 * k + 3] = Xs
        J[:, k, 6:9] = -p[:, k:k + 1] * Xs
    return J


def fit_covariance(problem, Hn, idx=None, weighting=None) -> HomographyCovariance | None:
    """The covariance of the normalized estimate ``Hn`` of ``problem`` on ``idx``.

    Parameters
    ----------
    problem : :class:`hafpipe.solvers.problem.Problem` — its solver decides
        the gauge (F-compatible family with F, else the 8-dof chart), its
        point σ the a priori point weights.
    Hn : (3, 3) the estimate in the problem's normalized coordinates.
    idx : indices of the correspondences of the fit (None: all).
    weighting : the fit's :class:`~hafpipe.solvers.weighting.AffineWeighting`
        (its affine row weights; default the problem's initial one).

    Returns
    -------
    HomographyCovariance, or None when the normal matrix is singular or
    the estimate maps a point to infinity.
    """
    Hn = np.asarray(Hn, dtype=np.float64)
    if kernels.use_kernels():
        return _fit_covariance_compiled(problem, Hn, idx, weighting)
    x1, x2, A, pw, aw = problem.take(idx, weighting=weighting)
    n = x1.shape[0]
    pw, aw = _broadcast_weights(n, A, pw, aw)
    base, P = _chart(Hn / np.linalg.norm(Hn), problem.basis)
    Hb = base.reshape(3, 3)            # the point of the chart: a multiple of Hn
    X = np.column_stack([x1, np.ones(n)])
    r, J = _terms(Hb, X, x2, A, pw, aw)
    if not np.all(np.isfinite(r)) or np.any(np.abs(r) >= 1e6):
        return None
    Jp = J[:, :2].reshape(-1, 9) @ P
    Jall = J.reshape(-1, 9) @ P
    N, N_point = Jall.T @ Jall, Jp.T @ Jp
    r2_point, r2_all = float(np.sum(r[:, :2] ** 2)), float(np.sum(r ** 2))
    try:
        w = np.linalg.eigvalsh(N)
        if not w[0] > 1e-12 * max(w[-1], 1e-300):
            return None
        N_inv = np.linalg.inv(N)
    except np.linalg.LinAlgError:
        return None
    f_point, _ = _factors(r2_point, r2_all, N_point, N, pw, aw)
    return _covariance(problem, Hn, base, P, N_inv, r2_all, f_point, pw, aw)


def _fit_covariance_compiled(problem, Hn, idx, weighting):
    """:func:`fit_covariance`'s sums, tests and inverses in one kernel call
    (:func:`hafpipe.solvers.kernels.covariance_core`)."""
    from .problem import _NO_AFFINES, _NO_E, _NO_M, _NO_WEIGHTS, kernel_indices

    idx = kernel_indices(idx, problem.n)
    has_A = problem.A is not None
    row_w = (weighting or problem.initial).row_w if has_A else None
    M, e = problem.basis if problem.basis is not None else (_NO_M, _NO_E)
    status, base, P, N_inv, _, r2_all, f_point = kernels.covariance_core(
        _c(Hn), problem.basis is not None, M, e, problem.x1, problem.x2,
        problem.A if has_A else _NO_AFFINES, has_A, problem.point_w,
        row_w if has_A else _NO_WEIGHTS, idx)
    if status:
        return None
    return _covariance(problem, Hn, base, P, N_inv, r2_all,
                       None if np.isnan(f_point) else float(f_point), problem.point_w[idx],
                       None if row_w is None else row_w[idx])


def _covariance(problem, Hn, base, P, N_inv, r2_all, f_point, pw, aw):
    """The :class:`HomographyCovariance` from the inverse normal matrix in the
    chart (base, P) at Hn: the variance factor, then pixels and the unit norm."""
    dof = P.shape[1]
    m_all = 2 * np.count_nonzero(pw > 0) + (0 if aw is None else 4 * np.count_nonzero(aw > 0))
    redundancy = float(m_all - dof)
    if f_point is not None:
        f, source = f_point, "points"
    elif redundancy >= 1:
        f, source = r2_all / redundancy, "all terms"
    else:
        f, source = 1.0, "a priori"
    cov_b = P @ (f * N_inv) @ P.T                       # of vec(Hb), normalized coords
    # pixels: vec(T2⁻¹ Hb T1) = (T2⁻¹ ⊗ T1ᵀ) vec(Hb); then the unit-norm map
    L = np.kron(np.linalg.inv(problem.norm.T2), problem.norm.T1.T)
    g = L @ base
    u = g / np.linalg.norm(g)
    D = (np.eye(9) - np.outer(u, u)) / np.linalg.norm(g)
    T = D @ L
    cov = T @ cov_b @ T.T
    cov = 0.5 * (cov + cov.T)
    H = problem.to_pixels(Hn)
    return HomographyCovariance(
        H=H, cov=cov, gauge="family3" if problem.basis is not None else "chart8", dof=dof,
        sigma0=float(np.sqrt(max(f, 0.0))), sigma0_from=source, redundancy=redundancy,
        n_points=int(np.count_nonzero(pw > 0)),
        n_affines=0 if aw is None else int(np.count_nonzero(aw > 0)),
        point_sigma=float(problem.point_sigma))


def homography_covariance(H, x1, x2, affines=None, F=None, method="dlt", point_sigma=1.0,
                          affine_sigma=None) -> HomographyCovariance | None:
    """The covariance of a given pixel ``H`` fitted to all-inlier correspondences.

    For estimates made elsewhere (OpenCV's, a caller's): the Gauss–Newton
    covariance of the geometric cost of ``method``'s solver
    (:mod:`hafpipe.solvers.refine`) at ``H``, in that solver's gauge. With
    ``affine_sigma=None`` and an AC method the affine σ is estimated from
    the data as in the fits (variance components, starting at ``H``).

    Parameters
    ----------
    H : (3, 3) pixel homography, any scale.
    x1, x2 : (N, 2); affines : (N, 2, 2) or None; F : (3, 3) or None.
    method : a :data:`hafpipe.solvers.SOLVERS` key ("dlt" for a point-only
        8-dof estimate, "3pt"/"haf" for one in the F-compatible family).
    point_sigma : a priori point σ (px); affine_sigma : relative, or None.
    The computation is in Hartley-normalized coordinates (raw pixels make
    the normal matrix too ill-conditioned to invert reliably).

    Returns
    -------
    HomographyCovariance or None (singular normal matrix).

    Raises
    ------
    InputError
        As :func:`hafpipe.solvers.problem.prepare`.
    """
    from .problem import prepare

    problem = prepare(x1, x2, affines, F, method, True, point_sigma, affine_sigma)
    T1, T2 = problem.norm.T1, problem.norm.T2
    Hn = T2 @ np.asarray(H, dtype=np.float64) @ np.linalg.inv(T1)
    Hn = Hn / np.linalg.norm(Hn)
    wt = problem.estimate_affine_sigma(start=Hn).weighting
    return fit_covariance(problem, Hn, weighting=wt)
