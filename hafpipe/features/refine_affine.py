"""Photometric refinement of affine correspondences (ACs).

An AC ``(x1, x2, A)`` says that near ``x1`` image 2 is image 1 seen through
the affine map ``u ↦ x2 + A u`` (``u`` = offset from ``x1`` in image-1
pixels, ``A[r, c] = ∂x2_r/∂x1_c``). Refinement aligns a square patch of
image 1 around ``x1`` (the *template*, kept fixed) with image 2 under that
map, estimating ``x2`` and ``A`` to sub-pixel accuracy.

Two methods are available (:data:`METHODS`):

``"lk"``
    Inverse-compositional Lucas–Kanade (Baker & Matthews, "Lucas-Kanade 20
    years on", IJCV 2004), with an optional gain/bias photometric model,
    batched over all ACs: every patch of every AC is gathered by one
    bilinear ``cv2.remap`` call per pyramid level, and the 6 (or 8 with
    gain/bias) parameter Gauss–Newton updates are solved as a batch of small
    systems whose matrices are inverted once per stage (the inverse
    compositional trick makes them constant).
``"ecc"``
    ``cv2.findTransformECC(MOTION_AFFINE)`` per AC on the same template
    (Evangelidis & Psarakis, PAMI 2008), for comparison.

Both are evaluated by the same code (NCC, residual, drift, covariance), so
their figures are comparable. See ``hafpipe.bench.affine_speed``.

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
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum

import cv2
import numpy as np

from ..errors import InputError
from ..types import AffineCorrespondences, as_affines, as_points

__all__ = ["RefineStatus", "RefineOptions", "RefinedACs", "refine_affines", "METHODS",
           "as_grey_float32"]


class RefineStatus(IntEnum):
    """Why an AC was accepted or rejected (first failed check wins)."""

    ACCEPTED = 0
    OUT_OF_BOUNDS = 1      # a patch leaves image 1 or image 2
    LOW_TEXTURE = 2        # template's weaker gradient direction too flat (aperture problem)
    DEGENERATE = 3         # A not invertible / flipped, or the warp blew up
    NOT_CONVERGED = 4      # no convergence within max_iterations
    POINT_DRIFT = 5        # x2 moved more than max_shift pixels
    AFFINE_DRIFT = 6       # ‖A − A_initial‖_F / ‖A_initial‖_F > max_affine_change
    LOW_NCC = 7            # final normalized cross-correlation below min_ncc


@dataclass(frozen=True)
class RefineOptions:
    """Settings of :func:`refine_affines` (all thresholds live here).

    Attributes
    ----------
    method : {"lk", "ecc"}
        Registry key of :data:`METHODS`. "lk" is the default: equally
        accurate and 3–4× faster per AC (``hafpipe bench affine-speed``).
    photometric : bool
        LK only: estimate a per-AC gain and bias (I2 ≈ g·I1 + b) jointly with
        the warp. ECC is invariant to them by construction.
    levels : int ≥ 1
        LK only: coarse-to-fine stages (1 = finest only). ECC runs on the
        finest stage (its own ``gaussFiltSize`` smoothing aside).
    max_samples : int
        Grid half-width R cap; R = min(max_samples, ceil(max radius)).
    min_samples : int
        Smallest grid half-width of a coarse stage.
    max_iterations, coarse_iterations : int
        Gauss–Newton iterations at the finest stage / at each coarse stage.
        For ECC, its iteration cap (ECC does not report how many it used:
        ``RefinedACs.iterations`` then holds the cap).
    tol : float
        Convergence: largest motion of the patch (centre + corners) caused by
        one update, in image-1 pixels.
    window_sigma : float or None
        Gaussian weighting of the patch, σ as a fraction of the radius
        (None = flat window).
    min_ncc : float
        Reject ACs whose final NCC is lower.
    max_shift : float
        Reject ACs whose x2 moved more than this (pixels of image 2).
    max_affine_change : float
        Reject ACs with ‖A − A_initial‖_F / ‖A_initial‖_F above this.
    min_texture : float
        Reject templates whose structure tensor's smaller eigenvalue, as an
        RMS gradient (intensity per pixel, images in [0, 1]), is below this.
    ecc_gauss_size : int
        ``gaussFiltSize`` of ``findTransformECC`` (odd, ≥ 1).
    block_size : int
        ACs processed together (memory ≈ block_size · 9 · (2R+1)² floats).
    """

    method: str = "lk"
    photometric: bool = True
    levels: int = 2
    max_samples: int = 15
    min_samples: int = 4
    max_iterations: int = 30
    coarse_iterations: int = 10
    tol: float = 0.01
    window_sigma: float | None = None
    min_ncc: float = 0.8
    max_shift: float = 3.0
    max_affine_change: float = 0.5
    min_texture: float = 2e-3
    ecc_gauss_size: int = 1
    block_size: int = 2048

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"method must be one of {sorted(METHODS)}, got {self.method!r}")
        for name in ("levels", "max_samples", "min_samples", "max_iterations", "block_size"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if self.coarse_iterations < 0:
            raise InputError(f"coarse_iterations must be ≥ 0, got {self.coarse_iterations}")
        for name in ("tol", "max_shift", "max_affine_change"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.window_sigma is not None and not self.window_sigma > 0:
            raise InputError(f"window_sigma must be > 0 or None, got {self.window_sigma}")
        if self.ecc_gauss_size < 1 or self.ecc_gauss_size % 2 == 0:
            raise InputError(f"ecc_gauss_size must be odd and ≥ 1, got {self.ecc_gauss_size}")


@dataclass(frozen=True)
class RefinedACs:
    """Result of :func:`refine_affines`, one row per input AC (accepted or not).

    Attributes
    ----------
    x1 : (N, 2) float64 — unchanged points of image 1.
    x2 : (N, 2) float64 — refined points of image 2 (the image of x1).
    A : (N, 2, 2) float64 — refined Jacobians ∂x2/∂x1.
    A_initial, x2_initial : the inputs.
    ncc : (N,) float64 — final normalized cross-correlation of the patches
        (NaN where never evaluated).
    converged : (N,) bool — the iteration met ``tol``.
    iterations : (N,) int — Gauss–Newton (or ECC) iterations, all stages.
    residual : (N,) float64 — RMS intensity residual after the best gain/bias.
    status : (N,) int — :class:`RefineStatus` codes.
    cov_A : (N, 4, 4) float64 — Gauss–Newton covariance of the row-major
        vec(A) = (a11, a12, a21, a22): σ² H⁻¹ propagated. Its shape is
        meaningful (e.g. for ``correct_affines(..., cov=cov_A)``); its scale
        is optimistic (measured 2–4× too small with image noise: neighbouring
        bilinear samples are correlated and the template is noisy too).
    cov_x2 : (N, 2, 2) float64 — same for x2, in pixels².
    method : str — the method used.

    Rows that were rejected keep their last estimate for diagnosis: select
    with :attr:`accepted` or :meth:`correspondences`.
    """

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    A_initial: np.ndarray
    x2_initial: np.ndarray
    ncc: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    cov_A: np.ndarray
    cov_x2: np.ndarray
    method: str

    def __len__(self) -> int:
        return self.x1.shape[0]

    @property
    def accepted(self) -> np.ndarray:
        """(N,) bool: passed every check."""
        return self.status == RefineStatus.ACCEPTED

    def correspondences(self, accepted_only: bool = True) -> AffineCorrespondences:
        """The refined ACs as :class:`~hafpipe.types.AffineCorrespondences`."""
        idx = np.flatnonzero(self.accepted) if accepted_only else slice(None)
        return AffineCorrespondences(self.x1[idx], self.x2[idx], self.A[idx])

    def counts(self) -> dict[str, int]:
        """Number of ACs per status name."""
        return {s.name.lower(): int(np.sum(self.status == s)) for s in RefineStatus}


# --------------------------------------------------------------------------- images

def as_grey_float32(img, name: str = "image") -> np.ndarray:
    """A grey float32 image: uint8/uint16 are scaled to [0, 1], colour (BGR) is converted."""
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


# Steepest-descent images SD_j = G_{a(j)} φ_{m(j)} with G = (Tx, Ty, T, 1) and
# φ = (1, gx, gy): [Tx, Ty, Tx gx, Tx gy, Ty gx, Ty gy, T, 1].
_SD_G = np.array([0, 1, 0, 0, 1, 1, 2, 3])
_SD_PHI = np.array([0, 0, 1, 2, 1, 2, 0, 0])
# H_ij = Σ w G_a G_b φ_m φ_n: index tables into the 10 products G_a G_b (a ≤ b)
# and the 6 products φ_m φ_n (m ≤ n).
_PAIRS = [(a, b) for a in range(4) for b in range(a, 4)]
_PAIR_INDEX = {p: i for i, p in enumerate(_PAIRS)}
_MOMENTS = [(m, k) for m in range(3) for k in range(m, 3)]
_MOMENT_INDEX = {p: i for i, p in enumerate(_MOMENTS)}
_H_PAIR = np.array([[_PAIR_INDEX[tuple(sorted((a, b)))] for b in _SD_G] for a in _SD_G])
_H_MOMENT = np.array([[_MOMENT_INDEX[tuple(sorted((m, k)))] for k in _SD_PHI] for m in _SD_PHI])


class _Stage:
    """Template data of one coarse-to-fine stage for a block of ACs.

    Holds the template ``T`` (n, P) sampled from image 1 on the grid, the
    inverse of the normal matrix ``H = Σ w SDᵀ SD`` (constant under the
    inverse compositional update) and, for LK, the weighted steepest-descent
    images ``SDw = w SD`` (n, min(k, 7), P; the constant last one is w).

    Steepest-descent images of the warp increment ``g ↦ (I + D) g + d`` and
    of the photometric increment ``(1 + α) T + β`` (Baker & Matthews 2004,
    linear appearance variation), in the order of the update vector::

        [Tx, Ty, Tx·gx, Tx·gy, Ty·gx, Ty·gy, (T, 1)]
        ↔ [dx, dy, D00, D01, D10, D11, (α, β)]

    with ``Tx, Ty`` the template gradients per grid step.
    """

    _ROWS = ("lev2", "spacing", "T", "SDw", "s1", "sT", "texture", "Hinv", "valid", "inside",
             "well_posed")

    def __init__(self, pyr1, x1, spacing, lev1, lev2, R, photometric, window_sigma,
                 need_sd=True):
        n = x1.shape[0]
        S = 2 * R + 1
        self.R, self.n, self.photometric = R, n, photometric
        self.k = k = 8 if photometric else 6
        self.lev2 = lev2
        self.spacing = spacing
        self.phi = _grid(R)                                  # (3, P)
        P = self.P = S * S
        if window_sigma is None:
            w = np.ones(P, np.float32)
        else:
            sw = window_sigma * R
            w = np.exp(-(self.phi[1] ** 2 + self.phi[2] ** 2) / (2 * sw * sw)).astype(np.float32)
        self.w = w

        TT = _sample_template(pyr1, x1, spacing, lev1, R)
        self.inside = np.all(np.isfinite(TT), axis=(1, 2))
        TT[~self.inside] = 0.0
        # G = (Tx, Ty, T): central differences on the grid, ∂T/∂g per grid step.
        G = np.empty((n, 3, P), np.float32)
        G4 = G.reshape(n, 3, S, S)
        np.subtract(TT[:, 1:-1, 2:], TT[:, 1:-1, :-2], out=G4[:, 0])
        np.subtract(TT[:, 2:, 1:-1], TT[:, :-2, 1:-1], out=G4[:, 1])
        G4[:, :2] *= 0.5
        G4[:, 2] = TT[:, 1:-1, 1:-1]
        del TT
        self.T = np.ascontiguousarray(G[:, 2])

        moments = self._moments(G)                             # (n, 10, 6) float64
        H = moments[:, _H_PAIR[:k, :k], _H_MOMENT[:k, :k]]
        # Structure tensor Σ w ∇T ∇Tᵀ / Σ w → texture in intensity per image-1 pixel.
        sw = float(w.sum())
        jxx, jxy, jyy = (moments[:, _PAIR_INDEX[p], 0] / sw for p in ((0, 0), (0, 1), (1, 1)))
        lam_min = 0.5 * (jxx + jyy) - np.sqrt(0.25 * (jxx - jyy) ** 2 + jxy ** 2)
        self.texture = np.sqrt(np.maximum(lam_min, 0.0)) / spacing
        ev = np.linalg.eigvalsh(H)
        self.well_posed = ev[:, 0] > 1e-10 * ev[:, -1]
        self.valid = self.inside & self.well_posed
        self.Hinv = np.linalg.inv(np.where(self.valid[:, None, None], H, np.eye(k)))

        self.SDw = self.s1 = self.sT = None
        if need_sd:
            # w·SD_j = G_a (w φ_m), and the constant sums used by rhs():
            # s1 = Σ w SD, sT = Σ w SD T (from the same moments).
            # The last SD image (1, photometric bias) is the same for every AC:
            # it is not stored, rhs() uses w directly.
            wphi = self.phi * w                                # (3, P)
            SDw = np.empty((n, min(k, 7), P), np.float32)
            for j in range(SDw.shape[1]):
                np.multiply(G[:, _SD_G[j]], wphi[_SD_PHI[j]], out=SDw[:, j])
            self.SDw = SDw
            self.s1 = moments[:, [_PAIR_INDEX[(min(a, 3), 3)] for a in _SD_G[:k]], _SD_PHI[:k]]
            self.sT = moments[:, [_PAIR_INDEX[tuple(sorted((a, 2)))] for a in _SD_G[:k]],
                              _SD_PHI[:k]]

    def _moments(self, G, chunk: int = 512) -> np.ndarray:
        """Σ_g w G_a G_b φ_m φ_n for the 10 pairs (a ≤ b) and 6 pairs (m ≤ n).

        One GEMM of the (n·10, P) products against the (P, 6) weighted grid
        moments, instead of forming the k steepest-descent images.
        """
        n, P = self.n, self.P
        phi = self.phi.astype(np.float64)
        psi = np.stack([phi[m] * phi[k] for m, k in _MOMENTS], axis=1) * self.w[:, None]
        psi32 = psi.astype(np.float32)                         # (P, 6)
        out = np.empty((n, len(_PAIRS), len(_MOMENTS)))
        # Pairs with G_3 = 1 are moments of G itself (and of 1: the grid's own).
        lin = [i for i, (a, b) in enumerate(_PAIRS) if b == 3 and a < 3]
        quad = [(i, a, b) for i, (a, b) in enumerate(_PAIRS) if b < 3]
        out[:, _PAIR_INDEX[(3, 3)]] = psi.sum(axis=0)
        out[:, lin] = _matmul_rows(G.reshape(3 * n, P), psi32).reshape(n, 3, -1)
        buf = np.empty((min(chunk, n), len(quad), P), np.float32)
        for lo in range(0, n, chunk):
            Gc = G[lo:lo + chunk]
            m = Gc.shape[0]
            for j, (_, a, b) in enumerate(quad):
                np.multiply(Gc[:, a], Gc[:, b], out=buf[:m, j])
            out[lo:lo + m, [i for i, _, _ in quad]] = (
                _matmul_rows(buf[:m].reshape(m * len(quad), P), psi32)).reshape(m, len(quad), -1)
        return out

    def subset(self, idx: np.ndarray) -> "_Stage":
        """The same stage restricted to rows ``idx`` (a shallow copy)."""
        new = object.__new__(_Stage)
        new.__dict__.update(self.__dict__)
        for name in self._ROWS:
            v = getattr(self, name)
            setattr(new, name, None if v is None else v[idx])
        new.n = len(idx)
        return new

    def rhs(self, Iw: np.ndarray, gain: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """b = Σ w SDᵀ (Î − T) with Î = (I(W) − bias)/gain, shape (n, k) float64.

        b is linear in the sampled patch I(W), so the photometric correction
        and the template enter through the constants s1 = Σ w SD and
        sT = Σ w SD T: ``b = (Σ w SD I(W) − bias·s1)/gain − sT`` — one pass
        over the samples per iteration.
        """
        bI = np.empty((Iw.shape[0], self.k))
        bI[:, :self.SDw.shape[1]] = np.einsum("nkp,np->nk", self.SDw, Iw)
        if self.k == 8:
            bI[:, 7] = _matmul_rows(Iw, self.w[:, None])[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):   # frozen failed rows
            return (bI - bias[:, None] * self.s1) / gain[:, None] - self.sT


# --------------------------------------------------------------------------- LK

def _compose_inverse(Mg, c, delta):
    """W ← W ∘ W_Δ⁻¹ with W(g) = c + M' g and W_Δ(g) = (I + D) g + d.

    W(W_Δ⁻¹(g)) = c + M'(I + D)⁻¹(g − d), so M' ← M'(I + D)⁻¹ and
    c ← c − M'_new d.
    """
    d = delta[:, 0:2]
    D = delta[:, 2:6].reshape(-1, 2, 2)
    M_new = Mg @ np.linalg.inv(np.eye(2) + D)
    c_new = c - np.einsum("nij,nj->ni", M_new, d)
    return M_new, c_new


def _lk_stage(stage: _Stage, pyr2, c, Mg, gain, bias, max_iter, tol, active_mask):
    """Run inverse-compositional Gauss–Newton on one stage, in place.

    Parameters
    ----------
    stage : template data (n ACs, any order); rows are processed sorted by
        their image-2 pyramid level.
    c (n, 2), Mg (n, 2, 2), gain (n,), bias (n,) : warp (grid units) and
        photometric state, updated in place.
    active_mask : (n,) bool — rows to iterate (others untouched).

    Returns
    -------
    converged (n,) bool, iterations (n,) int, fail (n,) int8 —
    :class:`RefineStatus` code of rows that left image 2 (OUT_OF_BOUNDS) or
    whose warp degenerated (DEGENERATE), 0 elsewhere.
    """
    n = stage.n
    converged = np.zeros(n, bool)
    fail = np.zeros(n, np.int8)
    iters = np.zeros(n, int)
    act = np.flatnonzero(active_mask)
    act = act[np.argsort(stage.lev2[act], kind="stable")]
    sub = stage.subset(act)
    m0 = len(act)
    Iw = np.empty((m0, stage.P), np.float32)
    XY = np.empty((2 * m0, stage.P), np.float32)
    corner = stage.R * np.sqrt(2.0)
    live = np.ones(m0, bool)   # rows of the batch still iterating
    for _ in range(max_iter):
        m = len(act)
        if not live.any():
            break
        _sample_affine(pyr2, sub.lev2, _runs(sub.lev2), c[act], Mg[act], stage.phi, Iw[:m], XY)
        delta = np.einsum("nij,nj->ni", sub.Hinv, sub.rhs(Iw[:m], gain[act], bias[act]))
        delta[~live] = 0.0      # finished rows stay in the batch, frozen
        # A NaN sample (outside image 2) makes b, hence delta, non-finite.
        ok = np.all(np.isfinite(delta), axis=1)
        delta[~ok] = 0.0
        Mn, cn = _compose_inverse(Mg[act], c[act], delta)   # identity for delta = 0
        if sub.photometric:
            # Î ≈ (1 + α) T + β  ⇒  gain ← gain (1 + α), bias ← bias + gain β.
            bias[act] += gain[act] * delta[:, 7]
            gain[act] *= 1.0 + delta[:, 6]
        Mg[act], c[act] = Mn, cn
        iters[act[live]] += 1
        # Largest motion of centre/corners by this update, in image-1 pixels.
        step = (np.linalg.norm(delta[:, 0:2], axis=1)
                + corner * np.linalg.norm(delta[:, 2:6], axis=1)) * sub.spacing
        det = Mn[:, 0, 0] * Mn[:, 1, 1] - Mn[:, 0, 1] * Mn[:, 1, 0]
        degen = live & ok & (~(det > 0) | ~np.all(np.isfinite(cn), axis=1)
                             | ~(gain[act] > 1e-3))
        lost = live & ~ok
        done = live & ok & ~degen & (step < tol)
        converged[act[done]] = True
        fail[act[lost]] = RefineStatus.OUT_OF_BOUNDS
        fail[act[degen]] = RefineStatus.DEGENERATE
        live &= ~(done | lost | degen)
        if live.sum() < 0.5 * m:    # compact: copying the batch costs about one iteration
            keep = np.flatnonzero(live)
            act, sub, live = act[keep], sub.subset(keep), np.ones(len(keep), bool)
    return converged, iters, fail


def _refine_lk(ctx: "_Context", opts: RefineOptions):
    """Coarse-to-fine batched LK; returns (x2, A, converged, iterations, fail codes).

    A coarse stage only proposes a better start: rows it loses (out of
    image 2, degenerate warp) or moves implausibly far (beyond ``max_shift``
    or ``max_affine_change`` from the input) are reset to their state before
    that stage. Only the finest stage's outcome decides.
    """
    n = ctx.n
    iters = np.zeros(n, int)
    todo = ctx.todo
    c = ctx.x2.copy()
    A = ctx.A.copy()
    gain = np.ones(n)
    bias = np.zeros(n)
    A_norm = np.linalg.norm(ctx.A, axis=(1, 2))
    for k in range(opts.levels - 1, 0, -1):
        stage = ctx.stage(k)
        run = todo & stage.valid
        c_prev, A_prev = c.copy(), A.copy()
        Mg = A * stage.spacing[:, None, None]
        gain[:], bias[:] = 1.0, 0.0
        # A coarse stage only has to land in the finer stage's basin: looser tol.
        _, it, f = _lk_stage(stage, ctx.pyr2, c, Mg, gain, bias, opts.coarse_iterations,
                             opts.tol * 2 ** k, run)
        iters += it
        A = Mg / stage.spacing[:, None, None]
        with np.errstate(invalid="ignore"):
            implausible = ~(np.linalg.norm(c - ctx.x2, axis=1) <= opts.max_shift) | ~(
                np.linalg.norm(A - ctx.A, axis=(1, 2)) <= opts.max_affine_change * A_norm)
        reset = (f > 0) | implausible
        c[reset], A[reset] = c_prev[reset], A_prev[reset]
    # Finest stage: fresh photometric estimate (blur differs between levels).
    stage = ctx.fine
    gain[:], bias[:] = 1.0, 0.0
    Mg = A * stage.spacing[:, None, None]
    converged, it, fail = _lk_stage(stage, ctx.pyr2, c, Mg, gain, bias, opts.max_iterations,
                                    opts.tol, todo)
    iters += it
    A = Mg / stage.spacing[:, None, None]
    return c, A, converged, iters, fail


# --------------------------------------------------------------------------- ECC

def _refine_ecc(ctx: "_Context", opts: RefineOptions):
    """Per-AC ``cv2.findTransformECC(MOTION_AFFINE)`` on the finest-stage template."""
    stage = ctx.fine
    n, R = ctx.n, stage.R
    c = ctx.x2.copy()
    A = ctx.A.copy()
    converged = np.zeros(n, bool)
    fail = np.zeros(n, np.int8)
    iters = np.zeros(n, int)
    side = 2 * R + 1
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, opts.max_iterations, 1e-6)
    for i in np.flatnonzero(ctx.todo):
        lev = int(stage.lev2[i])
        img = ctx.pyr2[lev]
        f = 2.0 ** -lev
        Mg = A[i] * stage.spacing[i] * f              # grid → level-ℓ pixels
        ctr = c[i] * f
        half = int(math.ceil(np.abs(Mg).sum(axis=1).max() * R * 1.25 + 4))
        ox, oy = int(math.floor(ctr[0])) - half, int(math.floor(ctr[1])) - half
        side2 = 2 * half + 2
        if ox < 0 or oy < 0 or ox + side2 > img.shape[1] or oy + side2 > img.shape[0]:
            fail[i] = RefineStatus.OUT_OF_BOUNDS
            continue
        crop = img[oy:oy + side2, ox:ox + side2]
        # Template pixel q = g + R maps to c + M' g: warp = [M' | c − M' R 1 − o].
        warp = np.empty((2, 3), np.float32)
        warp[:, :2] = Mg
        warp[:, 2] = ctr - Mg @ np.array([R, R]) - np.array([ox, oy])
        tmpl = stage.T[i].reshape(side, side)
        try:
            _, warp = cv2.findTransformECC(tmpl, crop, warp, cv2.MOTION_AFFINE, criteria, None,
                                           opts.ecc_gauss_size)
        except cv2.error:   # raised when the correlation stops increasing (divergence)
            continue
        warp = warp.astype(np.float64)
        Mg_new = warp[:, :2]
        ctr_new = warp[:, :2] @ np.array([R, R]) + warp[:, 2] + np.array([ox, oy])
        A[i] = Mg_new / (stage.spacing[i] * f)
        c[i] = ctr_new / f
        converged[i] = True   # ECC raises when it diverges; otherwise it met eps or the count
        iters[i] = opts.max_iterations
    return c, A, converged, iters, fail


METHODS = {"lk": _refine_lk, "ecc": _refine_ecc}
"""Registry of refinement methods: name → function(context, options)."""


# --------------------------------------------------------------------------- driver

class _Context:
    """One block of ACs: inputs, per-AC sampling levels, finest-stage template."""

    def __init__(self, pyr1, pyr2, x1, x2, A, radius, R: int, opts: RefineOptions):
        self.pyr1, self.pyr2 = pyr1, pyr2
        self.x1, self.x2, self.A, self.radius = x1, x2, A, radius
        self.n = x1.shape[0]
        self.opts = opts
        self.R = R
        det = np.linalg.det(A)
        self.degenerate = ~(det > 1e-12)
        # Relative scale of image 2 to image 1 at each AC, and the blur scale
        # β (image-1 px) at which both images are compared: at least one
        # sample spacing, one image-1 pixel and one image-2 pixel.
        self.scale = np.sqrt(np.where(self.degenerate, 1.0, np.abs(det)))
        s0 = radius / self.R
        self.beta0 = np.maximum.reduce([s0, np.ones_like(s0), 1.0 / self.scale])
        self.fine = self.stage(0)
        # ACs worth refining: A invertible, template inside image 1, textured.
        self.low_texture = self.fine.inside & (~self.fine.well_posed
                                               | (self.fine.texture < opts.min_texture))
        self.todo = ~self.degenerate & self.fine.inside & ~self.low_texture

    def _levels(self, k):
        top1, top2 = self.pyr1.max_level, self.pyr2.max_level
        beta = self.beta0 * 2.0 ** k
        lev1 = np.clip(np.floor(np.log2(beta) + 1e-9), 0, top1).astype(int)
        # Match the blur: a level-ℓ2 pixel of image 2 spans 2^ℓ2 / scale image-1
        # pixels, as close as possible to the 2^ℓ1 of the template's level.
        lev2 = np.clip(np.round(lev1 + np.log2(self.scale)), 0, top2).astype(int)
        return lev1, lev2

    def stage(self, k: int) -> _Stage:
        """Template of stage k (0 = finest) on a grid of about R / 2^k samples."""
        R = max(self.opts.min_samples, int(round(self.R / 2 ** k))) if k else self.R
        lev1, lev2 = self._levels(k)
        st = _Stage(self.pyr1, self.x1, self.radius / R, lev1, lev2, R,
                    self.opts.photometric, self.opts.window_sigma,
                    need_sd=self.opts.method == "lk")
        st.valid &= ~self.degenerate
        return st


def _grid_half_width(radius: np.ndarray, opts: RefineOptions) -> int:
    """R = min(max_samples, ceil(max radius)): at most one sample per image-1 pixel."""
    return int(min(opts.max_samples, max(2, math.ceil(float(radius.max())))))


def _evaluate(ctx: _Context, c, A):
    """NCC, residual and Gauss–Newton covariances at the finest stage.

    NCC and the residual use the window weights w; the residual is the RMS of
    ``I2(W) − (g T + b)`` with the least-squares gain/bias, which equals
    ``std(I2(W)) √(1 − ncc²)``. Covariance: σ² H⁻¹ of the geometric
    parameters (σ² from that residual), propagated to vec(A) through
    ``δA = −A D`` (from A ← A (I + D)⁻¹) and to x2 through ``δx2 = −M' d``.
    """
    st = ctx.fine
    n = ctx.n
    ncc = np.full(n, np.nan)
    resid = np.full(n, np.nan)
    covA = np.full((n, 4, 4), np.nan)
    covx = np.full((n, 2, 2), np.nan)
    ok = ctx.todo & np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(A), axis=(1, 2))
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return ncc, resid, covA, covx, ok
    idx = idx[np.argsort(st.lev2[idx], kind="stable")]
    sub = st.subset(idx)
    Mg = A[idx] * sub.spacing[:, None, None]
    Iw = np.empty((len(idx), st.P), np.float32)
    _sample_affine(ctx.pyr2, sub.lev2, _runs(sub.lev2), c[idx], Mg, st.phi, Iw)
    inside = np.all(np.isfinite(Iw), axis=1)
    # Weighted, centred second moments (float32 passes, float64 sums of P terms).
    w = (st.w / st.w.sum()).astype(np.float32)
    t = sub.T - _matmul_rows(sub.T, w[:, None])
    Iw -= _matmul_rows(Iw, w[:, None])
    tw = t * w
    stt = np.einsum("np,np->n", tw, t).astype(np.float64)
    sti = np.einsum("np,np->n", tw, Iw).astype(np.float64)
    Iw *= np.sqrt(w)
    sii = np.einsum("np,np->n", Iw, Iw).astype(np.float64)
    with np.errstate(all="ignore"):
        r = sti / np.sqrt(stt * sii)
        res = np.sqrt(np.maximum(sii - sti * sti / stt, 0.0))
    # Per-sample noise variance in template intensity units (Î = I/gain with
    # gain = sti/stt); the geometric block of σ² H⁻¹ is the marginal
    # covariance (exact for a flat window, an approximation with weights).
    with np.errstate(all="ignore"):
        gain = sti / stt
        sigma2 = (res / gain) ** 2 * st.P / max(st.P - sub.k, 1)
        cov_p = sub.Hinv[:, :6, :6] * sigma2[:, None, None]
    K = np.einsum("nij,kl->nikjl", A[idx], np.eye(2)).reshape(-1, 4, 4)   # kron(A, I2)
    covA[idx] = K @ cov_p[:, 2:6, 2:6] @ K.transpose(0, 2, 1)
    covx[idx] = Mg @ cov_p[:, 0:2, 0:2] @ Mg.transpose(0, 2, 1)
    ncc[idx] = np.where(inside, r, np.nan)
    resid[idx] = np.where(inside, res, np.nan)
    ok[idx] &= inside
    return ncc, resid, covA, covx, ok


def refine_affines(img1, img2, x1, x2, A, patch_radius=15.0, options: RefineOptions | None = None,
                   **overrides) -> RefinedACs:
    """Refine affine correspondences photometrically, sub-pixel, all at once.

    For each AC the patch of image 1 around ``x1`` (fixed) is aligned with
    image 2 under ``u ↦ x2 + A u``; ``x2`` and ``A`` are re-estimated.

    Parameters
    ----------
    img1, img2 : (H, W) grey images (float32 in [0, 1], or uint8/uint16,
        or BGR colour: converted by :func:`as_grey_float32`).
    x1, x2 : (N, 2) pixel coordinates.
    A : (N, 2, 2) initial Jacobians ∂x2/∂x1.
    patch_radius : float or (N,) array
        Patch half-width in image-1 pixels, fixed or per AC (e.g. a multiple
        of the feature scale).
    options : RefineOptions, optional
        Settings; keyword ``overrides`` replace single fields
        (``refine_affines(..., method="ecc", min_ncc=0.9)``).

    Returns
    -------
    RefinedACs
        One row per input AC with the refined ``x2``, ``A``, NCC, status…

    Raises
    ------
    InputError
        Bad shapes, non-finite values, unknown option or bad radius.
    """
    opts = options or RefineOptions()
    if overrides:
        try:
            opts = dataclasses.replace(opts, **overrides)
        except TypeError as exc:
            raise InputError(f"unknown refinement option: {exc}") from None
    img1 = as_grey_float32(img1, "img1")
    img2 = as_grey_float32(img2, "img2")
    x1 = as_points(x1, "x1")
    n = x1.shape[0]
    x2 = as_points(x2, "x2", n=n)
    A = as_affines(A, n, "A")
    try:
        radius = np.array(np.broadcast_to(np.asarray(patch_radius, dtype=np.float64), (n,)))
    except (TypeError, ValueError):
        radius = None
    if radius is None or not np.all(np.isfinite(radius)) or np.any(radius < 2):
        raise InputError(f"patch_radius must be a number or ({n},) array of values ≥ 2")

    status = np.full(n, RefineStatus.ACCEPTED, dtype=np.int8)
    c, Aref = x2.copy(), A.copy()
    converged = np.zeros(n, bool)
    iters = np.zeros(n, int)
    fail = np.zeros(n, np.int8)
    ncc, resid = np.full(n, np.nan), np.full(n, np.nan)
    covA, covx = np.full((n, 4, 4), np.nan), np.full((n, 2, 2), np.nan)
    evaluated = np.zeros(n, bool)
    degenerate, outside, low_texture = (np.zeros(n, bool) for _ in range(3))
    # Blocks of ACs bound the memory (k·P floats per AC); every block uses
    # the same grid, so the results do not depend on the split.
    pyr1, pyr2 = _Pyramid(img1), _Pyramid(img2)
    R = _grid_half_width(radius, opts) if n else 2
    for lo in range(0, n, opts.block_size):
        sl = slice(lo, min(n, lo + opts.block_size))
        ctx = _Context(pyr1, pyr2, x1[sl], x2[sl], A[sl], radius[sl], R, opts)
        c[sl], Aref[sl], converged[sl], iters[sl], fail[sl] = METHODS[opts.method](ctx, opts)
        ncc[sl], resid[sl], covA[sl], covx[sl], evaluated[sl] = _evaluate(ctx, c[sl], Aref[sl])
        degenerate[sl], outside[sl], low_texture[sl] = (ctx.degenerate, ~ctx.fine.inside,
                                                        ctx.low_texture)

    shift = np.linalg.norm(c - x2, axis=1)
    change = np.linalg.norm(Aref - A, axis=(1, 2)) / np.linalg.norm(A, axis=(1, 2))
    with np.errstate(invalid="ignore"):
        checks = [  # later entries do not overwrite earlier failures
            (RefineStatus.DEGENERATE, degenerate),
            (RefineStatus.OUT_OF_BOUNDS, outside),
            (RefineStatus.LOW_TEXTURE, low_texture),
        ] + [(RefineStatus(code), fail == code) for code in np.unique(fail[fail > 0])] + [
            (RefineStatus.OUT_OF_BOUNDS, ~evaluated),
            (RefineStatus.NOT_CONVERGED, ~converged),
            (RefineStatus.POINT_DRIFT, ~(shift <= opts.max_shift)),
            (RefineStatus.AFFINE_DRIFT, ~(change <= opts.max_affine_change)),
            (RefineStatus.LOW_NCC, ~(ncc >= opts.min_ncc)),
        ]
    for code, mask in checks:
        status[(status == RefineStatus.ACCEPTED) & mask] = code
    return RefinedACs(x1=x1, x2=c, A=Aref, A_initial=A, x2_initial=x2, ncc=ncc,
                      converged=converged, iterations=iters, residual=resid, status=status,
                      cov_A=covA, cov_x2=covx, method=opts.method)
