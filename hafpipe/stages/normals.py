"""Stage ``normals``: surface normals of every plane (calibrated runs only).

Per plane, two estimates in camera-1 coordinates (plane ``nᵀX1 = d``,
``nᵀX > 0``, i.e. pointing away from camera 1):

* from its homography — unique once R, t are known
  (:func:`hafpipe.geometry.normals.normal_from_homography`);
* from its points' ACs — one normal per AC (Barath, Molnár & Hajder 2015,
  :func:`hafpipe.geometry.normals.normals_from_affines`), combined by their geometric
  median on the sphere, with their angular spread (median angle to it).

Writes ``normals.json`` (per plane) and ``point_normals.npz`` (per match).
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from ..errors import HafpipeError, InputError
from ..io import schema
from ..geometry.normals import angle_between, normal_from_homography, normals_from_affines, robust_mean_normal
from ..pipeline import Workspace, skip_or_log
from . import affine as affine_stage
from . import estimate as estimate_stage
from . import fundamental as fundamental_stage
from . import match as match_stage

log = logging.getLogger(__name__)
FORMAT_VERSION = 1
KIND = "hafpipe.normals"
POINTS_KIND = "hafpipe.point_normals"


def run(cfg: dict, ws: Workspace, overwrite: bool = False) -> Path:
    section = cfg["normals"]
    fp = ws.fingerprint("normals", cfg, ("match", "fundamental", "affine", "estimate"),
                        FORMAT_VERSION)
    out = ws.path("normals")
    if skip_or_log(ws, "normals", fp, overwrite):
        return out
    f = fundamental_stage.load(ws)
    if not bool(f["calibrated"]):
        raise InputError("normals need calibrated cameras: give --cameras P1 P2 to "
                         "`hafpipe match`/`run`, or [cameras] K1 in the config")
    t0 = time.perf_counter()
    K1, K2, R, t = f["K1"], f["K2"], f["R"], f["t"]
    m = match_stage.load(ws)
    est = estimate_stage.load(ws)
    aff = affine_stage.load(ws)
    n = len(m["x1"])
    source = estimate_stage.resolve_source(aff, None, section["affine_source"])
    A = affine_stage.select(aff, source, n)[0] if source else np.full((n, 2, 2), np.nan)
    point_normals = np.full((n, 3), np.nan)
    planes = []
    for rec in est["planes"]:
        idx = np.asarray(rec["inliers"], dtype=np.int64)
        spec = (estimate_stage.best_method(rec) if section["from_method"] == "auto"
                else section["from_method"])
        entry = {"id": rec["id"], "method": spec, "normal": None, "d": None}
        if spec is not None and rec["methods"].get(spec, {}).get("H") is not None:
            nH, d = normal_from_homography(np.array(rec["methods"][spec]["H"]), K1, K2, R, t)
            entry.update(normal=nH.tolist(), d=float(d))
        ok = np.all(np.isfinite(A[idx]), axis=(1, 2))
        entry.update(affine_source=source, n_point_normals=int(ok.sum()))
        if ok.sum() >= 1:
            try:
                pn = normals_from_affines(K1, K2, R, t, m["x1"][idx[ok]], m["x2"][idx[ok]],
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
    seconds = time.perf_counter() - t0
    schema.save_npz(ws.root / "point_normals.npz", POINTS_KIND, FORMAT_VERSION,
                    fingerprint=fp, normals=point_normals)
    schema.save_json(out, KIND, FORMAT_VERSION, {
        "fingerprint": fp, "frame": "camera 1", "planes": planes, "plane_angles": angles,
        "seconds": seconds})
    for e in planes:
        log.info("normals: plane %d n=%s spread %.2f°", e["id"], e["normal"], e.get("spread_deg", np.nan))
    return out


def load(ws: Workspace) -> dict:
    return schema.load_json(ws.require("normals"), KIND, FORMAT_VERSION)


def load_points(ws: Workspace) -> dict:
    return schema.load_npz(ws.root / "point_normals.npz", POINTS_KIND, FORMAT_VERSION)
