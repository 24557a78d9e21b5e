"""Stage ``fundamental``: the epipolar geometry (and calibration, if known).

* cameras given (``.P`` files): F exact from P1, P2 and the calibration
  K1, K2, R, t (X2 = R X1 + t) from decomposing them;
* intrinsics in the config: F robustly, then R, t from the essential matrix
  (t up to scale) unless R, t are given too;
* otherwise: F robustly (OpenCV USAC_MAGSAC, or the paper's RANSAC 8-point).

The inlier mask marks matches within ``threshold`` px (Sampson distance) of F.
"""
from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from ..errors import EstimationError, InputError
from ..geometry import fundamental_from_pose, sampson_error
from ..io import schema
from ..pipeline import StageTimer, Workspace, skip_or_log
from . import match as match_stage

log = logging.getLogger(__name__)
FORMAT_VERSION = 1
KIND = "hafpipe.fundamental"
METHODS = {"magsac": cv2.USAC_MAGSAC, "ransac8": cv2.FM_RANSAC}


def sampson_distance(F, x1, x2):
    """First-order geometric distance (px) of each match to F, shape (N,)."""
    h1 = np.hstack([x1, np.ones((len(x1), 1))])
    h2 = np.hstack([x2, np.ones((len(x2), 1))])
    return sampson_error(F, h1, h2, absolute=True)


def calibration(cfg: dict, inputs: dict):
    """(K1, K2, R, t, source) from the .P files or the config, or None."""
    from ..geometry import cameras

    if inputs.get("cameras"):
        c1 = cameras.camera_from_P(np.array(inputs["cameras"]["P1"]))
        c2 = cameras.camera_from_P(np.array(inputs["cameras"]["P2"]))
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
    return None


def _matrix(value, shape, name):
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise InputError(f"config {name} must be a finite {shape} array")
    return a


def run(cfg: dict, ws: Workspace, overwrite: bool = False) -> Path:
    from ..geometry import cameras

    section = cfg["fundamental"]
    fp = ws.fingerprint("fundamental", cfg, ("inputs", "match"), FORMAT_VERSION,
                        extra={"cameras": cfg["cameras"]})
    out = ws.path("fundamental")
    if skip_or_log(ws, "fundamental", fp, overwrite):
        return out
    inputs = match_stage.load_inputs(ws)
    m = match_stage.load(ws)
    x1, x2 = m["x1"], m["x2"]
    with StageTimer() as timer:
        calib = calibration(cfg, inputs)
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
    n_in = int(inliers.sum())
    log.info("fundamental: %s, %d/%d inliers", source, n_in, len(x1))
    arrays = dict(F=F, inliers=inliers, source=source, seconds=timer.seconds,
                  calibrated=calib is not None)
    if calib is not None:
        arrays.update(K1=K1, K2=K2, R=R, t=np.asarray(t, dtype=np.float64).reshape(3))
    schema.save_npz(out, KIND, FORMAT_VERSION, fingerprint=fp, **arrays)
    return out


def robust_fundamental(x1, x2, section) -> np.ndarray:
    """F by OpenCV's robust estimators; EstimationError when it fails."""
    if len(x1) < 8:
        raise EstimationError(f"only {len(x1)} matches: F needs at least 8")
    try:
        method = METHODS[section["method"]]
    except KeyError:
        raise InputError(f"fundamental.method must be one of {', '.join(METHODS)}") from None
    F, mask = cv2.findFundamentalMat(x1, x2, method, section["threshold"],
                                     section["confidence"], section["max_iterations"])
    if F is None or F.shape != (3, 3):
        raise EstimationError("no fundamental matrix found (too few consistent matches)")
    return F / np.linalg.norm(F)


def load(ws: Workspace) -> dict:
    return schema.load_npz(ws.require("fundamental"), KIND, FORMAT_VERSION)
