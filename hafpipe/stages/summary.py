"""Stage ``summary``: the inputs, every plane with its H per method, normals, timings.

The last stage of every run, and cheap: it is rewritten each time (no
fingerprint), so that ``wall_seconds`` describes the invocation that wrote it.
"""
from __future__ import annotations

import logging
from types import SimpleNamespace

import numpy as np

from ..diagnostics import focal_fit, run_warnings
from ..io.results import Estimates, Normals, Summary
from . import affine, estimate, fundamental, match, segment

log = logging.getLogger(__name__)

#: What the warnings see of a run without F yet (``--until match``): an
#: uncalibrated run, so only the checks that need no F are made.
NO_FUNDAMENTAL = SimpleNamespace(calibrated=False)


def run(job) -> Summary:
    """Collect the run folder's results, and warn of suspicious ones.

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        The configuration the folder's files were made with (copied into
        the summary), the run folder (the inputs and matches must be there;
        F, planes, ACs, estimates and normals are reported when usable:
        ``job.has``, never a file of another run) and ``job.wall``, the
        wall times of this invocation's stages.

    Returns
    -------
    Summary
        For ``summary.json``.
    """
    ws = job.ws
    inputs = match.load_inputs(ws)
    m = match.load(ws)
    f = fundamental.load(ws) if job.has("fundamental") else None   # none after --until match
    seg = segment.load(ws) if job.has("segment") else None   # none after --until fundamental
    est = estimate.load(ws) if job.has("estimate") else Estimates()
    nrm = Normals.load(ws.verified("normals")) if job.has("normals") else Normals()
    normals = {p["id"]: p for p in nrm.planes}
    stage_seconds = {"match": m.seconds}
    if f is not None:
        stage_seconds["fundamental"] = f.seconds
    if seg is not None:
        stage_seconds["segment"] = seg.seconds
    if job.has("affine"):
        stage_seconds["affine"] = affine.load(ws).seconds
    if job.has("estimate"):
        stage_seconds["estimate"] = est.seconds
    if normals:
        stage_seconds["normals"] = nrm.seconds
    planes = []
    for rec in est.planes:
        p = {"id": rec["id"], "n_inliers": rec["n_inliers"], "inliers": rec["inliers"],
             "H": {spec: e.get("H") for spec, e in rec["methods"].items()},
             "rms_px": {spec: e.get("rms_px") for spec, e in rec["methods"].items()}}
        if rec["id"] in normals:
            p["normal"] = normals[rec["id"]]["normal"]
            p["normal_method"] = normals[rec["id"]]["method"]
        unc = plane_uncertainty(rec, normals.get(rec["id"]))
        if unc is not None:
            p["uncertainty"] = unc
        planes.append(p)
    labels = seg.labels if seg is not None else np.full(len(m), -1, dtype=np.int64)
    calibrated = f is not None and f.calibrated
    fit = focal_fit(f.F, f.K1, f.K2) if calibrated and f.source != "cameras" else None
    warnings = run_warnings(inputs, m, f if f is not None else NO_FUNDAMENTAL, labels,
                            normal_planes=normals, focal=fit)
    for w in warnings:
        log.warning("%s", w)
    focal = fit.as_dict() if fit is not None else None
    if focal is not None and not focal["determined"]:
        log.info("the matches do not determine the focal length (as when the two optical axes "
                 "meet): the focal length from %s is unchecked", f.calibration_source)
    return Summary(
        inputs=inputs.as_dict(), n_matches=len(m), match_source=m.source,
        fundamental=None if f is None else {"F": f.F.tolist(), "source": f.source,
                                            "n_inliers": int(f.inliers.sum()),
                                            "model": f.model or "general",
                                            "evidence": f.evidence},
        calibrated=calibrated, n_planes=len(planes), planes=planes,
        stage_seconds={k: None if v is None else float(v) for k, v in stage_seconds.items()},
        wall_seconds=dict(job.wall), config=job.cfg, warnings=warnings,
        calibration=f.calibration_source if calibrated else None, focal_check=focal)


def plane_uncertainty(rec: dict, normal: dict | None) -> dict | None:
    """A plane's ``uncertainty`` in ``summary.json``: that of the method its
    normal came from (else the default method, :func:`estimate.best_method`).

    Parameters
    ----------
    rec : the plane of ``estimates.json``; normal : its entry of
        ``normals.json`` or None.

    Returns
    -------
    ``{"method", "normal_sigma_deg": float | None, "transfer_sigma_px":
    {"median", "max"}}``, or None when that method has no covariance.
    """
    spec = normal.get("method") if normal is not None else None
    if spec is None:
        spec = estimate.best_method(rec)
    e = rec["methods"].get(spec) if spec is not None else None
    if e is None or e.get("transfer_sigma_px") is None:
        return None
    return {"method": spec,
            "normal_sigma_deg": None if normal is None else normal.get("normal_sigma_deg"),
            "transfer_sigma_px": dict(e["transfer_sigma_px"])}


def load(ws) -> Summary:
    """``summary.json`` of the run folder ``ws``."""
    return Summary.load(ws.verified("summary"))
