"""The robust point/AC methods: OpenCV's RANSAC and MAGSAC, hafpipe's LO-RANSAC.

``opencv`` / ``magsac`` call ``cv2.findHomography`` (OpenCV's global RNG:
callers that need a fixed draw call ``cv2.setRNGSeed`` first); ``dlt``,
``3pt``, ``ha``, ``haf`` call :func:`hafpipe.robust.homography.ransac_homography`
with the solver of the same name and the ``[estimate]`` section's options.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from ..errors import HafpipeError
from ..geometry import normalize_homography
from .registry import DERIVED_AFFINE_SIGMA_SCALE, PlaneInput, PlaneResult, get_method

__all__ = ["DERIVED_AFFINE_SIGMA_SCALE", "scoring_options", "opencv_estimator", "opencv_fit",
           "point_covariance",
           "ransac_estimator", "estimate_plane"]


def scoring_options(section: Mapping) -> dict:
    """The ``scoring`` / ``max_threshold`` / ``lo_fit`` arguments of :func:`ransac_homography`.

    Parameters
    ----------
    section : the ``[estimate]`` config section (``scoring``, ``threshold``,
        ``magsac_cutoff``, ``lo_fit``).

    Returns
    -------
    dict with ``scoring``, ``max_threshold`` (``magsac_cutoff × threshold``)
    and ``lo_fit``.

    Raises
    ------
    InputError
        An unknown scoring or a bad cut-off.
    """
    from ..robust.loss import make_loss

    opts = {"scoring": section["scoring"],
            "max_threshold": section["magsac_cutoff"] * section["threshold"],
            "lo_fit": section["lo_fit"]}
    make_loss(opts["scoring"], section["threshold"], opts["max_threshold"])
    return opts


def opencv_estimator(flag_name: str):
    """``estimate()`` of an OpenCV ``findHomography`` method (``flag_name``: a cv2
    constant such as ``"RANSAC"``, ``"USAC_MAGSAC"``), with the section's
    threshold, max_iterations and confidence; its covariance is
    :func:`point_covariance` on OpenCV's inliers with σ_p = threshold / 2."""

    def estimate(inp: PlaneInput, section: Mapping) -> PlaneResult:
        import cv2

        H, mask = cv2.findHomography(inp.x1, inp.x2, getattr(cv2, flag_name),
                                     section["threshold"],
                                     maxIters=section["max_iterations"],
                                     confidence=section["confidence"])
        if H is None:
            raise HafpipeError(f"{flag_name.lower()} found no homography")
        H = normalize_homography(H)
        inl = mask.ravel().astype(bool)
        return PlaneResult(H, inl, covariance=point_covariance(
            H, inp.x1[inl], inp.x2[inl], section["threshold"] / 2.0))

    return estimate


def point_covariance(H, x1, x2, point_sigma):
    """The Gauss–Newton covariance of the point transfer cost at a given ``H``
    (8-dof; :func:`hafpipe.solvers.covariance.homography_covariance`), or None
    with fewer than five points or a singular normal matrix."""
    from ..solvers.covariance import homography_covariance

    if len(x1) < 5:
        return None
    try:
        return homography_covariance(H, x1, x2, method="dlt", point_sigma=point_sigma)
    except HafpipeError:
        return None


def opencv_fit(inp: PlaneInput, **options) -> np.ndarray:
    """OpenCV's least-squares ``findHomography(x1, x2, 0)`` of all the points,
    or HafpipeError when it gives none (``options`` are ignored)."""
    import cv2

    H, _ = cv2.findHomography(np.ascontiguousarray(inp.x1, np.float64),
                              np.ascontiguousarray(inp.x2, np.float64), 0)
    if H is None or not np.all(np.isfinite(H)):
        raise HafpipeError("cv2.findHomography found no homography")
    return H


def ransac_estimator(solver: str, uses_affines: bool, uses_fundamental: bool):
    """``estimate()`` of hafpipe's LO-RANSAC with ``solver`` (a key of
    :data:`hafpipe.solvers.SOLVERS`).

    Options from the section: threshold, confidence, max_iterations, seed,
    refine, normalize, :func:`scoring_options`; ``quality`` and the derived
    σ scale of the input. ``PlaneResult.details`` is the
    :class:`hafpipe.robust.ransac.RansacResult` (iterations, score),
    ``PlaneResult.covariance`` its final fit's covariance.
    """

    def estimate(inp: PlaneInput, section: Mapping) -> PlaneResult:
        from ..robust.homography import ransac_homography

        r = ransac_homography(inp.x1, inp.x2, affines=inp.A if uses_affines else None,
                              F=inp.F if uses_fundamental else None, method=solver,
                              threshold=section["threshold"],
                              confidence=section["confidence"],
                              max_iterations=section["max_iterations"], seed=section["seed"],
                              refine=section["refine"], normalize=section["normalize"],
                              affine_weights=inp.quality if uses_affines else None,
                              affine_sigma_scale=inp.affine_sigma_scale(),
                              **scoring_options(section))
        return PlaneResult(r.H, np.asarray(r.inliers, bool), details=r, covariance=r.covariance)

    return estimate


def estimate_plane(method, x1, x2, A, F, section, derived=False, quality=None):
    """One method on one plane's points; returns (H, inlier mask).

    A convenience over :meth:`hafpipe.methods.Method.run` for callers with
    plain arrays.

    Parameters
    ----------
    method : a registered name or :class:`~hafpipe.methods.MethodSpec`
        (its source is ignored: pass the source's arrays).
    x1, x2 : (N, 2) points; A : (N, 2, 2) ACs or None; F : (3, 3) or None.
    section : the ``[estimate]`` config section.
    derived : the ACs were computed from the points (Delaunay/3PT): their
        estimated σ is inflated by :data:`DERIVED_AFFINE_SIGMA_SCALE`.
    quality : (N,) per-AC weights of the affine rows, or None.

    Returns
    -------
    H : (3, 3); inliers : (N,) bool.

    Raises
    ------
    HafpipeError
        Unknown method, a missing input, or the method failed.
    """
    name = getattr(method, "name", method)
    m = get_method(name)
    r = m.run(PlaneInput(x1, x2, A if m.needs_acs else None, F, derived=derived,
                         quality=quality), section)
    return r.H, r.inliers
