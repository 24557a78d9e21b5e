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

Conventions: x2 ≃ H x1; ``A[i, r, c] = ∂x2_r / ∂x1_c`` at ``x1[i]``; images are
2-D ``uint8`` grey arrays (row = y, column = x).

Errors: a bad image (not a 2-D uint8 numpy array, a side < 16 px) or a bad
option raises :class:`~hafpipe.errors.InputError`; too few keypoints or no
surviving match is not an error but an empty :class:`Matches`.

Accuracy (measured, see ``tests/test_asift.py``): against the true Jacobian
of a known warp the relative error ‖A − J‖_F/‖J‖_F has a median of 0.12–0.18
(0.11 for plain SIFT on mild warps, where SIFT still matches): good for
RANSAC hypotheses, not a final fit.

Public API::

    detect(image, method="asift", ...) -> Features
    match_features(features1, features2, config=None) -> Matches
    match(image1, image2, config=None, progress=None) -> Matches
    MatchConfig, Features, Matches, view_params, view_offsets, keypoint_frames,
    dedup_matches
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace
from typing import Callable, Mapping

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..types import AffineCorrespondences

__all__ = [
    "MatchConfig", "Features", "Matches", "METHODS", "MAX_TILT", "MIN_IMAGE_SIDE",
    "SIFT_OFFSET",
    "view_params", "view_offsets", "keypoint_frames", "detect", "match_features", "match",
    "dedup_matches",
]

#: Feature methods: ``asift`` (SIFT on simulated affine views) or plain ``sift``.
METHODS = ("asift", "sift")

#: Progress callback: ``progress(message)``, called after each stage with a
#: one-line message that starts with the stage name (``detect1``, ``detect2``,
#: ``match``) — the same one-argument form as the CLI's stage reporter.
ProgressCallback = Callable[[str], None]

_FLANN_KDTREE = 1  # cvflann::FLANN_INDEX_KDTREE

#: Largest tilt accepted (the ASIFT paper stops at 4√2 ≈ 5.7).
MAX_TILT = 16.0

#: Smallest image side accepted, in pixels: every simulated view (compressed by
#: up to :data:`MAX_TILT`) must keep at least one column.
MIN_IMAGE_SIDE = 16


# ----------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------

@dataclass(frozen=True)
class MatchConfig:
    """Every option of the matching stage, with its default.

    Attributes
    ----------
    method : ``"asift"`` or ``"sift"``.
    max_tilt : float
        ASIFT: largest simulated tilt. Tilts are ``tilt_step**k`` for
        k = 0, 1, … while ≤ ``max_tilt`` (1, √2, 2, 2√2, 4 for the default).
    tilt_step : float
        Ratio of consecutive tilts (√2 in the ASIFT paper).
    roll_step : float
        Degrees; the roll step at tilt t is ``roll_step / t`` over [0°, 180°)
        (OpenCV's ``rotateStepBase``, 72°).
    n_features : int
        SIFT's ``nfeatures`` — the strongest keypoints kept *per simulated
        view* (for plain SIFT: in total); 0 keeps all.
    contrast_threshold : float
        SIFT's ``contrastThreshold``.
    ratio : float
        Lowe's ratio test: keep a match when d1 < ratio · d2.
    ratio_neighbours : int
        Neighbours searched per query. The second distance ``d2`` of the ratio
        test is that of the nearest neighbour lying farther than
        ``same_point_radius`` from the best one *in image 2*: the same point
        found in several simulated views (or with several orientations) is not
        a rival. When all of them are that close, ``d2`` is the last one's
        distance (a lower bound: the test errs on the side of rejection).
        2 gives Lowe's plain test.
    same_point_radius : float
        Pixels: keypoints of one image closer than this are taken for the same
        point (ratio test above, mutual check below). The repeated detections
        of a point across views lie within ~1–2 px of each other.
    mutual : bool
        Also match image 2 → image 1 and keep a match only when the best
        match of its image-2 keypoint lies within ``same_point_radius`` of its
        image-1 point (a spatial cross-check: the views may differ).
    dedup_radius : float
        Pixels. Matches repeated across simulated views — the point pairs
        within this distance of each other in both images — are reduced to the
        one with the best ratio.
    flann_trees, flann_checks : int
        FLANN randomized KD-forest size and leaves checked per query.
    seed : int
        Seed of the KD-forest's randomization (FLANN draws from OpenCV's RNG:
        matching calls ``cv2.setRNGSeed(seed)``), so results are repeatable.
    max_image_side : int
        Downscale an image whose longer side exceeds this before detection
        (0 = never). Points and affines are returned in the original pixels.
    """

    method: str = "asift"
    max_tilt: float = 4.0
    tilt_step: float = math.sqrt(2.0)
    roll_step: float = 72.0
    n_features: int = 0
    contrast_threshold: float = 0.04
    ratio: float = 0.8
    ratio_neighbours: int = 4
    same_point_radius: float = 4.0
    mutual: bool = False
    dedup_radius: float = 1.0
    flann_trees: int = 4
    flann_checks: int = 32
    seed: int = 0
    max_image_side: int = 0

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"match method must be one of {', '.join(METHODS)}, "
                             f"got {self.method!r}")
        _check_number("max_tilt", self.max_tilt, low=1.0)
        if self.max_tilt > MAX_TILT:
            raise InputError(f"match max_tilt must be ≤ {MAX_TILT:g}, got {self.max_tilt}")
        _check_number("tilt_step", self.tilt_step, low=1.0, strict=True)
        _check_number("roll_step", self.roll_step, low=0.0, strict=True)
        _check_int("n_features", self.n_features, low=0)
        _check_number("contrast_threshold", self.contrast_threshold, low=0.0)
        _check_number("ratio", self.ratio, low=0.0, strict=True)
        if self.ratio > 1.0:
            raise InputError(f"match ratio must be in (0, 1], got {self.ratio}")
        _check_int("ratio_neighbours", self.ratio_neighbours, low=2)
        _check_number("same_point_radius", self.same_point_radius, low=0.0)
        if not isinstance(self.mutual, bool):
            raise InputError(f"match mutual must be true or false, got {self.mutual!r}")
        _check_number("dedup_radius", self.dedup_radius, low=0.0)
        _check_int("flann_trees", self.flann_trees, low=1)
        _check_int("flann_checks", self.flann_checks, low=1)
        _check_int("seed", self.seed, low=0)
        _check_int("max_image_side", self.max_image_side, low=0)
        if 0 < self.max_image_side < 16:
            raise InputError(f"match max_image_side must be 0 or ≥ 16, "
                             f"got {self.max_image_side}")

    @classmethod
    def from_dict(cls, values: Mapping | None) -> "MatchConfig":
        """Build from a mapping of option → value; unknown keys are errors."""
        if values is None:
            return cls()
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InputError(f"unknown match option(s): {', '.join(unknown)} "
                             f"(known: {', '.join(sorted(known))})")
        return cls(**dict(values))

    @property
    def n_tilts(self) -> int:
        """Number of tilt levels above 1 (OpenCV's ``maxTilt``)."""
        return _n_tilts(self.max_tilt, self.tilt_step) if self.method == "asift" else 0


def _check_number(name, value, low=None, strict=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise InputError(f"match {name} must be a finite number, got {value!r}")
    if low is not None and (value <= low if strict else value < low):
        raise InputError(f"match {name} must be {'>' if strict else '≥'} {low}, "
                         f"got {value}")


def _check_int(name, value, low=None):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"match {name} must be an integer, got {value!r}")
    if low is not None and value < low:
        raise InputError(f"match {name} must be ≥ {low}, got {value}")


def _as_config(config) -> MatchConfig:
    if isinstance(config, MatchConfig):
        return config
    if config is None or isinstance(config, Mapping):
        return MatchConfig.from_dict(config)
    raise InputError(f"config must be a MatchConfig or a mapping, "
                     f"got {type(config).__name__}")


def _n_tilts(max_tilt: float, tilt_step: float) -> int:
    # Largest k with tilt_step**k ≤ max_tilt (a little slack for rounding).
    return int(math.floor(math.log(max_tilt) / math.log(tilt_step) + 1e-9))


# ----------------------------------------------------------------------------
# Simulated views and keypoint frames
# ----------------------------------------------------------------------------

def view_params(n_tilts: int = 5, tilt_step: float = math.sqrt(2.0),
                roll_step: float = 72.0) -> tuple[np.ndarray, np.ndarray]:
    """Tilts and rolls of ASIFT's simulated views, in OpenCV's order.

    The rule of ``cv2.AffineFeature``'s constructor (with ``minTilt = 0``):
    view 0 is the image itself (t = 1, φ = 0); then for k = 1 … ``n_tilts``,
    ``t = tilt_step**k`` and φ = 0, Δ, 2Δ, … < 180° with Δ = ``roll_step``/t.
    Computed in float32 as OpenCV does, so that the list is the same one the
    constructor builds; :func:`detect` also sets it explicitly with
    ``setViewParams`` (``getViewParams`` returns nothing from Python), so the
    keypoints' ``class_id`` indexes exactly these arrays.

    Returns
    -------
    tilts, rolls : (V,) float64 — tilt factors and roll angles in degrees.
    """
    f32 = np.float32
    tilts, rolls = [1.0], [0.0]
    tilt = f32(1.0)
    for _ in range(int(n_tilts)):
        tilt = f32(tilt * f32(tilt_step))
        step = f32(f32(roll_step) / tilt)
        n_roll = int(math.floor(f32(180.0) / step))
        if f32(n_roll * step) == f32(180.0):
            n_roll -= 1
        for j in range(n_roll + 1):
            tilts.append(float(tilt))
            rolls.append(float(f32(step * f32(j))))
    return np.array(tilts), np.array(rolls)


def _rotation(deg: np.ndarray) -> np.ndarray:
    """(…,) angles in degrees → (…, 2, 2) rotations [[c, −s], [s, c]]."""
    r = np.deg2rad(deg)
    c, s = np.cos(r), np.sin(r)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def keypoint_frames(size: np.ndarray, angle: np.ndarray, tilt: np.ndarray,
                    roll: np.ndarray) -> np.ndarray:
    """Local affine frames of keypoints, in the original image.

    ``F = L⁻¹ · (size/2) · R(angle)`` with ``L = diag(1/tilt, 1) · R(roll)``
    the linear part of the simulated view's pose (original → view); see the
    module docstring. For plain SIFT (tilt 1, roll 0) this is the similarity
    ``(size/2) · R(angle)``.

    Parameters
    ----------
    size, angle : (N,) — ``kp.size`` (diameter, view pixels) and ``kp.angle``
        (degrees, in the view).
    tilt, roll : (N,) — tilt factor and roll (degrees) of each keypoint's view.

    Returns
    -------
    F : (N, 2, 2) — maps the canonical unit disc to the keypoint's region;
        ``F[i] @ [1, 0]`` is its reference direction, scaled by its radius.
    """
    size = np.asarray(size, dtype=np.float64)
    n = size.shape[0]
    in_view = 0.5 * size[:, None, None] * _rotation(np.asarray(angle, np.float64))
    # L⁻¹ = R(roll)ᵀ · diag(tilt, 1): stretch the view's x back by the tilt,
    # then undo the roll.
    stretch = np.zeros((n, 2, 2))
    stretch[:, 0, 0] = np.asarray(tilt, np.float64)
    stretch[:, 1, 1] = 1.0
    unroll = np.swapaxes(_rotation(np.asarray(roll, np.float64)), -1, -2)
    return unroll @ stretch @ in_view


#: OpenCV's SIFT doubles the image (``INTER_LINEAR_EXACT``, which aligns pixel
#: centres: x_dbl = 2·x + ½) but maps keypoints back by halving, so every
#: ``kp.pt`` of SIFT is (+¼, +¼) px off in the image SIFT ran on (measured on
#: blobs at known positions, OpenCV 5.1; ``tests/test_asift.py`` checks it).
SIFT_OFFSET = 0.25


def view_offsets(tilts: np.ndarray, rolls: np.ndarray, n_columns: int = 4096) -> np.ndarray:
    """Systematic offset of OpenCV's ``kp.pt`` in each simulated view.

    Two biases, both in the view's own axes (x along the tilt direction):

    * SIFT's (+¼, +¼) (:data:`SIFT_OFFSET`), mapped to the original image by
      ``L⁻¹ = R(−φ) · diag(t, 1)``: ``(¼·t, ¼)``;
    * the tilt's subsampling: ``resize(…, fx=1/t, INTER_NEAREST)`` fills view
      column ``k`` from rotated column ``⌊k·t⌋ = k·t − frac(k·t)``, while the
      pose maps it back to ``k·t``: content at rotated column ``X`` comes back
      at ``X + mean(frac(k·t))`` — ≈ ½ px for irrational tilts, and ≈ 1 px for
      "2" and "4", which are just below the integer in float32 (1.9999999:
      ``⌊2k − ε⌋ = 2k − 1``).

    Parameters
    ----------
    tilts, rolls : (V,) views (rolls in degrees), as from :func:`view_params`.
    n_columns : columns averaged over for the subsampling bias.

    Returns
    -------
    (V, 2) offsets in original-image pixels: true position = ``kp.pt − offset``.
    """
    tilts = np.asarray(tilts, np.float64)
    k = np.arange(1, n_columns, dtype=np.float64)
    # OpenCV samples with its float32 tilt, as a double.
    t32 = tilts.astype(np.float32).astype(np.float64)
    sub = np.where(t32 == 1.0, 0.0, np.mod(k[None, :] * t32[:, None], 1.0).mean(axis=1))
    in_rotated = np.stack([SIFT_OFFSET * tilts + sub, np.full_like(tilts, SIFT_OFFSET)], -1)
    unroll = np.swapaxes(_rotation(np.asarray(rolls, np.float64)), -1, -2)
    return (unroll @ in_rotated[:, :, None])[:, :, 0]


# ----------------------------------------------------------------------------
# Detection
# ----------------------------------------------------------------------------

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
        (both in the simulated view) and ``kp.response``.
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

        ``sx, sy`` are the realised per-axis factors of the resampling (pixel
        centres at integers, as ``cv2.resize`` aligns them); frames get the
        chain rule ``F = diag(1/sx, 1/sy) · F'``.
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


def _downscale(image: np.ndarray, max_side: int) -> tuple[np.ndarray, float, float]:
    """Resample so the longer side is ≤ ``max_side``.

    Returns (image, sx, sy) with the realised factors (new size / old size).
    """
    h, w = image.shape
    if max_side <= 0 or max(h, w) <= max_side:
        return image, 1.0, 1.0
    s = max_side / max(h, w)
    size = (max(1, round(w * s)), max(1, round(h * s)))
    small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return small, size[0] / w, size[1] / h


def detect(image, method: str = "asift", max_tilt: float = 4.0,
           tilt_step: float = math.sqrt(2.0), roll_step: float = 72.0,
           n_features: int = 0, contrast_threshold: float = 0.04) -> Features:
    """Detect SIFT/ASIFT keypoints with descriptors and local affine frames.

    Parameters
    ----------
    image : (H, W) uint8 grey image.
    method : ``"asift"`` (SIFT on simulated views, ``cv2.AffineFeature``) or
        ``"sift"``.
    max_tilt, tilt_step, roll_step : ASIFT's views (see :class:`MatchConfig`).
    n_features : SIFT's ``nfeatures`` per simulated view (0 = all).
    contrast_threshold : SIFT's ``contrastThreshold``.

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
                      contrast_threshold=contrast_threshold)
    image = _as_grey(image, "image")
    return _detect(image, cfg)


def _detect(image: np.ndarray, cfg: MatchConfig) -> Features:
    sift = cv2.SIFT.create(nfeatures=int(cfg.n_features),
                           contrastThreshold=float(cfg.contrast_threshold))
    if cfg.method == "asift" and cfg.n_tilts > 0:
        tilts, rolls = view_params(cfg.n_tilts, cfg.tilt_step, cfg.roll_step)
        detector = cv2.AffineFeature.create(sift, maxTilt=cfg.n_tilts, minTilt=0,
                                            tiltStep=float(cfg.tilt_step),
                                            rotateStepBase=float(cfg.roll_step))
        detector.setViewParams(tilts.astype(np.float32).tolist(),
                               rolls.astype(np.float32).tolist())
    else:  # plain SIFT is the single view t = 1, φ = 0
        tilts, rolls = np.ones(1), np.zeros(1)
        detector = sift
    kps, desc = detector.detectAndCompute(image, None)
    n = len(kps)
    if n == 0 or desc is None:
        return Features(np.zeros((0, 2)), np.zeros((0, 2, 2)),
                        np.zeros((0, 128), np.float32), np.zeros(0, np.int32),
                        np.zeros(0), np.zeros(0), np.zeros(0), tilts, rolls,
                        tuple(image.shape))
    xy = np.array([kp.pt for kp in kps], dtype=np.float64)
    size = np.array([kp.size for kp in kps], dtype=np.float64)
    angle = np.array([kp.angle for kp in kps], dtype=np.float64)
    response = np.array([kp.response for kp in kps], dtype=np.float64)
    view = (np.array([kp.class_id for kp in kps], dtype=np.int32)
            if detector is not sift else np.zeros(n, np.int32))
    if view.min() < 0 or view.max() >= tilts.shape[0]:  # pragma: no cover
        raise RuntimeError("AffineFeature returned a view index outside its view list")
    xy -= view_offsets(tilts, rolls)[view]
    frames = keypoint_frames(size, angle, tilts[view], rolls[view])
    return Features(xy, frames, np.ascontiguousarray(desc, dtype=np.float32), view,
                    size, angle, response, tilts, rolls, tuple(image.shape))


# ----------------------------------------------------------------------------
# Matching
# ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Matches:
    """Putative affine correspondences between two images.

    Attributes
    ----------
    x1, x2 : (N, 2) float64 — matched points in image 1 and image 2 (pixels).
    A : (N, 2, 2) float64 — local affine transformation ``F2 · F1⁻¹`` of each
        match, an estimate of the Jacobian of x1 → x2 (``A[i, r, c] =
        ∂x2_r/∂x1_c``).
    ratio : (N,) float64 — Lowe ratio d1/d2 (smaller is more distinctive).
    distance : (N,) float64 — L2 descriptor distance of the match.
    view1, view2 : (N,) int32 — simulated view of each keypoint (0 = the
        image itself; always 0 for plain SIFT).
    size1, size2 : (N,) float64 — keypoint diameter in the original image,
        area-equivalent (2·√|det F|).
    repeats : (N,) int64 — how many candidate matches (simulated-view pairs)
        were merged into this one by the de-duplication. A quality cue: on a
        synthetic warp the median AC error was 0.20 for repeats = 1 and 0.12
        for repeats ≥ 3.
    idx1, idx2 : (N,) int64 — indices into the :class:`Features` matched.

    Matches are sorted by ratio (best first).
    """

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    ratio: np.ndarray
    distance: np.ndarray
    view1: np.ndarray
    view2: np.ndarray
    size1: np.ndarray
    size2: np.ndarray
    repeats: np.ndarray
    idx1: np.ndarray
    idx2: np.ndarray

    def __post_init__(self):
        n = np.asarray(self.x1).shape[0] if np.ndim(self.x1) else -1
        shapes = {"x1": (n, 2), "x2": (n, 2), "A": (n, 2, 2)}
        for name in ("x1", "x2", "A"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != shapes[name]:
                raise InputError(f"Matches.{name} must have shape {shapes[name]}, "
                                 f"got {a.shape}")
            object.__setattr__(self, name, a)
        for name, dtype in (("ratio", np.float64), ("distance", np.float64),
                            ("view1", np.int32), ("view2", np.int32),
                            ("size1", np.float64), ("size2", np.float64),
                            ("repeats", np.int64), ("idx1", np.int64), ("idx2", np.int64)):
            a = np.asarray(getattr(self, name)).astype(dtype, copy=False)
            if a.shape != (n,):
                raise InputError(f"Matches.{name} must have shape ({n},), got {a.shape}")
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return self.x1.shape[0]

    @classmethod
    def empty(cls) -> "Matches":
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)),
                   z, z, z, z, z, z, z, z, z)

    def subset(self, idx) -> "Matches":
        """Matches selected by an index array or boolean mask."""
        return Matches(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def correspondences(self) -> AffineCorrespondences:
        """As the solvers' container (x1, x2, A)."""
        return AffineCorrespondences(self.x1, self.x2, self.A)


def _flann_knn(train: np.ndarray, query: np.ndarray, k: int, cfg: MatchConfig):
    """k nearest neighbours of each query row among the train rows (FLANN KD-forest).

    Returns (indices (M, k) int64, distances (M, k) float64 L2), sorted by
    distance. ``k`` is clipped to the number of train rows.
    """
    k = min(k, train.shape[0])
    cv2.setRNGSeed(int(cfg.seed))  # the forest's random split dimensions
    index = cv2.flann_Index(train, dict(algorithm=_FLANN_KDTREE, trees=int(cfg.flann_trees)))
    idx, d2 = index.knnSearch(query, k, params=dict(checks=int(cfg.flann_checks)))
    idx = idx.astype(np.int64)
    d = np.sqrt(np.maximum(d2.astype(np.float64), 0.0))  # FLANN's L2 is squared
    # FLANN marks missing neighbours with −1 (tiny train sets): treat as infinitely far.
    bad = idx < 0
    if bad.any():
        idx[bad] = 0
        d[bad] = np.inf
    order = np.argsort(d, axis=1, kind="stable")
    return np.take_along_axis(idx, order, 1), np.take_along_axis(d, order, 1)


def _ratio_test(idx: np.ndarray, d: np.ndarray, xy_train: np.ndarray,
                radius: float) -> np.ndarray:
    """Lowe ratio d1/d2 with a spatially distinct second neighbour.

    ``d2`` is the distance of the first neighbour (after the best) lying more
    than ``radius`` pixels from the best one in the train image; when none of
    the k neighbours does, the k-th distance is used (a lower bound on the
    true d2, so the ratio errs on the side of rejection).
    """
    m, k = idx.shape
    if k < 2:
        return np.full(m, np.inf)
    far = np.linalg.norm(xy_train[idx[:, 1:]] - xy_train[idx[:, :1]], axis=-1) > radius
    first = np.where(far.any(axis=1), far.argmax(axis=1) + 1, k - 1)
    d2 = d[np.arange(m), first]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = d[:, 0] / d2  # d2 = inf (no rival at all) gives 0
    r[np.isnan(r)] = 1.0  # 0/0: two identical descriptors at different places
    return r


def dedup_matches(x1: np.ndarray, x2: np.ndarray, rank: np.ndarray,
                  radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy suppression of repeated point pairs.

    Visits the matches by increasing ``rank`` (ties broken by index) and keeps
    one unless a kept match lies within ``radius`` of it in image 1 *and* in
    image 2. Afterwards no two kept matches are within ``radius`` in both
    images.

    Parameters
    ----------
    x1, x2 : (N, 2) matched points.
    rank : (N,) — smaller is better (e.g. the ratio).
    radius : pixels; 0 removes only exact repeats.

    Returns
    -------
    keep : (N,) bool mask.
    repeats : (N,) int — for a kept match, 1 + the number of matches it
        suppressed (how many simulated-view pairs found it); 0 for the others.
    """
    n = x1.shape[0]
    keep = np.ones(n, dtype=bool)
    repeats = np.ones(n, dtype=np.int64)
    if n < 2:
        return keep, repeats
    # Candidates: all four coordinates within the radius (L∞ box in 4-D), then
    # the exact test — Euclidean distance within the radius in each image.
    pairs = cKDTree(np.hstack([x1, x2])).query_pairs(radius, p=np.inf,
                                                     output_type="ndarray")
    if pairs.shape[0] == 0:
        return keep, repeats
    i, j = pairs[:, 0], pairs[:, 1]
    close = (np.linalg.norm(x1[i] - x1[j], axis=1) <= radius) & \
            (np.linalg.norm(x2[i] - x2[j], axis=1) <= radius)
    i, j = i[close], j[close]
    if i.size == 0:
        return keep, repeats
    order = np.lexsort((np.arange(n), rank))
    pos = np.empty(n, np.int64)
    pos[order] = np.arange(n)
    # Orient each pair better → worse, then visit in rank order.
    better = np.where(pos[i] < pos[j], i, j)
    worse = np.where(pos[i] < pos[j], j, i)
    s = np.argsort(pos[better], kind="stable")
    better, worse = better[s], worse[s]
    starts = np.searchsorted(pos[better], np.arange(n))
    ends = np.searchsorted(pos[better], np.arange(n), side="right")
    for p in np.flatnonzero(ends > starts):  # matches with a worse neighbour
        b = order[p]
        if keep[b]:
            w = worse[starts[p]:ends[p]]
            repeats[b] += np.count_nonzero(keep[w])
            keep[w] = False
    repeats[~keep] = 0
    return keep, repeats


def match_features(features1: Features, features2: Features, config=None) -> Matches:
    """Match two feature sets: FLANN + ratio test, optional mutual check, dedup.

    Parameters
    ----------
    features1, features2 : from :func:`detect`.
    config : :class:`MatchConfig`, a mapping of its options, or None.

    Returns
    -------
    Matches sorted by ratio; empty when image 1 has no keypoint, image 2
    fewer than two (no ratio test), or nothing passes the tests.
    """
    cfg = _as_config(config)
    f1, f2 = features1, features2
    if len(f1) < 1 or len(f2) < 2:
        return Matches.empty()
    idx, d = _flann_knn(f2.descriptors, f1.descriptors, cfg.ratio_neighbours, cfg)
    ratio = _ratio_test(idx, d, f2.xy, cfg.same_point_radius)
    i1 = np.flatnonzero(ratio < cfg.ratio)
    i2 = idx[i1, 0]
    if cfg.mutual and i1.size:
        # Best match of each candidate image-2 keypoint, back in image 1: it
        # must be (a view of) the same image-1 point.
        back, _ = _flann_knn(f1.descriptors, f2.descriptors[i2], 1, cfg)
        ok = np.linalg.norm(f1.xy[back[:, 0]] - f1.xy[i1], axis=1) <= cfg.same_point_radius
        i1, i2 = i1[ok], i2[ok]
    if i1.size == 0:
        return Matches.empty()
    r, dist = ratio[i1], d[i1, 0]
    keep, repeats = dedup_matches(f1.xy[i1], f2.xy[i2], np.lexsort((dist, r)).argsort(),
                                  cfg.dedup_radius)
    i1, i2, r, dist, repeats = i1[keep], i2[keep], r[keep], dist[keep], repeats[keep]
    order = np.lexsort((dist, r))
    i1, i2, r, dist, repeats = i1[order], i2[order], r[order], dist[order], repeats[order]
    # Both frames map the same canonical patch into their image: x1 = F1 u,
    # x2 = F2 u (locally), hence ∂x2/∂x1 = F2 F1⁻¹.
    A = f2.frames[i2] @ np.linalg.inv(f1.frames[i1])
    return Matches(x1=f1.xy[i1], x2=f2.xy[i2], A=A, ratio=r, distance=dist,
                   view1=f1.view[i1], view2=f2.view[i2],
                   size1=f1.scale[i1], size2=f2.scale[i2],
                   repeats=repeats, idx1=i1, idx2=i2)


def match(image1, image2, config=None,
          progress: ProgressCallback | None = None) -> Matches:
    """Detect and match two grey images; every match carries its local affine.

    Parameters
    ----------
    image1, image2 : (H1, W1), (H2, W2) uint8 grey images (sizes may differ).
    config : :class:`MatchConfig`, a mapping of its options, or None (defaults).
    progress : optional ``progress(message)`` called after each stage with a
        line starting with its name: ``"detect1: 33321 keypoints (1.52 s)"``,
        ``"detect2: …"``, ``"match: 10135 matches (1.21 s)"``.

    Returns
    -------
    Matches (see :func:`match_features`). Too few features or no surviving
    match give an *empty* :class:`Matches`, not an error: the caller decides
    how many it needs.

    Raises
    ------
    InputError
        An image is not a 2-D uint8 array with both sides ≥
        :data:`MIN_IMAGE_SIDE`, or the config is invalid.
    """
    cfg = _as_config(config)
    images = [_as_grey(image1, "image1"), _as_grey(image2, "image2")]
    feats = []
    for k, img in enumerate(images):
        t0 = time.perf_counter()
        small, sx, sy = _downscale(img, cfg.max_image_side)
        if min(small.shape) < MIN_IMAGE_SIDE:
            raise InputError(f"image{k + 1} would be {small.shape[1]}×{small.shape[0]} px "
                             f"after downscaling to max_image_side = {cfg.max_image_side}; "
                             f"need at least {MIN_IMAGE_SIDE} px per side")
        f = _detect(small, cfg)
        if small is not img:
            f = f.to_original(sx, sy, img.shape)
        feats.append(f)
        if progress is not None:
            progress(f"detect{k + 1}: {len(f)} keypoints "
                     f"({time.perf_counter() - t0:.2f} s)")
    t0 = time.perf_counter()
    m = match_features(feats[0], feats[1], cfg)
    if progress is not None:
        progress(f"match: {len(m)} matches ({time.perf_counter() - t0:.2f} s)")
    return m
