"""``summary.json``: the inputs, every plane with its H per method, normals, timings."""
from __future__ import annotations

from pathlib import Path

from ..io import schema
from ..pipeline import Workspace

FORMAT_VERSION = 1
KIND = "hafpipe.summary"


def write(ws: Workspace, cfg: dict, wall: dict | None = None) -> Path:
    from . import affine, estimate, fundamental, match, segment
    from . import normals as normals_stage

    inputs = match.load_inputs(ws)
    m = match.load(ws)
    f = fundamental.load(ws)
    seg = segment.load(ws)
    est = estimate.load(ws) if ws.exists("estimate") else {"planes": []}
    nrm = normals_stage.load(ws) if ws.exists("normals") else {"planes": []}
    normals = {p["id"]: p for p in nrm["planes"]}
    stage_seconds = {
        "match": float(m["seconds"]), "fundamental": float(f["seconds"]),
        "segment": float(seg["seconds"]),
    }
    if ws.exists("affine"):
        stage_seconds["affine"] = float(affine.load(ws)["seconds"])
    if ws.exists("estimate"):
        stage_seconds["estimate"] = float(est["seconds"])
    if normals:
        stage_seconds["normals"] = float(nrm["seconds"])
    planes = []
    for rec in est["planes"]:
        p = {"id": rec["id"], "n_inliers": rec["n_inliers"], "inliers": rec["inliers"],
             "H": {spec: e.get("H") for spec, e in rec["methods"].items()},
             "rms_px": {spec: e.get("rms_px") for spec, e in rec["methods"].items()}}
        if rec["id"] in normals:
            p["normal"] = normals[rec["id"]]["normal"]
            p["normal_method"] = normals[rec["id"]]["method"]
        planes.append(p)
    data = {
        "inputs": dict(inputs.data),
        "n_matches": int(len(m["x1"])),
        "match_source": str(m["source"]),
        "fundamental": {"F": f["F"].tolist(), "source": str(f["source"]),
                        "n_inliers": int(f["inliers"].sum())},
        "calibrated": bool(f["calibrated"]),
        "n_planes": len(planes),
        "planes": planes,
        "stage_seconds": stage_seconds,
        "wall_seconds": wall or {},
        "config": cfg,
    }
    path = ws.path("summary")
    schema.save_json(path, KIND, FORMAT_VERSION, data)
    return path
