"""Options of ASIFT/SIFT detection and matching (:class:`MatchConfig`), validated."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Mapping

import numpy as np

from ..errors import InputError

__all__ = ["MatchConfig", "METHODS", "MAX_TILT", "MIN_IMAGE_SIDE", "WORKING_SIZE"]

#: Feature methods: ``asift`` (SIFT on simulated affine views) or plain ``sift``.
METHODS = ("asift", "sift")

#: Largest tilt accepted (the ASIFT paper stops at 4√2 ≈ 5.7).
MAX_TILT = 16.0

#: Smallest image side accepted, in pixels: every simulated view (compressed by
#: up to :data:`MAX_TILT`) must keep at least one column.
MIN_IMAGE_SIDE = 16

#: Default working size (``max_image_side``), px: a larger image is matched
#: downscaled so that its longer side is this long; every later stage works in
#: the original pixels. Chosen by measurement (docs/bench/working_size.md and
#: scale.md; docs/config.md, "Working image size"): ASIFT's time and memory
#: grow with the working pixels (24 MP sample: 1.57 GB and 60 s at 1800 px,
#: 319 s at full size); the accuracy of H on 1712 px photos saturates at
#: 1400 px on one pair, not on another; 1800 keeps every image of the bundled
#: sample and of the public data sets (≤ 1712 px) at full size.
WORKING_SIZE = 1800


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
    tilted_scale : float
        ASIFT: the tilted views (t > 1) are simulated from the image resampled
        by this factor (area averaging, as the working size), their keypoints
        mapped back to the image (``x = (x' + ½)/s − ½``, frames
        ``diag(1/sx, 1/sy) · F'``); the view t = 1 is always the image itself.
        1 = every view from the image. 0.5 leaves out, on the tilted views,
        the finest octave SIFT makes by doubling its input (SIFT doubles the
        half image back to the image's own resolution): about a quarter of
        their pixels and half of their keypoints.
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
        The working size: an image whose longer side exceeds this is
        downscaled (area averaging) to it before detection and matching
        (0 = never). Points, sizes and affines are returned in the original
        pixels (``x = (x' + ½)/s − ½``, ``A_full = S2 A S1⁻¹`` with
        ``S = diag(1/sx, 1/sy)`` each image's factor); the radii above are in
        the working pixels. Default :data:`WORKING_SIZE`.
    escalate : bool
        Matching on demand (MODS, Mishkin–Matas–Perdoch 2015), done by the
        match stage (:func:`hafpipe.features.on_demand.match_on_demand`, not
        by :func:`hafpipe.features.asift.match`): after matching with these
        options, verify the geometry (the dominant homography's inliers,
        USAC_MAGSAC at 3 px) and, when fewer than ``escalate_min_inliers``,
        match again with ``max_tilt = escalate_max_tilt`` (ASIFT only; the
        first views' keypoints reused, RootSIFT and the FGINN rival, the
        verified homography's matches kept: ``escalate_*`` below).
    escalate_min_inliers : int
        The dominant homography's inliers at which the first matching is
        reliable (no escalation).
    escalate_max_tilt : float
        The largest simulated tilt of the escalated matching (≤
        :data:`MAX_TILT`; not above ``max_tilt``: no escalation).
    escalate_rootsift : bool
        The escalated matching compares RootSIFT descriptors
        (:mod:`hafpipe.features.tentative`).
    escalate_fginn_radius : float
        Pixels: the escalated matching's ratio-test rival is the first
        neighbour farther than this from the nearest one (MODS's first
        geometrically inconsistent neighbour; 10 px as MODS), among
        :data:`~hafpipe.features.tentative.FGINN_NEIGHBOURS` neighbours.
    escalate_keep : ``"inliers"`` or ``"all"``
        After escalating, keep only the matches of the verified homography
        (within ``escalate_keep_px``; when it has at least 8 distinct
        inliers), as MODS returns them, or every match.
    escalate_keep_px : float
        The transfer error (px) under which ``"inliers"`` keeps a match.
    """

    method: str = "asift"
    max_tilt: float = 4.0
    tilt_step: float = math.sqrt(2.0)
    roll_step: float = 72.0
    n_features: int = 0
    contrast_threshold: float = 0.04
    tilted_scale: float = 1.0
    ratio: float = 0.8
    ratio_neighbours: int = 4
    same_point_radius: float = 4.0
    mutual: bool = False
    dedup_radius: float = 1.0
    flann_trees: int = 4
    flann_checks: int = 32
    seed: int = 0
    max_image_side: int = WORKING_SIZE
    escalate: bool = True
    escalate_min_inliers: int = 100
    escalate_max_tilt: float = 16.0
    escalate_rootsift: bool = True
    escalate_fginn_radius: float = 10.0
    escalate_keep: str = "inliers"
    escalate_keep_px: float = 5.0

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
        _check_number("tilted_scale", self.tilted_scale, low=0.0, strict=True)
        if self.tilted_scale > 1.0:
            raise InputError(f"match tilted_scale must be in (0, 1], got {self.tilted_scale}")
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
        if not isinstance(self.escalate, bool):
            raise InputError(f"match escalate must be true or false, got {self.escalate!r}")
        _check_int("escalate_min_inliers", self.escalate_min_inliers, low=0)
        _check_number("escalate_max_tilt", self.escalate_max_tilt, low=1.0)
        if self.escalate_max_tilt > MAX_TILT:
            raise InputError(f"match escalate_max_tilt must be ≤ {MAX_TILT:g}, "
                             f"got {self.escalate_max_tilt}")
        if not isinstance(self.escalate_rootsift, bool):
            raise InputError(f"match escalate_rootsift must be true or false, "
                             f"got {self.escalate_rootsift!r}")
        _check_number("escalate_fginn_radius", self.escalate_fginn_radius, low=0.0)
        if self.escalate_keep not in ("inliers", "all"):
            raise InputError(f"match escalate_keep must be inliers or all, "
                             f"got {self.escalate_keep!r}")
        _check_number("escalate_keep_px", self.escalate_keep_px, low=0.0, strict=True)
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
