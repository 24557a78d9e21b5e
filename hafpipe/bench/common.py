"""Helpers shared by the benchmarks: the data folder, timing, a test texture."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np


PROJECT_ROOT = Path(__file__).resolve().parents[2]
"""The project folder (holding ``hafpipe/`` and ``data_samples/``)."""

DATA_ROOT = PROJECT_ROOT.parent / "shared" / "data"
"""The shared data folder, ``../shared/data`` beside the project (not resolved)."""


def timed(fn):
    """(result, wall seconds, CPU seconds) of ``fn()``."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def best_timed(fn, repeats: int):
    """:func:`timed` of the fastest (wall time) of ``repeats`` calls of ``fn``."""
    best = (None, math.inf, math.inf)
    for _ in range(max(1, repeats)):
        run = timed(fn)
        if run[1] < best[1]:
            best = run
    return best


def procedural_texture(rng: np.random.Generator, size=(800, 600), octaves: int = 6,
                       slope: float = 0.5, sigmas=None) -> np.ndarray:
    """A natural-looking grey texture in [0, 1], shape (height, width), float32.

    Sum of Gaussian-blurred white noise at scales σ = 1, 2, 4, … px
    (``octaves`` of them, or the given ``sigmas``), each octave normalized
    and weighted by ``σ**slope`` (``slope`` 0.5–1 is close to the spectra of
    natural images; 0 gives equal weights and more fine detail), so that NCC
    has both a sharp peak and a wide basin.
    """
    import cv2

    w, h = size
    if sigmas is None:
        sigmas = [2.0 ** k for k in range(octaves)]
    img = np.zeros((h, w), np.float32)
    for sigma in sigmas:
        noise = rng.standard_normal((h, w)).astype(np.float32)
        blurred = cv2.GaussianBlur(noise, (0, 0), sigma)
        img += blurred / (blurred.std() + 1e-12) * sigma ** slope
    img -= img.min()
    return img / img.max()
