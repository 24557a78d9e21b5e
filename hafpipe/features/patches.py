"""Patch geometry and sampling of the photometric refinement.

Patch sampling
--------------
Every AC uses the same grid of ``(2R+1)²`` samples, ``g ∈ {−R…R}²``, spaced
``s = radius / R`` image-1 pixels, so that ACs of different feature scales
share one batch. The warp is written in grid units,
``W(g) = c + M' g`` with ``M' = s A`` and ``c = x2``. Each image is sampled
from the level of its Gaussian pyramid (``cv2.pyrDown``; level ℓ pixel
coordinates are ``x / 2^ℓ``) whose resolution matches the sample spacing,
so large patches are not aliased and both images are compared at a similar
blur. Coarse-to-fine: ``levels`` stages, stage k on a grid of ``R / 2^k``
samples from pyramid levels k higher; the coarse stages widen the basin of
convergence where the initial A is poor (strong tilt, similarity frames).

All samples are bilinear ``cv2.remap`` lookups (NaN outside the image),
gathered for a whole batch of ACs per pyramid level.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from ..errors import InputError

__all__ = ["as_grey_float32"]


def as_grey_float32(img, name: str = "image") -> np.ndarray:
    """A grey float32 image for the refinement.

    Parameters
    ----------
    img : (H, W) grey or (H, W, 3|4) BGR(A) array, both sides ≥ 8
        uint8/uint16 are scaled to [0, 1], other dtypes kept as values;
        colour is converted with ``cv2.cvtColor``.
    name : str
        Used in error messages.

    Returns
    -------
    (H, W) float32, C-contiguous.

    Raises
    ------
    InputError
        Wrong shape, too small, or not finite.
    """
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if a.ndim != 2 or min(a.shape) < 8:
        raise InputError(f"{name} must be a 2-D grey (or 3-channel) image, got shape {a.shape}")
    if a.dtype == np.uint8:
        a = a.astype(np.float32) / 255.0
    elif a.dtype == np.uint16:
        a = a.astype(np.float32) / 65535.0
    else:
        a = np.asarray(a, dtype=np.float32)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf")
    return np.ascontiguousarray(a)


class _Pyramid:
    """Gaussian pyramid built on demand; level ℓ pixel = x / 2^ℓ (pyrDown)."""

    def __init__(self, img: np.ndarray):
        self.levels = [img]

    @property
    def max_level(self) -> int:
        h, w = self.levels[0].shape
        return max(0, int(math.floor(math.log2(max(1, min(h, w) / 16)))))

    def __getitem__(self, level: int) -> np.ndarray:
        while len(self.levels) <= level:
            self.levels.append(cv2.pyrDown(self.levels[-1]))
        return self.levels[level]


_MAX_REMAP_ROWS = 16384  # cv2.remap maps must stay below SHRT_MAX rows


def _remap_groups(pyr: _Pyramid, levels: np.ndarray, bounds, X: np.ndarray, Y: np.ndarray,
                  out: np.ndarray) -> None:
    """Bilinear samples ``out[i] = I_ℓi(X[i], Y[i])``; NaN outside the image.

    ``levels`` is sorted so that each level is a contiguous run of rows,
    listed in ``bounds`` as (level, start, stop); ``X``/``Y`` are already in
    that level's pixel units. One ``cv2.remap`` per run (exact float bilinear
    interpolation in OpenCV 5).
    """
    for lev, a, b in bounds:
        src = pyr[lev]
        for lo in range(a, b, _MAX_REMAP_ROWS):
            hi = min(b, lo + _MAX_REMAP_ROWS)
            cv2.remap(src, X[lo:hi], Y[lo:hi], cv2.INTER_LINEAR, dst=out[lo:hi],
                      borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))


def _runs(levels: np.ndarray):
    """(level, start, stop) of the runs of equal values in a sorted array."""
    if len(levels) == 0:
        return []
    cut = np.flatnonzero(np.diff(levels)) + 1
    starts = np.r_[0, cut]
    stops = np.r_[cut, len(levels)]
    return [(int(levels[a]), int(a), int(b)) for a, b in zip(starts, stops)]


def _grid(R: int, border: int = 0):
    """Φ = [1, gx, gy] of the grid g ∈ {−R−border … R+border}², shape (3, P) float32."""
    g = np.arange(-R - border, R + border + 1, dtype=np.float32)
    gy, gx = np.meshgrid(g, g, indexing="ij")
    return np.stack([np.ones(gx.size, np.float32), gx.ravel(), gy.ravel()])


# Largest m·n·k of one BLAS product call. The products here are tall and thin
# (k or n is 3–6) and memory-bound: a second BLAS thread gains nothing, and on
# a busy machine OpenBLAS's spinning threads cost more than the product
# (measured 2.5× the CPU time). OpenBLAS runs a call single-threaded below
# 4·65536 multiply-adds, so the rows are fed in chunks under that size.
_BLAS_CHUNK_MACS = 200_000


def _matmul_rows(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a @ b`` for 2-D a (m, k), b (k, n), computed in row chunks (see above)."""
    m, k = a.shape
    if out is None:
        out = np.empty((m, b.shape[1]), np.result_type(a, b))
    step = max(1, _BLAS_CHUNK_MACS // max(1, k * b.shape[1]))
    for lo in range(0, m, step):
        np.matmul(a[lo:lo + step], b, out=out[lo:lo + step])
    return out


def _sample_affine(pyr, levels, bounds, c, M, phi, out, xy=None):
    """Sample ``I(c + M g)`` at every grid point; c (n, 2), M (n, 2, 2) in level-0 px.

    The coordinates ``(c + M g) / 2^ℓ`` of all ACs come from one GEMM
    ``[c | M] Φ`` laid out as (x-rows of all ACs; y-rows of all ACs) so that
    both maps are contiguous. ``xy`` is an optional (≥ 2n, P) float32 buffer.
    """
    n = c.shape[0]
    inv = np.ldexp(1.0, -levels)[:, None]
    coef = np.empty((2, n, 3), np.float32)
    coef[:, :, 0] = (c * inv).T
    coef[:, :, 1] = (M[:, :, 0] * inv).T
    coef[:, :, 2] = (M[:, :, 1] * inv).T
    if xy is None:
        xy = np.empty((2 * n, phi.shape[1]), np.float32)
    XY = xy[:2 * n]
    _matmul_rows(coef.reshape(2 * n, 3), phi, out=XY)
    _remap_groups(pyr, levels, bounds, XY[:n], XY[n:], out)


def _sample_template(pyr1, x1, spacing, lev1, R):
    """Image-1 samples on the grid with a one-sample border, (n, 2R+3, 2R+3) float32."""
    n = x1.shape[0]
    Sb = 2 * R + 3
    Mg = spacing[:, None, None] * np.eye(2)
    phi = _grid(R, 1)
    if np.all(lev1[:-1] <= lev1[1:]):
        TT = np.empty((n, Sb * Sb), np.float32)
        _sample_affine(pyr1, lev1, _runs(lev1), x1, Mg, phi, TT)
    else:
        order = np.argsort(lev1, kind="stable")
        TTs = np.empty((n, Sb * Sb), np.float32)
        _sample_affine(pyr1, lev1[order], _runs(lev1[order]), x1[order], Mg[order], phi, TTs)
        TT = np.empty_like(TTs)
        TT[order] = TTs
    return TT.reshape(n, Sb, Sb)
