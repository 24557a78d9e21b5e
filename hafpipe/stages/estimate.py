"""Stage ``estimate``: the homography of every plane by every requested method.

The methods are those of the registry :mod:`hafpipe.methods`
(``hafpipe estimate --help`` lists them); ``estimate.methods`` names them as
``NAME`` or ``NAME@SOURCE`` (e.g. ``ha@refined``), parsed by
:func:`hafpipe.methods.parse_method`. The built-in ones: opencv, magsac
(OpenCV), dlt, 3pt, ha, haf (hafpipe's LO-RANSAC with that solver), rhe and
rhe-min (RHE on the plane's Delaunay edges, calibrated runs: the edge whose
H has the best photo-consistency (NCC), or the lowest RMS transfer error on
the plane's points, the paper's "RHE MIN").

The RHE entries also report ``rhe_avg_rms_px``, the mean over edges of the
per-edge RMS error (the paper's "RHE AVG"), and the number of edges. The
edges are those of a Delaunay triangulation of the plane's points thinned
on a grid to about ``estimate.rhe_max_edges / 3`` (the full mesh of a dense
plane has edges of a few pixels, which fix the plane poorly), at least
``rhe_min_edge_px`` long (:func:`hafpipe.methods.rhe_edges`).

``SOURCE`` picks the ACs of a method that needs them (``delaunay``,
``asift``, ``refined``); without it ``estimate.affine_source`` decides
(``auto``: refined, else asift, else delaunay). Each method runs on the
plane's points from the segmentation; its H maps image 1 to image 2 and is
reported with its inlier count and the RMS transfer error over all of the
plane's points.

hafpipe's RANSAC scores models by ``estimate.scoring``: ``magsac`` (default,
MAGSAC++'s σ-marginalised loss with re-weighted fits, residuals up to
``magsac_cutoff × threshold`` weighing in) or ``msac`` (truncated quadratic,
least squares on the inliers); see :mod:`hafpipe.robust.loss`. Either way a
point is an inlier when its transfer error is below ``estimate.threshold``.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ..errors import HafpipeError, InputError
from ..geometry import transfer_error
from ..io.results import Estimates
from ..methods import Calibration, PlaneInput, RHEContext, parse_method, scoring_options
from . import affine as affine_stage
from . import fundamental as fundamental_stage
from . import match as match_stage
from . import segment as segment_stage

log = logging.getLogger(__name__)


def parse_methods(section) -> list:
    """The validated :class:`~hafpipe.methods.MethodSpec` of ``estimate.methods``.

    Raises
    ------
    InputError
        A spec names no registered method, or a source its method does not
        accept (the message lists the known methods).
    """
    return [parse_method(s, what="estimate.methods") for s in section["methods"]]


def resolve_source(aff: dict, wanted: str | None, default: str) -> str | None:
    """The AC source to use: the one asked for, or the best one present.

    Parameters
    ----------
    aff : the affine stage's arrays (:func:`hafpipe.stages.affine.load`).
    wanted : the spec's source, or None.
    default : ``estimate.affine_source`` (a source, or ``auto``: refined,
        else asift, else delaunay).

    Returns
    -------
    The source name, or None when it is not present.
    """
    present = {affine_stage.SOURCES[i] for i in np.unique(aff["source"])}
    choice = wanted or default
    if choice != "auto":
        return choice if choice in present else None
    for s in ("refined", "asift", "delaunay"):
        if s in present:
            return s
    return None


def rhe_context(ws, cfg: dict, f=None, m=None, who: str = "rhe") -> RHEContext:
    """The RHE inputs of a run folder: calibration, grey images, matches.

    Parameters
    ----------
    ws : the run folder; cfg : the resolved config (its ``[estimate]``).
    f, m : fundamental.npz and matches.npz if already loaded (read from
        ``ws`` otherwise).
    who : the methods that need them, for the error message.

    Raises
    ------
    InputError
        The run is not calibrated.
    """
    from ..io import images as img_io

    if f is None:
        f = fundamental_stage.load(ws)
    if not bool(f["calibrated"]):
        raise InputError(f"estimate: {who} needs calibrated cameras (--cameras P1 P2)")
    inputs = match_stage.load_inputs(ws)
    g1 = img_io.read_image(inputs["image1"]["path"])[0]
    g2 = img_io.read_image(inputs["image2"]["path"])[0]
    if m is None:
        m = match_stage.load(ws)
    return RHEContext(Calibration(f["K1"], f["K2"], f["R"], f["t"]), (g1, g2),
                      m["x1"], m["x2"], cfg["estimate"])


def run(job) -> Estimates:
    """Estimate every plane's H by every method of ``estimate.methods``.

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        ``cfg["estimate"]``; reads ``matches.npz``, ``fundamental.npz``,
        ``planes.npz`` and ``affines.npz`` (and the images, for RHE).

    Returns
    -------
    Estimates
        For ``estimates.json``.

    Raises
    ------
    InputError
        A bad method spec or scoring option; RHE on an uncalibrated run.
    """
    cfg, ws = job.cfg, job.ws
    section = cfg["estimate"]
    specs = parse_methods(section)
    scoring_options(section)        # validated before any work
    m = match_stage.load(ws)
    f = fundamental_stage.load(ws)
    F = f.F
    planes = segment_stage.load(ws)
    aff = affine_stage.load(ws)
    n = len(m.x1)
    needing = [str(spec) for spec in specs
               if spec.method.needs_calibration or spec.method.needs_images]
    rhe_ctx = rhe_context(ws, cfg, f, m, who=", ".join(needing)) if needing else None
    by_source = {}
    records = []
    for k in range(len(planes["H"])):
        idx = np.nonzero(planes["labels"] == k)[0]
        x1, x2 = m["x1"][idx], m["x2"][idx]
        rec = {"id": k, "n_inliers": int(len(idx)), "inliers": idx.tolist(), "methods": {}}
        shared = {}       # work shared by the methods of this plane (RHE's edges)
        for spec, text in zip(specs, section["methods"]):
            method = spec.method
            entry = {"affine_source": None}
            t0 = time.perf_counter()
            try:
                if method.needs_acs:
                    source = resolve_source(aff, spec.source, section["affine_source"])
                    if source is None:
                        raise HafpipeError(f"no {spec.source or 'affine'} ACs available")
                    if source not in by_source:
                        by_source[source] = affine_stage.select(aff, source, n)
                    A, q, x2_src = (a[idx] for a in by_source[source])
                    sel = np.all(np.isfinite(A), axis=(1, 2))
                    quality = None
                    if section["quality_weights"]:
                        q = q[sel]
                        quality = np.where(np.isfinite(q), np.clip(q, 0.0, 1.0), 1.0)
                    entry["affine_source"] = source
                    # Refined ACs come with refined points in image 2.
                    inp = PlaneInput(x1[sel], x2_src[sel], A[sel], F,
                                     derived=source == "delaunay", quality=quality,
                                     shared=shared)
                elif rhe_ctx is not None and (method.needs_calibration or method.needs_images):
                    inp = rhe_ctx.plane_input(idx, F=F, shared=shared)
                else:
                    inp = PlaneInput(x1, x2, None, F, shared=shared)
                res = method.run(inp, section)
                H, inl = res.H, res.inliers
                entry.update(res.extra)
                err = transfer_error(H, x1, x2)
                entry.update(H=H.tolist(), n_inliers=int(inl.sum()),
                             rms_px=float(np.sqrt(np.mean(err ** 2))),
                             median_px=float(np.median(err)))
            except HafpipeError as exc:
                entry.update(H=None, error=str(exc))
                log.warning("estimate: plane %d, %s: %s", k, text, exc)
            entry["seconds"] = time.perf_counter() - t0
            rec["methods"][text] = entry
        records.append(rec)
    return Estimates(planes=records)


def load(ws) -> Estimates:
    """The run folder's ``estimates.json`` (checked kind and version)."""
    return Estimates.load(ws.require("estimate"))


def best_method(rec: dict, prefer=("haf", "ha", "3pt", "magsac", "opencv", "dlt", "rhe-min"),
                sources=("refined", "asift", "delaunay")) -> str | None:
    """The method whose H a downstream stage uses by default for a plane.

    Parameters
    ----------
    rec : one plane of ``estimates.json``.
    prefer : method names, best first.
    sources : AC sources, best first.

    Returns
    -------
    The spec text (a key of ``rec["methods"]``) of the first method of
    ``prefer`` that produced an H; among its AC-source variants the one
    whose ACs were the best available (``sources`` order, judged by the
    source actually used). None when no preferred method produced an H.
    """
    rank = {s: i for i, s in enumerate(sources)}
    for p in prefer:
        cands = [(rank.get(e.get("affine_source"), len(rank)), text)
                 for text, e in rec["methods"].items()
                 if parse_method(text, check=False).name == p and e.get("H") is not None]
        if cands:
            return min(cands)[1]
    return None
