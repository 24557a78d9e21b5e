"""The batched coarse-to-fine search of RHE (:func:`rhe`, :func:`rhe_many`).

``coarse`` angles on a uniform grid, the best ``candidates`` local maxima
re-sampled with ``fine`` angles over ± one coarse step (both on patches
sub-sampled every ``coarse_stride`` pixels), then Brent's bounded
minimisation on the full patches (see :mod:`hafpipe.solvers.rhe`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError
from ...geometry.cameras import triangulate_optimal
from ...types import as_points
from .ncc import INVALID_SCORE, _pair_score, _Scorer, prepare_image
from .pencil import _pencil, _validate_calibration, _validate_pair

__all__ = ["RHEResult", "RHEOptions", "rhe", "rhe_many"]


@dataclass(frozen=True)
class RHEResult:
    """Outcome of one RHE estimate (a failure is a value with a reason).

    Attributes
    ----------
    ok : bool — False when the pair does not determine a plane.
    reason : str or None — why it failed.
    H : (3, 3) or None — ``x2 ≃ H x1``, ``H[2,2] = 1``.
    alpha : float — rotation angle in (0, π) (module docstring), NaN on failure.
    normal : (3,) or None — plane ``nᵀX1 = d`` in camera-1 coordinates, ``d > 0``.
    d : float — plane distance from camera 1 (units of t).
    score : float — mean NCC of the two patches at ``alpha`` (in [−1, 1]).
    ncc : (2,) — NCC of each patch at ``alpha``.
    X : (2, 3) — the triangulated points p1, p2 (camera-1 frame).
    n_evaluations : int — number of angles scored.
    alphas, scores : (K,) or None — only with ``return_scores=True``: the
        angles of the search grids, sorted, and their scores (for
        :func:`rhe`, on the sub-sampled patches; the refinement's angles are
        not included; for :func:`rhe_bruteforce`, every angle).
    """

    ok: bool
    reason: str | None = None
    H: np.ndarray | None = None
    alpha: float = float("nan")
    normal: np.ndarray | None = None
    d: float = float("nan")
    score: float = float("nan")
    ncc: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    X: np.ndarray | None = None
    n_evaluations: int = 0
    alphas: np.ndarray | None = None
    scores: np.ndarray | None = None


def _check_options(patch_size, coarse, fine, candidates, min_valid):
    if int(patch_size) != patch_size or patch_size < 3:
        raise InputError(f"patch_size must be an integer ≥ 3, got {patch_size}")
    if int(coarse) != coarse or coarse < 3:
        raise InputError(f"coarse must be an integer ≥ 3, got {coarse}")
    if int(fine) != fine or fine < 0:
        raise InputError(f"fine must be a non-negative integer, got {fine}")
    if int(candidates) != candidates or candidates < 1:
        raise InputError(f"candidates must be a positive integer, got {candidates}")
    if not 0.0 < min_valid <= 1.0:
        raise InputError(f"min_valid must be in (0, 1], got {min_valid}")


# ---------------------------------------------------------------------------
# Geometry of the pencil of planes through p1p2

def _local_maxima(scores, k):
    """Indices of the k best local maxima of a periodic sequence."""
    left, right = np.roll(scores, 1), np.roll(scores, -1)
    peaks = np.flatnonzero((scores >= left) & (scores >= right))
    if len(peaks) == 0:  # pragma: no cover - a finite sequence has a maximum
        peaks = np.array([int(np.argmax(scores))])
    return peaks[np.argsort(-scores[peaks])][:k]


def _wrap(alpha):
    """Angle of the same plane in [0, π)."""
    return float(np.mod(alpha, np.pi))


def _search(scorer, coarse, fine, candidates, tol, return_scores):
    """Coarse grid → fine grids around the best peaks → Brent refinement.

    The two grids score the sub-sampled patches (level 1), the refinement the
    full ones (level 0). Returns the best angle, its full-patch score and,
    with ``return_scores``, the grid angles and their (level-1) scores.
    """
    from scipy.optimize import minimize_scalar

    step = np.pi / coarse
    grid = (np.arange(coarse) + 0.5) * step
    s_grid = scorer.score(grid, level=1)
    all_a, all_s = grid, s_grid
    best = _local_maxima(s_grid, candidates)
    fstep = step
    if fine > 0:
        # `fine` new angles strictly inside (α_c − step, α_c + step) per peak.
        off = (np.arange(1, fine + 1) / (fine + 1) * 2.0 - 1.0) * step
        cand = (grid[best][:, None] + off[None, :]).ravel()
        all_a = np.concatenate([grid, cand])
        all_s = np.concatenate([s_grid, scorer.score(cand, level=1)])
        fstep = 2.0 * step / (fine + 1)
    a0 = float(all_a[int(np.argmax(all_s))])
    s0 = float(scorer.score([a0])[0])
    if s0 > INVALID_SCORE:
        # Brent's bounded method: golden-section steps, parabolic when it can.
        res = minimize_scalar(lambda a: -float(scorer.score([a])[0]),
                              bounds=(a0 - fstep, a0 + fstep), method="bounded",
                              options={"xatol": tol})
        if -res.fun > s0:
            a0, s0 = float(res.x), -float(res.fun)
    alphas = scores = None
    if return_scores:
        alphas = np.mod(all_a, np.pi)
        order = np.argsort(alphas)
        alphas, scores = alphas[order], all_s[order]
    return a0, s0, alphas, scores


def _result(pencil, scorer_ncc, K1, K2, R, t, alpha, n_eval, alphas=None, scores=None):
    alpha = _wrap(alpha)
    if not 0.0 < alpha < np.pi:
        return RHEResult(ok=False, reason="best plane is seen edge-on by camera 1",
                         X=pencil.X, n_evaluations=n_eval)
    ncc = np.asarray(scorer_ncc(alpha), dtype=np.float64)
    score = float(_pair_score(ncc))
    if score <= INVALID_SCORE:
        return RHEResult(ok=False, reason="no plane of the pencil keeps the patches in image 2",
                         X=pencil.X, n_evaluations=n_eval, alphas=alphas, scores=scores)
    H, n, d = pencil.homography(K1, K2, R, t, alpha)
    return RHEResult(ok=True, H=H, alpha=alpha, normal=n, d=d, score=score, ncc=ncc,
                     X=pencil.X, n_evaluations=n_eval, alphas=alphas, scores=scores)


@dataclass(frozen=True)
class RHEOptions:
    """Search options of :func:`rhe` (validated on construction).

    Attributes
    ----------
    patch_size : side in pixels of the square patch around each point in
        image 1 (the paper used 60–120).
    coarse : angles of the uniform grid over (0, π) (step π/coarse).
    fine : angles added within ± one coarse step of each candidate peak.
    candidates : coarse local maxima refined by the fine grid.
    coarse_stride : the coarse and fine grids score every
        ``coarse_stride``-th pixel of the patches (both directions); the final
        refinement always uses every pixel.
    tol : angular tolerance (rad) of the final Brent refinement.
    min_valid : smallest fraction of a patch that must be observable in
        both images for its NCC to count.
    """

    patch_size: int = 61
    coarse: int = 36
    fine: int = 8
    candidates: int = 3
    coarse_stride: int = 2
    tol: float = 1e-4
    min_valid: float = 0.5

    def __post_init__(self):
        _check_options(self.patch_size, self.coarse, self.fine, self.candidates,
                       self.min_valid)
        if int(self.coarse_stride) != self.coarse_stride or not \
                1 <= self.coarse_stride <= self.patch_size // 2:
            raise InputError(f"coarse_stride must be an integer in 1..patch_size//2, "
                             f"got {self.coarse_stride}")
        if not 0 < self.tol < 0.1:
            raise InputError(f"tol must be in (0, 0.1) rad, got {self.tol}")
        for name in ("patch_size", "coarse", "fine", "candidates", "coarse_stride"):
            object.__setattr__(self, name, int(getattr(self, name)))


def _rhe_prepared(img1, img2, K1, K2, R, t, X, x1c, opt: RHEOptions, return_scores):
    pencil, reason = _pencil(K1, K2, R, t, X, x1c)
    if pencil is None:
        return RHEResult(ok=False, reason=reason, X=X)
    scorer = _Scorer(img1, img2, pencil, np.linalg.inv(K1), opt.patch_size, opt.min_valid,
                     opt.coarse_stride)
    if scorer.flat:
        return RHEResult(ok=False, reason="a patch of image 1 is textureless", X=X)
    alpha, _, alphas, scores = _search(scorer, opt.coarse, opt.fine, opt.candidates,
                                       opt.tol, return_scores)
    return _result(pencil, lambda a: scorer([a])[0], K1, K2, R, t, alpha,
                   scorer.n_evaluations, alphas, scores)


def rhe(image1, image2, K1, K2, R, t, x1_pair, x2_pair, patch_size: int = 61,
        coarse: int = 36, fine: int = 8, candidates: int = 3, coarse_stride: int = 2,
        tol: float = 1e-4, min_valid: float = 0.5,
        return_scores: bool = False) -> RHEResult:
    """Homography of the plane through two point correspondences, by rotation.

    Barath & Hajder, section 3 (RHE), with the batched coarse-to-fine search of
    the module docstring instead of the paper's exhaustive loop.

    Parameters
    ----------
    image1, image2 : (H, W) grey images (converted to float32).
    K1, K2 : (3, 3) intrinsics; R : (3, 3), t : (3,) with ``X2 = R X1 + t``.
    x1_pair, x2_pair : (2, 2) the two points in image 1 and image 2 (rows).
    patch_size, coarse, fine, candidates, coarse_stride, tol, min_valid :
        search options, see :class:`RHEOptions`.
    return_scores : keep the angles of the two grids and their scores
        (sub-sampled patches) in the result.

    Returns
    -------
    RHEResult — ``ok=False`` with a reason for a degenerate pair (coincident
    points, points behind a camera, segment aimed at a camera centre,
    textureless patch, no observable plane).

    Raises
    ------
    InputError
        Wrong shapes or non-finite input, bad options.
    """
    opt = RHEOptions(patch_size, coarse, fine, candidates, coarse_stride, tol, min_valid)
    img1, img2 = prepare_image(image1, "image1"), prepare_image(image2, "image2")
    K1, K2, R, t = _validate_calibration(K1, K2, R, t)
    x1, x2 = _validate_pair(x1_pair, x2_pair)
    X, x1c, _ = triangulate_optimal(K1, K2, R, t, x1, x2)
    return _rhe_prepared(img1, img2, K1, K2, R, t, X, x1c, opt, return_scores)


def rhe_many(image1, image2, K1, K2, R, t, x1, x2, pairs, patch_size: int = 61,
             coarse: int = 36, fine: int = 8, candidates: int = 3, coarse_stride: int = 2,
             tol: float = 1e-4, min_valid: float = 0.5,
             return_scores: bool = False) -> list[RHEResult]:
    """RHE for many point pairs of one image pair (e.g. a plane's Delaunay edges).

    The images are converted and all points triangulated once.

    Parameters
    ----------
    image1, image2, K1, K2, R, t : as in :func:`rhe`.
    x1, x2 : (N, 2) matched points.
    pairs : (E, 2) integer indices into x1/x2, one estimate per row.
    patch_size, coarse, fine, candidates, coarse_stride, tol, min_valid,
    return_scores : as in :func:`rhe`.

    Returns
    -------
    list of E :class:`RHEResult`, in the order of ``pairs``.
    """
    opt = RHEOptions(patch_size, coarse, fine, candidates, coarse_stride, tol, min_valid)
    img1, img2 = prepare_image(image1, "image1"), prepare_image(image2, "image2")
    K1, K2, R, t = _validate_calibration(K1, K2, R, t)
    x1 = as_points(x1, "x1")
    x2 = as_points(x2, "x2", n=len(x1))
    pairs = np.asarray(pairs)
    if pairs.size == 0:
        return []
    if pairs.ndim != 2 or pairs.shape[1] != 2 or not np.issubdtype(pairs.dtype, np.integer):
        raise InputError(f"pairs must be an (E, 2) integer array, got {pairs.shape} {pairs.dtype}")
    if pairs.min() < 0 or pairs.max() >= len(x1):
        raise InputError(f"pairs index outside 0..{len(x1) - 1}")
    X, x1c, _ = triangulate_optimal(K1, K2, R, t, x1, x2)
    return [_rhe_prepared(img1, img2, K1, K2, R, t, X[list(e)], x1c[list(e)], opt,
                          return_scores)
            for e in pairs]
