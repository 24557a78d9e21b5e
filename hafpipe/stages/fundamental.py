"""Stage ``fundamental``: the epipolar geometry (and calibration, if known).

* cameras given (``.P`` files): F exact from P1, P2 and the calibration
  K1, K2, R, t (X2 = R X1 + t) from decomposing them;
* intrinsics in the config: F robustly, then R, t from the essential matrix
  (t up to scale) unless R, t are given too;
* a focal length per image — ``--focal-px`` / ``--focal-35mm`` (recorded in
  ``inputs.json``), else the EXIF tags of both images
  (:mod:`hafpipe.io.exif`) — : ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``
  with the principal point at the image centre, F robustly, then R, t from
  the essential matrix;
* otherwise: F robustly (OpenCV USAC_MAGSAC, or the paper's RANSAC 8-point).

The calibration source is recorded (``Fundamental.calibration_source``:
``cameras`` > ``config`` > ``focal option`` > ``exif``, the first known wins).

The inlier mask marks matches within ``threshold`` px (Sampson distance) of F.

Then the scene model (:func:`scene_model`, ``fundamental.model = "auto"``):
``"planar"`` when one homography explains the matches F explains — then F
is not determined by the matches (any ``[e']ₓH`` fits them), and unless F
comes from the cameras the later stages do not use it — else ``"general"``.
"""
from __future__ import annotations

import logging

import cv2
import numpy as np

from ..errors import InputError, NoPlaneError
from ..features.verify import transfer_errors
from ..geometry import fundamental_from_pose, sampson_error
from ..io.runfiles import Fundamental
from . import match as match_stage

log = logging.getLogger(__name__)
METHODS = {"magsac": cv2.USAC_MAGSAC, "ransac8": cv2.FM_RANSAC}


def sampson_distance(F, x1, x2):
    """First-order geometric (Sampson) distance of each match to F.

    Parameters
    ----------
    F : (3, 3) array
    x1, x2 : (N, 2) arrays
        Pixel coordinates in image 1 and 2.

    Returns
    -------
    (N,) float64
        Distances in pixels.
    """
    h1 = np.hstack([x1, np.ones((len(x1), 1))])
    h2 = np.hstack([x2, np.ones((len(x2), 1))])
    return sampson_error(F, h1, h2, absolute=True)


def calibration(cfg: dict, inputs):
    """The run's calibration, from the ``.P`` files or the ``[cameras]`` config.

    Parameters
    ----------
    cfg : dict
        Resolved configuration (its ``cameras`` section).
    inputs : RunInputs
        ``inputs.json`` (its ``cameras``: the ``.P`` matrices).

    Returns
    -------
    tuple or None
        ``(K1, K2, R, t, source)`` with ``source`` ``"P"`` (from the
        cameras), ``"config"`` (K, R, t in the config),
        ``"config-essential"`` (K only: R, t are None, to be found from the
        essential matrix), ``"focal option"`` (``--focal-px`` /
        ``--focal-35mm``) or ``"exif"`` (both images' EXIF focal lengths;
        R, t None for both); None for an uncalibrated run. In this order of
        priority: the first known wins.
    """
    from ..geometry import cameras

    if inputs.cameras:
        c1 = cameras.camera_from_P(np.array(inputs.cameras["P1"]))
        c2 = cameras.camera_from_P(np.array(inputs.cameras["P2"]))
        R, t = cameras.relative_pose(c1, c2)
        return c1.K, c2.K, R, t, "P"
    cc = cfg["cameras"]
    if cc["K1"]:
        K1 = _matrix(cc["K1"], (3, 3), "cameras.K1")
        K2 = _matrix(cc["K2"], (3, 3), "cameras.K2") if cc["K2"] else K1
        if cc["R"]:
            R = _matrix(cc["R"], (3, 3), "cameras.R")
            t = _matrix(cc["t"], (3,), "cameras.t")
            return K1, K2, R, t, "config"
        return K1, K2, None, None, "config-essential"
    sizes = [(im["width"], im["height"]) for im in (inputs.image1, inputs.image2)]
    if inputs.focal:
        f1, f2 = inputs.focal["px"]
        return (cameras.centred_intrinsics(f1, *sizes[0]),
                cameras.centred_intrinsics(f2, *sizes[1]), None, None, "focal option")
    exif = inputs.exif_focals()
    if all(f is not None for f in exif):
        return (cameras.centred_intrinsics(exif[0], *sizes[0]),
                cameras.centred_intrinsics(exif[1], *sizes[1]), None, None, "exif")
    return None


#: ``Fundamental.calibration_source`` of each :func:`calibration` source.
CALIBRATION_SOURCES = {"P": "cameras", "config": "config", "config-essential": "config",
                       "focal option": "focal option", "exif": "exif"}


def _matrix(value, shape, name):
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise InputError(f"config {name} must be a finite {shape} array")
    return a


def run(job) -> Fundamental:
    """F of the run's matches, and the calibration when one is known.

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        ``cfg["fundamental"]``, ``cfg["cameras"]``; reads ``inputs.json``
        (cameras, focal lengths) and ``matches.npz``.

    Returns
    -------
    Fundamental
        For ``fundamental.npz``.
    """
    from ..geometry import cameras

    section = job.cfg["fundamental"]
    inputs = match_stage.load_inputs(job.ws)
    m = match_stage.load(job.ws)
    x1, x2 = m.x1, m.x2
    # Thresholds in the pixels of the images as matched (MatchSet.pixel_scale).
    section = {**section, "threshold": m.threshold(section["threshold"]),
               "planar_threshold": m.threshold(section["planar_threshold"])}
    calib = calibration(job.cfg, inputs)
    if calib is not None and calib[4] == "P":
        K1, K2, R, t, _ = calib
        F = fundamental_from_pose(K1, K2, R, t)
        source = "cameras"
    else:
        F = robust_fundamental(x1, x2, section)
        source = section["method"]
        if calib is not None:
            K1, K2, R, t, how = calib
            if R is None:
                pose = cameras.pose_from_essential(K1, K2, x1, x2, section["threshold"],
                                                   section["confidence"])
                R, t = pose.R, pose.t
    inliers = sampson_distance(F, x1, x2) < section["threshold"]
    log.info("fundamental: %s, %d/%d inliers", source, int(inliers.sum()), len(x1))
    model, evidence, plane_H = scene_model(x1, x2, F, inliers, section, affines=m.A,
                                           kept_by_h=kept_by_homography(m.on_demand))
    log.info("fundamental: scene model %s (%s)", model, evidence["rule"])
    decided = dict(model=model, evidence=evidence, plane_H=plane_H)
    if calib is None:
        return Fundamental(F=F, inliers=inliers, source=source, calibrated=False, **decided)
    how = CALIBRATION_SOURCES[calib[4]]
    log.info("fundamental: calibration from %s (f = %.1f, %.1f px)", how, K1[0, 0], K2[0, 0])
    return Fundamental(F=F, inliers=inliers, source=source, calibrated=True, K1=K1, K2=K2, R=R,
                       t=np.asarray(t, dtype=np.float64).reshape(3), calibration_source=how,
                       **decided)


def gric(e2, sigma: float, d: int, k: int, r: int = 4) -> float:
    """Torr's Geometric Robust Information Criterion of a two-view model.

    ``GRIC = Σ min(eᵢ²/σ², λ₃(r − d)) + λ₁ d n + λ₂ k`` with ``λ₁ = ln r``,
    ``λ₂ = ln(r n)``, ``λ₃ = 2`` (Torr, "Geometric motion segmentation and
    model selection", Phil. Trans. R. Soc. A 356, 1998). Lower is better.

    Parameters
    ----------
    e2 : (n,) squared residuals (px²) of the matches scored.
    sigma : the noise level (px).
    d : the model's manifold dimension (F: 3, H: 2); k : its parameters (F: 7, H: 8).
    r : the dimension of the data (4 for two-view matches).

    Returns
    -------
    float
    """
    e2 = np.asarray(e2, np.float64)
    n = len(e2)
    if n == 0:
        return 0.0
    rho = np.minimum(e2 / sigma ** 2, 2.0 * (r - d))
    return float(rho.sum() + np.log(r) * d * n + np.log(r * n) * k)


def dominant_homography(x1, x2, affines, threshold: float, section) -> np.ndarray | None:
    """The homography of the most matches: the better of cv2's USAC_MAGSAC
    (4 points) and hafpipe's HA LO-RANSAC (2-AC samples, MSAC).

    Two ACs per sample find a plane among few inliers (a 4-point sample
    needs ``ε⁻⁴`` draws: at the 4 % inliers of an extreme-view pair, cv2's
    USAC_MAGSAC missed a 120-match plane and returned 20 inliers); points
    alone do better where the ACs are poor (external matches: local affine
    fits on each point's neighbours, which outliers spoil). The ACs are the
    matcher's frames, else those fits; matches with neither take no part in
    HA. The one with more inliers at ``threshold`` wins.

    Parameters
    ----------
    x1, x2 : (N, 2) float64; affines : (N, 2, 2) or None.
    threshold : px, forward transfer error.
    section : ``[fundamental]`` (``confidence``, ``max_iterations``).

    Returns
    -------
    (3, 3) float64 with ``H[2, 2] = 1``, or None (fewer than 8 inliers found).
    """
    from ..errors import HafpipeError
    from ..features.delaunay import neighbour_affines
    from ..robust.homography import ransac_homography
    from ..robust.sequential import coincident

    n = len(x1)
    if n < 8:
        return None
    candidates = []
    cv2.setRNGSeed(0)
    H4, _ = cv2.findHomography(x1, x2, cv2.USAC_MAGSAC, threshold,
                               confidence=section["confidence"],
                               maxIters=section["max_iterations"])
    if H4 is not None and H4.shape == (3, 3) and np.all(np.isfinite(H4)) and H4[2, 2] != 0:
        candidates.append(H4 / H4[2, 2])
    A = np.full((n, 2, 2), np.nan) if affines is None else np.array(affines, np.float64)
    missing = ~np.all(np.isfinite(A), axis=(1, 2))
    if missing.any():
        A[missing] = neighbour_affines(x1, x2)[missing]
    ok = np.flatnonzero(np.all(np.isfinite(A), axis=(1, 2)))
    if len(ok) >= 8:
        try:
            res = ransac_homography(x1[ok], x2[ok], affines=A[ok], method="ha",
                                    threshold=threshold, confidence=section["confidence"],
                                    max_iterations=section["max_iterations"], seed=0,
                                    scoring="msac", min_inliers=8)
            if np.all(np.isfinite(res.H)):
                candidates.append(np.asarray(res.H, np.float64))
        except HafpipeError:
            pass
    # A many-to-one set (one point matched from everywhere) fits a rank-1 H: no plane.
    inlying = [transfer_errors(H, x1, x2) < threshold for H in candidates]
    kept = [(H, e) for H, e in zip(candidates, inlying)
            if not coincident(x1[e], x2[e], threshold)]
    if not kept:
        return None
    candidates = [H for H, _ in kept]
    support = [int(np.sum(e)) for _, e in kept]
    best = int(np.argmax(support))
    return candidates[best] if support[best] >= 8 else None


def kept_by_homography(on_demand) -> bool:
    """Whether matching on demand kept only the matches of its verified
    homography (``matches.npz`` ``on_demand``: escalated, and its last level
    kept fewer matches than it found)."""
    if not on_demand or not on_demand.get("escalated"):
        return False
    last = on_demand["levels"][-1]
    return last.get("kept") is not None and last["kept"] < last["matches"]


def scene_model(x1, x2, F, f_inliers, section, affines=None, kept_by_h: bool = False
                ) -> tuple[str, dict, np.ndarray | None]:
    """One plane or a general 3D scene, decided from the matches (DEGENSAC-style).

    The dominant homography ``H`` of all matches
    (:func:`dominant_homography`: HA LO-RANSAC at ``planar_threshold`` px
    forward transfer error) is compared with F's inliers: the scene is
    ``"planar"`` when

    * ``H`` explains at least ``planar_share`` of F's inliers (F's support
      is one plane: F is not determined by it — Chum, Werner, Matas,
      "Two-view geometry estimation unaffected by a dominant plane", CVPR
      2005), or
    * fewer than half of ``H``'s inliers are F-inliers (F ignores the
      dominant plane: an F fitted to outliers, as a free epipole lets it);

    and ``"general"`` otherwise, or when no H with at least 8 inliers
    exists. Matches that matching on demand kept for lying on its verified
    homography (``kept_by_h``) are ``"planar"`` by construction: any F's
    support off the dominant H is then within that H's band, no evidence
    of depth (EVD's fox: an F explained 34 such matches, and the scene was
    judged general). ``model = "planar"`` / ``"general"`` in ``section`` forces the
    answer (the evidence is still computed). GRIC scores of H and F
    (σ = ``threshold`` / 2 on the matches either model explains; F's
    Sampson distance, H's transfer error / √2) are recorded beside, as
    evidence only.

    Parameters
    ----------
    x1, x2 : (N, 2) float64 matches.
    F : (3, 3); f_inliers : (N,) bool — F and its inliers.
    section : ``[fundamental]`` (``model``, ``planar_threshold``,
        ``planar_share``, ``threshold``, ``confidence``, ``max_iterations``).
    affines : (N, 2, 2) the matcher's ACs (NaN where none), or None.
    kept_by_h : the matches are those of matching on demand's verified
        homography (:func:`kept_by_homography`).

    Returns
    -------
    model : ``"planar"`` or ``"general"``
    evidence : dict — ``rule`` (what decided), ``n_matches``,
        ``n_f_inliers``, ``n_h_inliers``, ``n_h_and_f``,
        ``share_f_explained_by_h``, ``share_h_on_f``, ``n_consistent``
        (matches F or H explains), ``gric_f``, ``gric_h``,
        ``planar_threshold``, ``planar_share``.
    plane_H : (3, 3) or None — the dominant homography.
    """
    t_h = float(section.get("planar_threshold", 3.0))
    share = float(section.get("planar_share", 0.85))
    forced = section.get("model", "auto")
    n = len(x1)
    H = dominant_homography(x1, x2, affines, t_h, section)
    in_h = np.zeros(n, bool)
    e_h = np.full(n, np.inf)
    if H is not None:
        e_h = transfer_errors(H, x1, x2)
        in_h = e_h < t_h
    f_in = np.asarray(f_inliers, bool)
    n_f, n_h, n_hf = int(f_in.sum()), int(in_h.sum()), int((in_h & f_in).sum())
    both = in_h | f_in
    sigma = section["threshold"] / 2.0
    e_f = sampson_distance(F, x1[both], x2[both])
    ev = dict(n_matches=n, n_f_inliers=n_f, n_h_inliers=n_h, n_h_and_f=n_hf,
              share_f_explained_by_h=n_hf / n_f if n_f else None,
              share_h_on_f=n_hf / n_h if n_h else None, n_consistent=int(both.sum()),
              gric_f=gric(e_f ** 2, sigma, 3, 7),
              gric_h=gric(np.minimum(e_h[both], 1e6) ** 2 / 2.0, sigma, 2, 8),
              planar_threshold=t_h, planar_share=share)
    if n_h < 8:
        model, rule = "general", f"no homography with 8 inliers ({n_h})"
    elif kept_by_h:
        model, rule = "planar", ("the matches are those matching on demand kept on its "
                                 "verified homography")
    elif n_f and n_hf >= share * n_f:
        model, rule = "planar", (f"one H explains {n_hf}/{n_f} of F's inliers "
                                 f"(≥ {share:g}): F is not determined")
    elif n_hf < 0.5 * n_h:
        model, rule = "planar", (f"F explains only {n_hf}/{n_h} of the dominant H's inliers "
                                 "(< 1/2): F fits outliers")
    else:
        model, rule = "general", (f"F explains {n_f - n_hf} matches off the dominant H "
                                  f"({n_hf}/{n_f} on it, < {share:g})")
    if forced != "auto":
        model, rule = forced, f"fundamental.model = {forced} (auto: {model}, {rule})"
    ev["rule"] = rule
    return model, ev, H


def robust_fundamental(x1, x2, section) -> np.ndarray:
    """F by OpenCV's robust estimators, unit Frobenius norm.

    Parameters
    ----------
    x1, x2 : (N, 2) float64
        The matches.
    section : dict
        ``[fundamental]``: ``method`` (``magsac``/``ransac8``), ``threshold``
        (px), ``confidence``, ``max_iterations``.

    Returns
    -------
    (3, 3) float64

    Raises
    ------
    NoPlaneError
        Fewer than 8 matches, or no F found (CLI exit code 3). InputError for an unknown method.
    """
    if len(x1) < 8:
        raise NoPlaneError(f"only {len(x1)} matches: F needs at least 8; too few to find a plane")
    try:
        method = METHODS[section["method"]]
    except KeyError:
        raise InputError(f"fundamental.method must be one of {', '.join(METHODS)}") from None
    F, mask = cv2.findFundamentalMat(x1, x2, method, section["threshold"],
                                     section["confidence"], section["max_iterations"])
    if F is None or F.shape != (3, 3):
        raise NoPlaneError("no fundamental matrix found (too few consistent matches)")
    return F / np.linalg.norm(F)


def load(ws) -> Fundamental:
    """``fundamental.npz`` of the run folder ``ws``."""
    return Fundamental.load(ws.verified("fundamental"))
