"""``hafpipe bench affine`` — accuracy of each AC source, and its effect on H.

Three questions on real and rendered image pairs with a known plane
homography:

1. **How accurate is each source of affine correspondences (ACs)?** The
   relative error ``‖A − J‖_F / ‖J‖_F`` against the true Jacobian
   ``J = affine_from_homography(H, x1)`` of the match's true plane
   (:func:`hafpipe.metrics.relative_affine_error`), median and 90th
   percentile over the *correct* matches: those whose transfer error under the true H is below
   :data:`CORRECT_PX`. Sources (:data:`SOURCES`):

   * ``asift`` — ASIFT's local affine frames (:mod:`hafpipe.features.asift`);
   * ``delaunay/3pt`` — the paper's (section 4.2): Delaunay triangles of the
     true plane's correct matches, the 3PT homography of each triangle with
     the true F, its affine at each vertex, averaged per point
     (:func:`hafpipe.features.delaunay.delaunay_affines`,
     :func:`~hafpipe.features.delaunay.mean_per_point`). Where F is not
     defined (graf and homogr are single-plane pairs: every
     ``[e2]× H`` is a valid F and picking one would feed the answer in)
     ``delaunay/affine`` replaces it: each triangle's own affine map, fitted
     exactly to its 3 vertices (:func:`triangle_affines`), averaged per point.
     Dense ASIFT matches make tiny triangles, whose affines magnify the
     point noise; the accuracy table therefore also shows the same source on
     the correct matches thinned to one per :data:`DELAUNAY_GRID_PX` cell
     (``… px grid``; accuracy only, it has ACs at few points);
   * ``refined`` — photometric refinement of the ASIFT AC
     (:func:`hafpipe.features.refine_affine.refine_affines`, the ``affine``
     section's patch radius and NCC threshold); only accepted ACs count, and
     the share accepted is reported;
   * ``refined+epi`` — the refined ACs made consistent with the true F
     (:func:`hafpipe.features.epipolar.correct_affines`), where F is known.
     The correction moves the points too: J is evaluated at the corrected x1.

2. **What does that do to the homographies?** Per true plane, every method
   runs on the same points: the plane's correct matches that have an AC
   from every source (so that no source gets a different point set).
   Methods: OpenCV ``RANSAC`` and ``USAC_MAGSAC``, 3PT-RANSAC (where F is
   known), and HA-RSC / HAF-RSC with each AC source: the entries
   :data:`METHODS` of the method registry (:mod:`hafpipe.methods`), each
   run through its ``estimate()`` with the ``estimate`` section
   (:func:`~hafpipe.bench.affine_measure.plane_methods`; Delaunay ACs are
   marked as derived from the points; refined ACs bring their
   refined x2, epipolar-corrected ones their corrected x1 and x2; HAF only
   where F is known). Two settings: ``all`` correct matches, and ``sparse``
   — :data:`SPARSE_POINTS` of them drawn at random, :data:`SPARSE_DRAWS`
   seeded draws, median error over draws (a failed estimate counts as
   infinite; the CSV also has the mean of the successful ones) — where few
   points must be helped by the affines. Errors (px), per data set:

   * homogr: mean transfer error ‖H(x_A) − x_B‖ on the annotated
     validation points (label 1 rows of ``_pts.txt``, A = image 1);
   * data_samples, graf: mean ‖H(x1) − H_true(x1)‖ over the plane's points
     used for the fit;
   * Model House: RMS ‖H(c1) − c2‖ over the plane's ground-truth corner
     matches (``nview-corners``), whose own noise (0.3–0.5 px) is a floor:
     the true H's RMS on them is reported as method ``true H``.

3. **How fast is the refinement?** ms per AC (wall and CPU) of the batched
   LK refinement of each pair's correct matches and of per-patch ECC on a
   subset, timed with :mod:`hafpipe.bench.affine_speed`'s helper.

Ground truth per data set: see :mod:`hafpipe.bench.affine_pairs`; the
measurements on one pair are in :mod:`hafpipe.bench.affine_measure`, the
report in :mod:`hafpipe.bench.affine_report`.
"""
from __future__ import annotations

import datetime as _dt
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..config import load_config
from ..io.atomic import write_text_atomic
from ..progress import counted
from ..report import code_state, load_summary
from .affine_measure import (ACCURACY_SOURCES, CORRECT_PX, DELAUNAY_GRID_PX, ECC_TIMING_ACS,
                             METHODS, MIN_PLANE_POINTS, SOURCES, SPARSE_DRAWS, SPARSE_POINTS,
                             PairResult, SourceACs, evaluate_pair, plane_methods,
                             triangle_affines)
from .affine_pairs import DATASETS, Pair, TruePlane, cached_matches, default_data_root, load_pairs
from .affine_report import CSV_FIELDS, render_csv, render_markdown, summary_accuracy
from .common import PROJECT_ROOT

__all__ = [
    "DATASETS", "SOURCES", "ACCURACY_SOURCES", "CORRECT_PX", "DELAUNAY_GRID_PX",
    "ECC_TIMING_ACS", "MIN_PLANE_POINTS", "SPARSE_DRAWS", "SPARSE_POINTS", "CSV_FIELDS",
    "TruePlane", "Pair", "PairResult", "SourceACs", "triangle_affines",
    "METHODS", "plane_methods", "default_data_root", "load_pairs", "cached_matches", "evaluate_pair",
    "summary_accuracy", "render_markdown", "render_csv", "AffineResult", "evaluate",
    "run_bench",
]


@dataclass
class AffineResult:
    """What :func:`evaluate` measured: one :class:`PairResult` per pair, and notes."""

    pairs: list[PairResult]
    notes: list[str] = field(default_factory=list)


def evaluate(pairs, cfg: dict, cache_dir=None, sparse_points=SPARSE_POINTS,
             sparse_draws=SPARSE_DRAWS, seed=0, ecc_n=ECC_TIMING_ACS, log_fn=None,
             notes=(), methods=METHODS) -> AffineResult:
    """Every measurement of :func:`evaluate_pair` on each pair.

    Parameters
    ----------
    pairs : list of Pair (:func:`load_pairs`).
    cfg : resolved configuration (:func:`hafpipe.config.load_config`).
    cache_dir, sparse_points, sparse_draws, seed, ecc_n, log_fn, methods : see
        :func:`evaluate_pair`; a ``log_fn`` with a ``step`` method
        (:class:`hafpipe.progress.Progress`) also hears
        ``step(done, len(pairs), "pairs", "pair")``.
    notes : notes so far (e.g. of :func:`load_pairs`); the pairs' are appended.
    """
    result = AffineResult([], list(notes))
    for p in counted(pairs, log_fn, "pairs", "pair"):
        res = evaluate_pair(p, cfg, cache_dir, sparse_points, sparse_draws, seed, ecc_n, log_fn,
                            methods)
        result.notes.extend(res.notes)
        result.pairs.append(res)
    return result


def run_bench(datasets=DATASETS, out_dir: Path | None = Path("docs/bench"), preset=None,
              overrides=(), cache_dir: Path | None = None, data_root=None, data_samples=None,
              sparse_points=SPARSE_POINTS, sparse_draws=SPARSE_DRAWS, seed=0,
              ecc_n=ECC_TIMING_ACS, command="hafpipe bench affine", log_fn=None,
              methods=METHODS):
    """Run the benchmark and write ``affine.md`` and ``affine.csv``.

    Parameters
    ----------
    datasets : names from :data:`DATASETS`.
    out_dir : output folder (None = write nothing).
    preset, overrides : configuration (:func:`hafpipe.config.load_config`).
    cache_dir : match cache folder (None = no cache).
    data_root, data_samples : see :func:`load_pairs`.
    sparse_points, sparse_draws, seed, ecc_n : see :func:`evaluate_pair`.
    command : the command line recorded in the report.
    log_fn : callable taking a progress line, or None.
    methods : registry methods of the homography part (:func:`plane_methods`).

    Returns
    -------
    results : list of PairResult; markdown : str; csv : str.
    """
    t0 = time.perf_counter()
    started = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    machine = f"{load_summary()}  \nCode: {code_state(PROJECT_ROOT)}"
    cfg = load_config(preset, list(overrides))
    notes: list[str] = []
    pairs = load_pairs(datasets, data_root, data_samples, notes)
    result = evaluate(pairs, cfg, cache_dir, sparse_points, sparse_draws, seed, ecc_n, log_fn,
                      notes, methods)
    md = render_markdown(result.pairs, command, result.notes, started, time.perf_counter() - t0,
                         machine, sparse_points, methods)
    text = render_csv(result.pairs)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out_dir / "affine.md", md)
        write_text_atomic(out_dir / "affine.csv", text)
    return result.pairs, md, text
