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
"""
from __future__ import annotations

import logging

import cv2
import numpy as np

from ..errors import InputError, NoPlaneError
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
    section = {**section, "threshold": m.threshold(section["threshold"])}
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
    if calib is None:
        return Fundamental(F=F, inliers=inliers, source=source, calibrated=False)
    how = CALIBRATION_SOURCES[calib[4]]
    log.info("fundamental: calibration from %s (f = %.1f, %.1f px)", how, K1[0, 0], K2[0, 0])
    return Fundamental(F=F, inliers=inliers, source=source, calibrated=True, K1=K1, K2=K2, R=R,
                       t=np.asarray(t, dtype=np.float64).reshape(3), calibration_source=how)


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
