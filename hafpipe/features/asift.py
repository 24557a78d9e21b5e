"""ASIFT matching where every match carries a local affine transformation.

Affine-SIFT (Yu & Morel, "ASIFT: An Algorithm for Fully Affine Invariant
Comparison", IPOL 2011) runs SIFT on simulated views of each image; OpenCV
implements it as ``cv2.AffineFeature``. Each simulated view ``v`` with tilt
``t`` and roll ``φ`` is the original image rotated by ``φ`` and then
compressed by ``1/t`` along the rotated x axis (after an x-only Gaussian
anti-alias blur of σ = 0.8 √(t² − 1)). Its pose, as a 2×3 affine map from the
original image to the view, has the linear part ::

    L_v = diag(1/t, 1) · R(φ),     R(φ) = [[cos φ, −sin φ], [sin φ, cos φ]]

(translation aside: it only keeps the rotated canvas in positive pixels).
OpenCV maps ``kp.pt`` back to the original image but leaves ``kp.size`` and
``kp.angle`` in the view, so the keypoint's measurement region — a disc of
radius ``size/2`` oriented by ``angle`` in the view — is an ellipse in the
original image. Its *local affine frame* is the 2×2 matrix taking the
canonical unit disc (with its reference direction along +x) to that region ::

    F = L_v⁻¹ · (size/2) · R(θ) = R(−φ) · diag(t, 1) · (size/2) · R(θ)

with ``θ = kp.angle`` (degrees, measured in pixel coordinates: x right,
y down, so positive angles turn clockwise on screen). A descriptor match says
the two canonical patches look alike, hence the local affine transformation
of the match, the Jacobian of x1 → x2, is ``A = F2 · F1⁻¹``.

Positions are OpenCV's ``kp.pt`` minus a per-view systematic offset
(:func:`view_offsets`: SIFT's ¼ px and the tilt's nearest-neighbour
subsampling, up to ~2 px along the tilt direction at t = 4), so that the same
point seen in different views lands on the same pixel — which the
de-duplication and the transfer errors rely on.

Matching: FLANN KD-forest k-NN, Lowe's ratio test against the nearest
*spatially distinct* rival (repeats of a point across views are not rivals),
optional mutual check, then de-duplication of the point pairs repeated across
simulated views (the best ratio is kept).

Working size: an image whose longer side exceeds ``max_image_side`` (default
:data:`~.match_config.WORKING_SIZE`, 1800 px) is detected and matched
downscaled (:func:`working_scale`); the matches come back in the original
pixels (:func:`matches_in`: points ``x = (x' + ½)/s − ½``, affines
``A_full = S2 A S1⁻¹`` with ``S = diag(1/sx, 1/sy)`` each image's factor).

Conventions: x2 ≃ H x1; ``A[i, r, c] = ∂x2_r / ∂x1_c`` at ``x1[i]``; images are
2-D ``uint8`` grey arrays (row = y, column = x).

Errors: a bad image (not a 2-D uint8 numpy array, a side < 16 px) or a bad
option raises :class:`~hafpipe.errors.InputError`; too few keypoints or no
surviving match is not an error but an empty :class:`MatchTable`.

Accuracy (measured, see ``tests/test_asift.py``): against the true Jacobian
of a known warp the relative error ‖A − J‖_F/‖J‖_F has a median of 0.12–0.18
(0.11 for plain SIFT on mild warps, where SIFT still matches): good for
RANSAC hypotheses, not a final fit.

Modules: :mod:`.match_config` (:class:`MatchConfig`), :mod:`.views`
(simulated views, keypoint frames, offsets), :mod:`.matching` (FLANN, ratio
test, de-duplication); this one detects and re-exports the public API::

    detect(image, method="asift", ...) -> Features
    match_features(features1, features2, config=None) -> MatchTable
    match(image1, image2, config=None, progress=None) -> MatchTable
    working_scale(shape, max_side) -> ((width, height), sx, sy)
    matches_in(matches, features1, features2) -> MatchTable
    MatchConfig, Features, MatchTable, view_params, view_offsets, keypoint_frames,
    dedup_matches
"""
from __future__ import annotations

import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable

import cv2
import numpy as np

from ..errors import InputError
from ..progress import step
from ..threads import threads
from .match_config import (MAX_TILT, METHODS, MIN_IMAGE_SIDE, WORKING_SIZE, MatchConfig,
                           _as_config)
from .matching import MatchTable, dedup_matches, match_features
from .views import SIFT_OFFSET, keypoint_frames, view_offsets, view_params

__all__ = [
    "MatchConfig", "Features", "MatchTable", "METHODS", "MAX_TILT", "MIN_IMAGE_SIDE",
    "SIFT_OFFSET",
    "view_params", "view_offsets", "keypoint_frames", "detect", "match_features", "match",
    "dedup_matches", "working_scale", "matches_in", "WORKING_SIZE",
]

#: Progress callback: ``progress(message)``, called after each stage with a
#: one-line message that starts with the stage name (``detect1``, ``detect2``,
#: ``match``) — the same one-argument form as the CLI's stage reporter; one
#: with a ``step`` method (:class:`hafpipe.progress.Progress`) also hears of
#: each simulated view detected.
ProgressCallback = Callable[[str], None]


@dataclass(frozen=True)
class Features:
    """Keypoints of one image with descriptors and local affine frames.

    Attributes
    ----------
    xy : (N, 2) float64 — positions in the original image (pixels, x right,
        y down; pixel centres at integers, OpenCV's convention).
    frames : (N, 2, 2) float64 — local affine frame of each keypoint in the
        original image (:func:`keypoint_frames`).
    descriptors : (N, D) float32 — SIFT descriptors (D = 128).
    view : (N,) int32 — simulated view of each keypoint (index into ``tilts``,
        ``rolls``; 0 is the image itself).
    size, angle, response : (N,) float64 — SIFT's ``kp.size``, ``kp.angle``
        (both in the simulated view, in the pixels of the image it was
        simulated from: see ``tilted_scale``) and ``kp.response``.
    tilts, rolls : (V,) float64 — the simulated views (rolls in degrees).
    image_shape : (height, width) of the image the pixels refer to.
    """

    xy: np.ndarray
    frames: np.ndarray
    descriptors: np.ndarray
    view: np.ndarray
    size: np.ndarray
    angle: np.ndarray
    response: np.ndarray
    tilts: np.ndarray
    rolls: np.ndarray
    image_shape: tuple[int, int]

    def __len__(self) -> int:
        return self.xy.shape[0]

    @property
    def scale(self) -> np.ndarray:
        """(N,) area-equivalent keypoint diameter in the original image, 2·√|det F|."""
        return 2.0 * np.sqrt(np.abs(np.linalg.det(self.frames))) if len(self) \
            else np.zeros(0)

    def to_original(self, sx: float, sy: float, shape: tuple[int, int]) -> "Features":
        """The same features in the image before a resampling ``x' = (x + ½)·s − ½``.

        Frames get the chain rule ``F = diag(1/sx, 1/sy) · F'``.

        Parameters
        ----------
        sx, sy : float
            The realised per-axis factors of the resampling (new size / old
            size; pixel centres at integers, as ``cv2.resize`` aligns them).
        shape : (height, width)
            Size of the original image.

        Returns
        -------
        Features
        """
        inv = np.array([1.0 / sx, 1.0 / sy])
        return replace(self, xy=(self.xy + 0.5) * inv - 0.5,
                       frames=inv[None, :, None] * self.frames,
                       image_shape=tuple(shape))


def _as_grey(image, name: str) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise InputError(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.ndim != 2:
        raise InputError(f"{name} must be a 2-D grey image, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise InputError(f"{name} must have dtype uint8, got {image.dtype}")
    if image.size == 0:
        raise InputError(f"{name} is empty (shape {image.shape})")
    if min(image.shape) < MIN_IMAGE_SIDE:
        raise InputError(f"{name} is {image.shape[1]}×{image.shape[0]} px; "
                         f"need at least {MIN_IMAGE_SIDE} px per side")
    return np.ascontiguousarray(image)


def working_scale(shape: tuple[int, int], max_side: int) -> tuple[tuple[int, int], float, float]:
    """The size an image is matched at, and the realised factors.

    Parameters
    ----------
    shape : (height, width) of the image.
    max_side : the working size: the longer side is brought down to this
        (``match.max_image_side``); 0, or an image no larger, keeps the size.

    Returns
    -------
    (width, height), sx, sy
        The working size (as ``cv2.resize`` takes it) and the factors
        ``sx = width / W``, ``sy = height / H`` (1.0 when unchanged). Pixel
        coordinates map as ``x' = (x + ½)·s − ½``.
    """
    h, w = int(shape[0]), int(shape[1])
    if max_side <= 0 or max(h, w) <= max_side:
        return (w, h), 1.0, 1.0
    s = max_side / max(h, w)
    size = (max(1, round(w * s)), max(1, round(h * s)))
    return size, size[0] / w, size[1] / h


def _downscale(image: np.ndarray, max_side: int) -> tuple[np.ndarray, float, float]:
    """Resample so the longer side is ≤ ``max_side`` (area averaging).

    Returns (image, sx, sy) with the realised factors (new size / old size).
    """
    size, sx, sy = working_scale(image.shape, max_side)
    if sx == 1.0 and sy == 1.0:
        return image, 1.0, 1.0
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA), sx, sy


def detect(image, method: str = "asift", max_tilt: float = 4.0,
           tilt_step: float = math.sqrt(2.0), roll_step: float = 72.0,
           n_features: int = 0, contrast_threshold: float = 0.04,
           tilted_scale: float = 1.0) -> Features:
    """Detect SIFT/ASIFT keypoints with descriptors and local affine frames.

    Parameters
    ----------
    image : (H, W) uint8 grey image.
    method : ``"asift"`` (SIFT on simulated views, ``cv2.AffineFeature``) or
        ``"sift"``.
    max_tilt, tilt_step, roll_step : ASIFT's views (see :class:`MatchConfig`).
    n_features : SIFT's ``nfeatures`` per simulated view (0 = all).
    contrast_threshold : SIFT's ``contrastThreshold``.
    tilted_scale : the tilted views simulated from the image resampled by
        this factor (see :class:`MatchConfig`).

    Returns
    -------
    Features — possibly with N = 0 (a flat image has no keypoints).

    Raises
    ------
    InputError
        The image is not a 2-D uint8 array with both sides ≥
        :data:`MIN_IMAGE_SIDE`, or an option is invalid.
    """
    cfg = MatchConfig(method=method, max_tilt=max_tilt, tilt_step=tilt_step,
                      roll_step=roll_step, n_features=n_features,
                      contrast_threshold=contrast_threshold, tilted_scale=tilted_scale)
    image = _as_grey(image, "image")
    return _detect(image, cfg)


def _views_at_once() -> int:
    """Simulated views detected at the same time: one per thread of
    :func:`hafpipe.threads.threads` (``-j``), at least 1."""
    return max(1, threads())


def _detect_views(images, cfg: MatchConfig, tilts, rolls, progress, label):
    """ASIFT keypoints and descriptors, one ``cv2.AffineFeature`` call per
    simulated view, :func:`_views_at_once` views at a time on a thread pool
    (OpenCV releases the GIL), reporting each view as a step.

    ``images``: the image each view is simulated from (one per view, or one
    for all). The same keypoints and descriptors, in the same order, as one
    call over all the views (each view is detected on its own either way;
    tested, for any thread count). Returns (keypoints per view, descriptors
    per view) in view order.
    """
    t32, r32 = tilts.astype(np.float32).tolist(), rolls.astype(np.float32).tolist()
    n_views = len(t32)
    if isinstance(images, np.ndarray):
        images = [images] * n_views
    local = threading.local()

    def one(v):
        det = getattr(local, "detector", None)
        if det is None:  # one detector per thread: OpenCV's objects are not shared
            sift = cv2.SIFT.create(nfeatures=int(cfg.n_features),
                                   contrastThreshold=float(cfg.contrast_threshold))
            det = local.detector = cv2.AffineFeature.create(
                sift, maxTilt=cfg.n_tilts, minTilt=0, tiltStep=float(cfg.tilt_step),
                rotateStepBase=float(cfg.roll_step))
        det.setViewParams(t32[v:v + 1], r32[v:v + 1])
        return det.detectAndCompute(images[v], None)

    step(progress, 0, n_views, label, "view")
    workers = min(_views_at_once(), n_views)
    if workers <= 1:   # also no view at all: an escalation that adds no tilt level
        results = []
        for v in range(n_views):
            results.append(one(v))
            step(progress, v + 1, n_views, label, "view")
        return results
    with ThreadPoolExecutor(workers, thread_name_prefix="hafpipe-asift") as pool:
        futures = [pool.submit(one, v) for v in range(n_views)]  # view 0, the largest, first
        results = []
        for v, fut in enumerate(futures):
            results.append(fut.result())
            step(progress, v + 1, n_views, label, "view")
    return results


def _keypoint_arrays(kps) -> np.ndarray:
    """(N, 5) float64 of x, y, size, angle, response of OpenCV keypoints."""
    if not len(kps):
        return np.zeros((0, 5))
    return np.array([(*kp.pt, kp.size, kp.angle, kp.response) for kp in kps],
                    dtype=np.float64)


def _detect(image: np.ndarray, cfg: MatchConfig, progress=None, label: str = "detect",
            skip_views: int = 0) -> Features:
    # skip_views (ASIFT): detect only the views from this index on (matching on
    # demand has the first ones already); ``view`` still indexes the full list.
    first = 0
    if cfg.method == "asift" and cfg.n_tilts > 0:
        tilts, rolls = view_params(cfg.n_tilts, cfg.tilt_step, cfg.roll_step)
        first = int(skip_views)
        if cfg.tilted_scale != 1.0 and np.any(tilts[first:] != 1.0):
            return _detect_tilted_scaled(image, cfg, tilts, rolls, first, progress, label)
        per_view = _detect_views(image, cfg, tilts[first:], rolls[first:], progress, label)
    else:  # plain SIFT is the single view t = 1, φ = 0
        tilts, rolls = np.ones(1), np.zeros(1)
        sift = cv2.SIFT.create(nfeatures=int(cfg.n_features),
                               contrastThreshold=float(cfg.contrast_threshold))
        step(progress, 0, 1, label, "view")
        per_view = [sift.detectAndCompute(image, None)]
        step(progress, 1, 1, label, "view")
    return _features(per_view, first, tilts, rolls, image.shape)


def _detect_tilted_scaled(image, cfg, tilts, rolls, first, progress, label) -> Features:
    """ASIFT with ``cfg.tilted_scale`` < 1: the view t = 1 on the image, the
    tilted views (views 1… of :func:`view_params`) simulated from the image
    resampled by that factor (:func:`working_scale`'s rule, area averaging);
    their keypoints (each view's offsets taken in the resampled image) then
    mapped back by :meth:`Features.to_original`. One pool for all views."""
    h, w = image.shape
    size = (max(MIN_IMAGE_SIDE, round(w * cfg.tilted_scale)),
            max(MIN_IMAGE_SIDE, round(h * cfg.tilted_scale)))
    small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    sx, sy = size[0] / w, size[1] / h
    images = [image if t == 1.0 else small for t in tilts[first:]]
    per_view = _detect_views(images, cfg, tilts[first:], rolls[first:], progress, label)
    views = np.arange(first, len(tilts))
    full = [pv for v, pv in zip(views, per_view) if tilts[v] == 1.0]
    scaled = [pv for v, pv in zip(views, per_view) if tilts[v] != 1.0]
    n_full = len(full)  # view 0 (when not skipped) comes first in view order
    parts = []
    if n_full:
        parts.append(_features(full, first, tilts, rolls, image.shape))
    if scaled:
        parts.append(_features(scaled, first + n_full, tilts, rolls, small.shape)
                     .to_original(sx, sy, image.shape))
    if len(parts) == 1:
        return parts[0]
    from .on_demand import concat_features
    return concat_features(parts[0], parts[1])


def _features(per_view, first: int, tilts, rolls, shape) -> Features:
    """Features of the keypoints and descriptors of consecutive views from
    ``first`` on, in the pixels of the image they were detected in."""
    per_view = [(v, k, d) for v, (k, d) in enumerate(per_view, start=first)
                if len(k) and d is not None]
    n = sum(len(k) for _, k, _ in per_view)
    if n == 0:
        return Features(np.zeros((0, 2)), np.zeros((0, 2, 2)),
                        np.zeros((0, 128), np.float32), np.zeros(0, np.int32),
                        np.zeros(0), np.zeros(0), np.zeros(0), tilts, rolls,
                        tuple(shape))
    kp = np.concatenate([_keypoint_arrays(k) for _, k, _ in per_view])
    desc = np.concatenate([d for _, _, d in per_view])
    xy, size, angle, response = kp[:, :2].copy(), kp[:, 2], kp[:, 3], kp[:, 4]
    # One view per call: its class_id is 0 and its view is its index.
    view = np.concatenate([np.full(len(k), v, np.int32) for v, k, _ in per_view])
    xy -= view_offsets(tilts, rolls)[view]
    frames = keypoint_frames(size, angle, tilts[view], rolls[view])
    return Features(xy, frames, np.ascontiguousarray(desc, dtype=np.float32), view,
                    size, angle, response, tilts, rolls, tuple(shape))


def match(image1, image2, config=None,
          progress: ProgressCallback | None = None) -> MatchTable:
    """Detect and match two grey images; every match carries its local affine.

    Parameters
    ----------
    image1, image2 : (H1, W1), (H2, W2) uint8 grey images (sizes may differ).
    config : :class:`MatchConfig`, a mapping of its options, or None (defaults).
    progress : optional ``progress(message)`` called after each stage with a
        line starting with its name: ``"detect1: 33321 keypoints (1.52 s)"``,
        ``"detect2: …"``, ``"match: 10135 matches (1.21 s)"``; a
        :class:`hafpipe.progress.Progress` also hears of the simulated views
        detected, ``step(done, n_views, "detect1" | "detect2", "view")``.

    Returns
    -------
    MatchTable (see :func:`match_features`). Too few features or no surviving
    match give an *empty* :class:`MatchTable`, not an error: the caller decides
    how many it needs.

    Raises
    ------
    InputError
        An image is not a 2-D uint8 array with both sides ≥
        :data:`MIN_IMAGE_SIDE`, or the config is invalid.
    """
    cfg = _as_config(config)
    images = [_as_grey(image1, "image1"), _as_grey(image2, "image2")]
    pairs = [_detect_working(img, cfg, progress, k) for k, img in enumerate(images)]
    return _match_working(pairs[0], pairs[1], cfg, progress)


def _detect_working(img: np.ndarray, cfg: MatchConfig, progress, k: int,
                    skip_views: int = 0) -> tuple[Features, Features]:
    """Image ``k`` (0, 1) detected at the working size: (working, original) features
    (the same object when the image is not downscaled)."""
    t0 = time.perf_counter()
    small, sx, sy = _downscale(img, cfg.max_image_side)
    if min(small.shape) < MIN_IMAGE_SIDE:
        raise InputError(f"image{k + 1} would be {small.shape[1]}×{small.shape[0]} px "
                         f"after downscaling to max_image_side = {cfg.max_image_side}; "
                         f"need at least {MIN_IMAGE_SIDE} px per side")
    f = _detect(small, cfg, progress, f"detect{k + 1}", skip_views=skip_views)
    del small
    original = f if (sx, sy) == (1.0, 1.0) else f.to_original(sx, sy, img.shape)
    if progress is not None:
        at = "" if f is original else f" at {f.image_shape[1]}×{f.image_shape[0]}"
        progress(f"detect{k + 1}: {len(f)} keypoints{at} "
                 f"({time.perf_counter() - t0:.2f} s)")
    return f, original


def _match_working(pair1: tuple[Features, Features], pair2: tuple[Features, Features],
                   cfg: MatchConfig, progress, matcher=None) -> MatchTable:
    """Match the working features, then express the matches in the original images.

    ``matcher(f1, f2, cfg)`` replaces :func:`match_features` (matching on demand)."""
    t0 = time.perf_counter()
    # Matched in the working pixels, where the radii (same point, de-duplication)
    # were chosen; then expressed in the original images.
    m = (matcher or match_features)(pair1[0], pair2[0], cfg)
    if any(f is not o for f, o in (pair1, pair2)):
        m = matches_in(m, pair1[1], pair2[1])
    if progress is not None:
        progress(f"match: {len(m)} matches ({time.perf_counter() - t0:.2f} s)")
    return m


def matches_in(matches: MatchTable, features1: Features, features2: Features) -> MatchTable:
    """The matches re-expressed with other coordinates of the same keypoints.

    For matches found between downscaled images, ``features1``/``features2``
    are those features in the original images (:meth:`Features.to_original`):
    positions, sizes and the local affines ``A = F2 F1⁻¹`` are recomputed from
    them (``matches.idx1``/``idx2`` index both), which is
    ``A_full = S2⁻¹ A S1`` with ``S = diag(sx, sy)`` each image's factors.

    Parameters
    ----------
    matches : MatchTable
        From :func:`match_features` on the working features.
    features1, features2 : Features
        The same keypoints (same order) in the coordinates wanted.

    Returns
    -------
    MatchTable
    """
    i1, i2 = matches.idx1, matches.idx2
    if len(i1) and (i1.max() >= len(features1) or i2.max() >= len(features2)):
        raise InputError("matches index keypoints beyond the features given")
    A = features2.frames[i2] @ np.linalg.inv(features1.frames[i1]) if len(i1) \
        else np.zeros((0, 2, 2))
    return replace(matches, x1=features1.xy[i1], x2=features2.xy[i2], A=A,
                   size1=features1.scale[i1], size2=features2.scale[i2])
