"""The methods of ``hafpipe eval homogr``: the peers (OpenCV, and PoseLib /
GC-RANSAC when installed), hafpipe's own, the ablations and the flagged
ones (see :mod:`hafpipe.eval.homogr`), and :func:`estimate`, the one place a
method name becomes a homography."""
from __future__ import annotations

import numpy as np

from ..errors import HafpipeError
from .. import report
from .pairs import PairMatches

__all__ = ["METHODS", "PEERS", "OURS", "PEERS_REFINED", "FLAGGED", "DEFAULT_METHODS",
           "FLAG_NOTE", "available_methods", "estimate"]

PEERS = ("opencv", "magsac", "poselib", "gcransac")
OURS = ("dlt", "dlt@refined", "ha@asift", "ha@refined")
PEERS_REFINED = ("opencv@refined", "magsac@refined")
FLAGGED = ("3pt", "haf@asift", "haf@refined")
METHODS = PEERS + OURS + PEERS_REFINED + FLAGGED
"""Every method name (``--methods`` choices)."""

#: Methods run without ``--methods``: all (peers only where importable).
DEFAULT_METHODS = METHODS

#: Why the flagged methods are not comparable here.
FLAG_NOTE = ("needs F; the homogr scenes are planar, so F is not determined by the matches "
             "(MAGSAC F used anyway): not meaningful, excluded from the comparison")

_OPTIONAL = {"poselib": "poselib", "gcransac": "pygcransac"}


def _importable(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def available_methods(methods=None) -> tuple[list[str], dict[str, str]]:
    """The methods to run and the skipped ones with the reason.

    ``methods`` None selects :data:`DEFAULT_METHODS`; peers whose package is
    not importable are skipped (not an error).
    """
    wanted = report.check_methods(methods, METHODS, DEFAULT_METHODS)
    run, skipped = [], {}
    for m in wanted:
        if m in _OPTIONAL and not _importable(_OPTIONAL[m]):
            skipped[m] = f"package {_OPTIONAL[m]} not installed"
        else:
            run.append(m)
    return run, skipped


def _opencv(method, x1, x2, section, seed):
    from ..methods import estimate_plane

    import cv2

    cv2.setRNGSeed(int(seed))
    return estimate_plane(method, x1, x2, None, None, section)[0]


def _poselib(x1, x2, section, seed):
    import poselib

    opt = {"max_reproj_error": float(section["threshold"]),
           "max_iterations": int(section["max_iterations"]),
           "success_prob": float(section["confidence"]), "seed": int(seed)}
    H, _ = poselib.estimate_homography(list(x1), list(x2), opt, {})
    return np.asarray(H, np.float64)


def _gcransac(x1, x2, shapes, section, seed):
    import pygcransac

    (h1, w1), (h2, w2) = shapes
    corr = np.ascontiguousarray(np.hstack([x1, x2]), np.float64)
    # Empty probabilities: the default PROSAC sampler uses the match order
    # (ASIFT sorts matches by their ratio, best first). No seed parameter.
    H, _ = pygcransac.findHomography(corr, int(h1), int(w1), int(h2), int(w2), np.array([]),
                                     threshold=float(section["threshold"]),
                                     conf=float(section["confidence"]),
                                     max_iters=int(section["max_iterations"]))
    if H is None:
        raise HafpipeError("gcransac found no homography")
    return np.asarray(H, np.float64).reshape(3, 3)


def estimate(method: str, data: PairMatches, section: dict, seed: int = 0, F=None) -> np.ndarray:
    """One method's homography A → B (x2 ≃ H x1) from a pair's correspondences.

    Parameters
    ----------
    method : a name of :data:`METHODS`.
    data : :class:`hafpipe.eval.pairs.PairMatches`.
    section : the ``[estimate]`` config section (threshold, confidence,
        max_iterations, refine); its ``seed`` is replaced by ``seed``.
    seed : RNG seed of the robust estimator.
    F : (3, 3) fundamental matrix (3pt, haf only).

    Returns
    -------
    H : (3, 3)

    Raises
    ------
    HafpipeError
        The method failed (too few correspondences, no model, no refined ACs,
        no F).
    """
    from ..methods import estimate_plane

    section = dict(section, seed=int(seed))
    name, _, source = method.partition("@")
    if name == "poselib":
        return _poselib(data.x1, data.x2, section, seed)
    if name == "gcransac":
        return _gcransac(data.x1, data.x2, data.shapes, section, seed)
    if name in ("3pt", "haf") and F is None:
        raise HafpipeError(f"{method}: no fundamental matrix")
    x1, x2, A = data.x1, data.x2, None
    if source == "refined":
        ok = data.refined_ok
        if not ok.any():
            raise HafpipeError(f"{method}: no refined ACs")
        x1, x2, A = data.x1[ok], data.x2_refined[ok], data.A_refined[ok]
    elif name in ("ha", "haf"):
        ok = np.all(np.isfinite(data.A), axis=(1, 2))
        x1, x2, A = data.x1[ok], data.x2[ok], data.A[ok]
    if name in ("opencv", "magsac"):
        return _opencv(name, x1, x2, section, seed)
    if name in ("dlt", "3pt"):
        A = None
    H, _ = estimate_plane(name, x1, x2, A, F, section)
    return np.asarray(H, np.float64)
