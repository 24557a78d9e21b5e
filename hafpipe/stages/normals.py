"""Stage ``normals``: surface normals of every plane (calibrated runs only).

Per plane, two estimates in camera-1 coordinates (plane ``nᵀX1 = d``,
``nᵀX > 0``, i.e. pointing away from camera 1):

* from its homography — unique once R, t are known
  (:func:`hafpipe.geometry.normals.normal_from_homography`), with its
  first-order covariance from the estimate's (``normal_cov``,
  ``normal_sigma_deg``: :func:`hafpipe.geometry.normals.normal_covariance`);
* from its points' ACs — one normal per AC (Barath, Molnár & Hajder 2015,
  :func:`hafpipe.geometry.normals.normals_from_affines`), combined by their geometric
  median on the sphere, with their angular spread (median angle to it).

Writes ``normals.json`` (per plane) and ``point_normals.npz`` (per match).
"""
from __future__ import annotations

import logging

import numpy as np

from ..errors import HafpipeError, InputError
from ..geometry.normals import (angle_between, normal_covariance, normal_from_homography,
                                normal_sigma_deg, normals_from_affines, robust_mean_normal)
from ..io.results import Estimates, Normals, PointNormals
from . import affine as affine_stage
from . import estimate as estimate_stage
from . import fundamental as fundamental_stage
from . import match as match_stage

log = logging.getLogger(__name__)


def run(job) -> tuple[Normals, PointNormals]:
    """The normal of every plane, from its H and from its points' ACs.

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        ``cfg["normals"]``; reads ``matches.npz``, ``fundamental.npz``
        (calibrated), ``affines.npz`` and ``estimates.json``.

    Returns
    -------
    (Normals, PointNormals)
        For ``normals.json`` and ``point_normals.npz``.

    Raises
    ------
    InputError
        The run is not calibrated.
    """
    ws, section = job.ws, job.cfg["normals"]
    f = fundamental_stage.load(ws)
    if not f.calibrated:
        raise InputError("normals need calibrated cameras: give --cameras P1 P2, --focal-px F "
                         "or --focal-35mm F to `hafpipe match`/`run` (or photos with an EXIF "
                         "focal length), or [cameras] K1 in the config")
    K1, K2, R, t = f.calibration
    m = match_stage.load(ws)
    est = Estimates.load(ws.verified("estimate"))
    aff = affine_stage.load(ws)
    n = len(m.x1)
    source = estimate_stage.resolve_source(aff, None, section["affine_source"])
    A = affine_stage.select(aff, source, n)[0] if source else np.full((n, 2, 2), np.nan)
    point_normals = np.full((n, 3), np.nan)
    planes = []
    for rec in est.planes:
        idx = np.asarray(rec["inliers"], dtype=np.int64)
        spec = (estimate_stage.best_method(rec) if section["from_method"] == "auto"
                else section["from_method"])
        entry = {"id": rec["id"], "method": spec, "normal": None, "d": None}
        if spec is not None and rec["methods"].get(spec, {}).get("H") is not None:
            nH, d = normal_from_homography(np.array(rec["methods"][spec]["H"]), K1, K2, R, t)
            entry.update(normal=nH.tolist(), d=float(d))
            entry.update(normal_uncertainty(rec["methods"][spec], K1, K2, R, t))
        ok = np.all(np.isfinite(A[idx]), axis=(1, 2))
        entry.update(affine_source=source, n_point_normals=int(ok.sum()))
        if ok.sum() >= 1:
            try:
                pn = normals_from_affines(K1, K2, R, t, m.x1[idx[ok]], m.x2[idx[ok]],
                                          A[idx[ok]])
            except HafpipeError as exc:
                log.warning("normals: plane %d: %s", rec["id"], exc)
                pn = np.full((int(ok.sum()), 3), np.nan)
            point_normals[idx[ok]] = pn
            good = np.all(np.isfinite(pn), axis=1)
            if good.any():
                med = robust_mean_normal(pn[good])[0]
                spread = np.degrees(np.median(angle_between(pn[good], med)))
                entry.update(normal_from_points=med.tolist(), spread_deg=float(spread))
                if entry["normal"] is not None:
                    entry["points_vs_H_deg"] = float(np.degrees(
                        angle_between(np.array(entry["normal"]), med)))
        planes.append(entry)
    angles = []
    for i, a in enumerate(planes):
        for b in planes[i + 1:]:
            if a["normal"] is not None and b["normal"] is not None:
                angles.append({"planes": [a["id"], b["id"]], "angle_deg": float(np.degrees(
                    angle_between(np.array(a["normal"]), np.array(b["normal"]))))})
    for e in planes:
        log.info("normals: plane %d n=%s spread %.2f°", e["id"], e["normal"],
                 e.get("spread_deg", np.nan))
    return (Normals(frame="camera 1", planes=planes, plane_angles=angles),
            PointNormals(normals=point_normals))


def normal_uncertainty(est: dict, K1, K2, R, t) -> dict:
    """``normal_cov`` (3×3, radians²) and ``normal_sigma_deg`` of the normal of
    one ``estimates.json`` estimate, from its ``cov``
    (:func:`hafpipe.geometry.normals.normal_covariance`); nulls without a
    covariance or where the linearisation fails."""
    none = {"normal_cov": None, "normal_sigma_deg": None}
    if est.get("cov") is None:
        return none
    try:
        _, _, cov_n = normal_covariance(np.array(est["H"]), np.array(est["cov"]), K1, K2, R, t)
    except HafpipeError:
        return none
    return {"normal_cov": cov_n.tolist(), "normal_sigma_deg": normal_sigma_deg(cov_n)}


def load(ws) -> Normals:
    """``normals.json`` of the run folder ``ws``."""
    return Normals.load(ws.verified("normals"))


def load_points(ws) -> PointNormals:
    """``point_normals.npz`` of the run folder ``ws``."""
    return PointNormals.load(ws.check(ws.root / "point_normals.npz", "normals"))
