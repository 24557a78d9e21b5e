"""``hafpipe eval adelaide`` — multi-plane segmentation on AdelaideRMF.

Data: the AdelaideRMF homography sequences (Wong, Chin, Yu & Suter,
"Dynamic and hierarchical multi-structure geometric model fitting", ICCV
2011), read by :mod:`hafpipe.datasets.adelaide`. The given, labelled
correspondences are segmented (no matching); the score is the literature's
misclassification error (:func:`hafpipe.metrics.misclassification`: share
of all points, gross outliers included, whose label differs from the ground
truth after the best one-to-one matching of found to true planes).

Affine correspondences (ACs) for the given points
--------------------------------------------------
The data sets carry points only, so each point gets an AC from the images
(:func:`sequence_affines`): photometric refinement
(:func:`hafpipe.features.refine_affine.refine_affines`) of the patch around
it, started twice — from the identity and from a local affine fit on its
``neighbour_k`` nearest neighbours
(:func:`hafpipe.features.delaunay.neighbour_affines`) — keeping the accepted
result with the higher NCC. Neighbour fits alone are useless here: with
50–70 % gross outliers most neighbourhoods mix outliers and planes (their
median relative error against the ground-truth planes' Jacobians is 90–220
% on 7 of the 10 sequences), while the refined ACs of the inliers have a 1–6
% median error and most outliers fail the refinement. Points whose AC was
not accepted keep a placeholder AC with affine weight 0 (their point rows
still count). The given x2 are kept (the labels belong to them).

Segmentation (method ``ha``, the default)
-----------------------------------------
1. Sequential RANSAC with the HA solver
   (:func:`hafpipe.robust.sequential.segment_planes`: 2-AC samples, affine
   rows weighted by the acceptance above) at ``find_threshold`` px (4 px,
   the literature's threshold for this data).
2. :func:`reassign_and_refit`: every point goes to the plane with the
   smallest transfer error if it is below ``assign_threshold`` px, else it
   is an outlier; planes with fewer than ``min_support`` points are dropped;
   each plane is refitted (DLT + LM) on its points; repeated until the
   labels stop changing. The looser assignment threshold recovers the many
   ground-truth inliers with 4–10 px residuals (the human labels include
   window recesses and noisy SIFT points) while the 4 px search keeps the
   hypotheses clean.
3. :func:`merge_interleaved`: two planes are merged when one homography
   fitted to their union leaves at most ``merge_max_lost`` of it beyond the
   assignment threshold **and** their points are spatially interleaved (the
   normalized k-NN label-mixing index :func:`mixing_index` is at least
   ``merge_min_mixing``). Distinct planes occupy separate image regions (an
   index of 0–0.4 measured here, and at 10 px one H often explains two
   distinct planes, so the loss test alone would merge them); the two
   halves of one plane that a greedy search split apart interleave
   (0.66–0.91: physics, whose windows sit a little behind the wall). Then
   step 2 again.

Baselines and ablations (same run, same options): ``dlt`` — the same
three steps with the 4-point solver and no ACs; ``dlt-plain`` — sequential
RANSAC with the 4-point solver alone (step 1 only, the textbook baseline);
``ha-plain`` — HA step 1 only; ``ha-neighbour`` — all steps with the
neighbour-fit ACs instead of the refined ones (no image information).

Randomness: each method runs with seeds ``0 … seeds−1``; a sequence's
misclassification is the mean over the seeds (per-seed values in the JSON
and CSV). ``seconds`` is the median wall time of one segmentation (steps
1–3, ACs excluded: they are shared by the HA methods and reported as
``ac_seconds``) over all seeds and ``repeats``.

Every parameter is the same for every sequence (:class:`AdelaideOptions`).
"""
from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import click
import numpy as np

from ..errors import InputError
from ..metrics import misclassification
from ..robust.merge import merge_interleaved, mixing_index, reassign_and_refit  # noqa: F401
from .. import report
from ..cli.params import NameList
from ..cli.eval import report_options

log = logging.getLogger(__name__)

__all__ = ["AdelaideOptions", "MethodSpec", "METHODS", "DEFAULT_METHOD", "SequenceACs",
           "Segmentation", "sequence_affines", "reassign_and_refit", "mixing_index",
           "merge_interleaved", "segment", "AdelaideResult", "evaluate", "summary",
           "json_summary", "csv_rows", "markdown", "run", "adelaide_command"]

#: Published anchor (Barath & Matas, Progressive-X, ICCV 2019): mean
#: misclassification over the 19 AdelaideRMF homography sequences, 4 px.
PROGRESSIVE_X_MEAN = 0.064


@dataclass(frozen=True)
class AdelaideOptions:
    """Every setting of the evaluation (the same for all sequences).

    Attributes
    ----------
    find_threshold : float — px, inlier threshold of the sequential RANSAC.
    assign_threshold : float — px, largest transfer error of a point
        assigned to a plane in the reassignment (steps 2–3).
    min_support : int — smallest plane, in points (found and kept).
    max_planes : int — most planes the sequential RANSAC looks for.
    max_iterations, confidence : of each RANSAC run.
    reassign_iterations : int — cap on the reassign/refit rounds.
    merge_max_lost : float — share of the union a merged plane may leave
        beyond the assignment threshold.
    merge_min_mixing : float — smallest :func:`mixing_index` of a merge.
    mixing_neighbours : int — k of the k-NN graph of the mixing index.
    neighbour_k : int — neighbours of the local affine fits.
    refine_patch_radius : float — px, patch half-size of the refinement.
    refine_min_ncc : float — NCC an AC needs to be accepted.
    """

    find_threshold: float = 4.0
    assign_threshold: float = 10.0
    min_support: int = 15
    max_planes: int = 10
    max_iterations: int = 10000
    confidence: float = 0.999
    reassign_iterations: int = 20
    merge_max_lost: float = 0.05
    merge_min_mixing: float = 0.5
    mixing_neighbours: int = 6
    neighbour_k: int = 8
    refine_patch_radius: float = 15.0
    refine_min_ncc: float = 0.8

    def __post_init__(self):
        for name in ("find_threshold", "assign_threshold", "refine_patch_radius"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number, got {v!r}")
        for name in ("min_support", "max_planes", "max_iterations", "reassign_iterations",
                     "mixing_neighbours", "neighbour_k"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
        if self.min_support < 4:
            raise InputError(f"min_support must be at least 4, got {self.min_support}")
        if not 0.0 <= self.merge_max_lost < 1.0:
            raise InputError(f"merge_max_lost must be in [0, 1), got {self.merge_max_lost}")
        if not self.merge_min_mixing >= 0.0:
            raise InputError(f"merge_min_mixing must be ≥ 0, got {self.merge_min_mixing}")


@dataclass(frozen=True)
class MethodSpec:
    """One segmentation method of the evaluation.

    Attributes
    ----------
    solver : "ha" or "dlt" — the minimal solver of the sequential RANSAC.
    acs : "refined" | "neighbour" | None — which ACs feed HA.
    post : bool — run the reassignment and merging (steps 2–3).
    description : str — for the report.
    """

    solver: str
    acs: str | None
    post: bool
    description: str


METHODS = {
    "ha": MethodSpec("ha", "refined", True,
                     "HA (2 refined ACs) sequential RANSAC + reassignment + interleaved merging"),
    "dlt": MethodSpec("dlt", None, True,
                      "4-point DLT sequential RANSAC + the same reassignment and merging"),
    "dlt-plain": MethodSpec("dlt", None, False,
                            "4-point DLT sequential RANSAC alone (the textbook baseline)"),
    "ha-plain": MethodSpec("ha", "refined", False,
                           "HA (refined ACs) sequential RANSAC alone (ablation)"),
    "ha-neighbour": MethodSpec("ha", "neighbour", True,
                               "as ha, but ACs from neighbour fits only (ablation, no images; "
                               "affine σ × 3 as for derived ACs)"),
}
"""Registry of the methods (``--methods`` choices)."""

DEFAULT_METHOD = "ha"


# --------------------------------------------------------------------------
# affine correspondences for the given points
# --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SequenceACs:
    """ACs of a sequence's given correspondences, from two sources.

    Attributes
    ----------
    A : (N, 2, 2) refined ACs where ``valid``, placeholders elsewhere.
    valid : (N,) bool — the refinement accepted the AC.
    ncc : (N,) float — NCC of the accepted AC (NaN elsewhere).
    A_neighbour : (N, 2, 2) local neighbour fits (identity where degenerate).
    neighbour_ok : (N,) bool — the neighbour fit was well posed.
    refined : bool — the refined source holds refined ACs (always, since
        the refinement is part of hafpipe; reported as ``refined_acs``).
    seconds : float — time to compute both.
    """

    A: np.ndarray
    valid: np.ndarray
    ncc: np.ndarray
    A_neighbour: np.ndarray
    neighbour_ok: np.ndarray
    refined: bool
    seconds: float

    def for_source(self, source: str) -> tuple[np.ndarray, np.ndarray]:
        """(A (N, 2, 2), affine weights (N,)) of ``"refined"`` or ``"neighbour"``."""
        if source == "neighbour":
            return self.A_neighbour, self.neighbour_ok.astype(np.float64)
        if source == "refined":
            return self.A, self.valid.astype(np.float64)
        raise InputError(f"unknown AC source {source!r} (refined | neighbour)")


def sequence_affines(grey1, grey2, x1, x2, options: AdelaideOptions = AdelaideOptions()
                     ) -> SequenceACs:
    """ACs for given correspondences: photometric refinement from two starts.

    Parameters
    ----------
    grey1, grey2 : (H, W) uint8 images.
    x1, x2 : (N, 2) the correspondences (x2 ≃ H x1 on each plane).
    options : :class:`AdelaideOptions` (``neighbour_k``, ``refine_*``).

    Returns
    -------
    SequenceACs

    Notes
    -----
    Starts: the identity (the views of these pairs differ by moderate
    rotation/scale, well inside the refinement's basin) and the neighbour
    fit. Per point, the accepted result (status ACCEPTED) with the higher
    NCC is kept.
    """
    from ..features.delaunay import neighbour_affines
    from ..features.refine_affine import refine_affines

    t0 = time.perf_counter()
    x1 = np.asarray(x1, np.float64)
    x2 = np.asarray(x2, np.float64)
    n = len(x1)
    eye = np.broadcast_to(np.eye(2), (n, 2, 2))
    A_nb = neighbour_affines(x1, x2, options.neighbour_k)
    nb_ok = np.all(np.isfinite(A_nb), axis=(1, 2))
    A_nb = np.where(nb_ok[:, None, None], A_nb, eye)
    A = A_nb.copy()
    best = np.full(n, -np.inf)
    for start in (np.array(eye), A_nb):
        r = refine_affines(grey1, grey2, x1, x2, start, patch_radius=options.refine_patch_radius,
                           min_ncc=options.refine_min_ncc)
        accepted = r.accepted
        ncc = np.asarray(r.ncc, np.float64)
        better = accepted & np.isfinite(ncc) & (ncc > best)
        A[better] = np.asarray(r.A)[better]
        best[better] = ncc[better]
    valid = np.isfinite(best)
    return SequenceACs(A=A, valid=valid, ncc=np.where(valid, best, np.nan), A_neighbour=A_nb,
                       neighbour_ok=nb_ok, refined=True, seconds=time.perf_counter() - t0)


# --------------------------------------------------------------------------
# reassignment, refit, merging
# --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Segmentation:
    """One segmentation of a sequence.

    Attributes
    ----------
    labels : (N,) int — −1 outlier, k = plane index.
    homographies : (K, 3, 3).
    n_found_by_ransac : int — planes of step 1.
    seconds : float — wall time of steps 1–3.
    """

    labels: np.ndarray
    homographies: np.ndarray
    n_found_by_ransac: int
    seconds: float

    @property
    def n_planes(self) -> int:
        return int(self.homographies.shape[0])


def segment(x1, x2, acs: SequenceACs | None, method: str = DEFAULT_METHOD,
            options: AdelaideOptions = AdelaideOptions(), seed: int = 0) -> Segmentation:
    """Segment correspondences into planes with one method of :data:`METHODS`.

    Parameters
    ----------
    x1, x2 : (N, 2) correspondences.
    acs : :class:`SequenceACs` (needed by the HA methods).
    method : a key of :data:`METHODS`.
    options : :class:`AdelaideOptions`.
    seed : seed of the sequential RANSAC.

    Returns
    -------
    Segmentation
    """
    from ..robust.sequential import segment_planes
    from ..methods import DERIVED_AFFINE_SIGMA_SCALE

    try:
        spec = METHODS[method]
    except KeyError:
        raise InputError(f"unknown method {method!r} (known: {', '.join(METHODS)})") from None
    x1 = np.asarray(x1, np.float64)
    x2 = np.asarray(x2, np.float64)
    kw = {}
    if spec.solver == "ha":
        if acs is None:
            raise InputError(f"method {method!r} needs ACs")
        A, w = acs.for_source(spec.acs)
        kw = dict(affines=A, affine_weights=w)
        if spec.acs == "neighbour":
            # Derived from the points: inflate their estimated σ as for the
            # pipeline's Delaunay ACs (see hafpipe.solvers.problem, "affine_sigma_scale").
            kw["affine_sigma_scale"] = DERIVED_AFFINE_SIGMA_SCALE
    t0 = time.perf_counter()
    res = segment_planes(x1, x2, method=spec.solver, threshold=options.find_threshold,
                         min_support=options.min_support, max_planes=options.max_planes,
                         seed=seed, confidence=options.confidence,
                         max_iterations=options.max_iterations, **kw)
    Hs = [p.H for p in res.planes]
    labels = np.asarray(res.labels)
    if spec.post and Hs:
        Hs, labels = reassign_and_refit(x1, x2, Hs, options.assign_threshold,
                                        options.min_support, options.reassign_iterations)
        Hs, labels = merge_interleaved(
            x1, x2, Hs, labels, options.assign_threshold, options.min_support,
            max_lost=options.merge_max_lost, min_mixing=options.merge_min_mixing,
            neighbours=options.mixing_neighbours, reassign_rounds=options.reassign_iterations)
    seconds = time.perf_counter() - t0
    H = np.array(Hs, np.float64).reshape(-1, 3, 3)
    return Segmentation(labels=np.asarray(labels, np.int64), homographies=H,
                        n_found_by_ransac=len(res.planes), seconds=seconds)


# --------------------------------------------------------------------------
# the evaluation
# --------------------------------------------------------------------------
@dataclass
class AdelaideResult:
    """Everything measured; :func:`summary`, :func:`markdown` format it."""

    command: str
    methods: list
    seeds: int
    repeats: int
    options: AdelaideOptions
    sequences: list = field(default_factory=list)   # {name, n, n_outliers, n_planes_true, …}
    runs: list = field(default_factory=list)        # {sequence, method, seed, …}
    refined_acs: bool = True
    seconds: float = 0.0


def evaluate(directory, methods=None, seeds: int = 5, repeats: int = 1,
             options: AdelaideOptions = AdelaideOptions(), sequences=None, command: str = "",
             progress=None) -> AdelaideResult:
    """Segment every sequence of an AdelaideRMF folder with every method.

    Parameters
    ----------
    directory : folder in the AdelaideRMF layout
        (:func:`hafpipe.datasets.adelaide.find_sequences`).
    methods : keys of :data:`METHODS` (default all, the default method first).
    seeds : RANSAC seeds 0 … seeds−1 per method and sequence.
    repeats : timed repetitions of each run (the result of a repeat is
        identical; only the time is kept).
    options : :class:`AdelaideOptions`.
    sequences : optional subset of sequence names.
    command : the command line for the report.
    progress : optional ``progress(message)``.

    Returns
    -------
    AdelaideResult
    """
    from ..datasets.adelaide import find_sequences, read_sequence

    methods = report.check_methods(methods, METHODS)
    if int(seeds) != seeds or seeds < 1:
        raise InputError(f"seeds must be a positive integer, got {seeds}")
    if int(repeats) != repeats or repeats < 1:
        raise InputError(f"repeats must be a positive integer, got {repeats}")
    seqs = find_sequences(directory, sequences)
    result = AdelaideResult(command=command, methods=methods, seeds=int(seeds),
                            repeats=int(repeats), options=options)
    t_start = time.perf_counter()
    need_acs = any(METHODS[m].solver == "ha" for m in methods)
    for seq in seqs:
        m, g1, g2 = read_sequence(seq)
        acs = sequence_affines(g1, g2, m.x1, m.x2, options) if need_acs else None
        if acs is not None:
            result.refined_acs &= acs.refined
        truth = m.labels
        n_true = int(len(np.unique(truth[truth > 0])))
        inl = truth > 0
        result.sequences.append({
            "sequence": seq.name, "n": len(m), "n_outliers": int(np.sum(~inl)),
            "n_planes_true": n_true,
            "ac_seconds": None if acs is None else acs.seconds,
            "ac_valid_inliers": None if acs is None else float(np.mean(acs.valid[inl])),
            "ac_valid_outliers": None if acs is None or inl.all()
            else float(np.mean(acs.valid[~inl]))})
        for method in methods:
            for seed in range(int(seeds)):
                times = []
                for _ in range(int(repeats)):
                    seg = segment(m.x1, m.x2, acs, method, options, seed)
                    times.append(seg.seconds)
                result.runs.append({
                    "sequence": seq.name, "method": method, "seed": seed,
                    "misclassification": misclassification(truth, seg.labels),
                    "n_planes_true": n_true, "n_planes_found": seg.n_planes,
                    "n_found_by_ransac": seg.n_found_by_ransac,
                    "seconds": float(np.median(times))})
        if progress is not None:
            errs = {mm: np.mean([r["misclassification"] for r in result.runs
                                 if r["sequence"] == seq.name and r["method"] == mm])
                    for mm in methods}
            progress(f"{seq.name}: " + ", ".join(f"{k} {100 * v:.1f} %" for k, v in errs.items()))
    result.seconds = time.perf_counter() - t_start
    return result


def summary(result: AdelaideResult, method: str) -> dict:
    """``{"per_sequence": {seq: {...}}, "mean_misclassification": float, …}`` of a method.

    Per sequence: ``misclassification`` (mean over seeds, 0–1),
    ``misclassification_per_seed``, ``n_planes_true``, ``n_planes_found``
    (the most frequent count over seeds), ``n_planes_found_per_seed``,
    ``seconds`` (median over seeds and repeats). Also the mean over
    sequences of each seed (``mean_misclassification_per_seed``).
    """
    per = {}
    for s in result.sequences:
        runs = sorted((r for r in result.runs
                       if r["sequence"] == s["sequence"] and r["method"] == method),
                      key=lambda r: r["seed"])
        if not runs:
            continue
        found = [r["n_planes_found"] for r in runs]
        per[s["sequence"]] = {
            "misclassification": float(np.mean([r["misclassification"] for r in runs])),
            "misclassification_per_seed": [r["misclassification"] for r in runs],
            "n_planes_true": s["n_planes_true"],
            "n_planes_found": Counter(found).most_common(1)[0][0],
            "n_planes_found_per_seed": found,
            "seconds": float(np.median([r["seconds"] for r in runs])),
        }
    per_seed = np.array([v["misclassification_per_seed"] for v in per.values()])
    return {
        "description": METHODS[method].description,
        "per_sequence": per,
        "mean_misclassification": float(np.mean([v["misclassification"] for v in per.values()]))
        if per else math.nan,
        "mean_misclassification_per_seed": per_seed.mean(axis=0).tolist() if per else [],
    }


def json_summary(result: AdelaideResult) -> dict:
    """The JSON document.

    Top level: the default method (the first of ``result.methods``) —
    ``method``, ``per_sequence`` (seq → {misclassification (0–1),
    n_planes_true, n_planes_found, seconds, …}) and
    ``mean_misclassification``; ``methods``: the same structure for every
    method run (the default included); ``baselines``: the names of the
    others; plus ``options``, ``seeds``, ``repeats``, ``sequences`` (data
    and AC statistics) and the published ``anchor``.
    """
    main = result.methods[0]
    sums = {m: summary(result, m) for m in result.methods}
    return {
        "dataset": "AdelaideRMF homography sequences (Wong et al., ICCV 2011)",
        "command": result.command,
        "method": main,
        "per_sequence": sums[main]["per_sequence"],
        "mean_misclassification": sums[main]["mean_misclassification"],
        "methods": sums,
        "baselines": [m for m in result.methods if m != main],
        "seeds": result.seeds,
        "repeats": result.repeats,
        "options": asdict(result.options),
        "refined_acs": result.refined_acs,
        "sequences": {s["sequence"]: {k: v for k, v in s.items() if k != "sequence"}
                      for s in result.sequences},
        "anchor": {"progressive_x_mean_misclassification": PROGRESSIVE_X_MEAN,
                   "note": "Barath & Matas, ICCV 2019: 19 sequences, 4 px threshold"},
        "seconds": result.seconds,
    }


def csv_rows(result: AdelaideResult) -> list[dict]:
    """One row per sequence, method and seed."""
    return [dict(r) for r in result.runs]


def markdown(result: AdelaideResult) -> str:
    """The report: settings, per-sequence table of every method, notes."""
    f = report.fmt
    o = result.options
    sums = {m: summary(result, m) for m in result.methods}
    lines = ["# AdelaideRMF multi-plane segmentation\n", report.run_header(result.command)]
    lines.append("Data: AdelaideRMF homography sequences, H. S. Wong, T.-J. Chin, J. Yu, "
                 "D. Suter, \"Dynamic and hierarchical multi-structure geometric model "
                 "fitting\", ICCV 2011. The given labelled correspondences are segmented (no "
                 "matching). Metric: misclassification error — share of all points (gross "
                 "outliers included) whose label differs from the ground truth after the best "
                 "one-to-one matching of found to true planes (outliers are a class of their "
                 "own).\n")
    lines.append(f"Settings (the same for every sequence): RANSAC threshold "
                 f"{o.find_threshold:g} px, assignment threshold {o.assign_threshold:g} px, "
                 f"min support {o.min_support}, ≤ {o.max_planes} planes, merge when ≤ "
                 f"{100 * o.merge_max_lost:g} % of the union is lost and the mixing index is ≥ "
                 f"{o.merge_min_mixing:g} ({o.mixing_neighbours}-NN); ACs refined "
                 f"(patch radius {o.refine_patch_radius:g} px, NCC ≥ {o.refine_min_ncc:g})"
                 + ("" if result.refined_acs else " — refinement unavailable: neighbour fits")
                 + f". {result.seeds} seed(s) per method; errors are means over seeds, "
                 f"seconds the median segmentation time (ACs excluded). Total "
                 f"{result.seconds:.0f} s.\n")
    lines.append("Methods:\n")
    lines += [f"- `{m}` — {METHODS[m].description}" for m in result.methods]
    lines.append("\n## Misclassification (%) per sequence\n")
    header = ["sequence", "points", "outliers", "planes"]
    for m in result.methods:
        header += [f"{m} (%)", f"{m} planes"]
    header.append(f"{result.methods[0]} s")
    rows = []
    for s in result.sequences:
        row = [s["sequence"], s["n"], f"{100 * s['n_outliers'] / s['n']:.0f} %",
               s["n_planes_true"]]
        for m in result.methods:
            v = sums[m]["per_sequence"].get(s["sequence"])
            row += [f(100 * v["misclassification"], 2) if v else "—",
                    v["n_planes_found"] if v else "—"]
        v = sums[result.methods[0]]["per_sequence"].get(s["sequence"])
        row.append(f(v["seconds"], 2) if v else "—")
        rows.append(row)
    mean_row = ["**mean**", "", "", ""]
    for m in result.methods:
        mean_row += [f"**{f(100 * sums[m]['mean_misclassification'], 2)}**", ""]
    mean_row.append("")
    rows.append(mean_row)
    lines.append(report.markdown_table(header, rows))
    if result.seeds > 1:
        lines.append("\nMean over the sequences, per seed (%):\n")
        lines.append(report.markdown_table(
            ["method"] + [f"seed {i}" for i in range(result.seeds)] + ["worst"],
            [[m] + [f(100 * v, 2) for v in sums[m]["mean_misclassification_per_seed"]]
             + [f(100 * max(sums[m]["mean_misclassification_per_seed"]), 2)]
             for m in result.methods]))
    if any(s["ac_seconds"] is not None for s in result.sequences):
        lines.append("\n## ACs of the given points\n")
        lines.append(report.markdown_table(
            ["sequence", "accepted (inliers)", "accepted (outliers)", "seconds"],
            [[s["sequence"], f"{100 * s['ac_valid_inliers']:.0f} %",
              "—" if s["ac_valid_outliers"] is None else f"{100 * s['ac_valid_outliers']:.0f} %",
              f(s["ac_seconds"], 2)] for s in result.sequences]))
    lines.append(f"\nPublished anchor: Progressive-X (Barath & Matas, ICCV 2019) "
                 f"{100 * PROGRESSIVE_X_MEAN:.1f} % mean over the 19 sequences of the full set "
                 f"(4 px). This folder has {len(result.sequences)} of them, so the means are "
                 "not directly comparable.\n")
    lines.append("Protocol and the reasons for each step: see the docstring of "
                 "`hafpipe/eval/adelaide.py`.\n")
    return "\n".join(lines)


def command_line(directory, out_dir, methods, seeds, repeats, options, sequences,
                 json_path) -> str:
    """The ``hafpipe eval adelaide`` command equivalent to the parameters."""
    d = AdelaideOptions()
    parts = ["hafpipe eval adelaide", str(directory), "--out", str(out_dir)]
    if methods:
        parts += ["--methods", ",".join(methods)]
    parts += ["--seeds", str(seeds), "--repeats", str(repeats)]
    for name, flag in (("find_threshold", "--find-threshold"),
                       ("assign_threshold", "--assign-threshold"),
                       ("min_support", "--min-support")):
        if getattr(options, name) != getattr(d, name):
            parts += [flag, f"{getattr(options, name):g}"]
    if sequences:
        parts += ["--sequences", ",".join(sequences)]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", methods=None, seeds=5, repeats=1,
        options: AdelaideOptions | None = None, sequences=None, json_path=None,
        progress=None) -> dict:
    """Evaluate and write ``adelaide.md``, ``adelaide.csv`` and the JSON.

    Parameters
    ----------
    directory : the AdelaideRMF folder.
    out_dir : output folder.
    methods, seeds, repeats, options, sequences : see :func:`evaluate`.
    json_path : where the JSON goes (default ``<out_dir>/adelaide.json``).
    progress : optional ``progress(message)``.

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    options = options or AdelaideOptions()
    cmd = command_line(directory, out_dir, methods, seeds, repeats, options, sequences,
                       json_path)
    result = evaluate(directory, methods, seeds, repeats, options, sequences, cmd, progress)
    return report.write_report(out_dir, "adelaide", markdown(result), csv_rows(result),
                               json_summary(result), json_path)


@click.command("adelaide")
@report_options("Write the JSON here [default: OUT/adelaide.json].")
@click.option("--methods", type=NameList(list(METHODS)), default=None,
              help=f"Comma-separated, the first is the reported default "
                   f"({', '.join(METHODS)}) [default: all].")
@click.option("--seeds", type=click.IntRange(min=1), default=5, show_default=True,
              help="RANSAC seeds 0…N−1 per method; errors are means over them.")
@click.option("--repeats", type=click.IntRange(min=1), default=1, show_default=True,
              help="Timed repetitions of each run (median time reported).")
@click.option("--sequences", type=NameList(), default=None,
              help="Comma-separated subset of the sequences.")
@click.option("--find-threshold", type=click.FloatRange(min=0, min_open=True),
              default=AdelaideOptions.find_threshold, show_default=True,
              help="Sequential-RANSAC inlier threshold (px).")
@click.option("--assign-threshold", type=click.FloatRange(min=0, min_open=True),
              default=AdelaideOptions.assign_threshold, show_default=True,
              help="Reassignment threshold (px).")
@click.option("--min-support", type=click.IntRange(min=4), default=AdelaideOptions.min_support,
              show_default=True, help="Smallest plane (points).")
def adelaide_command(directory, out_dir, json_path, methods, seeds, repeats, sequences,
                     find_threshold, assign_threshold, min_support):
    """Multi-plane segmentation of AdelaideRMF's labelled correspondences.

    HA sequential RANSAC on photometrically refined ACs of the given points,
    reassignment and merging; baselines in the same run. Writes
    adelaide.md, adelaide.csv and adelaide.json into --out.
    """
    options = replace(AdelaideOptions(), find_threshold=find_threshold,
                      assign_threshold=assign_threshold, min_support=min_support)
    paths = run(directory, out_dir, methods, seeds, repeats, options, sequences, json_path,
                progress=lambda msg: click.echo(msg, err=True))
    click.echo(f"wrote {paths['md']}")
