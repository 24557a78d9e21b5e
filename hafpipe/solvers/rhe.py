"""RHE — rotary homography estimation (Barath & Hajder, section 3).

With calibrated cameras (``X2 = R X1 + t``), two point correspondences are
triangulated to p1, p2 (camera-1 frame, Hartley–Sturm optimal correction).
Every plane through the segment p1p2 is one rotation angle α about it, and
induces ``H_α = K2 (R + t n_αᵀ/d_α) K1⁻¹``; α is chosen by photo-consistency:
the normalized cross-correlation (NCC) of the patches around the two point
projections in image 1 with image 2 sampled through H_α.

Parametrisation of the pencil of planes. With ``u = (p2 − p1)/‖p2 − p1‖``,
``e_a = (p1 × p2)/‖p1 × p2‖`` (normal of the plane through the segment *and*
camera 1's centre) and ``e_b = u × e_a`` oriented so that ``e_bᵀ p1 > 0``::

    n_α = cos α · e_a + sin α · e_b,    d_α = n_αᵀ p1 = sin α · e_bᵀ p1,
    H_α ∝ d_α K2 R K1⁻¹ + K2 t n_αᵀ K1⁻¹ = cos α · G_a + sin α · G_b,
    G_a = K2 t e_aᵀ K1⁻¹,   G_b = K2 ((e_bᵀp1) R + t e_bᵀ) K1⁻¹.

So α ∈ (0, π) covers every plane of the pencil once (n and −n are the same
plane), ``d_α > 0`` throughout (the orientation of :mod:`hafpipe.geometry.normals`),
α = π/2 is the plane facing camera 1 most directly and the excluded end
points α → 0, π are the plane seen edge-on by camera 1. Because H_α is
linear in (cos α, sin α), the pixels of both patches are mapped for many α
at once by two precomputed 3-vectors per pixel.

Search (:func:`rhe`): ``coarse`` angles on a uniform grid, the best
``candidates`` local maxima of the score (the pencil is periodic in α with
period π) each re-sampled with ``fine`` angles over ± one coarse step — both
grids on patches sub-sampled every ``coarse_stride`` pixels — and Brent's
bounded scalar minimisation (golden section + parabolic steps) on the full
patches over ± one fine step around the best. :func:`rhe_bruteforce` is the
paper's exhaustive loop — angle by angle, patch by patch — kept as a
reference.

Score of an angle: the mean of the two patches' NCC (the paper sums them).
Patches are the ``patch_size``² pixels of image 1 centred on the pixel
nearest each (corrected) point, mapped through the full H_α (not its local
affine approximation). Image conventions: grey images, pixel centres at
integer coordinates (OpenCV's), bilinear sampling by ``cv2.remap`` (1/32 px
sub-pixel grid). Patch pixels outside either image, or whose plane point is
behind a camera, are masked out of the NCC; an angle at which either patch
keeps less than ``min_valid`` of its pixels is invalid (score −1).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.cameras import _as_array, depths, triangulate_optimal
from ..errors import DegenerateConfigurationError, InputError
from ..geometry import apply_homography, homography_from_plane
from ..types import as_points

__all__ = ["RHEResult", "RHEOptions", "rhe", "rhe_many", "rhe_bruteforce",
           "homography_of_angle", "prepare_image"]

#: Score of an angle whose patches are (mostly) not observable.
INVALID_SCORE = -1.0

#: cv2.remap needs maps with fewer than SHRT_MAX rows.
_REMAP_MAX_ROWS = 32000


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


def prepare_image(image, name: str = "image") -> np.ndarray:
    """A grey image as a C-contiguous float32 (H, W) array (values unchanged)."""
    try:
        a = np.asarray(image)
    except (TypeError, ValueError) as exc:  # pragma: no cover - exotic input
        raise InputError(f"{name} must be an array: {exc}") from None
    if a.ndim != 2:
        raise InputError(f"{name} must be a grey (H, W) image, got shape {a.shape}")
    if a.shape[0] < 2 or a.shape[1] < 2:
        raise InputError(f"{name} is too small: {a.shape}")
    if not np.issubdtype(a.dtype, np.number):
        raise InputError(f"{name} must be numeric, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf")
    return a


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
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class _Pencil:
    """Planes through segment p1p2: ``n_α = cos α e_a + sin α e_b``."""

    X: np.ndarray        # (2, 3) p1, p2
    x1: np.ndarray       # (2, 2) their projections in image 1
    e_a: np.ndarray
    e_b: np.ndarray
    Ga: np.ndarray       # (3, 3): H_α ∝ cos α Ga + sin α Gb
    Gb: np.ndarray

    def plane(self, alpha):
        n = np.cos(alpha) * self.e_a + np.sin(alpha) * self.e_b
        return n, float(n @ self.X[0])

    def homography(self, K1, K2, R, t, alpha):
        n, d = self.plane(alpha)
        return homography_from_plane(K1, K2, R, t, n, d), n, d


def _pencil(K1, K2, R, t, X, x1c, rel_tol=1e-6):
    """Build the pencil, or return the reason why the pair is degenerate."""
    p1, p2 = X
    if not np.all(np.isfinite(X)):
        return None, "a point triangulates to infinity (no parallax)"
    z1, z2 = depths(R, t, X)
    if np.any(z1 <= 0) or np.any(z2 <= 0):
        return None, "a triangulated point is behind a camera"
    scale = max(np.linalg.norm(p1), np.linalg.norm(p2))
    seg = p2 - p1
    if np.linalg.norm(seg) <= rel_tol * scale:
        return None, "the two points coincide"
    u = seg / np.linalg.norm(seg)
    c = np.cross(p1, p2)
    if np.linalg.norm(c) <= rel_tol * scale ** 2:
        return None, "the segment points at camera 1 (all its planes are seen edge-on)"
    C2 = -R.T @ t
    if np.linalg.norm(np.cross(p1 - C2, p2 - C2)) <= rel_tol * scale ** 2:
        return None, "the segment points at camera 2 (all its planes are seen edge-on)"
    e_a = c / np.linalg.norm(c)
    e_b = np.cross(u, e_a)
    if e_b @ p1 < 0:
        e_b = -e_b
    K1inv = np.linalg.inv(K1)
    Ga = K2 @ np.outer(t, e_a) @ K1inv
    Gb = K2 @ ((e_b @ p1) * R + np.outer(t, e_b)) @ K1inv
    return _Pencil(X=X, x1=x1c, e_a=e_a, e_b=e_b, Ga=Ga, Gb=Gb), None


# ---------------------------------------------------------------------------
# Patches and masked NCC
# ---------------------------------------------------------------------------

def _patch_grid(image1, centres, patch_size):
    """Integer pixel grid around each centre and image 1's values there.

    Returns q (2, M, 2) float64 pixel coordinates, values (2, M) float32,
    mask (2, M) bool (inside image 1).
    """
    r = patch_size // 2
    o = np.arange(-r, patch_size - r)
    ou, ov = np.meshgrid(o, o)
    off = np.stack([ou.ravel(), ov.ravel()], axis=1)                # (M, 2)
    c = np.rint(centres).astype(np.int64)                            # (2, 2)
    q = c[:, None, :] + off[None]                                    # (2, M, 2)
    h, w = image1.shape
    inside = (q[..., 0] >= 0) & (q[..., 0] < w) & (q[..., 1] >= 0) & (q[..., 1] < h)
    vals = image1[np.clip(q[..., 1], 0, h - 1), np.clip(q[..., 0], 0, w - 1)]
    return q.astype(np.float64), np.where(inside, vals, 0.0).astype(np.float32), inside


def _masked_ncc(a, ma, b, mb, min_valid):
    """NCC of a (..., M) with b (..., M) over the pixels valid in both.

    Means and variances are taken over the common valid pixels only. Returns
    (...,) scores; patches with too few valid pixels score ``INVALID_SCORE``
    and flat ones 0.
    """
    # float64 and centred on a's mean: the reference favours precision.
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    m = (ma & mb).astype(np.float64)
    n = m.sum(-1)
    mu = (a * m).sum(-1, keepdims=True) / np.maximum(n, 1.0)[..., None]
    a, b = a - mu, b - mu
    am, bm = a * m, b * m
    full = ma.shape[-1]
    return _ncc_from_sums(n, am.sum(-1), bm.sum(-1), (am * b).sum(-1), (am * a).sum(-1),
                          (bm * b).sum(-1), min_valid * full)


def _ncc_from_sums(n, sa, sb, sab, saa, sbb, min_count):
    """Masked NCC from its sums over the common valid pixels (any float dtype,
    kept): n = Σ m, sa = Σ m a, sb = Σ m b, sab = Σ m a b, saa = Σ m a², sbb = Σ m b².

    Flat patches score 0; fewer than ``min_count`` valid pixels ``INVALID_SCORE``.
    """
    nn = np.maximum(n, 1.0)
    cov = sab - sa * sb / nn
    va = saa - sa * sa / nn
    vb = sbb - sb * sb / nn
    den = np.sqrt(np.maximum(va, 0.0) * np.maximum(vb, 0.0))
    tiny = 1e-12 * nn
    ncc = np.where(den > tiny, cov / np.where(den > tiny, den, 1.0), 0.0)
    return np.where(n >= min_count, ncc, INVALID_SCORE)


class _Level:
    """One sampling of both patches: per-pixel coefficients and NCC weights.

    ``coef`` (2, 4, 2, M): for cos α and sin α, four linear forms of each
    pixel q of each patch — the homogeneous image-2 point
    ``H_α q = cos α·Ga q + sin α·Gb q`` and the sign of the depth of the plane
    point on q's ray, ``n_αᵀ K1⁻¹ q``.
    """

    def __init__(self, coef, a, ma, mu, side):
        self.side = side
        self.M = a.shape[1]                 # pixels per patch
        self.coef = np.ascontiguousarray(coef.reshape(2, -1), dtype=np.float32)   # (2, 8M)
        maf = ma.astype(np.float32)
        # NCC is invariant to an offset per patch: centring both images on the
        # mean μ of the image-1 patch keeps the float32 sums well conditioned.
        self.mu = mu.astype(np.float32)[None, :, None]                  # (1, 2, 1)
        a = np.where(ma, a - mu[:, None], 0.0).astype(np.float32)
        # Right-hand sides of the NCC sums (a is 0 outside image 1).
        self.W_ok = np.stack([a, a * a, maf], axis=-1)                   # (2, M, 3)
        self.W_b = np.stack([a, maf], axis=-1)                           # (2, M, 2)
        self.maf = maf


class _Scorer:
    """Scores many angles of one pencil at once (the fast path).

    ``score(alphas, level)`` maps all patch pixels for all angles with one
    matrix product, samples image 2 with one ``cv2.remap`` call on a stacked
    map, and forms every masked NCC from six sums computed as matrix
    products. Level 0 is the full patch, level 1 every ``stride``-th pixel.
    """

    def __init__(self, image1, image2, pencil, K1inv, patch_size, min_valid, stride=1):
        import cv2

        self._cv2 = cv2
        self.image2 = image2
        self.h2, self.w2 = image2.shape
        self.min_valid = min_valid
        q, a, ma = _patch_grid(image1, pencil.x1, patch_size)
        va = np.where(ma, a, 0).astype(np.float64)
        n = np.maximum(ma.sum(-1), 1)
        mu = va.sum(-1) / n
        var = (va ** 2).sum(-1) / n - mu ** 2
        self.flat = bool(np.any(var <= 1e-12 * np.maximum(mu ** 2, 1e-12)))
        # All eight linear forms of all pixels in one product (8, 3) @ (3, 2M).
        forms = np.stack([np.vstack([pencil.Ga, pencil.e_a @ K1inv]),
                          np.vstack([pencil.Gb, pencil.e_b @ K1inv])])            # (2, 4, 3)
        M = q.shape[1]
        coef = (forms.reshape(8, 3)[:, :2] @ q.reshape(-1, 2).T
                + forms.reshape(8, 3)[:, 2:]).reshape(2, 4, 2, M)
        self.levels = [_Level(coef, a, ma, mu, patch_size)]
        if stride == 1:
            self.levels.append(self.levels[0])
        else:
            r = patch_size // 2
            keep = (np.arange(patch_size) - r) % stride == 0            # centred sub-grid
            sel = (keep[:, None] & keep[None, :]).ravel()
            self.levels.append(_Level(coef[..., sel], a[:, sel], ma[:, sel], mu,
                                      int(keep.sum())))
        self.n_evaluations = 0

    def __call__(self, alphas, level=0):
        """NCC (K, 2) of both patches for angles (K,)."""
        cv2 = self._cv2
        L = self.levels[level]
        # α and α + π are the same plane (n → −n, d → −d): score in [0, π),
        # where d_α > 0 and H_α has the positive scale the masks assume.
        alphas = np.mod(np.atleast_1d(np.asarray(alphas, dtype=np.float64)), np.pi)
        chunk = max(1, _REMAP_MAX_ROWS // (2 * L.side))
        if len(alphas) > chunk:           # keep the stacked remap map within limits
            return np.concatenate([self(alphas[k:k + chunk], level)
                                   for k in range(0, len(alphas), chunk)])
        K, M = len(alphas), L.M
        cs = np.stack([np.cos(alphas), np.sin(alphas)], axis=1).astype(np.float32)
        Y = (cs @ L.coef).reshape(K, 4, 2, M)
        z, depth1 = Y[:, 2], Y[:, 3]
        bad = (z <= 0) | (depth1 <= 0)
        z = np.where(bad, np.float32(1.0), z)
        u = Y[:, 0] / z
        v = Y[:, 1] / z
        # Far-away or invalid samples → just outside the image (weight 0).
        np.clip(u, -2.0, self.w2 + 1.0, out=u)
        np.clip(v, -2.0, self.h2 + 1.0, out=v)
        u[bad] = -2.0
        # Valid: all bilinear neighbours with non-zero weight inside image 2.
        ok = ((u >= 0) & (u <= self.w2 - 1) & (v >= 0) & (v <= self.h2 - 1)).astype(np.float32)
        shape = (K * 2 * L.side, L.side)          # remap wants < 32767 rows and cols
        b = cv2.remap(self.image2, u.reshape(shape), v.reshape(shape), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        b = (b.reshape(K, 2, M) - L.mu) * ok                             # (K, 2, M)
        # Masked sums, with m = ok·ma: a is 0 where ma is 0 and b where ok is.
        okp, bp = ok.transpose(1, 0, 2), b.transpose(1, 0, 2)           # (2, K, M)
        s_ok = okp @ L.W_ok                       # Σ m a, Σ m a², Σ m  (2, K, 3)
        s_b = bp @ L.W_b                          # Σ m a b, Σ m b
        s_bb = (bp * bp) @ L.maf[:, :, None]      # Σ m b²
        sa, saa, n = s_ok[..., 0], s_ok[..., 1], s_ok[..., 2]
        sab, sb, sbb = s_b[..., 0], s_b[..., 1], s_bb[..., 0]
        ncc = _ncc_from_sums(n, sa, sb, sab, saa, sbb, self.min_valid * L.M)
        self.n_evaluations += K
        return ncc.T.astype(np.float64)                                  # (K, 2)

    def score(self, alphas, level=0):
        """Mean NCC of the two patches, (K,)."""
        return _pair_score(self(alphas, level))


def _pair_score(ncc):
    """Score of an angle from the NCC (..., 2) of its two patches.

    The mean (the paper sums the two similarities); an angle at which either
    patch is not observable is invalid.
    """
    return np.where(np.any(ncc <= INVALID_SCORE, axis=-1), INVALID_SCORE, ncc.mean(axis=-1))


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


def _validate_pair(x1_pair, x2_pair):
    x1 = as_points(x1_pair, "x1_pair", n=2)
    x2 = as_points(x2_pair, "x2_pair", n=2)
    return x1, x2


def _validate_calibration(K1, K2, R, t):
    return (_as_array(K1, (3, 3), "K1"), _as_array(K2, (3, 3), "K2"),
            _as_array(R, (3, 3), "R"), _as_array(t, (3,), "t"))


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


def rhe_bruteforce(image1, image2, K1, K2, R, t, x1_pair, x2_pair, patch_size: int = 61,
                   step: float = np.pi / 720, min_valid: float = 0.5,
                   return_scores: bool = False) -> RHEResult:
    """Reference RHE: the paper's exhaustive search, one angle and patch at a time.

    For each α on a uniform grid of spacing ``step`` over (0, π) (the paper's
    steps 1–3): the third point ``p3 = p1 + n_α × u`` fixes the plane through
    p1, p2, p3, its homography ``H_α = K2 (R + t nᵀ/d) K1⁻¹`` is formed, and
    each of the two patches is mapped through it and correlated on its own.
    (The paper correlates through the local affine ``A_α,i`` of H_α at each
    point; both implementations here use H_α itself, exact over the patch.)
    No batching and no refinement: the answer is the best grid angle. Same
    patches, sampling and masking as :func:`rhe`, so the two agree to within
    ``step``; it exists for :mod:`hafpipe.bench.rhe_speed`.

    Parameters
    ----------
    image1, image2, K1, K2, R, t, x1_pair, x2_pair, patch_size, min_valid,
    return_scores : as in :func:`rhe`.
    step : angular spacing in radians (default 0.25°).

    Returns
    -------
    RHEResult.
    """
    import cv2

    _check_options(patch_size, 3, 0, 1, min_valid)
    if not 0 < step < np.pi / 2:
        raise InputError(f"step must be in (0, π/2), got {step}")
    img1, img2 = prepare_image(image1, "image1"), prepare_image(image2, "image2")
    K1, K2, R, t = _validate_calibration(K1, K2, R, t)
    x1, x2 = _validate_pair(x1_pair, x2_pair)
    X, x1c, _ = triangulate_optimal(K1, K2, R, t, x1, x2)
    pencil, reason = _pencil(K1, K2, R, t, X, x1c)
    if pencil is None:
        return RHEResult(ok=False, reason=reason, X=X)
    q, a, ma = _patch_grid(img1, x1c, int(patch_size))
    P = int(patch_size)
    h2, w2 = img2.shape
    qh = np.concatenate([q, np.ones(q.shape[:-1] + (1,))], axis=-1)
    rays = qh @ np.linalg.inv(K1).T
    p1, p2 = X
    u = (p2 - p1) / np.linalg.norm(p2 - p1)
    alphas = np.arange(step / 2, np.pi, step)
    ncc = np.empty((len(alphas), 2))
    for k, alpha in enumerate(alphas):
        # Step 1: the third point and the plane through p1, p2, p3.
        n_alpha = np.cos(alpha) * pencil.e_a + np.sin(alpha) * pencil.e_b
        p3 = p1 + np.cross(n_alpha, u)
        n = np.cross(p2 - p1, p3 - p1)
        n /= np.linalg.norm(n)
        d = n @ p1
        if d < 0:
            n, d = -n, -d
        H = homography_from_plane(K1, K2, R, t, n, d)
        # Step 2: similarity of each patch on its own.
        for i in range(2):
            y = apply_homography(H, q[i])
            # A pixel is usable if its ray meets the plane in front of camera 1
            # and that point is in front of camera 2: the third homogeneous
            # coordinate of H q then has the sign it has at the (valid) point.
            ok = rays[i] @ n > 0
            ok &= (qh[i] @ H[2]) * (H[2] @ np.append(x1c[i], 1.0)) > 0
            ok &= np.all(np.isfinite(y), axis=1)
            ok &= (y[:, 0] >= 0) & (y[:, 0] <= w2 - 1) & (y[:, 1] >= 0) & (y[:, 1] <= h2 - 1)
            y = np.where(ok[:, None], y, -2.0).astype(np.float32).reshape(P, P, 2)
            b = cv2.remap(img2, y[..., 0], y[..., 1], cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0).ravel()
            ncc[k, i] = float(_masked_ncc(a[i], ma[i], b, ok, min_valid))
    scores = _pair_score(ncc)
    best = int(np.argmax(scores))
    return _result(pencil, lambda _alpha: ncc[best], K1, K2, R, t, alphas[best], len(alphas),
                   alphas if return_scores else None, scores if return_scores else None)


def homography_of_angle(K1, K2, R, t, x1_pair, x2_pair, alpha):
    """``(H_α, n_α, d_α)`` of the pencil through two correspondences at angle α.

    Parameters
    ----------
    K1, K2, R, t, x1_pair, x2_pair : as in :func:`rhe`.
    alpha : float, radians (module docstring's parametrisation).

    Raises
    ------
    DegenerateConfigurationError
        The pair does not span a pencil of observable planes.
    """
    K1, K2, R, t = _validate_calibration(K1, K2, R, t)
    x1, x2 = _validate_pair(x1_pair, x2_pair)
    X, x1c, _ = triangulate_optimal(K1, K2, R, t, x1, x2)
    pencil, reason = _pencil(K1, K2, R, t, X, x1c)
    if pencil is None:
        raise DegenerateConfigurationError(reason)
    H, n, d = pencil.homography(K1, K2, R, t, float(alpha))
    return H, n, d
