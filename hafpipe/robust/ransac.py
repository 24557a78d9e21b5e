"""Generic, batched LO-RANSAC (MSAC or MAGSAC++ scoring) and the homography
estimator built on it.

:func:`ransac` knows nothing about homographies: it draws minimal samples,
asks an :class:`Estimator` to solve and score them, and keeps the best model
by a robust cost ``C(θ) = Σ_i ρ(r_i(θ)²)`` — the truncated quadratic of MSAC
(Torr & Zisserman 2000), ``ρ = min(r², t²)``, or the σ-marginalised loss of
MAGSAC++ (Barath et al. 2020), see :mod:`hafpipe.robust.loss` — with local
optimisation (LO-RANSAC, Chum et al. 2003; Lebeda et al. 2012)
whenever a new best model appears, adaptive termination from the inlier ratio,
and one final refinement on the final inlier set. Samples are drawn, solved
and scored ``batch`` at a time in numpy; the order of the samples inside a
batch is kept, so that without local optimisation the iterations and the
model are exactly those of the one-sample-at-a-time loop, and with it they
differ only in when LO runs (see :func:`ransac`).

:class:`HomographyEstimator` implements the protocol on top of
:class:`hafpipe.solvers.problem.Problem`; :func:`ransac_homography` is the public
entry point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import EstimationError, InputError
from ..solvers.problem import Problem, prepare
from ..scratch import MAX_BATCH_ELEMENTS, scratch
from ..solvers.refine import lm_refine
from .loss import Loss, make_loss

__all__ = ["Estimator", "RansacResult", "ransac", "required_iterations",
           "HomographyEstimator", "ransac_homography"]


# MAX_BATCH_ELEMENTS (from hafpipe.scratch, whose buffer cap is sized from it):
# largest batch·N of one residual evaluation (memory of a batch: 4 such arrays).
#: Size of the first batch (then doubling up to ``batch_size``).
INITIAL_BATCH = 16



# --------------------------------------------------------------------------
# protocol and result
# --------------------------------------------------------------------------
@runtime_checkable
class Estimator(Protocol):
    """What :func:`ransac` needs from a model family and its data.

    Attributes
    ----------
    sample_size : int
        Number of data points in a minimal sample (k).
    n : int
        Number of data points (N).

    Methods
    -------
    solve(idx) -> (models, ok)
        ``idx`` (B, k) int indices of B samples (no repeated index within a
        row). Returns ``models`` (B, ...) and ``ok`` (B,) bool — False where
        the sample does not determine a model. One model per sample.
    residuals(models, out=None) -> (B, N)
        SQUARED residuals of every data point under each model (B, ...), in
        the units of the threshold squared. Non-finite values are allowed
        (they count as outliers). If ``out`` (B, N) float64 is given the
        result is written into it and returned (lets the caller reuse one
        buffer: fresh large arrays cost page faults in the hot loop).
    refine(inliers, model=None, final=False[, weights=None, repeat=False]) -> model or None
        A model fitted to the data points selected by the boolean mask
        ``inliers`` (N,); ``model`` is the current best model (a starting
        point for iterative methods, may be ignored). ``final=False`` is the
        local optimisation inside the loop and should be cheap (e.g. a
        linear weighted fit);
        ``final=True`` is the one refinement of the final inlier set (e.g.
        non-linear least squares). None when no model could be fitted.
        With a weighted loss (``scoring="magsac"``) :func:`ransac` also
        passes ``weights`` (N,) in [0, 1], zero outside ``inliers``: the
        fit should then be weighted least squares (residual² × weight). Its
        final fit is iterated (:data:`FINAL_IRLS` rounds, each with the
        weights of the previous model); rounds after the first pass
        ``repeat=True``, and the estimator may keep what the first one
        estimated besides the model (HA's affine σ). Estimators that only
        support ``"msac"`` may omit both keywords.
    sample_ok(idx) -> (B,) bool, optional
        Cheap test that rejects samples before solving them (degenerate or
        geometrically inconsistent minimal sets).
    """

    sample_size: int
    n: int

    def solve(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def residuals(self, models: np.ndarray, out: np.ndarray | None = None) -> np.ndarray: ...

    def refine(self, inliers: np.ndarray, model: Any = None,
               final: bool = False) -> Any | None: ...


@dataclass(frozen=True, eq=False)
class RansacResult:
    """Outcome of :func:`ransac` (a failure is a value, not an exception).

    Attributes
    ----------
    model : the best model, or None on failure. For
        :func:`ransac_homography` a (3, 3) homography in pixels with
        ``H[2, 2] = 1``; for a bare :class:`HomographyEstimator` the
        homography in the problem's normalized coordinates.
    inliers : (N,) bool — squared residual below ``threshold²``.
    residuals : (N,) float or None — squared residuals of ``model`` (the
        estimator's units, pixels² for homographies).
    iterations : int — minimal samples evaluated (samples with a repeated
        index are not drawn; samples rejected by ``sample_ok`` or by the
        solver are counted).
    n_inliers : int
    score : float — robust cost ``Σ ρ(r²)`` of ``model`` over all N data
        points (MSAC's ``min(r², t²)``, or the MAGSAC++ loss, which reaches
        ``max_threshold²`` at that residual): lower is better; N times the
        cap means nothing fits.
    refinements : int — calls to ``estimator.refine`` (local optimisation
        and final).
    threshold : float — the inlier threshold ``t`` (not squared).
    success : bool — a model with at least ``min_support`` inliers was found.
    reason : str — why it failed ("" on success).
    """

    model: Any
    inliers: np.ndarray
    residuals: np.ndarray | None
    iterations: int
    n_inliers: int
    score: float
    refinements: int
    threshold: float
    success: bool
    reason: str = ""

    def __post_init__(self):
        for name in ("model", "inliers", "residuals"):
            a = getattr(self, name)
            if isinstance(a, np.ndarray):
                a.setflags(write=False)

    @property
    def H(self):
        """The model (alias; a homography for the homography estimators)."""
        return self.model

    @property
    def inlier_ratio(self) -> float:
        return self.n_inliers / self.inliers.size if self.inliers.size else 0.0

    @property
    def inlier_indices(self) -> np.ndarray:
        """(n_inliers,) indices of the inliers."""
        return np.flatnonzero(self.inliers)


def required_iterations(n_inliers: int, n: int, sample_size: int, confidence: float,
                        cap: int) -> int:
    """Samples needed to draw one all-inlier sample with probability ``confidence``.

    ``k = log(1 − p) / log(1 − w^m)`` with inlier ratio ``w = n_inliers / n``
    and sample size ``m`` (Fischler & Bolles 1981), rounded up and clipped to
    ``[1, cap]``. Drawing without replacement is approximated by ``w^m``.
    """
    if n_inliers <= 0 or n <= 0:
        return cap
    p_good = (n_inliers / n) ** sample_size
    if p_good >= 1.0:
        return 1
    if confidence >= 1.0:
        return cap
    k = math.log1p(-confidence) / math.log1p(-p_good)
    return int(min(cap, max(1, math.ceil(k))))


# --------------------------------------------------------------------------
# the generic loop
# --------------------------------------------------------------------------
def _check_parameters(threshold, confidence, max_iterations):
    if not (np.isfinite(threshold) and threshold > 0):
        raise InputError(f"threshold must be a positive number, got {threshold}")
    if not (0.0 < confidence <= 1.0):
        raise InputError(f"confidence must be in (0, 1], got {confidence}")
    if int(max_iterations) != max_iterations or max_iterations < 1:
        raise InputError(f"max_iterations must be a positive integer, got {max_iterations}")


def _draw(rng, n, k, b):
    """(b', k) index samples without a repeated index (b' ≤ b)."""
    idx = rng.integers(0, n, size=(b, k))
    if k > 1:
        s = np.sort(idx, axis=1)
        idx = idx[np.all(s[:, 1:] != s[:, :-1], axis=1)]
    return idx


def _failed(n, iterations, refinements, loss: Loss, reason):
    return RansacResult(model=None, inliers=np.zeros(n, bool), residuals=None,
                        iterations=iterations, n_inliers=0,
                        score=float(n) * loss.t2, refinements=refinements,
                        threshold=loss.threshold, success=False, reason=reason)


def ransac(estimator: Estimator, threshold: float, confidence: float = 0.999,
           max_iterations: int = 10000, seed=0, min_support: int | None = None,
           batch_size: int = 64, lo_iterations: int = 3, lo_sample_size: int | None = None,
           final_refine: bool = True, min_iterations: int = 0,
           scoring: str = "msac", max_threshold: float | None = None) -> RansacResult:
    """LO-RANSAC (MSAC or MAGSAC++ scoring) over an :class:`Estimator`.

    Parameters
    ----------
    estimator : Estimator
    threshold : float
        Inlier threshold ``t`` on the residual (not squared): a data point
        is an inlier when ``residual² < t²``. Same units as the estimator's
        residuals (pixels for :class:`HomographyEstimator`).
    confidence : float in (0, 1]
        Probability of having drawn at least one all-inlier sample when
        stopping (1 runs ``max_iterations``).
    max_iterations : int
        Cap on the number of minimal samples evaluated.
    seed : int, SeedSequence or Generator — fed to ``np.random.default_rng``.
    min_support : int, optional
        Inliers needed for success; default ``sample_size + 1``. Models with
        less support are not locally optimised.
    batch_size : int
        Maximum number of samples solved and scored in one numpy call
        (further capped so that batch·N ≤ ``MAX_BATCH_ELEMENTS``). Batches
        start at ``INITIAL_BATCH`` and double, and never exceed the number
        of samples still needed, so little work is wasted when few are.
    lo_iterations : int
        Local optimisation steps per new best model: fit (``refine(final=
        False)``) on its inliers, re-threshold (re-weight), repeat while the
        cost drops.
    lo_sample_size : int, optional
        Each LO fit uses at most this many inliers, drawn at random (the
        non-minimal inner sample of LO-RANSAC); default ``7·sample_size``
        (Lebeda et al. 2012). The final refinement uses all inliers.
    min_iterations : int
        Samples drawn at least, whatever the adaptive rule says (0: none);
        capped by ``max_iterations``.
    final_refine : bool
        Refit the best model on its inliers with ``refine(final=True)``
        (with ``"magsac"``: :data:`FINAL_IRLS` re-weighted refits, each
        with the weights of the previous model); the inliers are then those
        of the refit. The refit is trusted (it is the estimator's best fit of
        that set by its own criterion, e.g. one with affine terms, so its
        cost is not compared) unless it keeps fewer than ``min_support``
        inliers.
    scoring : "msac" | "magsac"
        The loss that scores models and weights the fits
        (:mod:`hafpipe.robust.loss`); ``threshold`` is the largest residual
        of an inlier in both (the reported inliers, ``min_support`` and the
        adaptive stopping count those).
    max_threshold : float, optional
        ``"magsac"`` only: the residual where its loss saturates (points up
        to it weigh in the fits); default
        :data:`~hafpipe.robust.loss.DEFAULT_MAX_THRESHOLD_RATIO` × threshold.

    Returns
    -------
    RansacResult
        ``success`` False (with ``reason``) when no model reached
        ``min_support``; this function never raises for that.

    Notes
    -----
    Within a batch, samples keep their draw order: the running best model
    and the adaptive bound ``required_iterations`` are updated sample by
    sample, and the loop stops at the first sample where the bound is met;
    later samples of that batch are discarded unseen. Local optimisation is
    run once per batch, on the batch's best model if it beats the previous
    best, so LO timing is the only way the batch size affects the result.
    """
    _check_parameters(threshold, confidence, max_iterations)
    loss = make_loss(scoring, threshold, max_threshold)
    max_iterations = int(max_iterations)
    n, k = int(estimator.n), int(estimator.sample_size)
    in_cost = loss.inlier_cost         # a loss below it is an inlier
    min_support = k + 1 if min_support is None else int(min_support)
    lo_cap = 7 * k if lo_sample_size is None else int(lo_sample_size)
    if n < max(k, min_support):
        return _failed(n, 0, 0, loss,
                       f"{n} data points, fewer than the sample size {k} or the "
                       f"minimum support {min_support}")
    rng = np.random.default_rng(seed)
    # LO draws its inner samples from its own stream, so that the minimal
    # samples are the same whatever the batch size and LO settings.
    lo_rng = rng.spawn(1)[0]
    sample_ok = getattr(estimator, "sample_ok", None)
    batch_size = max(1, min(int(batch_size), MAX_BATCH_ELEMENTS // n))

    best_model, best_r2, best_cost, best_count = None, None, math.inf, 0
    needed, done, refinements = max_iterations, 0, 0
    b_cur = min(INITIAL_BATCH, batch_size)
    while done < needed:
        idx = _draw(rng, n, k, min(b_cur, needed - done))
        b_cur = min(2 * b_cur, batch_size)
        b = idx.shape[0]
        if b == 0:
            continue
        cost = np.full(b, math.inf)
        valid = np.ones(b, bool) if sample_ok is None else np.asarray(sample_ok(idx), bool)
        rows = np.full(b, -1)
        models = None
        if valid.any():
            models, ok = estimator.solve(idx[valid])
            pos = np.flatnonzero(valid)[ok]
            models = models[ok]
            if pos.size:
                r2 = estimator.residuals(models, out=scratch.get("r2", (pos.size, n)))
                # The loss in place: an inlier costs less than in_cost; NaN gets the cap.
                loss.cost_(r2)
                cost[pos] = r2.sum(axis=1)
                rows[pos] = np.arange(pos.size)

        # Replay the batch in draw order: new-best events and the stopping point.
        before = np.minimum.accumulate(np.concatenate([[best_cost], cost[:-1]]))
        events = np.flatnonzero(cost < before)
        stop, batch_best = b - 1, -1
        for i, e in enumerate(events):
            batch_best = e
            cnt = int(np.count_nonzero(r2[rows[e]] < in_cost))
            needed = max(required_iterations(cnt, n, k, confidence, max_iterations),
                         min(min_iterations, max_iterations))
            next_event = events[i + 1] if i + 1 < events.size else b
            j = max(e, needed - done - 1)
            if j < next_event:
                stop = min(stop, j)
                break
        if batch_best >= 0:
            # cnt: the inliers of batch_best, counted by the last pass of the loop above
            row = r2[rows[batch_best]].copy()
            model, c = models[rows[batch_best]], float(cost[batch_best])
            if cnt >= min_support and lo_iterations > 0:
                model, row, c, cnt, nref = _local_optimisation(
                    estimator, model, row, c, loss, lo_rng, lo_iterations, lo_cap, k)
                refinements += nref
            best_model, best_r2, best_cost, best_count = model, row, c, cnt
            needed = max(required_iterations(best_count, n, k, confidence, max_iterations),
                         min(min_iterations, max_iterations))
        done += stop + 1

    if best_model is None or best_count < min_support:
        return _failed(n, done, refinements, loss,
                       f"no model with at least {min_support} inliers in {done} samples "
                       f"(best had {best_count})")

    model = best_model
    inliers = best_r2 < in_cost
    full = None
    if final_refine:
        if loss.weighted:
            model, inliers, full, nref = _final_irls(estimator, model, loss, min_support)
            refinements += nref
        else:
            refinements += 1
            m2 = estimator.refine(inliers, model, final=True)
            if m2 is not None:
                r2f = estimator.residuals(np.asarray(m2)[None])[0]
                in2 = r2f < loss.inlier_t2
                if np.count_nonzero(in2) >= min_support:
                    model, inliers, full = m2, in2, r2f
    if full is None:
        full = estimator.residuals(np.asarray(model)[None])[0]
        inliers = full < loss.inlier_t2
    n_in = int(np.count_nonzero(inliers))
    score = float(loss.cost_(full.copy()).sum())
    return RansacResult(model=model, inliers=inliers, residuals=full, iterations=done,
                        n_inliers=n_in, score=score, refinements=refinements,
                        threshold=float(threshold), success=True)


def _local_optimisation(estimator, model, cost_row, cost, loss: Loss, rng, iterations,
                        cap, k):
    """Iterated re-fit on the inliers (``refine(final=False)``) while the cost drops.

    ``cost_row`` is the loss row of ``model``; the fits use the points below
    the loss's cut-off (``loss.t2``). A weighted loss re-weights every fit
    from the residuals of the previous model (σ-consensus++ of MAGSAC++).
    Returns (model, cost_row, cost, n_inliers, n_refits).
    """
    t2 = loss.t2
    nref = 0
    mask = cost_row < t2
    raw = estimator.residuals(np.asarray(model)[None])[0] if loss.weighted else None
    for _ in range(iterations):
        members = np.flatnonzero(mask)
        if members.size <= k:
            break
        fit = mask
        if members.size > cap:
            fit = np.zeros_like(mask)
            fit[rng.choice(members, cap, replace=False)] = True
        if loss.weighted:
            m2 = estimator.refine(fit, model, final=False,
                                  weights=np.where(fit, loss.weights(raw), 0.0))
        else:
            m2 = estimator.refine(fit, model, final=False)
        nref += 1
        if m2 is None:
            break
        r2n = estimator.residuals(np.asarray(m2)[None])[0]
        raw_n = r2n.copy() if loss.weighted else None
        loss.cost_(r2n)
        c2 = float(r2n.sum())
        if not c2 < cost:
            break
        new_mask = r2n < t2
        model, cost_row, cost, raw = m2, r2n, c2, raw_n
        if not loss.weighted and members.size <= cap and np.array_equal(new_mask, mask):
            break  # an exact re-fit of an unchanged set: converged
        mask = new_mask
    return model, cost_row, cost, int(np.count_nonzero(cost_row < loss.inlier_cost)), nref


#: Re-weighted final refits of a weighted loss (each from the previous model's weights).
FINAL_IRLS = 3


def _final_irls(estimator, model, loss: Loss, min_support):
    """The final fit of a weighted loss: :data:`FINAL_IRLS` rounds of
    ``refine(final=True, weights=w(r))`` (``repeat=True`` after the first),
    stopping when a round loses the minimum support (inliers below
    ``loss.threshold``) or fails. Returns (model, inliers, raw r², n_refits)."""
    raw = estimator.residuals(np.asarray(model)[None])[0]
    nref = 0
    for round_ in range(FINAL_IRLS):
        w = loss.weights(raw)
        fit = w > 0
        if np.count_nonzero(fit) < min_support:
            break
        if round_:
            m2 = estimator.refine(fit, model, final=True, weights=w, repeat=True)
        else:
            m2 = estimator.refine(fit, model, final=True, weights=w)
        nref += 1
        if m2 is None:
            break
        r2 = estimator.residuals(np.asarray(m2)[None])[0]
        if np.count_nonzero(r2 < loss.inlier_t2) < min_support:
            break
        model, raw = m2, r2
    return model, raw < loss.inlier_t2, raw, nref


# --------------------------------------------------------------------------
# homographies
# --------------------------------------------------------------------------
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
    """

    def __init__(self, problem: Problem, active=None, lm: bool = True):
        self.problem = problem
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
        # Orientation checks of a sample (see sample_ok).
        A = problem.A if self.active is None or problem.A is None else problem.A[self.active]
        self._det_sign = None if A is None else np.sign(
            A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0])
        self._x1, self._x2 = x1, x2

    def _global(self, idx):
        return idx if self.active is None else self.active[idx]

    def solve(self, idx):
        """Linear solves of a batch of samples (B, k) → Hn (B, 3, 3), ok (B,)."""
        return self.problem.solve(self._global(idx))

    def residuals(self, models, out=None):
        """Squared forward transfer errors in pixels², (B, 3, 3) → (B, N).

        ``u2' = (h1·x1)/(h3·x1)``; points mapped to infinity give inf/NaN.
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

    def sample_ok(self, idx):
        """Reject samples that no plane seen from the front of both cameras can give.

        For such a plane the depth factor ``s = h3·x1`` has one sign at every
        visible point, so ``det A_i = det H / s_i³`` has one sign (HA, HAF),
        and every triangle of a 4-point sample has the same orientation
        change between the images (DLT; Marquez-Neila et al. 2013, as in
        OpenCV). 3PT and HAF single-point samples are not tested.
        """
        idx = np.asarray(idx)
        k = idx.shape[1]
        ok = np.ones(idx.shape[0], bool)
        if self._det_sign is not None and k >= 2:
            d = self._det_sign[idx]
            ok &= np.all(d == d[:, :1], axis=1) & (d[:, 0] != 0)
        if self._det_sign is None and k == 4:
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

        ``final=False``: one weighted linear solve of the chosen solver.
        ``final=True``: the steps of :meth:`Problem.fit` — the automatic
        affine-σ estimate (:meth:`Problem.update_affine_sigma`), then
        :func:`lm_refine` from ``model`` on the weighted geometric cost of
        :mod:`hafpipe.solvers.refine` when ``lm``, else (or without
        ``model``) the weighted linear solve.
        ``weights`` (N,) ≥ 0, optional: IRLS weights of the correspondences
        (MAGSAC++); each one's point and affine terms are multiplied by its
        weight (its rows by the square root). ``repeat``: a further round
        of the final fit — LM from ``model`` with the affine σ and gating of
        the first round, not estimated again.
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
            H, ok = pb.solve(idx, scale)
            return H if ok else None
        # Final fit = Problem.fit's steps: the σ estimate on this set, then
        # LM (from the current model, close to the optimum already) or the
        # linear solve with the new weights.
        if repeat and model is not None and self.lm:   # σ kept from the first final fit
            _, _, A, pw, aw = pb.take(idx, scale)
            return lm_refine(model, pb.x1[idx], pb.x2[idx], A, pb.basis, pw, aw)
        if pb.update_affine_sigma(idx, scale, model) and self.lm and pb.sigma_fit is not None:
            return pb.sigma_fit             # the σ estimate's own LM fit at the new weights
        if model is None or not self.lm:
            model, ok = pb.solve(idx, scale)
            if not ok:
                return None
        if not self.lm:
            return model
        _, _, A, pw, aw = pb.take(idx, scale)
        return lm_refine(model, pb.x1[idx], pb.x2[idx], A, pb.basis, pw, aw)

    def to_pixels(self, Hn):
        """Normalized model(s) (..., 3, 3) → pixels with ``H[2, 2] = 1``."""
        return self.problem.to_pixels(Hn)


def _orient(a, b, c):
    """Signed doubled area of triangles (a, b, c), each (B, 2)."""
    return ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
            - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def default_min_inliers(sample_size: int) -> int:
    """A minimal sample plus one confirming correspondence, never fewer than 4."""
    return max(4, sample_size + 1)


def ransac_homography(x1, x2, affines=None, F=None, method="ha", threshold=2.0,
                      confidence=0.999, max_iterations=10000, seed=0, refine=True,
                      point_sigma=None, affine_sigma=None, affine_weights=None, *,
                      affine_sigma_scale=1.0, min_inliers=None, normalize=True,
                      batch_size=64, scoring="magsac", max_threshold=None) -> RansacResult:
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

    Returns
    -------
    RansacResult
        ``.H`` (3, 3) in pixels with ``H[2, 2] = 1``, ``.inliers`` (N,) bool,
        ``.iterations``, ``.n_inliers``, ``.score`` (robust cost, pixels²),
        ``.refinements``.

    Raises
    ------
    InputError
        Bad shapes or values, missing affines/F, too few correspondences,
        bad threshold/confidence/max_iterations/scoring.
    EstimationError
        No model with at least ``min_inliers`` inliers was found.
    """
    _check_parameters(threshold, confidence, max_iterations)
    if point_sigma is None:
        point_sigma = threshold / 2.0
    problem = prepare(x1, x2, affines, F, method, normalize, point_sigma, affine_sigma,
                      affine_weights, affine_sigma_scale=affine_sigma_scale)
    est = HomographyEstimator(problem, lm=refine)
    min_support = default_min_inliers(est.sample_size) if min_inliers is None else int(min_inliers)
    res = ransac(est, threshold, confidence, max_iterations, seed, min_support=min_support,
                 batch_size=batch_size, scoring=scoring, max_threshold=max_threshold)
    if not res.success:
        raise EstimationError(f"ransac_homography ({method}): {res.reason}")
    return _with_model(res, est.to_pixels(res.model))


def _with_model(res: RansacResult, model) -> RansacResult:
    return replace(res, model=model)
