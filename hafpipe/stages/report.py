"""Stage ``report``: one page of the run, ``DIR/report.html``.

The last stage of every run (after the summary, and rewritten with it: no
fingerprint). It gathers what the run folder holds — ``summary.json`` (the
planes, H by every method, normals, uncertainty, stage times, resolved
config, warnings, calibration, F), ``estimates.json`` (per-method details),
the render stage's pictures and a subsample of the plane points
triangulated in camera 1 — and writes one self-contained page
(:func:`hafpipe.viz.html.run_page`): it opens from disk with no network.

Pictures: each render PNG is embedded as a down-scaled JPEG thumbnail
(``data:`` URI, so that the page alone, mailed or copied, still shows
them) that links to the full-size file relative to the run folder
(``render/planes.png``). The 3D view is ``render/scene.png`` and an inline
canvas viewer of at most :data:`MAX_SCENE_POINTS` points.
"""
from __future__ import annotations

import base64
import logging

import numpy as np

from ..io.results import Estimates, ReportPage
from . import estimate as estimate_stage
from . import fundamental as fundamental_stage
from . import match as match_stage
from . import segment as segment_stage
from . import summary as summary_stage

log = logging.getLogger(__name__)

#: Points of the interactive 3D view (an even subsample of every plane's).
MAX_SCENE_POINTS = 3000
#: Longer side (px) of the embedded thumbnails, and their JPEG quality.
THUMB_SIDE = 1100
THUMB_QUALITY = 82
#: The pictures shown, in order, with their captions (others are linked).
PICTURES = (("planes.png", "Planes: each plane's Delaunay mesh on image 1"),
            ("normals.png", "Normals: each plane's normal at its points, in both images"),
            ("matches.png", "Matches, coloured by plane (grey: on no plane)"),
            ("uncertainty.png", "Uncertainty: each plane's predicted 1σ transfer ellipses on "
                                "image 2 (magnified as the legend says)"),
            ("scene.png", "The 3D scene: plane points and patches (camera 1 frame)"))


def run(job) -> ReportPage:
    """Write the run's page from the files of the run folder.

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        Reads ``summary.json`` (required), and, when usable
        (``job.has``), the F and calibration, the planes, the estimates
        and the render stage's files.

    Returns
    -------
    ReportPage
        For ``report.html``.
    """
    from ..viz.html import run_page

    ws = job.ws
    s = summary_stage.load(ws)
    est = estimate_stage.load(ws) if job.has("estimate") else Estimates()
    f = fundamental_stage.load(ws) if job.has("fundamental") else None
    pictures, links = [], []
    if job.has("render"):
        from . import render as render_stage

        names = render_stage.load(ws).files
        for name, caption in PICTURES:
            if name in names:
                path = ws.root / "render" / name
                thumb, (h, w) = thumbnail_uri(ws.check(path, "render"))
                pictures.append({"href": f"render/{name}", "caption": caption,
                                 "thumb": thumb, "wide": w > 1.8 * h})
        links = [f"render/{n}" for n in names if n not in dict(PICTURES)]
    scene = None
    if f is not None and f.calibrated and job.has("segment") and job.has("normals"):
        scene = scene_points(match_stage.load(ws), f, segment_stage.load(ws).labels)
    html = run_page(summary=s, estimates=est.planes, pictures=pictures,
                    links=links, scene=scene,
                    calibration=None if f is None or not f.calibrated else {
                        "K1": f.K1.tolist(), "K2": f.K2.tolist(), "R": f.R.tolist(),
                        "t": f.t.tolist()},
                    generator=ReportPage.generator_tag())
    log.info("report: %s (%d kB)", ws.path("report").name, len(html) // 1024)
    return ReportPage(html=html)


def thumbnail_uri(path, side: int = THUMB_SIDE,
                  quality: int = THUMB_QUALITY) -> tuple[str, tuple[int, int]]:
    """A ``data:image/jpeg;base64,…`` URI of the picture at ``path``, its
    longer side at most ``side`` px (area averaging), and the picture's
    (height, width)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"cannot read picture {path}")
    h, w = img.shape[:2]
    scale = side / max(h, w)
    if scale < 1:
        img = cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))),
                         interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return ("data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii"),
            (h, w))


def scene_points(m, f, labels, limit: int = MAX_SCENE_POINTS) -> dict | None:
    """An even subsample of the plane points, triangulated (linearly) in camera 1.

    Parameters
    ----------
    m : MatchSet; f : calibrated Fundamental; labels : (N,) plane ids.
    limit : the most points kept (every plane in proportion).

    Returns
    -------
    dict or None
        ``{"xyz": (n, 3) list, "labels": (n,) list}`` centred in its
        bounding box and scaled to a half-extent of 1 (the viewer's
        frame: x right, y down, z away from camera 1), or None without
        points.
    """
    from ..geometry import triangulate
    from ..geometry.cameras import pair_projections

    idx = np.flatnonzero(labels >= 0)
    if not len(idx):
        return None
    idx = idx[:: int(np.ceil(len(idx) / limit))]
    # Linear triangulation: a picture, not a measurement (the render stage's
    # scene files use the optimal one).
    with np.errstate(divide="ignore", invalid="ignore"):
        X = triangulate(*pair_projections(*f.calibration), m.x1[idx], m.x2[idx])
    good = np.all(np.isfinite(X), axis=1) & (X[:, 2] > 0)
    X, lab = X[good], labels[idx][good]   # the points off the others (far triangulations) go
    if not len(X):
        return None
    centre = np.median(X, axis=0)
    radius = np.percentile(np.linalg.norm(X - centre, axis=1), 95) or 1.0
    keep = np.linalg.norm(X - centre, axis=1) <= 3 * radius
    X, lab = X[keep], lab[keep]
    lo, hi = X.min(axis=0), X.max(axis=0)
    X = (X - (lo + hi) / 2) / (max(float(np.max(hi - lo)) / 2, 1e-12))
    return {"xyz": np.round(X, 3).tolist(), "labels": lab.astype(int).tolist()}


def load(ws) -> ReportPage:
    """``report.html`` of the run folder ``ws``."""
    return ReportPage.load(ws.require("report"))
