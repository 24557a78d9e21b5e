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

Each estimate also carries its first-order covariance (``cov``, of H scaled
to ‖H‖_F = 1; :mod:`hafpipe.solvers.covariance`) and the RMS transfer σ it
predicts at its inliers (``transfer_sigma_px``: median and max), or nulls
when the method gives none (RHE).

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
from ..methods import (AC_SOURCE_PREFERENCE, Calibration, PlaneInput, RHEContext,
                       canonical_name, parse_method, scoring_options)
from ..metrics import rms_transfer_error
from ..progress import step
from . import affine as affine_stage
from . import fundamental as fundamental_stage
from . import match as match_stage
from . import segment as segment_stage

log = logging.getLogger(__name__)


def parse_methods(section) -> list:
    """The validated :class:`~hafpipe.methods.MethodSpec` of ``estimate.methods``.

    An AC method accepts the affine stage's sources
    (:data:`hafpipe.stages.affine.SOURCES`) as ``@SOURCE``.

    Raises
    ------
    InputError
        A spec names no registered method, a source its method does not
        accept (the message lists the known methods), or two specs name the
        same method and source once spaces are stripped and aliases resolved
        (``rhe`` and its alias ``rhe-ncc``).
    """
    specs = []
    for text in section["methods"]:
        spec = parse_method(text, ac_sources=affine_stage.SOURCES, what="estimate.methods")
        if spec in specs:
            raise InputError(f"estimate.methods: {text!r} repeats {str(spec)!r}")
        specs.append(spec)
    return specs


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
    for s in AC_SOURCE_PREFERENCE:
        if s in present:
            return s
    return None


#: The ``error`` of a method that needs F on a planar scene whose F came from the matches.
PLANAR_SKIP = ("skipped: planar scene (fundamental.model = planar), F is not determined by "
               "the matches; this method needs F: give the cameras (--cameras P1 P2)")


def calibration(f, who: str = "rhe") -> Calibration:
    """The run's :class:`~hafpipe.methods.Calibration` from ``fundamental.npz``.

    Parameters
    ----------
    f : the fundamental stage's container (:func:`hafpipe.stages.fundamental.load`).
    who : the methods that need it, for the error message.

    Raises
    ------
    InputError
        The run is not calibrated.
    """
    if not bool(f["calibrated"]):
        raise InputError(f"estimate: {who} needs calibrated cameras (--cameras P1 P2)")
    return Calibration(f["K1"], f["K2"], f["R"], f["t"])


def load_images(ws) -> tuple:
    """The run's two grey images (the paths of ``inputs.json``)."""
    from ..io import images as img_io

    inputs = match_stage.load_inputs(ws)
    return (img_io.read_image(inputs["image1"]["path"])[0],
            img_io.read_image(inputs["image2"]["path"])[0])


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
    if f is None:
        f = fundamental_stage.load(ws)
    cal = calibration(f, who)
    if m is None:
        m = match_stage.load(ws)
    return RHEContext(cal, load_images(ws), m["x1"], m["x2"], cfg["estimate"])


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
        A bad or repeated method spec, a bad scoring option; a method that
        needs calibration (RHE) on an uncalibrated run.

    Notes
    -----
    Each method gets one :class:`~hafpipe.methods.PlaneInput` with all it
    needs: the plane's points and F always; the ACs of its source (and their
    points in image 2, their quality) when it needs ACs; the calibration and
    the grey images when it needs them. ``estimates.json`` keys each method
    by its canonical spec text (``str(spec)``).
    """
    cfg, ws = job.cfg, job.ws
    section = cfg["estimate"]
    specs = parse_methods(section)
    scoring_options(section)        # validated before any work
    m = match_stage.load(ws)
    # The inlier threshold in the pixels of the images as matched (MatchSet.pixel_scale).
    section = {**section, "threshold": m.threshold(section["threshold"])}
    f = fundamental_stage.load(ws)
    F = None if f.f_undetermined else f.F    # a planar scene does not determine F
    planes = segment_stage.load(ws)
    aff = affine_stage.load(ws)
    n = len(m.x1)
    needing = [str(spec) for spec in specs if spec.method.needs_calibration]
    cal = calibration(f, who=", ".join(needing)) if needing else None
    images = load_images(ws) if any(spec.method.needs_images for spec in specs) else None
    by_source = {}
    records = []
    n_fits = len(planes["H"]) * len(specs)
    step(job.progress, 0, n_fits, "estimate", "fit")
    for k in range(len(planes["H"])):
        idx = np.nonzero(planes["labels"] == k)[0]
        x1, x2 = m["x1"][idx], m["x2"][idx]
        rec = {"id": k, "n_inliers": int(len(idx)), "inliers": idx.tolist(), "methods": {}}
        shared = {}       # work shared by the methods of this plane (RHE's edges)
        for spec in specs:
            method, text = spec.method, str(spec)
            entry = {"affine_source": None}
            t0 = time.perf_counter()
            if F is None and method.needs_F:
                entry.update(H=None, error=PLANAR_SKIP, seconds=0.0)
                log.info("estimate: plane %d, %s: %s", k, text, PLANAR_SKIP)
                rec["methods"][text] = entry
                step(job.progress, k * len(specs) + len(rec["methods"]), n_fits, "estimate",
                     "fit")
                continue
            try:
                fields = dict(x1=x1, x2=x2, F=F, shared=shared)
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
                    fields.update(x1=x1[sel], x2=x2_src[sel], A=A[sel],
                                  derived=source == "delaunay", quality=quality)
                if method.needs_calibration:
                    fields["calibration"] = cal
                if method.needs_images:
                    fields["images"] = images
                inp = PlaneInput(**fields)
                res = method.run(inp, section)
                H, inl = res.H, res.inliers
                entry.update(res.extra)
                err = transfer_error(H, x1, x2)
                entry.update(H=H.tolist(), n_inliers=int(inl.sum()),
                             rms_px=rms_transfer_error(H, x1, x2),
                             median_px=float(np.median(err)))
                entry.update(uncertainty_fields(res.covariance, inp.x1[inl]))
            except HafpipeError as exc:
                entry.update(H=None, error=str(exc))
                log.warning("estimate: plane %d, %s: %s", k, text, exc)
            entry["seconds"] = time.perf_counter() - t0
            rec["methods"][text] = entry
            step(job.progress, k * len(specs) + len(rec["methods"]), n_fits, "estimate", "fit")
        records.append(rec)
    return Estimates(planes=records)


def uncertainty_fields(cov, x) -> dict:
    """The ``estimates.json`` fields of a method's covariance.

    Parameters
    ----------
    cov : :class:`hafpipe.solvers.covariance.HomographyCovariance` or None.
    x : (k, 2) the image-1 points of the method's inliers.

    Returns
    -------
    ``{"cov": 9×9 | None, "cov_gauge", "cov_dof", "cov_sigma0", "cov_sigma0_from",
    "transfer_sigma_px": {"median", "max"} | None}`` (docs/formats.md).
    """
    if cov is None or not len(x):
        return {"cov": None, "transfer_sigma_px": None}
    return {**cov.to_json(), "transfer_sigma_px": cov.summary(x)}


def load(ws) -> Estimates:
    """The run folder's ``estimates.json`` (checked kind and version)."""
    return Estimates.load(ws.verified("estimate"))


def best_method(rec: dict, prefer=("haf", "ha", "3pt", "magsac", "opencv", "dlt", "rhe-min"),
                sources=AC_SOURCE_PREFERENCE) -> str | None:
    """The method whose H a downstream stage uses by default for a plane.

    Parameters
    ----------
    rec : one plane of ``estimates.json``.
    prefer : method names (or aliases), best first.
    sources : AC sources, best first.

    Returns
    -------
    The spec text (a key of ``rec["methods"]``) of the first method of
    ``prefer`` that produced an H (names compared after resolving aliases:
    a key ``rhe-ncc`` counts as ``rhe``); among its AC-source variants the one
    whose ACs were the best available (``sources`` order, judged by the
    source actually used). None when no preferred method produced an H.
    """
    rank = {s: i for i, s in enumerate(sources)}
    names = {text: canonical_name(parse_method(text, check=False).name)
             for text in rec["methods"]}
    for p in prefer:
        p = canonical_name(p)
        cands = [(rank.get(e.get("affine_source"), len(rank)), text)
                 for text, e in rec["methods"].items()
                 if names[text] == p and e.get("H") is not None]
        if cands:
            return min(cands)[1]
    return None
