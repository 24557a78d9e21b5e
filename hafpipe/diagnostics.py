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
        s = np.linalg.svd(K2.T @ F @ K1, compute_uv=False)
        ratio = s[1] / s[0] if s[0] > 0 else 0.0
        if ratio < MIN_ESSENTIAL_RATIO:
            out.append(f"F is inconsistent with the intrinsics K1, K2 (singular values of "
                       f"E = K2ᵀ F K1 in ratio {ratio:.2f}, not 1): normals are unreliable")
    return out


def run_warnings(inputs, matches, fundamental, labels, normal_planes=()) -> list[str]:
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

    Returns
    -------
    list of str
    """
    x1, x2 = matches.x1, matches.x2
    out = []
    same = inputs.image1["sha256"] == inputs.image2["sha256"]
    for w in (identical_images(x1, x2, same),
              matches_outside(x1, x2, (inputs.image1["width"], inputs.image1["height"]),
                              (inputs.image2["width"], inputs.image2["height"]))):
        if w:
            out.append(w)
    normal_planes = list(normal_planes)
    if fundamental.calibrated and normal_planes:
        K1, K2, R, _ = fundamental.calibration
        out += weak_normals(K1, K2, R, x1, x2, labels, normal_planes)
        if fundamental.source != "cameras":
            out += degenerate_fundamental(fundamental.F, K1, K2, fundamental.inliers, labels)
    return out
