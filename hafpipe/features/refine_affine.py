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

The patch grid, the warp in grid units and the pyramid levels each AC is
sampled from are described in :mod:`hafpipe.features.patches` ("Patch
sampling").

Modules: :mod:`.refine_options` (options, status codes, result),
:mod:`.patches` (patch geometry and sampling), :mod:`.lk` (the batched
Lucas–Kanade core), :mod:`.ecc`; this one drives them and evaluates the
outcome.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import InputError
from ..progress import step
from ..types import as_affines, as_points
from .ecc import _refine_ecc
from .lk import _refine_lk, _Stage
from .patches import _matmul_rows, _Pyramid, _runs, _sample_affine, as_grey_float32
from .refine_options import METHOD_NAMES, RefinedACs, RefineOptions, RefineStatus

__all__ = ["RefineStatus", "RefineOptions", "RefinedACs", "refine_affines", "METHODS",
           "as_grey_float32"]

METHODS = dict(zip(METHOD_NAMES, (_refine_lk, _refine_ecc)))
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
                   progress=None, **overrides) -> RefinedACs:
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
    progress : hafpipe.progress.Progress, optional
        Hears ``step(ACs done, N, "refine", "AC")`` after each block of
        ``options.block_size`` ACs.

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
    step(progress, 0, n, "refine", "AC")
    for lo in range(0, n, opts.block_size):
        sl = slice(lo, min(n, lo + opts.block_size))
        ctx = _Context(pyr1, pyr2, x1[sl], x2[sl], A[sl], radius[sl], R, opts)
        c[sl], Aref[sl], converged[sl], iters[sl], fail[sl] = METHODS[opts.method](ctx, opts)
        ncc[sl], resid[sl], covA[sl], covx[sl], evaluated[sl] = _evaluate(ctx, c[sl], Aref[sl])
        degenerate[sl], outside[sl], low_texture[sl] = (ctx.degenerate, ~ctx.fine.inside,
                                                        ctx.low_texture)
        step(progress, sl.stop, n, "refine", "AC")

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
