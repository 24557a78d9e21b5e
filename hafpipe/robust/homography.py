"""The homography estimator of the generic LO-RANSAC and its public entry point.

:class:`HomographyEstimator` implements :class:`hafpipe.robust.ransac.Estimator`
on a prepared :class:`hafpipe.solvers.problem.Problem` (any solver of
:data:`hafpipe.solvers.SOLVERS`); :func:`ransac_homography` is the one-call
robust fit of one plane.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import EstimationError, InputError
from ..scratch import scratch
from ..solvers import kernels
from ..solvers.covariance import fit_covariance
from ..solvers.problem import AffineWeighting, Problem, prepare
from ..types import check_count
from .ransac import RansacResult, check_parameters, ransac

__all__ = ["HomographyEstimator", "ransac_homography", "default_min_inliers", "LO_FITS",
           "POINTS_ONLY_MINIMUM"]

#: The values of ``lo_fit`` (:class:`HomographyEstimator`, :func:`ransac_homography`).
LO_FITS = ("joint", "points")

#: Points a points-only fit needs: a free homography (8 dof, 4 points; two
#: more so that one bad point cannot carry it) or one compatible with F (3
#: dof, 3 points as 3PT).
POINTS_ONLY_MINIMUM = {"free": 6, "F": 4}


class HomographyEstimator:
    """The :class:`Estimator` protocol for plane homographies on a :class:`Problem`.

    Models are homographies in the problem's NORMALIZED coordinates
    (``problem.to_pixels`` maps them to pixels). Residuals are the squared
    forward transfer error ``‖x2 − H(x1)‖²`` in PIXELS²: the normalization
    of image 2 is a similarity of scale ``k2``, so the error computed in
    normalized coordinates is divided by ``k2²``.

    Parameters
    ----------
    problem : Problem
        Prepared (normalized, weighted) data of all correspondences.
    active : (M,) int, optional
        Restrict the estimator to these correspondences of ``problem``
        (sequential RANSAC); indices and masks given to and returned by the
        estimator are then relative to ``active``.
    lm : bool
        Whether ``refine(final=True)`` ends with Levenberg–Marquardt
        (:func:`lm_refine`) or with the weighted linear solve.
    weighting : AffineWeighting, optional
        The affine weighting to start from (default ``problem.initial``).
    lo_fit : "joint" | "points"
        What the local-optimisation fits (``refine(final=False)``) use:
        the solver's rows, points and affines (``"joint"``), or the points
        alone (``"points"``: the affine rows weigh 0 whenever the set has
        enough points for a points-only fit, :data:`POINTS_ONLY_MINIMUM`).
        With ``"points"`` LO climbs the points' own robust cost, as the
        points-only RANSAC's LO does, and the affines enter the minimal
        samples and the final fit only: meant for 2-AC samples whose noisy
        affines bent the model towards part of the plane (homogr's Eiffel,
        seed 0). Measured, it does not hold out of sample (``hafpipe eval
        crossval --option estimate.lo_fit``), so ``"joint"`` stays the
        pipeline's default.

    Attributes
    ----------
    weighting : AffineWeighting
        The current affine weighting: the problem's is never changed; the
        first round of a final fit (``refine(final=True)``) replaces this
        one by its σ estimate (:meth:`Problem.estimate_affine_sigma`), and
        later solves use it. :func:`hafpipe.robust.sequential.segment_planes`
        hands it from one run to the next.
    """

    def __init__(self, problem: Problem, active=None, lm: bool = True,
                 weighting: AffineWeighting | None = None, lo_fit: str = "joint"):
        if lo_fit not in LO_FITS:
            raise InputError(f"lo_fit must be one of {', '.join(LO_FITS)}, got {lo_fit!r}")
        self.problem = problem
        self.lo_fit = lo_fit
        self.weighting = problem.initial if weighting is None else weighting
        self.active = None if active is None else np.asarray(active, dtype=np.intp)
        self.lm = bool(lm)
        self.sample_size = problem.solver.sample_size
        x1, x2 = problem.x1, problem.x2
        if self.active is not None:
            x1, x2 = x1[self.active], x2[self.active]
        self.n = x1.shape[0]
        self._X1 = np.ascontiguousarray(np.vstack([x1.T, np.ones(self.n)]))  # (3, N)
        # Image 2 is normalized by a similarity of scale k2: pixel error =
        # normalized error / k2, so the targets are stored divided by k2.
        self._inv_k2 = 1.0 / problem.norm.k2
        self._u2 = x2[:, 0] * self._inv_k2
        self._v2 = x2[:, 1] * self._inv_k2
        # Orientation checks of a sample (see sample_ok), as the solver declares.
        self.sample_test = problem.solver.sample_test
        A = problem.A if self.active is None or problem.A is None else problem.A[self.active]
        self._det_sign = None if A is None or self.sample_test != "affine_det" else np.sign(
            A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0])
        self._x1, self._x2 = x1, x2

    def _global(self, idx):
        return idx if self.active is None else self.active[idx]

    def solve(self, idx):
        """Linear solves of a batch of samples at the current :attr:`weighting`.

        Parameters
        ----------
        idx : (B, k) int sample indices (relative to ``active``).

        Returns
        -------
        Hn : (B, 3, 3) normalized homographies; ok : (B,) bool.
        """
        return self.problem.solve(self._global(idx), weighting=self.weighting, compiled=True)

    def residuals(self, models, out=None):
        """Squared forward transfer errors in pixels².

        ``u2' = (h1·x1)/(h3·x1)``; points mapped to infinity give inf/NaN.

        Parameters
        ----------
        models : (B, 3, 3) normalized homographies.
        out : optional (B, N) float64 buffer written and returned.

        Returns
        -------
        (B, N) float64.
        """
        models = np.asarray(models, dtype=np.float64)
        b = models.shape[0]
        Y = scratch.get("transfer", (3 * b, self.n))
        np.matmul(models.reshape(3 * b, 3), self._X1, out=Y)
        Y = Y.reshape(b, 3, self.n)
        u, v, w = Y[:, 0], Y[:, 1], Y[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(self._inv_k2, w, out=w)   # w ← 1/(k2·s)
            u *= w                                # predicted u2 / k2
            v *= w
            u -= self._u2                         # error in pixels
            v -= self._v2
            out = np.empty((b, self.n)) if out is None else out
            np.multiply(u, u, out=out)
            v *= v
            out += v
        return out

    def score(self, models, loss, out):
        """Loss rows of ``models`` (B, 3, 3) into ``out`` (B, N) and their sums (B,)
        by the compiled kernel (:func:`hafpipe.solvers.kernels.score_transfer`):
        the same values as ``loss.cost_(self.residuals(models))``. None when the
        kernels are off or the loss has no kernel form (the caller then does that)."""
        spec = loss.kernel_spec() if kernels.use_kernels() else None
        if spec is None:
            return None
        kind, t2, table = spec
        return kernels.score_transfer(np.ascontiguousarray(models, dtype=np.float64),
                                      self._X1, self._u2, self._v2, float(self._inv_k2),
                                      kind, float(t2), table, out)

    def evaluate(self, model, loss):
        """(r² (N,), loss row (N,), IRLS weights (N,), Σ loss, inliers) of one
        normalized model (3, 3) by the compiled kernel
        (:func:`hafpipe.solvers.kernels.evaluate_transfer`): what
        ``residuals``, ``loss.cost_`` and ``loss.weights`` give; None when the
        kernels are off or the loss has no kernel form."""
        spec = loss.kernel_tables() if kernels.use_kernels() else None
        if spec is None:
            return None
        kind, t2, rho, wtab = spec
        return kernels.evaluate_transfer(np.ascontiguousarray(model, dtype=np.float64),
                                         self._X1, self._u2, self._v2, float(self._inv_k2),
                                         kind, float(t2), rho, wtab, float(loss.inlier_t2))

    def sample_ok(self, idx):
        """Reject samples that no plane seen from the front of both cameras can give.

        The test is the solver's :attr:`~hafpipe.solvers.Solver.sample_test`.
        For such a plane the depth factor ``s = h3·x1`` has one sign at every
        visible point, so ``det A_i = det H / s_i³`` has one sign
        (``"affine_det"``: HA, HAF; samples of ≥ 2 ACs), and every triangle
        of a 4-point sample has the same orientation change between the
        images (``"triangles"``: DLT; Marquez-Neila et al. 2013, as in
        OpenCV). Solvers without a test (3PT) accept every sample.

        Parameters
        ----------
        idx : (B, k) int sample indices.

        Returns
        -------
        (B,) bool.
        """
        idx = np.asarray(idx)
        k = idx.shape[1]
        ok = np.ones(idx.shape[0], bool)
        if self.sample_test == "affine_det" and self._det_sign is not None and k >= 2:
            d = self._det_sign[idx]
            ok &= np.all(d == d[:, :1], axis=1) & (d[:, 0] != 0)
        elif self.sample_test == "triangles" and k == 4:
            p, q = self._x1[idx], self._x2[idx]      # (B, 4, 2)
            signs = []
            for (i, j, l) in ((0, 1, 2), (1, 2, 3), (0, 2, 3), (0, 1, 3)):
                o1 = _orient(p[:, i], p[:, j], p[:, l])
                o2 = _orient(q[:, i], q[:, j], q[:, l])
                signs.append(o1 * o2 < 0)
            neg = np.sum(signs, axis=0)
            ok &= (neg == 0) | (neg == 4)
        return ok

    def refine(self, inliers, model=None, final=False, weights=None, repeat=False):
        """Fit on the masked correspondences (N,) bool → Hn (3, 3) or None.

        Parameters
        ----------
        inliers : (N,) bool mask of the set to fit.
        model : the current normalized H (LM's start), or None.
        final : False — one weighted linear solve of the chosen solver;
            True — the steps of :meth:`Problem.fit`: the automatic affine-σ
            estimate (:meth:`Problem.estimate_affine_sigma`, which replaces
            :attr:`weighting`), then :func:`lm_refine` from ``model`` on the
            weighted geometric cost of :mod:`hafpipe.solvers.refine` when
            ``lm``, else (or without ``model``) the weighted linear solve.
        weights : (N,) ≥ 0, optional — IRLS weights of the correspondences
            (MAGSAC++); each one's point and affine terms are multiplied by
            its weight (its rows by the square root).
        repeat : a further round of the final fit — LM from ``model`` at the
            current :attr:`weighting` (σ and gate of the first round), not
            estimated again.
        """
        mask = np.asarray(inliers, bool)
        if weights is not None:
            mask = mask & (np.asarray(weights) > 0)
        local = np.flatnonzero(mask)
        idx = self._global(local)
        if idx.size < self.sample_size:
            return None
        pb = self.problem
        scale = None if weights is None else np.sqrt(np.asarray(weights, np.float64)[local])
        if not final:
            H, ok = pb.solve(idx, scale, self._lo_weighting(idx.size), compiled=True)
            return H if ok else None
        # Final fit = Problem.fit's steps: the σ estimate on this set, then
        # LM (from the current model, close to the optimum already) or the
        # linear solve with the new weights.
        if repeat and model is not None and self.lm:   # σ kept from the first final fit
            return pb.lm_fit(model, idx, scale, self.weighting)
        est = pb.estimate_affine_sigma(idx, scale, model, self.weighting, compiled=True)
        self.weighting = est.weighting
        if est.estimated and self.lm and est.fit is not None:
            return est.fit                  # the σ estimate's own LM fit at the new weights
        if model is None or not self.lm:
            model, ok = pb.solve(idx, scale, self.weighting, compiled=True)
            if not ok:
                return None
        if not self.lm:
            return model
        return pb.lm_fit(model, idx, scale, self.weighting)

    @property
    def lo_sample_size(self) -> int:
        """The inliers of one LO fit (:func:`hafpipe.robust.ransac.ransac`'s
        ``lo_sample_size``): 7 × the minimal sample of the rows LO fits
        (Lebeda et al. 2012) — of the points alone (4 points, 3 with F) with
        ``lo_fit="points"``, of the solver otherwise."""
        if self.lo_fit == "points" and self.weighting.row_w is not None:
            return 7 * (3 if self.problem.basis is not None else 4)
        return 7 * self.sample_size

    def _lo_weighting(self, n_fit: int) -> AffineWeighting:
        """The weighting of a local-optimisation fit of ``n_fit``
        correspondences (see ``lo_fit``)."""
        w = self.weighting
        minimum = POINTS_ONLY_MINIMUM["F" if self.problem.basis is not None else "free"]
        if self.lo_fit == "joint" or w.row_w is None or n_fit < minimum:
            return w
        return AffineWeighting(w.sigma, w.gate, w.t_weight, np.zeros_like(w.row_w))

    def to_pixels(self, Hn):
        """Normalized model(s) (..., 3, 3) → pixels with ``H[2, 2] = 1``
        (:meth:`Problem.to_pixels`)."""
        return self.problem.to_pixels(Hn)


def _orient(a, b, c):
    """Signed doubled area of triangles (a, b, c), each (B, 2)."""
    return ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
            - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def default_min_inliers(sample_size: int) -> int:
    """The default ``min_inliers`` of :func:`ransac_homography`: a minimal
    sample plus one confirming correspondence, never fewer than 4."""
    return max(4, sample_size + 1)


def ransac_homography(x1, x2, affines=None, F=None, method="ha", threshold=2.0,
                      confidence=0.999, max_iterations=10000, seed=0, refine=True,
                      point_sigma=None, affine_sigma=None, affine_weights=None, *,
                      affine_sigma_scale=1.0, min_inliers=None, normalize=True,
                      batch_size=64, scoring="magsac", max_threshold=None,
                      lo_fit="joint") -> RansacResult:
    """Robust homography from correspondences with outliers (LO-RANSAC).

    Minimal samples are solved by ``method`` (``SOLVERS[method].sample_size``
    correspondences: dlt 4, 3pt 3, ha 2, haf 1), scored by the robust loss
    ``scoring`` of the forward transfer error in pixels, locally optimised by
    (re-)weighted linear fits, and the final model is fitted to all its
    inliers (linear, the automatic affine-σ estimate, then LM if ``refine``).

    Parameters
    ----------
    x1, x2 : (N, 2) pixel coordinates, x2 ≃ H x1.
    affines : (N, 2, 2), ``affines[i, r, c] = ∂x2_r/∂x1_c``; "ha", "haf".
    F : (3, 3), ``x2ᵀ F x1 = 0``; "3pt", "haf".
    method : "dlt" | "3pt" | "ha" | "haf".
    threshold : inlier threshold on the transfer error ``‖x2 − H(x1)‖`` in
        pixels (an inlier has error < threshold).
    confidence : stopping confidence in (0, 1].
    max_iterations : cap on the minimal samples evaluated.
    seed : seed of ``np.random.default_rng``; the same seed gives the same
        result.
    refine : run LM on the final inlier set (otherwise the final fit is the
        linear one).
    point_sigma : point noise in pixels used to weight point against affine
        rows; default ``threshold / 2`` (a threshold of about two sigma).
    affine_sigma : relative affine noise; None estimates it from the final
        inlier set (see :mod:`hafpipe.solvers.problem`).
    affine_weights : optional (N,) per-AC weights of the affine rows.
    affine_sigma_scale : multiplies the estimated affine σ (≈ 3 for affines
        derived from the points themselves, see :mod:`hafpipe.solvers.problem`).
    min_inliers : support needed for success; default
        ``max(4, sample_size + 1)``.
    normalize : Hartley-normalize the data first (the paper's "Norm" forms;
        False: raw pixel coordinates, the "LIN" forms).
    batch_size : samples solved per numpy call (speed only).
    scoring : "magsac" (default; MAGSAC++: σ-marginalised loss and
        re-weighted fits, as the pipeline's ``estimate.scoring``) or "msac"
        (truncated quadratic, least squares on the inliers), see
        :mod:`hafpipe.robust.loss`.
    max_threshold : "magsac" only: residual (px) where its loss saturates;
        default 5 × threshold (10 px at 2 px, the MAGSAC++ authors' default).
    lo_fit : "joint" (default) | "points" — the local optimisation's fits on
        the solver's point and affine rows, or on the points alone (see
        :class:`HomographyEstimator`; the same for the point solvers).
        ``estimate.lo_fit`` of the config; ``"points"`` did not hold out of
        sample (``eval crossval``, docs/results/crossval-estimate.lo_fit.md).

    Returns
    -------
    RansacResult
        ``.H`` (3, 3) in pixels with ``H[2, 2] = 1``, ``.inliers`` (N,) bool,
        ``.iterations``, ``.n_inliers``, ``.score`` (robust cost, pixels²),
        ``.refinements``, ``.covariance`` (the
        :class:`~hafpipe.solvers.covariance.HomographyCovariance` of the
        final fit: the Gauss–Newton covariance of the weighted geometric cost
        on the inliers, with the fit's affine σ and a posteriori variance
        factor; None when not computable).

    Raises
    ------
    InputError
        Bad shapes or values (complex, boolean, NaN/inf or beyond
        :data:`hafpipe.types.MAX_MAGNITUDE`), missing affines/F, too few
        correspondences, negative ``affine_weights``, a bad threshold,
        confidence, max_iterations, seed, batch_size, min_inliers or
        scoring; the message names the argument.
    EstimationError
        No model with at least ``min_inliers`` inliers was found.
    """
    check_parameters(threshold, confidence, max_iterations)
    check_count(min_inliers, "min_inliers", optional=True)
    if point_sigma is None:
        point_sigma = threshold / 2.0
    problem = prepare(x1, x2, affines, F, method, normalize, point_sigma, affine_sigma,
                      affine_weights, affine_sigma_scale=affine_sigma_scale)
    est = HomographyEstimator(problem, lm=refine, lo_fit=lo_fit)
    min_support = default_min_inliers(est.sample_size) if min_inliers is None else int(min_inliers)
    res = ransac(est, threshold, confidence, max_iterations, seed, min_support=min_support,
                 batch_size=batch_size, scoring=scoring, max_threshold=max_threshold,
                 lo_sample_size=est.lo_sample_size)
    if not res.success:
        raise EstimationError(f"ransac_homography ({method}): {res.reason}")
    cov = fit_covariance(problem, res.model, np.flatnonzero(res.inliers), est.weighting)
    H = est.to_pixels(res.model) if cov is None else cov.H    # the same problem.to_pixels
    return replace(res, model=H, covariance=cov)
