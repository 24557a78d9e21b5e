"""Patches of image 1 and their masked NCC with image 2 through H_α, many α at once.

The score of an angle is the mean NCC of the two patches (:func:`_pair_score`).
Patch pixels outside either image, or whose plane point is behind a camera,
are masked out; an angle at which a patch keeps less than ``min_valid`` of
its pixels scores :data:`INVALID_SCORE`.
"""
from __future__ import annotations

import numpy as np

from ...errors import InputError

__all__ = ["INVALID_SCORE", "prepare_image"]

#: Score of an angle whose patches are (mostly) not observable.
INVALID_SCORE = -1.0

#: cv2.remap needs maps with fewer than SHRT_MAX rows.
_REMAP_MAX_ROWS = 32000


def prepare_image(image, name: str = "image") -> np.ndarray:
    """A grey image as a C-contiguous float32 (H, W) array (values unchanged).

    Parameters
    ----------
    image : (H, W) numeric array, both sides ≥ 2.
    name : str
        Used in error messages.

    Returns
    -------
    (H, W) float32

    Raises
    ------
    InputError
        Not 2-D, too small, not numeric, or not finite.
    """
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
