"""Generic, batched LO-RANSAC (MSAC or MAGSAC++ scoring).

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

Scoring defaults differ by entry point, on purpose and stated in each
signature: :func:`ransac` (this generic loop) ``"msac"``;
:func:`hafpipe.robust.homography.ransac_homography` ``"magsac"`` (as the
pipeline's ``estimate.scoring``); :func:`hafpipe.robust.sequential.segment_planes`
``"msac"``.

The homography estimator built on it, ``HomographyEstimator``, and
``ransac_homography`` live in :mod:`hafpipe.robust.homography` (which
imports this module, not the reverse).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import InputError
from ..scratch import MAX_BATCH_ELEMENTS, scratch
from ..types import MAX_MAGNITUDE, check_count, check_positive, check_probability, check_seed
from .loss import Loss, make_loss

__all__ = ["Estimator", "RansacResult", "ransac", "required_iterations", "check_parameters",
           "FINAL_IRLS"]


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
    refine(inliers, model=None, final=False, weights=None, repeat=False) -> model or None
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
        estimated besides the model (HA's affine σ). Estimators used only
        with ``"msac"`` are never passed either keyword and may omit them.
    sample_ok(idx) -> (B,) bool
        Cheap test that rejects samples before solving them (degenerate or
        geometrically inconsistent minimal sets). Optional: :func:`ransac`
        accepts every sample of an estimator that has no ``sample_ok``.
    score(models, loss, out) -> (B,) or None
        Optional, speed only: the loss rows of ``models`` under ``loss``
        written into ``out`` (B, N) — what ``loss.cost_(residuals(models))``
        gives — and their sums, in one pass (a compiled kernel); None when
        it cannot (then :func:`ransac` uses ``residuals`` and the loss).
    evaluate(model, loss) -> tuple or None
        Optional, speed only: for one model, ``(r² (N,), loss row (N,),
        IRLS weights (N,) or None, Σ loss, number of inliers)`` — what
        ``residuals``, ``loss.cost_`` and ``loss.weights`` give — used by
        the local optimisation and the final fit; None when it cannot.
    """

    sample_size: int
    n: int

    def solve(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def residuals(self, models: np.ndarray, out: np.ndarray | None = None) -> np.ndarray: ...

    def refine(self, inliers: np.ndarray, model: Any = None, final: bool = False,
               weights: np.ndarray | None = None, repeat: bool = False) -> Any | None: ...

    # sample_ok(idx) is optional (see above), so it is not a member of the
    # Protocol: isinstance(est, Estimator) holds for estimators without it.


@dataclass(frozen=True, eq=False)
class RansacResult:
    """Outcome of :func:`ransac` (a failure is a value, not an exception).

    Attributes
    ----------
    model : the best model, or None on failure. For
        :func:`~hafpipe.robust.homography.ransac_homography` a (3, 3)
        homography in pixels with ``H[2, 2] = 1``; for a bare
        :class:`~hafpipe.robust.homography.HomographyEstimator` the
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
    covariance : the first-order covariance of ``model``, or None: for
        :func:`~hafpipe.robust.homography.ransac_homography` a
        :class:`hafpipe.solvers.covariance.HomographyCovariance` of the
        final fit on ``inliers`` (None when it is not computable); the
        generic loop leaves it None.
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
    covariance: Any = None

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
def check_parameters(threshold, confidence, max_iterations):
    """Validate the common RANSAC parameters.

    Raises
    ------
    InputError
        ``threshold`` not a positive number of pixels (at most
        :data:`hafpipe.types.MAX_MAGNITUDE`), ``confidence`` outside (0, 1],
        ``max_iterations`` not a positive integer; the message names the
        argument.
    """
    check_positive(threshold, "threshold", MAX_MAGNITUDE)
    check_probability(confidence, "confidence")
    check_count(max_iterations, "max_iterations")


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
        residuals (pixels for
        :class:`~hafpipe.robust.homography.HomographyEstimator`).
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
    scoring : "msac" (default here) | "magsac"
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
    check_parameters(threshold, confidence, max_iterations)
    check_seed(seed)
    check_count(batch_size, "batch_size")
    check_count(min_support, "min_support", minimum=0, optional=True)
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
    score = getattr(estimator, "score", None)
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
                r2 = scratch.get("r2", (pos.size, n))
                sums = None if score is None else score(models, loss, r2)
                if sums is None:
                    r2 = estimator.residuals(models, out=r2)
                    # The loss in place: an inlier costs less than in_cost; NaN gets the cap.
                    loss.cost_(r2)
                    sums = r2.sum(axis=1)
                cost[pos] = sums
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
    wts = None
    if loss.weighted:
        ev = _evaluate(estimator, model, loss)
        wts = ev[2] if ev[2] is not None else loss.weights(ev[0])
    for _ in range(iterations):
        members = np.flatnonzero(mask)
        if members.size <= k:
            break
        fit = mask
        if members.size > cap:
            fit = np.zeros_like(mask)
            fit[rng.choice(members, cap, replace=False)] = True
        if loss.weighted:
            m2 = estimator.refine(fit, model, final=False, weights=np.where(fit, wts, 0.0))
        else:
            m2 = estimator.refine(fit, model, final=False)
        nref += 1
        if m2 is None:
            break
        raw_n, r2n, w_n, c2, _ = _evaluate(estimator, m2, loss)
        if not c2 < cost:
            break
        new_mask = r2n < t2
        model, cost_row, cost = m2, r2n, c2
        if loss.weighted:
            wts = w_n if w_n is not None else loss.weights(raw_n)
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
    raw, _, w, _, _ = _evaluate(estimator, model, loss)
    if w is None:
        w = loss.weights(raw)
    nref = 0
    for round_ in range(FINAL_IRLS):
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
        r2, _, w2, _, n_in = _evaluate(estimator, m2, loss)
        if n_in < min_support:
            break
        model, raw = m2, r2
        w = w2 if w2 is not None else loss.weights(raw)
    return model, raw < loss.inlier_t2, raw, nref


def _evaluate(estimator, model, loss: Loss):
    """(r² (N,), loss row (N,), IRLS weights (N,) or None, Σ loss, inliers) of
    one model: the estimator's compiled ``evaluate`` when it has one (and it
    does not decline), else ``residuals`` and the loss in numpy (weights None:
    computed by the caller only where needed)."""
    ev = getattr(estimator, "evaluate", None)
    out = None if ev is None else ev(model, loss)
    if out is not None:
        return out
    raw = estimator.residuals(np.asarray(model)[None])[0]
    row = loss.cost_(raw.copy())
    return raw, row, None, float(row.sum()), int(np.count_nonzero(raw < loss.inlier_t2))

