"""ECC refinement (Evangelidis & Psarakis, PAMI 2008): ``cv2.findTransformECC`` per AC."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .refine_options import RefineOptions, RefineStatus

if TYPE_CHECKING:
    from .refine_affine import _Context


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
