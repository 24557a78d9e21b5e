"""Homography estimation from one set of correspondences (no outliers).

:class:`Problem` holds a correspondence set prepared once for a solver —
normalized, with F reduced to the compatible-homography basis and with row
weights — so that RANSAC can solve thousands of samples of it without
redoing any of that. :func:`estimate_homography` is the public one-shot API.

Weighting. The HA/HAF systems mix point rows (pixels) and affine rows
(unitless). Rows are divided by the expected noise of what they measure:
``σ_p`` pixels for a point coordinate and ``σ_a,i = σ_rel·‖A_i‖_F / 2`` for
an entry of the i-th affine (a relative Frobenius error σ_rel spread over four
entries). With ``affine_sigma=None`` the ratio σ_rel/σ_p is estimated from the
data by variance-component estimation (Förstner 1979): fit H with the current
weights, compare each group's weighted squared residuals with its redundancy
(the share of its terms the fit did not absorb, from the hat matrix), rescale
σ_rel, repeat (:meth:`Problem.variance_component_sigma`). The redundancy is
what keeps a fit from a handful of ACs honest: a fit through six points
absorbs most of their noise, and judging the affines by the small point
residuals left would discount them. Affine errors are heavy-tailed, so each
AC's affine error is modelled as multivariate t (ν = :data:`AFFINE_T_DOF`):
the estimate also gives every AC an EM weight that discounts the few far-off
ones. This makes HA degrade towards DLT when the affines are poor and gain
when they are good. Gross affine errors are removed first, against a fit
from the points alone where there are enough
(:meth:`Problem.gate_affine_outliers`). Affines derived from
the points themselves (Delaunay/3PT, local fits) have errors correlated with
the point noise that no residual can reveal: each point's noise enters the
affines of all its neighbours, so they carry less information than their
scatter suggests. Callers that know their affines are derived pass
``affine_sigma_scale`` ≈ √(points per affine) (3 for the Delaunay and
nearest-neighbour sources), which inflates the estimate accordingly.
"""
from __future__ import annotations

import numpy as np

from ..errors import DegenerateConfigurationError, InputError
from ..geometry import (Normalization, affine_from_homography, normalize_homography,
                        plane_compatible_basis, rank2)
from . import SOLVERS, Solver, kernels, refine_homography
from .conditioning import POINT_CONDITION_TOL, point_conditioning
from ..types import (MAX_MAGNITUDE, as_affines, as_matrix3, as_points, as_weights,
                     check_positive)
from .weighting import AffineWeighting, SigmaEstimate, VarianceComponents

__all__ = ["Problem", "prepare", "estimate_homography", "get_solver", "rank2",
           "AffineWeighting", "SigmaEstimate", "VarianceComponents", "DEFAULT_AFFINE_SIGMA",
           "VCE_MAX_ACS", "AFFINE_T_DOF", "point_conditioning", "POINT_CONDITION_TOL"]

#: relative affine noise assumed when it cannot be estimated from the data
DEFAULT_AFFINE_SIGMA = 0.05
_CHI2_4_MEDIAN = 3.356694  # median of a χ²(4) variable
_CHI2_4_Q99 = 13.276704   # 99 % quantile of χ²(4)
_RATIO_RANGE = (1e-5, 1e2)  # clamp of σ_rel / σ_p (per pixel)
_EXACT = 1e-12             # variance factor below which the data are taken as noise-free
#: Largest number of ACs the affine σ is estimated from (a spread-out subset
#: of larger sets; the estimate of one ratio needs no more).
VCE_MAX_ACS = 200
#: Degrees of freedom ν of the multivariate-t model of an AC's affine error
#: (see Problem.variance_component_sigma); 0 or inf: Gaussian.
AFFINE_T_DOF = 4.0


def _t_weights(r2):
    """EM weights ω = (ν + 4)/(ν + r²) of the multivariate-t affine error model."""
    return (AFFINE_T_DOF + 4.0) / (AFFINE_T_DOF + r2)


def _spread_subset(x, m):
    """Positions of at most ``m`` of the points ``x`` (n, 2), spread over them
    and independent of their order: every k-th in lexicographic order."""
    n = len(x)
    if n <= m:
        return np.arange(n)
    order = np.lexsort((x[:, 1], x[:, 0]))
    return np.sort(order[np.linspace(0, n - 1, m).round().astype(int)])


def get_solver(method: str) -> Solver:
    """The :class:`Solver` named ``method``; InputError for an unknown name."""
    if not isinstance(method, str) or method not in SOLVERS:
        raise InputError(
            f"unknown method {method!r}; choose one of {', '.join(SOLVERS)}")
    return SOLVERS[method]


class Problem:
    """A correspondence set prepared for one solver; immutable.

    Everything that changes while a set is being fitted — σ_rel, the
    affine outlier gate, the t weights — is an :class:`AffineWeighting`
    value passed to and returned by the methods (``weighting=None``: the
    problem's :attr:`initial` weighting); nothing here is modified after
    construction.

    Parameters
    ----------
    solver : Solver
    x1, x2 : (N, 2) pixels; A : (N, 2, 2) or None; F : (3, 3) or None.
    normalization : Normalization or None — None: identity (the LIN forms).
    point_sigma : float, pixels.
    affine_sigma : float (relative) or None (estimate from the data when
        there is enough redundancy, starting from and else keeping
        DEFAULT_AFFINE_SIGMA).
    affine_weights : (N,) optional extra per-AC weights (e.g. a quality score
        in [0, 1]); they multiply the affine rows.
    affine_sigma_scale : float — multiplies the σ_rel estimated from the data
        (see the module docstring: > 1 for affines derived from the points).
    """

    def __init__(self, solver, x1, x2, A=None, F=None, normalization=None,
                 point_sigma=1.0, affine_sigma=None, affine_weights=None,
                 affine_sigma_scale=1.0):
        put = super().__setattr__
        put("solver", solver)
        put("n", x1.shape[0])
        put("norm", normalization or Normalization.identity())
        put("x1", _frozen(self.norm.points1(x1)))
        put("x2", _frozen(self.norm.points2(x2)))
        put("A", None)
        put("affine_scale", None)   # ‖A_i‖_F / 2, the scale of an entry's noise
        if solver.uses_affines:
            put("A", _frozen(self.norm.affines(A)))
            put("affine_scale", _frozen(np.linalg.norm(self.A, axis=(1, 2)) / 2.0))
        put("basis", None)
        if solver.uses_fundamental:
            put("basis", plane_compatible_basis(rank2(self.norm.fundamental(F))))
        put("point_sigma", float(point_sigma))
        put("point_w", _frozen(np.full(self.n, 1.0 / (self.point_sigma * self.norm.k2))))
        put("affine_weights", None if affine_weights is None else _frozen(affine_weights))
        put("affine_sigma_auto", affine_sigma is None)
        put("affine_sigma_scale", float(affine_sigma_scale))
        put("initial", self.make_weighting(
            DEFAULT_AFFINE_SIGMA if affine_sigma is None else affine_sigma,
            np.ones(self.n), np.ones(self.n)))

    def __setattr__(self, name, value):
        raise AttributeError(f"Problem is immutable (cannot set {name!r})")

    # -- weights ---------------------------------------------------------
    def make_weighting(self, sigma_rel: float, gate=None, t_weight=None) -> AffineWeighting:
        """The :class:`AffineWeighting` of σ_rel, a gate and t weights (N,)
        (None: those of :attr:`initial`)."""
        gate = self.initial.gate if gate is None else gate
        t_weight = self.initial.t_weight if t_weight is None else t_weight
        sigma = float(sigma_rel)
        if self.A is None:
            return AffineWeighting(sigma, gate, t_weight, None)
        w = 1.0 / (sigma * np.maximum(self.affine_scale, 1e-12))
        if self.affine_weights is not None:
            w = w * self.affine_weights
        return AffineWeighting(sigma, gate, t_weight, w * gate * np.sqrt(t_weight))

    @property
    def affine_sigma(self) -> float:
        """σ_rel of the :attr:`initial` weighting."""
        return self.initial.sigma

    @property
    def affine_w(self):
        """Affine row weights (N,) of the :attr:`initial` weighting, or None."""
        return self.initial.row_w

    # -- solving ---------------------------------------------------------
    def take(self, idx=None, scale=None, weighting: AffineWeighting | None = None):
        """(x1, x2, A, point_w, affine_w) of a subset; ``scale`` (len(idx),)
        optionally multiplies both row weights of each correspondence;
        ``weighting`` gives the affine row weights (default :attr:`initial`)."""
        aw_all = (weighting or self.initial).row_w
        if idx is None:
            out = (self.x1, self.x2, self.A, self.point_w, aw_all)
        else:
            out = (self.x1[idx], self.x2[idx], None if self.A is None else self.A[idx],
                   self.point_w[idx], None if aw_all is None else aw_all[idx])
        if scale is None:
            return out
        x1, x2, A, pw, aw = out
        return x1, x2, A, pw * scale, None if aw is None else aw * scale

    def solve(self, idx=None, scale=None, weighting: AffineWeighting | None = None,
              compiled: bool = False):
        """Linear solve on a subset (k,) or a batch of subsets (B, k).

        ``scale`` (k,), optional, multiplies the row weights of the subset's
        correspondences (a weighted fit of one subset); ``weighting`` as in
        :meth:`take`. ``compiled``: by the kernel
        :func:`hafpipe.solvers.kernels.linear_solve` when the kernels are on
        (RANSAC's solves). The one-shot fits keep the numpy solve: their
        LM (``refine_homography``, scipy, stopping at its tolerance) turns
        the kernel's different rounding (1e-15) into 1e-6 of H. Returns H in
        normalized coordinates (..., 3, 3) and ok (...,).
        """
        if compiled and kernels.use_kernels() and self.solver.name in kernels.SOLVE_KINDS:
            return self._solve_compiled(self.solver.name, idx, scale,
                                        (weighting or self.initial).row_w)
        x1, x2, A, pw, aw = self.take(idx, scale, weighting)
        return self.solver.solve(x1, x2, A, self.basis, pw, aw)

    def _solve_compiled(self, name, idx, scale, row_w):
        """:meth:`solve` (or the point solver ``name`` on this problem's
        points) by the compiled kernel :func:`hafpipe.solvers.kernels.linear_solve`."""
        idx = kernel_indices(idx, self.n, scale)
        single = idx.ndim == 1
        ids = idx[None] if single else idx
        use_A = name in ("ha", "haf")
        A = self.A if use_A else _NO_AFFINES
        aw = row_w if use_A else _NO_WEIGHTS
        has_scale = scale is not None
        sc = np.asarray(scale, dtype=np.float64) if has_scale else _NO_WEIGHTS
        M, e = self.basis if self.basis is not None else (_NO_M, _NO_E)
        H, ok = kernels.linear_solve(kernels.SOLVE_KINDS[name], self.x1, self.x2, A,
                                     self.point_w, aw, ids, sc, has_scale, M, e)
        return (H[0], ok[0]) if single else (H, ok)

    def lm_fit(self, H0, idx=None, scale=None, weighting: AffineWeighting | None = None):
        """:func:`hafpipe.solvers.refine.lm_refine` from ``H0`` on a subset, with the
        row weights of :meth:`take` (compiled in one call when the kernels are on)."""
        from .refine import lm_refine

        if not kernels.use_kernels():
            x1, x2, A, pw, aw = self.take(idx, scale, weighting)
            return lm_refine(H0, x1, x2, A, self.basis, pw, aw)
        idx = kernel_indices(idx, self.n, scale)
        has_A = self.A is not None
        has_scale = scale is not None
        M, e = self.basis if self.basis is not None else (_NO_M, _NO_E)
        return kernels.lm_refine_on(
            np.ascontiguousarray(H0, dtype=np.float64), self.basis is not None, M, e,
            self.x1, self.x2, self.A if has_A else _NO_AFFINES, has_A, self.point_w,
            (weighting or self.initial).row_w if has_A else _NO_WEIGHTS, idx,
            np.asarray(scale, dtype=np.float64) if has_scale else _NO_WEIGHTS, has_scale,
            30, 1e-10)

    def fit(self, idx=None, refine=True, weighting: AffineWeighting | None = None):
        """Linear solve, the automatic σ estimate, optional LM; normalized H or None.

        :meth:`fit_weighted` without the weighting it ends with.
        """
        return self.fit_weighted(idx, refine, weighting)[0]

    def fit_weighted(self, idx=None, refine=True, weighting: AffineWeighting | None = None):
        """Linear solve, the automatic σ estimate, optional LM.

        Parameters
        ----------
        idx : indices of the set to fit (None: all).
        refine : end with :func:`hafpipe.solvers.refine.refine_homography`.
        weighting : the starting weighting (default :attr:`initial`).

        Returns
        -------
        (H, weighting) — the normalized H (None when the linear solve fails)
        and the weighting of the fit (:meth:`estimate_affine_sigma`'s).
        """
        wt = weighting or self.initial
        H, ok = self.solve(idx, weighting=wt)
        if not ok:
            return None, wt
        est = self.estimate_affine_sigma(idx, weighting=wt)
        wt = est.weighting            # the outlier gate applies even without a σ
        if est.estimated:
            H2, ok2 = self.solve(idx, weighting=wt)
            if ok2:
                H = H2
        if refine:
            x1, x2, A, pw, aw = self.take(idx, weighting=wt)
            H = refine_homography(H, x1, x2, A, self.basis, pw, aw)
        return H, wt

    def estimate_affine_sigma(self, idx=None, scale=None, start=None,
                              weighting: AffineWeighting | None = None,
                              compiled: bool = False) -> SigmaEstimate:
        """The automatic σ step of :meth:`fit`: re-estimate σ_rel on ``idx``.

        Nothing to do (``estimated`` False, ``weighting`` unchanged) unless
        ``affine_sigma`` was None and the solver uses affines. Otherwise
        switches off the affine rows that contradict a points-only fit (when
        there are enough points for one), then estimates σ_rel and the t
        weights by :meth:`variance_component_sigma` (σ times
        ``affine_sigma_scale``); ``estimated`` is False when there is too
        little redundancy (or no noise) to tell.

        Parameters
        ----------
        idx : the set (None: all).
        scale : (len(idx),), optional per-correspondence row-weight factors
            (the square roots of IRLS weights), used by the fits of both steps.
        start : a normalized H to start the fits from.
        weighting : the weighting to start from (default :attr:`initial`).
        compiled : the points-only fit by the compiled solve (see :meth:`solve`).

        Returns
        -------
        SigmaEstimate
        """
        wt = weighting or self.initial
        if not (self.affine_sigma_auto and self.A is not None):
            return SigmaEstimate(wt, False)
        ref = self.reference_fit(idx, scale, compiled)
        if ref is not None:
            wt = self.make_weighting(wt.sigma, self.gate_affine_outliers(ref, idx, wt.gate),
                                wt.t_weight)
        est = self.variance_component_sigma(idx, scale, start, weighting=wt)
        if est is None:
            return SigmaEstimate(wt, False)
        wt = self.make_weighting(est.sigma * self.affine_sigma_scale, wt.gate, est.t_weight)
        return SigmaEstimate(wt, True, est.H if self.affine_sigma_scale == 1.0 else None)

    def variance_component_sigma(self, idx=None, scale=None, start=None,
                                 iterations: int = 5,
                                 weighting: AffineWeighting | None = None):
        """σ_rel by iterated variance-component estimation on the joint fit.

        Starting from the σ_rel of ``weighting`` (default :attr:`initial`),
        fit H by LM with its weights, compute the variance factors of the
        point and affine terms (:func:`hafpipe.solvers.refine.variance_factors`)
        and rescale σ_rel by √(f_affine / f_point); ``iterations`` times (a
        fixed count, so that the result is a function of the data and not of
        where a stopping test happens to fall; after the first few steps it
        changes by well under 1 %). Affine errors have heavy tails (a
        refinement pulled by an occlusion or a plane edge is off by far more
        than the median), so each AC's affine error is modelled as
        multivariate t with :data:`AFFINE_T_DOF` degrees of freedom, i.e. a
        Gaussian of its own scale: every iteration also updates the AC's
        weight to the EM value ``ω_i = (ν + 4) / (ν + r_i²)`` (r_i² its
        affine residual in units of σ_a,i; Lange, Little & Taylor 1989), and
        σ_rel is the scale of that model. ``scale``, ``start`` as in
        :meth:`estimate_affine_sigma`.

        Returns
        -------
        VarianceComponents ``(sigma, H, t_weight)`` — σ_rel of the last step;
        H the LM fit at that σ_rel and weights, None when the estimate used a
        subset (more than :data:`VCE_MAX_ACS` ACs; the t weights are then
        those of all of them at the subset's fit); ``t_weight`` (N,) the t
        weights with those of ``idx`` updated — or None when a group has no
        redundancy, the data are noise-free, or no fit exists.
        """
        from .refine import lm_refine

        wt = weighting or self.initial
        idx = np.arange(self.n) if idx is None else np.asarray(idx)
        if self.A is None or len(idx) == 0:
            return None
        # A spread-out, order-independent subset bounds the cost on large sets.
        sub = _spread_subset(self.x1[idx], VCE_MAX_ACS)
        complete = sub.size == idx.size
        isub = idx[sub]
        x1, x2, A, pw, aw = self.take(isub, None if scale is None else np.asarray(scale)[sub],
                                      wt)
        # affine row weights for σ_rel = 1, without the t weights (re-estimated here)
        unit = aw * wt.sigma / np.sqrt(wt.t_weight[isub])
        if not np.any(unit > 0):
            return None
        omega = np.ones(len(isub))
        sigma = wt.sigma
        if start is None:
            start, ok = self.solver.solve(x1, x2, A, self.basis, pw, unit / sigma)
            if not ok:
                return None
        H = start
        lo, hi = (r * self.point_sigma for r in _RATIO_RANGE)
        t_model = bool(AFFINE_T_DOF and np.isfinite(AFFINE_T_DOF))
        if kernels.use_kernels() and iterations > 0:   # the same loop, compiled
            from .refine import _c
            Mb, e = self.basis if self.basis is not None else (np.zeros((3, 3)), np.zeros(3))
            ok, H, sigma, omega, aff_scale2 = kernels.vce_loop(
                _c(H), self.basis is not None, _c(Mb), _c(e), _c(x1), _c(x2), _c(A),
                _c(self.affine_scale[isub]), _c(pw), _c(unit), float(sigma), int(iterations),
                float(lo), float(hi), _EXACT, float(AFFINE_T_DOF), t_model)
            if not ok:
                return None
            iterations = 0
        for it in range(iterations):
            w = unit * np.sqrt(omega) / sigma
            # one LM step per σ update (a joint iteration), a full LM at the last
            H, (fp, fa) = lm_refine(H, x1, x2, A, self.basis, pw, w, factors=True,
                                    max_iterations=30 if it == iterations - 1 else 1)
            if fp is None or fa is None or not (fp > _EXACT and fa > _EXACT):
                return None    # no redundancy, or noise-free data: nothing to estimate
            # the affines' own scale², σ²·f_a: independent of how right σ_p is
            aff_scale2 = sigma ** 2 * fa
            if t_model:
                omega = _t_weights(self._affine_residuals2(H, isub) / aff_scale2)
            sigma = float(np.clip(sigma * np.sqrt(fa / fp), lo, hi))
        t_weight = np.array(wt.t_weight, dtype=np.float64)
        t_weight[idx] = (
            1.0 if not t_model else
            omega if complete else _t_weights(self._affine_residuals2(H, idx) / aff_scale2))
        return VarianceComponents(sigma, H if complete else None, t_weight)

    def _affine_residuals2(self, Hn, idx):
        """Squared relative affine residuals Σ_rc ((A(H) − A)_rc / (‖A‖_F/2))², (len(idx),)."""
        if kernels.use_kernels():
            from .refine import _c
            return kernels.affine_residuals2(_c(Hn), _c(self.x1[idx]), _c(self.A[idx]),
                                             _c(self.affine_scale[idx]))
        ra = (affine_from_homography(Hn, self.x1[idx]) - self.A[idx]) / (
            self.affine_scale[idx][:, None, None])
        return np.sum(ra ** 2, axis=(1, 2))

    def gate_affine_outliers(self, Hn, idx=None, gate=None) -> np.ndarray:
        """The affine outlier gate (N,) after judging ``idx`` against ``Hn``.

        A RANSAC inlier is judged by its point only; its affine can still be
        grossly wrong (a photometric refinement stuck on repeated texture, an
        ASIFT frame from the wrong view). Affine errors have heavy tails, and
        a least-squares fit is not robust to them: the affine rows of ACs
        whose relative residual against the points-only fit ``Hn`` exceeds
        the 99 % quantile of χ²(4) at the robust (median) σ of all of them get
        weight 0; their point rows stay. ``gate``: the gate to start from
        (default that of :attr:`initial`), returned unchanged outside ``idx``
        (and entirely when the residuals have no spread).
        """
        gate = self.initial.gate if gate is None else gate
        idx = np.arange(self.n) if idx is None else np.asarray(idx)
        r2 = self._affine_residuals2(Hn, idx)
        s2 = np.median(r2) / _CHI2_4_MEDIAN
        if s2 > 0:
            gate = np.array(gate, dtype=np.float64)
            gate[idx] = (r2 <= _CHI2_4_Q99 * s2).astype(np.float64)
        return gate

    def reference_fit(self, idx=None, scale=None, compiled: bool = False):
        """A fit from the points alone (DLT, or 3PT with F), or None.

        Gross affine errors are judged against it (:meth:`gate_affine_outliers`):
        their residuals then measure their own error, not how far a fit
        dominated by them could bend towards them.
        """
        if compiled and kernels.use_kernels():     # see solve
            idx = kernel_indices(idx, self.n, scale)
            m = idx.shape[-1]
            if m < (4 if self.basis is not None else 6):
                return None
            H, ok = self._solve_compiled("3pt" if self.basis is not None else "dlt", idx,
                                         scale, None)
            return H if ok else None
        x1, x2, _, pw, _ = self.take(idx, scale)
        if self.basis is not None:
            if x1.shape[0] < 4:
                return None
            H, ok = SOLVERS["3pt"].solve(x1, x2, None, self.basis, pw, None)
        else:
            if x1.shape[0] < 6:
                return None
            H, ok = SOLVERS["dlt"].solve(x1, x2, None, None, pw, None)
        return H if ok else None

    def to_pixels(self, Hn):
        """Denormalize (..., 3, 3) and scale to H[2, 2] = 1."""
        return normalize_homography(self.norm.denormalize_homography(Hn))


def kernel_indices(idx, n: int, scale=None) -> np.ndarray:
    """``idx`` as the compiled kernels index with it, checked (they have no
    bounds checks): None → every row; a boolean mask of the ``n`` rows → its
    indices; integers must lie in ``[0, n)``, and ``scale`` (if given) must
    have one value per index of a subset.

    Raises
    ------
    InputError
        A mask of another length, non-integer or out-of-range indices, or a
        ``scale`` of the wrong length.
    """
    if idx is None:
        out = np.arange(n)
    else:
        a = np.asarray(idx)
        if a.dtype == bool:
            if a.shape != (n,):
                raise InputError(f"a boolean subset must have one value per correspondence "
                                 f"({n}), got shape {a.shape}")
            out = np.flatnonzero(a)
        elif a.size and not np.issubdtype(a.dtype, np.integer):
            raise InputError(f"subset indices must be integers, got dtype {a.dtype}")
        else:
            out = a.astype(np.intp, copy=False)
            if out.size and (out.min() < 0 or out.max() >= n):
                raise InputError(f"subset indices must lie in [0, {n}), "
                                 f"got {out.min()}…{out.max()}")
    if scale is not None and np.shape(scale) != out.shape[-1:]:
        raise InputError(f"scale must have one value per index of the subset "
                         f"({out.shape[-1]}), got shape {np.shape(scale)}")
    return out


# Placeholder arguments of the compiled solve for what a solver does not read.
_NO_AFFINES = np.zeros((1, 2, 2))
_NO_WEIGHTS = np.zeros(1)
_NO_M, _NO_E = np.zeros((3, 3)), np.zeros(3)


def _frozen(a):
    """A read-only float64 copy-free view of ``a``."""
    a = np.asarray(a, dtype=np.float64)
    a = a.view()
    a.setflags(write=False)
    return a


def prepare(x1, x2, affines=None, F=None, method="ha", normalize=True,
            point_sigma=1.0, affine_sigma=None, affine_weights=None,
            affine_sigma_scale=1.0) -> Problem:
    """Validate inputs and build a :class:`Problem` (used by the API and RANSAC)."""
    solver = get_solver(method)
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", n=x1.shape[0])
    n = x1.shape[0]
    A = None
    if solver.uses_affines:
        if affines is None:
            raise InputError(f"method {method!r} needs affines (N, 2, 2)")
        A = as_affines(affines, n)
    if solver.uses_fundamental:
        if F is None:
            raise InputError(f"method {method!r} needs the fundamental matrix F")
        F = as_matrix3(F, "F")
    if n < solver.sample_size:
        raise InputError(
            f"method {method!r} needs at least {solver.sample_size} correspondences, got {n}")
    check_positive(point_sigma, "point_sigma", MAX_MAGNITUDE)
    check_positive(affine_sigma, "affine_sigma", optional=True)
    check_positive(affine_sigma_scale, "affine_sigma_scale")
    if affine_weights is not None:
        affine_weights = as_weights(affine_weights, n, "affine_weights")
    normalization = _normalization(x1, x2) if normalize else None
    return Problem(solver, x1, x2, A, F, normalization, point_sigma, affine_sigma,
                   affine_weights, affine_sigma_scale)


def _normalization(x1, x2) -> Normalization:
    """Hartley normalization; for a single point (HAF's minimal case) a
    translation to it and a fixed scale, since one point has no spread."""
    try:
        return Normalization.from_points(x1, x2)
    except DegenerateConfigurationError:
        k = np.sqrt(2.0) / 500.0

        def T(c):
            return np.array([[k, 0, -k * c[0]], [0, k, -k * c[1]], [0, 0, 1.0]])
        return Normalization(T(x1.mean(axis=0)), T(x2.mean(axis=0)))


def estimate_homography(x1, x2, affines=None, F=None, method="ha", normalize=True,
                        refine=True, point_sigma=1.0, affine_sigma=None,
                        affine_weights=None, affine_sigma_scale=1.0) -> np.ndarray:
    """Homography from correspondences that are all inliers.

    Parameters
    ----------
    x1, x2 : (N, 2) pixel coordinates, x2 ≃ H x1.
    affines : (N, 2, 2), ``a_ij = ∂x2_i/∂x1_j``; needed by "ha" and "haf".
    F : (3, 3) with ``x2ᵀ F x1 = 0``; needed by "3pt" and "haf".
    method : "dlt" (N ≥ 4) | "3pt" (N ≥ 3) | "ha" (N ≥ 2) | "haf" (N ≥ 1).
    normalize : Hartley-normalize points (and affines, F) first — the paper's
        "Norm" forms; False gives the "LIN" forms on raw coordinates.
    refine : Levenberg–Marquardt on the weighted geometric error (see
        :mod:`hafpipe.solvers.refine`).
    point_sigma : expected point noise in pixels.
    affine_sigma : expected relative affine error (‖ΔA‖_F/‖A‖_F); None
        estimates it from the data (variance components, any N with
        redundancy: N ≥ 2 for HA, N ≥ 1 for HAF), else 0.05.
    affine_weights : optional (N,) per-AC weights multiplying the affine rows.
    affine_sigma_scale : multiplies the σ_rel estimated from the data; ≈ 3 for
        affines derived from the points themselves (see module docstring).

    Returns
    -------
    H : (3, 3) with ``H[2, 2] = 1``.

    Raises
    ------
    InputError
        Wrong shapes, NaN/inf, missing inputs, too few correspondences.
    DegenerateConfigurationError
        The data do not determine H (collinear points, singular system), or
        nearly so: DLT/3PT points of either image whose
        :func:`point_conditioning` is below :data:`POINT_CONDITION_TOL` (a
        millipixel of noise would decide H). RANSAC's minimal samples are
        not judged this way: their solver returns ``ok=False`` and they are
        skipped silently.
    """
    problem = prepare(x1, x2, affines, F, method, normalize, point_sigma,
                      affine_sigma, affine_weights, affine_sigma_scale=affine_sigma_scale)
    # prepare has validated x1, x2: the pixel points are the normalized ones mapped back
    px1, px2 = np.asarray(x1, dtype=np.float64), np.asarray(x2, dtype=np.float64)
    cond = min(point_conditioning(px1, method), point_conditioning(px2, method))
    if cond < POINT_CONDITION_TOL:
        raise DegenerateConfigurationError(
            f"the {problem.n} correspondences do not determine a homography with "
            f"method {method!r}: the points are (nearly) collinear — conditioning "
            f"{cond:.1e} < {POINT_CONDITION_TOL:.0e}, so any noise decides H")
    Hn = problem.fit(refine=refine)
    if Hn is None:
        raise DegenerateConfigurationError(
            f"the {problem.n} correspondences do not determine a homography with "
            f"method {method!r} (collinear points or a singular system)")
    return problem.to_pixels(Hn)
