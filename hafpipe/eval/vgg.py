"""``hafpipe eval vgg`` — the real-data protocol of Barath & Hajder (section 4.2)
on calibrated Oxford VGG multi-view sequences (e.g. Model House).

Ground truth
------------
:mod:`hafpipe.datasets.vgg_truth`: planes segmented from the sequence's 3D
points, per consecutive pair of views their homography from the cameras
and their ground-truth corner matches; the *floor* is the ground-truth H's
own RMS error on those, the *fit floor* a DLT fitted to them.

Correspondences
---------------
Each pair is matched by the pipeline's matcher (ASIFT, ``[match]`` of the
config preset), cached in ``<cache>/<v1>-<v2>.matches.npz``; photometrically
refined ACs (:func:`hafpipe.features.refine_affine.refine_affines`, the
"refined" source: refined A and refined x2) are cached beside them when the
module is available (:mod:`hafpipe.eval.pairs`). A correspondence belongs to
a ground-truth plane when that plane's H maps x1 within ``select_px`` of x2,
it satisfies the cameras' F within ``epipolar_px`` (Sampson distance), and
no other plane maps it closer. The ground-truth H is used **only** for this
selection; every estimate is scored on the ground-truth corner matches,
never on the correspondences it was fitted to.

Protocols
---------
*Dense* (the paper's): a seeded 50 % split of a plane's correspondences
fits H by each method — OpenCV RSC (``cv2.RANSAC``), OpenCV USAC_MAGSAC,
3PT RSC, HA RSC and HAF RSC with each AC source (``delaunay``: the paper's
3PT-per-Delaunay-triangle affines of the fitting half, averaged per point;
``delaunay-grid``: the same on a mesh thinned to a 32 px grid; ``asift``;
``refined``), and RHE on the Delaunay edges of the fitting half: AVG is the
mean error over edges, MIN the error of the edge whose H has the lowest RMS
on all the plane's correspondences (the paper's choice, made without the
ground truth), NCC that of the best photo-consistency. Error: RMS transfer
error on the plane's ground-truth corner matches. The methods and their
dispatch: :mod:`hafpipe.eval.vgg_methods`.

*Sparse*: k = 2, 3, 4, 6, 10 correspondences drawn at random (``draws`` per
k and plane, seeded) among the plane's correspondences that have every AC
source; HA and HAF from the k ACs (each source), 3PT (k ≥ 3) and DLT (k ≥ 4)
from the same k points, all non-robust (:func:`hafpipe.estimate_homography`,
Delaunay affines with their σ inflated as derived ACs, × 3). ``@refined``
variants of DLT and 3PT use the refined points of the refined ACs, so that
HA/HAF ``@refined`` can be compared on equal points. The simulated sources
(``sim1``, ``sim3``) give HA/HAF the ground-truth plane's affines with 1 % /
3 % relative error on the matched points: the accuracy the methods would
reach with ACs that good, the yardstick for the real sources. The Delaunay
ACs of a sparse draw are those of the plane's full mesh: they carry
information from the neighbours of the k points. A failed (degenerate)
estimate counts as an infinite error; tables give the median over all draws
of all planes, and the median *excess over the floor*
``√max(rms² − floor², 0)`` per draw (the estimate's own share of the error
if it and the ground truth's were independent; near the floor plain ratios
between methods tend to 1).

Outputs (:func:`run`, formatted by :mod:`hafpipe.eval.vgg_report`):
``vgg.md``, ``vgg.csv`` (long format: one row per floor, dense estimate and
sparse draw) and, with a JSON path, a document with ``per_plane``,
``relative_to_opencv``, ``floor_px``, ``sparse`` and ``sparse_excess``
(method → {k → median px}).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..datasets.vgg_truth import PairTruth, TruthOptions, read_truth
from ..errors import HafpipeError, InputError
from ..geometry import affine_from_homography, homogeneous, sampson_error, transfer_error
from ..metrics import rms_transfer_error
from ..progress import counted, steps_only
from ..synthetic import perturb_affines
from .. import report
from . import vgg_report
from .pairs import PairMatches, pair_matches
from .vgg_methods import (SIMULATED, SOURCES, affines, dense_estimate,  # noqa: F401
                          dense_label, expand_methods, families, is_rhe, min_k, needs_images, parse,
                          rhe_errors, source_of, sparse_error, sparse_label, sparse_left_out)

log = logging.getLogger(__name__)

__all__ = ["VGGConfig", "VGGResult", "PairCorrespondences", "pair_correspondences",
           "select_on_planes", "evaluate", "run", "command_line", "DEFAULT_KS",
           "SOURCES", "SIMULATED", "families", "expand_methods"]

DEFAULT_KS = (2, 3, 4, 6, 10)


@dataclass(frozen=True)
class VGGConfig(TruthOptions):
    """Every setting of the evaluation (the CLI exposes the common ones).

    The ground truth's settings are inherited from
    :class:`hafpipe.datasets.vgg_truth.TruthOptions` (``plane_*``,
    ``max_planes``, ``corner_max_reprojection_px``, ``min_corners``, ``seed``).

    Attributes
    ----------
    preset : the pipeline's config preset name or TOML path
        (:func:`hafpipe.config.load_config`; its ``[match]``, ``[estimate]``
        and ``[affine]`` sections), None for the defaults.
    pairs : evaluate only the first this many consecutive pairs.
    select_px : transfer error under the ground-truth H (px) of a
        correspondence selected on a plane.
    epipolar_px : Sampson distance to the cameras' F (px) of a selected
        correspondence.
    min_correspondences : correspondences a plane needs to be evaluated.
    fit_fraction : share of a plane's correspondences that fits H (dense).
    ks : sparse sample sizes.
    draws : sparse draws per k and plane.
    seed : seed of the split, the draws and the 3D RANSAC.
    """

    preset: str | None = None
    pairs: int | None = None
    select_px: float = 2.5
    epipolar_px: float = 2.0
    min_correspondences: int = 20
    fit_fraction: float = 0.5
    ks: tuple = DEFAULT_KS
    draws: int = 20

    def __post_init__(self):
        if int(self.draws) != self.draws or self.draws < 1:
            raise InputError(f"draws must be at least 1, got {self.draws}")
        if self.pairs is not None and (int(self.pairs) != self.pairs or self.pairs < 1):
            raise InputError(f"pairs must be a positive integer, got {self.pairs}")


#: The pipeline's correspondences of a pair (ASIFT matches, refined ACs).
PairCorrespondences = PairMatches


def pair_correspondences(view1, view2, match_config: dict, cache_dir=None,
                         refine: bool = True, images=None,
                         progress=None) -> PairCorrespondences:
    """ASIFT correspondences of a pair and their refined ACs, cached as npz
    (:func:`hafpipe.eval.pairs.pair_matches`, ``progress`` passed on)."""
    return pair_matches(view1.image, view2.image, match_config, cache_dir,
                        f"{view1.id}-{view2.id}", refine=refine, images=images,
                        progress=progress)


def select_on_planes(truth: PairTruth, x1, x2, config: VGGConfig = VGGConfig()):
    """Indices of the correspondences on each ground-truth plane of a pair.

    A correspondence is on a plane when the plane's ground-truth H maps x1
    within ``select_px`` of x2, its Sampson distance to F is below
    ``epipolar_px``, and no other plane maps it closer.

    Returns
    -------
    list of (M_k,) int arrays, one per ``truth.planes``.
    """
    if not truth.planes or len(x1) == 0:
        return [np.zeros(0, np.int64) for _ in truth.planes]
    err = np.stack([transfer_error(p.H, x1, x2) for p in truth.planes])  # (K, N)
    err = np.where(np.isfinite(err), err, np.inf)
    best = np.argmin(err, axis=0)
    ok = (err[best, np.arange(len(x1))] < config.select_px)
    ok &= sampson_error(truth.F, homogeneous(x1), homogeneous(x2), absolute=True) \
        < config.epipolar_px
    return [np.flatnonzero(ok & (best == k)) for k in range(len(truth.planes))]


@dataclass
class VGGResult:
    """Everything measured; :mod:`hafpipe.eval.vgg_report` formats it."""

    sequence: str
    command: str
    planes3d: list
    plane_rows: list = field(default_factory=list)  # per pair and plane: counts, floors
    dense: list = field(default_factory=list)       # {pair, plane, method, rms_px, …}
    sparse: list = field(default_factory=list)      # {pair, plane, method, k, draw, rms_px}
    dense_methods: list = field(default_factory=list)
    sparse_methods: list = field(default_factory=list)
    ks: tuple = DEFAULT_KS
    draws: int = 20
    seconds: dict = field(default_factory=dict)
    config: VGGConfig | None = None     # the settings of the run
    preset: str | None = None           # the --config preset (None: the default)


def evaluate(data, methods=None, config: VGGConfig = VGGConfig(), *, cache_dir=None,
             command: str = "", correspondences=None, progress=None) -> VGGResult:
    """Run both protocols on a VGG sequence.

    Parameters
    ----------
    data : sequence folder (:func:`hafpipe.datasets.vgg_truth.read_truth`) or
        a :class:`~hafpipe.datasets.vgg_truth.SequenceTruth` already read
        (with the same ground-truth settings as ``config``).
    methods : families/specs (:func:`~hafpipe.eval.vgg_methods.expand_methods`),
        None for all.
    config : :class:`VGGConfig`.
    cache_dir : folder of the match caches (None: no cache).
    command : the command line recorded in the report.
    correspondences : optional ``f(view1, view2) -> PairCorrespondences``
        replacing the matcher (tests).
    progress : :class:`hafpipe.progress.Progress`, optional
        Hears ``step(done, n_pairs, "pairs", "pair")`` and the matcher's
        steps (no lines).

    Returns
    -------
    VGGResult
    """
    from ..config import load_config
    from ..datasets.vgg_truth import SequenceTruth
    from ..io import images as img_io

    t_start = time.perf_counter()
    cfg = load_config(config.preset)
    section = dict(cfg["estimate"])
    max_edge_factor = cfg["affine"]["max_edge_factor"]
    dense_specs, sparse_specs = expand_methods(methods)
    gt = data if isinstance(data, SequenceTruth) else read_truth(data, config, config.pairs)
    need_refined = any(not is_rhe(s) and parse(s).source == "refined"
                       for s in dense_specs + sparse_specs)
    for name in sparse_left_out():
        log.warning("method %s: no minimal sample size (its own or its solver's): "
                    "left out of the sparse protocol", name)
    result = VGGResult(sequence=gt.name, command=command, planes3d=gt.planes,
                       dense_methods=dense_specs, sparse_methods=sparse_specs,
                       ks=tuple(config.ks), draws=config.draws, config=config,
                       preset=None if config.preset is None else str(config.preset))
    rhe_specs = [s for s in dense_specs if is_rhe(s)]
    use_images = needs_images(dense_specs)
    timing = {"match": 0.0, "refine": 0.0, "dense": 0.0, "rhe": 0.0, "sparse": 0.0}
    for ip, truth in enumerate(counted(gt.pairs(), progress, "pairs", "pair",
                                       total=len(gt.view_pairs))):
        v1, v2 = truth.view1, truth.view2
        if not truth.planes:
            log.warning("pair %s: no plane with %d ground-truth corners", truth.name,
                        config.min_corners)
            continue
        # Only RHE needs the images here (the matcher reads them itself when
        # its cache misses).
        grey = ((img_io.read_image(v1.image)[0], img_io.read_image(v2.image)[0])
                if use_images else None)
        if correspondences is not None:
            corr = correspondences(v1, v2)
        else:
            corr = pair_correspondences(v1, v2, cfg["match"], cache_dir, refine=need_refined,
                                        images=grey, progress=steps_only(progress))
        for k in ("match", "refine"):
            timing[k] += corr.seconds.get(k, 0.0)
        selected = select_on_planes(truth, corr.x1, corr.x2, config)
        for plane, idx in zip(truth.planes, selected):
            row = {"pair": truth.name, "plane": plane.name, "n_corners": len(plane.x1),
                   "n_correspondences": len(idx), "floor_px": plane.floor_px,
                   "fit_floor_px": plane.fit_floor_px, "consistency_px": plane.consistency_px,
                   "evaluated": len(idx) >= config.min_correspondences}
            result.plane_rows.append(row)
            if not row["evaluated"]:
                log.warning("pair %s, %s: only %d correspondences, skipped", truth.name,
                            plane.name, len(idx))
                continue
            rng = np.random.default_rng((config.seed, ip, plane.index))
            n_fit = max(int(round(config.fit_fraction * len(idx))), 4)
            fit = np.sort(rng.choice(idx, min(n_fit, len(idx)), replace=False))
            t0 = time.perf_counter()
            result.dense += _dense_plane(dense_specs, corr, fit, truth, plane, section,
                                         max_edge_factor, grey)
            timing["dense"] += time.perf_counter() - t0
            if rhe_specs:
                t0 = time.perf_counter()
                result.dense += _rhe_plane(rhe_specs, corr, fit, idx, truth, plane, grey,
                                           section)
                timing["rhe"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            result.sparse += _sparse_plane(sparse_specs, corr, idx, truth, plane, config,
                                           (config.seed, ip, plane.index), max_edge_factor)
            timing["sparse"] += time.perf_counter() - t0
    timing["total"] = time.perf_counter() - t_start
    result.seconds = timing
    return result


def _dense_plane(specs, corr, fit, truth, plane, section, max_edge_factor,
                 grey) -> list[dict]:
    """Every dense method but RHE on one plane → list of row dicts."""
    rows = []
    for spec in specs:
        if is_rhe(spec):
            continue
        rec = {"pair": truth.name, "plane": plane.name, "method": spec,
               "label": dense_label(spec), "n_fit": len(fit)}
        t1 = time.perf_counter()
        try:
            H, n_inliers, n_used = dense_estimate(spec, corr, fit, truth, section,
                                                  max_edge_factor, grey)
            rec.update(rms_px=rms_transfer_error(H, plane.x1, plane.x2), n_inliers=n_inliers,
                       n_used=n_used)
        except HafpipeError as exc:
            rec["rms_px"], rec["error"] = math.nan, str(exc)
            log.warning("pair %s, %s, %s: %s", truth.name, plane.name, spec, exc)
        rec["seconds"] = time.perf_counter() - t1
        rows.append(rec)
    return rows


def _rhe_plane(specs, corr, fit, idx, truth, plane, grey, section) -> list[dict]:
    """RHE's picks on one plane → list of row dicts."""
    try:
        errs, n_ok, n_edges = rhe_errors(specs, corr, fit, idx, truth, plane, grey, section)
        extra = {"n_edges": n_edges, "n_edges_ok": n_ok}
    except HafpipeError as exc:
        errs, extra = {s: math.nan for s in specs}, {"error": str(exc)}
    return [{"pair": truth.name, "plane": plane.name, "method": s, "label": dense_label(s),
             "n_fit": len(fit), "rms_px": errs[s], **extra} for s in specs]


def _sparse_plane(specs, corr, idx, truth, plane, config, seed, max_edge_factor):
    """Sparse draws on one plane → list of row dicts."""
    if not specs:
        return []
    sources = {parse(s).source for s in specs} - {None}
    x2s, As = {"asift": corr.x2[idx]}, {}
    sim = sorted(sources & SIMULATED.keys())
    if sim:
        # One standard-normal draw per plane, scaled to each σ (common random numbers).
        noise = np.random.default_rng((*seed, 0, 0)).standard_normal((len(idx), 2, 2))
        A_gt = affine_from_homography(plane.H, corr.x1[idx])
        for s in sim:
            x2s[s], As[s] = x2s["asift"], perturb_affines(A_gt, SIMULATED[s], noise)
    for s in sorted(sources - SIMULATED.keys()):
        try:
            x2s[s], As[s] = affines(s, corr, idx, truth.F, max_edge_factor)
        except HafpipeError as exc:
            log.warning("sparse: %s ACs unavailable: %s", s, exc)
    specs = [s for s in specs if source_of(s) in x2s]
    usable = np.all(np.isfinite(corr.A[idx]), axis=(1, 2))
    for s in As:
        usable &= np.all(np.isfinite(As[s]), axis=(1, 2)) & np.all(np.isfinite(x2s[s]), axis=1)
    cand = np.flatnonzero(usable)
    # Each spec's label and minimal sample once per plane, not once per draw.
    labels, mins = {s: sparse_label(s) for s in specs}, {s: min_k(s) for s in specs}
    x1_plane = corr.x1[idx]
    rows = []
    for k in config.ks:
        if len(cand) < k:
            continue
        rng = np.random.default_rng((*seed, k))
        for draw in range(config.draws):
            pick = cand[rng.choice(len(cand), k, replace=False)]
            x1 = x1_plane[pick]
            x2d = {s: v[pick] for s, v in x2s.items()}
            Ad = {s: v[pick] for s, v in As.items()}
            for spec in specs:
                if k < mins[spec]:
                    continue
                rows.append({"pair": truth.name, "plane": plane.name, "method": spec,
                             "label": labels[spec], "k": k, "draw": draw,
                             "rms_px": sparse_error(spec, x1, x2d, Ad, truth.F, plane)})
    return rows


def command_line(directory, out_dir, config: VGGConfig, methods, json_path) -> str:
    """The ``hafpipe eval vgg`` command equivalent to the given parameters."""
    parts = ["hafpipe eval vgg", str(directory), "--out", str(out_dir)]
    if config.preset:
        parts += ["--config", str(config.preset)]
    if config.pairs:
        parts += ["--pairs", str(config.pairs)]
    parts += ["--draws", str(config.draws), "--seed", str(config.seed)]
    if methods:
        parts += ["--methods", ",".join(methods)]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", methods=None, config: VGGConfig = VGGConfig(),
        json_path=None, cache_dir=None, correspondences=None, progress=None) -> Path:
    """Evaluate a sequence and write ``vgg.md``, ``vgg.csv`` (and the JSON).

    Parameters
    ----------
    directory : the sequence folder.
    out_dir : output folder; the match caches go to ``<out_dir>/cache/vgg-<name>``
        unless ``cache_dir`` is given.
    methods, config, correspondences, progress : see :func:`evaluate`.
    json_path : also write the JSON summary there.

    Returns
    -------
    Path of ``vgg.md``.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"sequence directory not found: {directory}")
    out = Path(out_dir)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache" / f"vgg-{directory.name}"
    cmd = command_line(directory, out_dir, config, methods, json_path)
    result = evaluate(directory, methods, config, cache_dir=cache, command=cmd,
                      correspondences=correspondences, progress=progress)
    paths = report.write_report(out, "vgg", vgg_report.markdown(result),
                                vgg_report.csv_rows(result),
                                vgg_report.json_summary(result) if json_path else None,
                                json_path)
    return paths["md"]
