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
4. :func:`hafpipe.robust.merge.spatial_reassign` (``spatial_weight`` > 0):
   the labels that minimise the Potts energy of
   :mod:`hafpipe.robust.spatial` — squared residuals in units of the search
   threshold, plus ``spatial_weight`` per pair of neighbours (the
   ``spatial_neighbours``-NN graph in joint (x1, x2) space) on two different
   planes — by α-expansion, alternated with refits. A point near the line
   where two planes meet, which both map within the assignment threshold,
   goes with its neighbours. With ``min_coherence`` > 0, step 1 also rejects
   or regrows a hypothesis whose inliers are not one region
   (:func:`hafpipe.robust.sequential.segment_planes`). With
   ``merge_label_cost`` > 0, once the labels are stable, two planes that one
   homography explains at a cost (:func:`hafpipe.robust.merge.merge_cost`,
   at the search threshold) below ``merge_label_cost × min_support``
   outliers become one, and the rounds start again. The settings are the
   pipeline's defaults (``[segment]``), chosen by ``hafpipe eval crossval
   --adelaide … --planes …`` (docs/results/crossval-segment.*.md).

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

Sequences with points only (a ``.mat`` without ``img1``/``img2`` and no
image files, see :mod:`hafpipe.datasets.adelaide`): the methods with refined
ACs need the images, so they are left out of the default method list (listed
as skipped in the report and the JSON's ``skipped``) and are an error when
asked for by ``methods``; the others (``dlt``, ``dlt-plain``,
``ha-neighbour``, …) run on every sequence.

Every parameter is the same for every sequence (:class:`AdelaideOptions`). The
methods and their settings: :mod:`hafpipe.eval.adelaide_segment`; the
outputs: :mod:`hafpipe.eval.adelaide_report`.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..progress import counted
from ..metrics import misclassification
from ..robust.merge import merge_interleaved, mixing_index, reassign_and_refit  # noqa: F401
from .. import report
from . import adelaide_report, adelaide_segment

log = logging.getLogger(__name__)
from .adelaide_report import json_summary, markdown, summary  # noqa: F401
from .adelaide_segment import (DEFAULT_METHOD, AdelaideOptions, Segmentation,  # noqa: F401
                               SegmentationMethod, SequenceACs, methods, neighbour_acs,
                               segment, sequence_affines)

__all__ = ["AdelaideOptions", "AdelaideConfig", "SegmentationMethod", "methods",
           "DEFAULT_METHOD", "SequenceACs", "Segmentation", "sequence_affines",
           "reassign_and_refit", "mixing_index", "merge_interleaved", "segment",
           "AdelaideResult", "evaluate", "summary", "json_summary", "markdown",
           "command_line", "run"]


@dataclass(frozen=True)
class AdelaideConfig:
    """Every setting of the evaluation.

    Attributes
    ----------
    seeds : RANSAC seeds 0 … seeds−1 per method and sequence.
    repeats : timed repetitions of each run (the result of a repeat is
        identical; only the time is kept).
    options : :class:`AdelaideOptions`, the segmentation's settings.
    """

    seeds: int = 5
    repeats: int = 1
    options: AdelaideOptions = AdelaideOptions()

    def __post_init__(self):
        if int(self.seeds) != self.seeds or self.seeds < 1:
            raise InputError(f"seeds must be a positive integer, got {self.seeds}")
        if int(self.repeats) != self.repeats or self.repeats < 1:
            raise InputError(f"repeats must be a positive integer, got {self.repeats}")


@dataclass
class AdelaideResult:
    """Everything measured; :mod:`hafpipe.eval.adelaide_report` formats it."""

    command: str
    methods: list
    seeds: int
    repeats: int
    options: AdelaideOptions
    sequences: list = field(default_factory=list)   # {name, n, n_outliers, n_planes_true, …}
    runs: list = field(default_factory=list)        # {sequence, method, seed, …}
    refined_acs: bool = True
    seconds: float = 0.0
    descriptions: dict = field(default_factory=dict)   # method → its description
    skipped: dict = field(default_factory=dict)        # method → why it was not run


def evaluate(data, methods=None, config: AdelaideConfig = AdelaideConfig(), *,
             command: str = "", progress=None) -> AdelaideResult:
    """Segment every sequence of an AdelaideRMF folder with every method.

    Parameters
    ----------
    data : folder in the AdelaideRMF layout
        (:func:`hafpipe.datasets.adelaide.find_sequences`), or a list of its
        :class:`~hafpipe.datasets.adelaide.AdelaideSequence`.
    methods : keys of :func:`~hafpipe.eval.adelaide_segment.methods` (default
        all, the default method first).
    config : :class:`AdelaideConfig`.
    command : the command line for the report.
    progress : optional ``progress(message)``;
        a :class:`hafpipe.progress.Progress` also hears
        ``step(done, total, "sequences", "seq")``.

    Returns
    -------
    AdelaideResult
    """
    from pathlib import Path

    from ..datasets.adelaide import find_sequences, read_sequence

    table = adelaide_segment.methods()
    explicit = methods is not None
    methods = report.check_methods(methods, list(table))
    options, seeds, repeats = config.options, config.seeds, config.repeats
    seqs = find_sequences(data) if isinstance(data, (str, Path)) else list(data)
    methods, skipped = _methods_for_images(methods, table, seqs, explicit)
    result = AdelaideResult(command=command, methods=methods, seeds=int(seeds),
                            repeats=int(repeats), options=options,
                            descriptions={m: table[m].description for m in methods},
                            skipped=skipped)
    t_start = time.perf_counter()
    need_acs = any(table[m].acs is not None for m in methods)
    for seq in counted(seqs, progress, "sequences", "seq"):
        m, g1, g2 = read_sequence(seq)
        acs = None
        if need_acs and g1 is not None:
            acs = sequence_affines(g1, g2, m.x1, m.x2, options)
            result.refined_acs &= acs.refined
        elif need_acs:   # points only: the neighbour fits (the only methods left need no more)
            acs = neighbour_acs(m.x1, m.x2, options)
        refined = acs is not None and g1 is not None
        truth = m.labels
        n_true = int(len(np.unique(truth[truth > 0])))
        inl = truth > 0
        result.sequences.append({
            "sequence": seq.name, "n": len(m), "n_outliers": int(np.sum(~inl)),
            "n_planes_true": n_true,
            "ac_seconds": None if acs is None else acs.seconds,
            "ac_valid_inliers": float(np.mean(acs.valid[inl])) if refined else None,
            "ac_valid_outliers": None if not refined or inl.all()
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


def _methods_for_images(methods, table, seqs, explicit: bool):
    """(methods, skipped) given the sequences with points only.

    A method with refined ACs needs the images. When a sequence has none
    (:attr:`~hafpipe.datasets.adelaide.AdelaideSequence.has_images`), such
    methods are left out of the default list (``skipped``: method → reason);
    asked for by name, they are an error.
    """
    bare = [s.name for s in seqs if not s.has_images]
    need = [m for m in methods if table[m].acs == "refined"]
    if not bare or not need:
        return methods, {}
    from ..datasets.adelaide import IMAGE_NAMES

    names = ", ".join(f"{a}.* / {b}.*" for a, b in IMAGE_NAMES)
    where = (f"{', '.join(bare)} {'has' if len(bare) == 1 else 'have'} no images "
             f"(looked for {names}, and img1/img2 in the .mat)")
    rest = [m for m in methods if m not in need]
    if explicit:
        raise InputError(f"{where}; the methods {', '.join(need)} compute their ACs from the "
                         f"images: choose among {', '.join(rest) or 'the methods without refined ACs'}")
    log.warning("%s: leaving out %s (their ACs need the images)", where, ", ".join(need))
    return rest, {m: f"needs the images for its ACs; {where}" for m in need}


def command_line(directory, out_dir, methods, config: AdelaideConfig, sequences,
                 json_path) -> str:
    """The ``hafpipe eval adelaide`` command equivalent to the parameters."""
    d, options = AdelaideOptions(), config.options
    parts = ["hafpipe eval adelaide", str(directory), "--out", str(out_dir)]
    if methods:
        parts += ["--methods", ",".join(methods)]
    parts += ["--seeds", str(config.seeds), "--repeats", str(config.repeats)]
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


def run(directory, out_dir="docs/results", methods=None,
        config: AdelaideConfig = AdelaideConfig(), sequences=None, json_path=None,
        progress=None) -> dict:
    """Evaluate and write ``adelaide.md``, ``adelaide.csv`` and the JSON.

    Parameters
    ----------
    directory : the AdelaideRMF folder.
    out_dir : output folder.
    methods, config, progress : see :func:`evaluate`.
    sequences : optional subset of sequence names.
    json_path : where the JSON goes (default ``<out_dir>/adelaide.json``).

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    from ..datasets.adelaide import find_sequences

    cmd = command_line(directory, out_dir, methods, config, sequences, json_path)
    result = evaluate(find_sequences(directory, sequences), methods, config, command=cmd,
                      progress=progress)
    return report.write_report(out_dir, "adelaide", markdown(result),
                               adelaide_report.csv_rows(result), json_summary(result),
                               json_path)
