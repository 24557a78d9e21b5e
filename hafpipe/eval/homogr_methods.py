"""The methods of ``hafpipe eval homogr``, built from the method registry
(:mod:`hafpipe.methods`) plus this evaluation's optional peers, and
:func:`estimate`, the one place a method name becomes a homography.

Roles (:func:`roles`), in the order of the tables:

* peers — the registry's OpenCV entries (:data:`REGISTRY_PEERS`) and the
  optional packages :data:`OPTIONAL_PEERS` (``poselib``, ``gcransac``). Those
  two are evaluation-local, not registry entries: they are no hafpipe
  method (the estimate stage and the other evaluations cannot use them), they
  need what only this evaluation passes (GC-RANSAC the image sizes), and
  they are skipped when their package is not importable;
* hafpipe — every other registered method that needs only points, or points
  and ACs (not F): a point method as ``NAME`` and ``NAME@refined`` (on
  the matches whose AC the refinement accepted, with their refined points),
  an AC method as ``NAME@asift`` and ``NAME@refined``;
* ablation — ``PEER@refined`` of the registry's peers: the peers on the same
  refined subset (how much of a difference is the refinement's);
* flagged — the registered methods that need F (``3pt``, and ``haf`` as
  ``@asift`` / ``@refined``): not meaningful on the planar homogr scenes
  (:data:`FLAG_NOTE`).

Methods that need a calibration or the images (RHE) are not run: the homogr
pairs have no cameras.
"""
from __future__ import annotations

import numpy as np

from ..errors import HafpipeError
from ..methods import REGISTRY, MethodSpec, PlaneInput, parse_method
from .. import report
from .pairs import PairMatches

__all__ = ["REGISTRY_PEERS", "OPTIONAL_PEERS", "FLAG_NOTE", "AC_SOURCES", "POINT_SOURCES",
           "roles", "method_names", "default_methods", "available_methods", "spec_of",
           "estimate"]

#: Registry entries that are other libraries' estimators: compared as peers.
REGISTRY_PEERS = ("opencv", "magsac")
#: Evaluation-local peers: name → the package that must be importable.
OPTIONAL_PEERS = {"poselib": "poselib", "gcransac": "pygcransac"}

#: The AC sources this evaluation builds: the ASIFT frames, the refined ACs.
AC_SOURCES = ("asift", "refined")
#: The point source it builds: the refined points (of the accepted refined ACs).
POINT_SOURCES = ("refined",)

#: Why the flagged methods are not comparable here.
FLAG_NOTE = ("needs F; these scenes are planar, so F is not determined by the matches "
             "(MAGSAC F used anyway): not meaningful, excluded from the comparison")


def roles() -> dict[str, list[str]]:
    """The method names by role: ``peers``, ``hafpipe``, ``ablation``, ``flagged``
    (see the module docstring), each in registry order."""
    usable = [m for m in REGISTRY.values() if not (m.needs_calibration or m.needs_images)]
    peers = [m.name for m in usable if m.name in REGISTRY_PEERS]
    ours, flagged = [], []
    for m in usable:
        if m.name in REGISTRY_PEERS:
            continue
        if m.needs_acs:
            sources = AC_SOURCES
        else:
            sources = (None,) if m.needs_F else (None,) + POINT_SOURCES
        (flagged if m.needs_F else ours).extend(str(MethodSpec(m.name, s)) for s in sources)
    return {"peers": peers + list(OPTIONAL_PEERS), "hafpipe": ours,
            "ablation": [str(MethodSpec(p, "refined")) for p in peers], "flagged": flagged}


def method_names() -> list[str]:
    """Every method name (``--methods`` choices): peers, hafpipe, ablation, flagged."""
    return [m for group in roles().values() for m in group]


def default_methods() -> list[str]:
    """Methods run without ``--methods``: all (peers only where importable)."""
    return method_names()


def _importable(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def available_methods(methods=None) -> tuple[list[str], dict[str, str]]:
    """The methods to run and the skipped ones with the reason.

    ``methods`` None selects :func:`default_methods`; optional peers whose
    package is not importable are skipped (not an error).

    Raises
    ------
    InputError
        An unknown name.
    """
    wanted = report.check_methods(methods, method_names(), default_methods())
    run, skipped = [], {}
    for m in wanted:
        if m in OPTIONAL_PEERS and not _importable(OPTIONAL_PEERS[m]):
            skipped[m] = f"package {OPTIONAL_PEERS[m]} not installed"
        else:
            run.append(m)
    return run, skipped


def spec_of(method: str) -> MethodSpec | None:
    """The parsed spec of a registered method name of :func:`method_names`
    (sources :data:`AC_SOURCES` / :data:`POINT_SOURCES`), None for an optional peer.

    Raises
    ------
    InputError
        Unknown method or a source this evaluation does not build.
    """
    if method in _PEER_ESTIMATORS:
        return None
    return parse_method(method, ac_sources=AC_SOURCES, point_sources=POINT_SOURCES)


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


#: The optional peers' estimators: name → f(x1, x2, shapes, section, seed).
_PEER_ESTIMATORS = {"poselib": lambda x1, x2, shapes, section, seed:
                    _poselib(x1, x2, section, seed),
                    "gcransac": _gcransac}


def estimate(method: str, data: PairMatches, section: dict, seed: int = 0, F=None) -> np.ndarray:
    """One method's homography A → B (x2 ≃ H x1) from a pair's correspondences.

    A registered method runs through :meth:`hafpipe.methods.Method.run` on all
    the matches (an AC method on those with an ASIFT AC; ``@refined`` on the
    accepted refined ACs and their points), after ``cv2.setRNGSeed(seed)``
    (OpenCV's methods draw from OpenCV's global RNG; hafpipe's from
    ``section["seed"]``).

    Parameters
    ----------
    method : a name of :func:`method_names`.
    data : :class:`hafpipe.eval.pairs.PairMatches`.
    section : the ``[estimate]`` config section (threshold, confidence,
        max_iterations, refine); its ``seed`` is replaced by ``seed``.
    seed : RNG seed of the robust estimator.
    F : (3, 3) fundamental matrix (methods that need it only).

    Returns
    -------
    H : (3, 3)

    Raises
    ------
    HafpipeError
        The method failed (too few correspondences, no model, no refined ACs,
        no F).
    """
    import cv2

    section = dict(section, seed=int(seed))
    spec = spec_of(method)
    if spec is None:
        return _PEER_ESTIMATORS[method](data.x1, data.x2, data.shapes, section, seed)
    m = spec.method
    if m.needs_F and F is None:
        raise HafpipeError(f"{method}: no fundamental matrix")
    x1, x2, A = data.x1, data.x2, None
    if spec.source == "refined":
        ok = data.refined_ok
        if not ok.any():
            raise HafpipeError(f"{method}: no refined ACs")
        x1, x2, A = data.x1[ok], data.x2_refined[ok], data.A_refined[ok]
    elif m.needs_acs:
        ok = np.all(np.isfinite(data.A), axis=(1, 2))
        x1, x2, A = data.x1[ok], data.x2[ok], data.A[ok]
    cv2.setRNGSeed(int(seed))
    r = m.run(PlaneInput(x1, x2, A if m.needs_acs else None, F if m.needs_F else None), section)
    return np.asarray(r.H, np.float64)
