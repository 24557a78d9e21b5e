"""Suspicious results: checks whose failure makes a run's numbers meaningless.

A run can end without error and still mean nothing: two copies of one image
give H = I and an arbitrary F; an external matches file in another pixel
convention puts points outside the images; a plane seen with almost no
parallax, or an F fitted to one dominant plane, gives a normal that is noise.
None of these is an input error (the numbers are well defined), so the run
goes on, and :func:`run_warnings` lists what a user must know before trusting
them. The summary stage stores the list in ``summary.json`` (``warnings``)
and logs each on stderr.

Each check is a plain function of arrays, usable on its own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Identical images: the median displacement of the matches (px) below which
#: the two images are taken for the same view ...
STILL_MEDIAN_PX = 0.5
#: ... when at least this fraction of matches moves less than 1 px.
STILL_FRACTION = 0.9
#: How far outside its image (px) a match may lie before it is counted as
#: outside: detectors localise keypoints to sub-pixel precision and ASIFT
#: maps those of tilted views back, so border keypoints fall up to ~1.5 px
#: out.
OUTSIDE_MARGIN_PX = 3.0
#: Median triangulation angle (degrees) of a plane's points below which its
#: normal is called unreliable (depth, and so the plane's tilt, is
#: undetermined without parallax).
MIN_PARALLAX_DEG = 0.5
#: Fraction of F's inliers on one plane above which an *estimated* F is
#: called degenerate (a homography explains its inliers; F is then
#: determined only up to a one-parameter family, Chum et al., CVPR 2005).
PLANAR_F_FRACTION = 0.9
#: Ratio of the two non-zero singular values of E = K2ᵀ F K1 below which F
#: is inconsistent with the intrinsics (a true E has two equal ones).
MIN_ESSENTIAL_RATIO = 0.5
#: Focal-length check (:func:`focal_fit`): the range of factors on both focal
#: lengths searched for the one that makes E = K2ᵀ F K1 most essential ...
FOCAL_SEARCH = (1 / 8, 8.0)
#: ... the factor beyond which (or below its inverse) the matches are said to
#: contradict the given focal lengths ...
FOCAL_FACTOR = 1.5
#: ... when the best factor also raises E's singular-value ratio by at least
#: this much over the given focal lengths'. The same margin decides whether
#: F determines the focal length at all: when halving or doubling the best
#: focal lengths lowers the ratio by less, it does not (as when the two
#: optical axes meet, Sturm 2001), and the check cannot tell.
FOCAL_MARGIN = 0.05
#: Fraction of F's inliers that must triangulate in front of both cameras
#: with the run's K1, K2, R, t; fewer means the intrinsics (a focal length
#: much too short) contradict the matches. With the right K, 99.99 % do on
#: the bundled sample and 99.3 % on VGG model_house 000–002 (chance
#: matches near their epipolar line); a focal length 0.4× the sample's puts
#: half of them behind a camera.
MIN_FRONT_FRACTION = 0.95


def identical_images(x1, x2, same_bytes: bool = False) -> str | None:
    """A warning when the two images are one view (same file, or matches that do not move).

    Parameters
    ----------
    x1, x2 : (N, 2) arrays
        The matches.
    same_bytes : bool
        The two image files have the same content (sha256).

    Returns
    -------
    str or None
    """
    if same_bytes:
        return "the two images are the same file content: H = I and F is meaningless"
    if len(x1) == 0:
        return None
    d = np.linalg.norm(np.asarray(x2, float) - np.asarray(x1, float), axis=1)
    if np.median(d) < STILL_MEDIAN_PX and np.mean(d < 1.0) >= STILL_FRACTION:
        return (f"the images look identical: {np.mean(d < 1.0):.0%} of the matches move "
                f"less than 1 px (median {np.median(d):.2f} px), so H ≈ I and F is meaningless")
    return None


def matches_outside(x1, x2, size1, size2) -> str | None:
    """A warning when matches lie outside their image (by more than :data:`OUTSIDE_MARGIN_PX`).

    Parameters
    ----------
    x1, x2 : (N, 2) arrays
        The matches (pixel centres at integers).
    size1, size2 : (width, height)
        The two images' sizes.

    Returns
    -------
    str or None
    """
    def outside(x, size):
        x = np.asarray(x, float)
        m = OUTSIDE_MARGIN_PX
        upper = np.asarray(size, float) - 0.5 + m  # the last pixel centre is size − 1
        return np.any((x < -0.5 - m) | (x > upper), axis=1)

    out = outside(x1, size1) | outside(x2, size2)
    if not out.any():
        return None
    return (f"{int(out.sum())} of {len(out)} matches lie outside the images "
            f"({size1[0]}×{size1[1]}, {size2[0]}×{size2[1]} px): "
            f"a matches file for other images, or in another pixel convention?")


def parallax_deg(K1, K2, R, x1, x2) -> np.ndarray:
    """The angle (degrees) between the two viewing rays of each match.

    Parameters
    ----------
    K1, K2, R : (3, 3) arrays
        Intrinsics and the rotation of camera 2 (``X2 = R X1 + t``).
    x1, x2 : (N, 2) arrays

    Returns
    -------
    (N,) float64
        0 for a pure rotation; independent of the length of ``t``.
    """
    def rays(K, x):
        h = np.hstack([np.asarray(x, float), np.ones((len(x), 1))])
        r = np.linalg.solve(K, h.T).T
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    r1 = rays(K1, x1)
    r2 = rays(K2, x2) @ R  # = (Rᵀ r2ᵀ)ᵀ: ray 2 in camera-1 coordinates
    cos = np.clip(np.sum(r1 * r2, axis=1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def weak_normals(K1, K2, R, x1, x2, labels, planes) -> list[str]:
    """Warnings for the planes whose points have too little parallax for a normal.

    Parameters
    ----------
    K1, K2, R : (3, 3) arrays
    x1, x2 : (N, 2) arrays
    labels : (N,) int array
        Plane of each match (−1 none).
    planes : iterable of int
        The planes that have a normal.

    Returns
    -------
    list of str
    """
    out = []
    for k in planes:
        on = labels == k
        if not on.any():
            continue
        med = float(np.median(parallax_deg(K1, K2, R, x1[on], x2[on])))
        if med < MIN_PARALLAX_DEG:
            out.append(f"plane {k}: median triangulation angle {med:.2f}° "
                       f"(< {MIN_PARALLAX_DEG}°): too little parallax, its normal is unreliable")
    return out


def degenerate_fundamental(F, K1, K2, inliers, labels) -> list[str]:
    """Warnings for an *estimated* F from which normals are computed.

    Parameters
    ----------
    F : (3, 3) array
    K1, K2 : (3, 3) arrays or None
        Intrinsics (None: the essential-matrix test is skipped).
    inliers : (N,) bool array
        F's inliers.
    labels : (N,) int array
        Plane of each match (−1 none).

    Returns
    -------
    list of str
    """
    out = []
    n_in = int(np.count_nonzero(inliers))
    if n_in:
        ids, counts = np.unique(labels[inliers & (labels >= 0)], return_counts=True)
        if len(ids) and counts.max() >= PLANAR_F_FRACTION * n_in:
            k = int(ids[np.argmax(counts)])
            out.append(f"F was estimated from matches {counts.max() / n_in:.0%} of which lie "
                       f"on plane {k}: a planar scene leaves F (and R, t and the normals "
                       f"from it) undetermined; give --cameras for reliable normals")
    if K1 is not None and K2 is not None:
        ratio = essential_ratio(F, K1, K2)
        if ratio < MIN_ESSENTIAL_RATIO:
            out.append(f"F is inconsistent with the intrinsics K1, K2 (singular values of "
                       f"E = K2ᵀ F K1 in ratio {ratio:.2f}, not 1): normals are unreliable")
    return out


def essential_ratio(F, K1, K2) -> float:
    """σ₂/σ₁ of ``E = K2ᵀ F K1``: 1 for an essential matrix, lower the more
    F contradicts the intrinsics.

    Parameters
    ----------
    F, K1, K2 : (3, 3) arrays

    Returns
    -------
    float
        In [0, 1].
    """
    s = np.linalg.svd(np.asarray(K2).T @ np.asarray(F) @ np.asarray(K1), compute_uv=False)
    return float(s[1] / s[0]) if s[0] > 0 else 0.0


def _scaled(K, s):
    K = np.array(K, dtype=np.float64)
    K[0, 0] *= s
    K[1, 1] *= s
    return K


@dataclass(frozen=True)
class FocalFit:
    """What F says of the focal lengths of K1, K2 (:func:`focal_fit`).

    Attributes
    ----------
    scale : float
        The factor on both focal lengths (principal points kept) that makes
        ``E = K2ᵀ F K1`` most essential (its two singular values most equal).
    ratio : float
        E's singular-value ratio σ₂/σ₁ at ``scale``.
    ratio_given : float
        The ratio at the given focal lengths (scale 1).
    determined : bool
        Whether F determines the focal length: halving or doubling the best
        focal lengths lowers the ratio by at least :data:`FOCAL_MARGIN`.
    """

    scale: float
    ratio: float
    ratio_given: float
    determined: bool

    def as_dict(self) -> dict:
        """``summary.json``'s ``focal_check``."""
        return {"scale": self.scale, "ratio": self.ratio, "ratio_given": self.ratio_given,
                "determined": self.determined}


def focal_fit(F, K1, K2) -> FocalFit:
    """The focal lengths F prefers: a 1-D search over one factor on both.

    Self-calibration of the focal length from F with known principal points
    (Bougnoux 1998; Hartley's and Mendonça–Cipolla's criterion, the two
    non-zero singular values of an essential matrix are equal), kept to one
    unknown: the ratio of the two focal lengths and the principal points are
    taken as given, so a wrong sensor width or 35 mm convention, which
    scales both, is what it finds. The factor is searched on a log grid over
    :data:`FOCAL_SEARCH`, then refined (golden section).

    Parameters
    ----------
    F : (3, 3) array
        Estimated fundamental matrix.
    K1, K2 : (3, 3) arrays
        The run's intrinsics.

    Returns
    -------
    FocalFit
    """
    from scipy.optimize import minimize_scalar

    lo, hi = np.log(FOCAL_SEARCH[0]), np.log(FOCAL_SEARCH[1])
    grid = np.linspace(lo, hi, 97)

    def ratio(log_s):
        return essential_ratio(F, _scaled(K1, np.exp(log_s)), _scaled(K2, np.exp(log_s)))

    values = np.array([ratio(g) for g in grid])
    i = int(np.argmax(values))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    best, best_ratio = grid[i], values[i]
    if b > a:
        res = minimize_scalar(lambda g: -ratio(g), bounds=(a, b), method="bounded",
                              options={"xatol": 1e-4})
        if -res.fun > best_ratio:
            best, best_ratio = float(res.x), float(-res.fun)
    step = np.log(2.0)
    around = [ratio(np.clip(best - step, lo, hi)), ratio(np.clip(best + step, lo, hi))]
    return FocalFit(scale=float(np.exp(best)), ratio=float(best_ratio),
                    ratio_given=ratio(0.0),
                    determined=bool(min(around) <= best_ratio - FOCAL_MARGIN))


def front_fraction(K1, K2, R, t, x1, x2) -> float:
    """The fraction of matches whose rays meet in front of both cameras.

    The depths ``λ1, λ2`` of each match solve ``λ1 R r1 − λ2 r2 = −t`` in
    the least-squares sense (the midpoint of the two rays ``r = K⁻¹ x``;
    only their signs matter here).

    Parameters
    ----------
    K1, K2, R : (3, 3) arrays; t : (3,) array
        The calibration (``X2 = R X1 + t``).
    x1, x2 : (N, 2) arrays

    Returns
    -------
    float
        1 for no matches (nothing to say).
    """
    x1, x2 = np.asarray(x1, float), np.asarray(x2, float)
    if len(x1) == 0:
        return 1.0
    r1 = np.linalg.solve(K1, np.hstack([x1, np.ones((len(x1), 1))]).T).T @ np.asarray(R).T
    r2 = np.linalg.solve(K2, np.hstack([x2, np.ones((len(x2), 1))]).T).T
    t = np.asarray(t, float).reshape(3)
    # normal equations of [R r1, −r2] (λ1, λ2)ᵀ = −t, one 2×2 system per match
    a, b, c = np.sum(r1 * r1, 1), -np.sum(r1 * r2, 1), np.sum(r2 * r2, 1)
    u, v = -(r1 @ t), r2 @ t
    det = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = (c * u - b * v) / det
        l2 = (a * v - b * u) / det
    return float(np.mean((l1 > 0) & (l2 > 0)))


def _focal_words(K1, K2, scale=1.0) -> str:
    f1, f2 = K1[0, 0] * scale, K2[0, 0] * scale
    return f"{f1:.0f} px" if abs(f1 - f2) < 0.5 else f"{f1:.0f} and {f2:.0f} px"


def focal_check(fundamental, x1, x2, fit: FocalFit | None = None) -> list[str]:
    """Warnings when the run's focal lengths contradict the matches.

    For a calibrated run whose F was estimated (calibration from the config,
    ``--focal-px``/``--focal-35mm`` or EXIF; not from ``.P`` files):

    * F prefers focal lengths more than :data:`FOCAL_FACTOR` times larger
      or smaller (:func:`focal_fit`, when it determines them), with an
      essential matrix at least :data:`FOCAL_MARGIN` more consistent;
    * fewer than :data:`MIN_FRONT_FRACTION` of F's inliers triangulate in
      front of both cameras with the run's K, R, t (a focal length much too
      short puts part of the scene behind a camera: found even when F does
      not determine the focal length).

    Parameters
    ----------
    fundamental : hafpipe.io.Fundamental
    x1, x2 : (N, 2) arrays
        The matches.
    fit : FocalFit, optional
        :func:`focal_fit` of the run (computed when not given).

    Returns
    -------
    list of str
    """
    f = fundamental
    if not f.calibrated or f.source == "cameras":
        return []
    K1, K2, R, t = f.calibration
    fit = focal_fit(f.F, K1, K2) if fit is None else fit
    where = {"config": "[cameras] K1", "focal option": "--focal-px/--focal-35mm",
             "exif": "EXIF"}.get(f.calibration_source, str(f.calibration_source))
    out = []
    off = fit.scale > FOCAL_FACTOR or fit.scale < 1 / FOCAL_FACTOR
    if fit.determined and off and fit.ratio - fit.ratio_given >= FOCAL_MARGIN:
        out.append(f"the focal length ({_focal_words(K1, K2)}, from {where}) contradicts the "
                   f"matches: F fits focal lengths {fit.scale:.2f}× as long "
                   f"(~{_focal_words(K1, K2, fit.scale)}; E's singular values in ratio "
                   f"{fit.ratio:.2f} there, {fit.ratio_given:.2f} with these): R, t and the "
                   f"normals are unreliable; check the focal length or give --cameras")
    inl = np.asarray(f.inliers, dtype=bool)
    front = front_fraction(K1, K2, R, t, np.asarray(x1)[inl], np.asarray(x2)[inl])
    if front < MIN_FRONT_FRACTION:
        out.append(f"with the focal length {_focal_words(K1, K2)} (from {where}) only "
                   f"{front:.0%} of F's inliers lie in front of both cameras: the focal length "
                   f"contradicts the matches (too short?); R, t and the normals are unreliable")
    return out


def exif_warnings(inputs) -> list[str]:
    """The warnings of the images' EXIF tags (unusable values, ignored), as recorded."""
    return [w for im in (inputs.image1, inputs.image2)
            for w in ((im.get("exif") or {}).get("warnings") or ())]


def run_warnings(inputs, matches, fundamental, labels, normal_planes=(),
                 focal: "FocalFit | None" = None) -> list[str]:
    """Every warning for a run folder's files.

    Parameters
    ----------
    inputs : hafpipe.io.RunInputs
    matches : hafpipe.io.MatchSet
    fundamental : hafpipe.io.Fundamental
    labels : (N,) int array
        The segmentation's plane labels.
    normal_planes : iterable of int
        Planes with a normal (calibrated runs).
    focal : FocalFit, optional
        :func:`focal_fit` of the run, when the caller has it already
        (computed by :func:`focal_check` otherwise).

    Returns
    -------
    list of str
        Identical images, matches outside the images, unusable EXIF tags,
        focal lengths the matches contradict, normals without parallax or
        from a degenerate F.
    """
    x1, x2 = matches.x1, matches.x2
    out = []
    same = inputs.image1["sha256"] == inputs.image2["sha256"]
    for w in (identical_images(x1, x2, same),
              matches_outside(x1, x2, (inputs.image1["width"], inputs.image1["height"]),
                              (inputs.image2["width"], inputs.image2["height"]))):
        if w:
            out.append(w)
    out += exif_warnings(inputs)
    if fundamental.calibrated:
        out += focal_check(fundamental, x1, x2, fit=focal)
    normal_planes = list(normal_planes)
    if fundamental.calibrated and normal_planes:
        K1, K2, R, _ = fundamental.calibration
        out += weak_normals(K1, K2, R, x1, x2, labels, normal_planes)
        if fundamental.source != "cameras":
            out += degenerate_fundamental(fundamental.F, K1, K2, fundamental.inliers, labels)
    return out
