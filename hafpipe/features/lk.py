"""Batched inverse-compositional Lucas–Kanade (Baker & Matthews, IJCV 2004).

The template data of a coarse-to-fine stage (:class:`_Stage`: template,
steepest-descent images, the constant inverse normal matrix) and the
Gauss–Newton iterations of all ACs of a block at once (:func:`_lk_stage`),
driven coarse to fine by :func:`_refine_lk`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .patches import _grid, _matmul_rows, _runs, _sample_affine, _sample_template
from .refine_options import RefineOptions, RefineStatus

if TYPE_CHECKING:
    from .refine_affine import _Context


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
