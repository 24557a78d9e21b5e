"""The segmentation methods of ``hafpipe eval adelaide`` (see
:mod:`hafpipe.eval.adelaide` for the protocol): their settings
(:class:`AdelaideOptions`), the ACs of the given points
(:func:`sequence_affines`), the method table (:func:`methods`, built from
the method registry) and
:func:`segment`, the one place a method name becomes a segmentation."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..robust.merge import merge_interleaved, reassign_and_refit

__all__ = ["AdelaideOptions", "SegmentationMethod", "DESCRIPTIONS", "methods", "DEFAULT_METHOD",
           "SequenceACs", "sequence_affines", "neighbour_acs", "Segmentation", "segment"]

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
    merge_label_cost : float — a pair also merges when one H explains it at
        a cost below this × ``min_support`` outliers more
        (:func:`hafpipe.robust.merge.merge_cost`; 0: off); the pipeline's
        ``segment.merge_label_cost``.
    mixing_neighbours : int — k of the k-NN graph of the mixing index.
    neighbour_k : int — neighbours of the local affine fits.
    refine_patch_radius : float — px, patch half-size of the refinement.
    refine_min_ncc : float — NCC an AC needs to be accepted.
    spatial_weight : float — λ of the spatial (Potts) relabelling, step 4
        (0: off); the pipeline's ``segment.spatial_weight``.
    spatial_neighbours : int — k of its joint (x1, x2) k-NN graph (and of
        the coherence rule).
    min_coherence : float — share of a found plane's inliers its largest
        connected part must hold (0: off); ``segment.min_coherence``.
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
    merge_label_cost: float = 1.0
    mixing_neighbours: int = 6
    neighbour_k: int = 8
    refine_patch_radius: float = 15.0
    refine_min_ncc: float = 0.8
    spatial_weight: float = 0.06
    spatial_neighbours: int = 16
    min_coherence: float = 0.5

    def __post_init__(self):
        for name in ("find_threshold", "assign_threshold", "refine_patch_radius"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number, got {v!r}")
        for name in ("min_support", "max_planes", "max_iterations", "reassign_iterations",
                     "mixing_neighbours", "neighbour_k", "spatial_neighbours"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
        if self.min_support < 4:
            raise InputError(f"min_support must be at least 4, got {self.min_support}")
        if not 0.0 <= self.merge_max_lost < 1.0:
            raise InputError(f"merge_max_lost must be in [0, 1), got {self.merge_max_lost}")
        if not self.merge_min_mixing >= 0.0:
            raise InputError(f"merge_min_mixing must be ≥ 0, got {self.merge_min_mixing}")
        if not (math.isfinite(self.merge_label_cost) and self.merge_label_cost >= 0.0):
            raise InputError(f"merge_label_cost must be ≥ 0, got {self.merge_label_cost}")
        if not (math.isfinite(self.spatial_weight) and self.spatial_weight >= 0.0):
            raise InputError(f"spatial_weight must be ≥ 0, got {self.spatial_weight}")
        if not 0.0 <= self.min_coherence <= 1.0:
            raise InputError(f"min_coherence must be in [0, 1], got {self.min_coherence}")


@dataclass(frozen=True)
class SegmentationMethod:
    """One segmentation method of the evaluation.

    Attributes
    ----------
    solver : the registered method (:mod:`hafpipe.methods`) whose solver is
        the minimal solver of the sequential RANSAC.
    acs : "refined" | "neighbour" | None — which ACs feed an AC solver.
    post : bool — run the reassignment and merging (steps 2–3).
    description : str — for the report.
    """

    solver: str
    acs: str | None
    post: bool
    description: str


#: Descriptions of the built-in variants (the report's and the JSON's text).
DESCRIPTIONS = {
    "ha": "HA (2 refined ACs) sequential RANSAC + reassignment + interleaved merging",
    "dlt": "4-point DLT sequential RANSAC + the same reassignment and merging",
    "dlt-plain": "4-point DLT sequential RANSAC alone (the textbook baseline)",
    "ha-plain": "HA (refined ACs) sequential RANSAC alone (ablation)",
    "ha-neighbour": "as ha, but ACs from neighbour fits only (ablation, no images; "
                    "affine σ × 3 as for derived ACs)",
}

DEFAULT_METHOD = "ha"


def methods() -> dict[str, SegmentationMethod]:
    """The segmentation variants (``--methods`` choices), the default first.

    From every registered method with a hafpipe solver that needs no F, no
    calibration and no images (:mod:`hafpipe.methods`; the data have points
    only): ``NAME`` (sequential RANSAC, with the refined ACs for an AC
    solver, + reassignment and merging), ``NAME-plain`` (sequential RANSAC
    alone) and, for an AC solver, ``NAME-neighbour`` (all steps, ACs from
    neighbour fits: no image information).
    """
    from ..methods import REGISTRY

    table = {}
    for m in REGISTRY.values():
        if m.solver is None or m.needs_F or m.needs_calibration or m.needs_images:
            continue
        acs = "refined" if m.needs_acs else None
        generic = f"{m.name}: {m.summary}; sequential RANSAC"
        table[m.name] = SegmentationMethod(
            m.name, acs, True,
            DESCRIPTIONS.get(m.name, f"{generic} + reassignment + interleaved merging"))
        table[f"{m.name}-plain"] = SegmentationMethod(
            m.name, acs, False, DESCRIPTIONS.get(f"{m.name}-plain", f"{generic} alone"))
        if m.needs_acs:
            table[f"{m.name}-neighbour"] = SegmentationMethod(
                m.name, "neighbour", True,
                DESCRIPTIONS.get(f"{m.name}-neighbour",
                                 f"as {m.name}, but ACs from neighbour fits only"))
    order = [DEFAULT_METHOD] if DEFAULT_METHOD in table else []
    return {k: table[k] for k in order + [k for k in table if k not in order]}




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


def neighbour_acs(x1, x2, options: AdelaideOptions = AdelaideOptions()) -> SequenceACs:
    """The ACs of a sequence without images: the neighbour fits only.

    The refined source is empty (``valid`` all False, ``refined`` False), so
    only the ``*-neighbour`` methods have ACs to use.
    """
    from ..features.delaunay import neighbour_affines

    t0 = time.perf_counter()
    x1 = np.asarray(x1, np.float64)
    n = len(x1)
    A_nb = neighbour_affines(x1, np.asarray(x2, np.float64), options.neighbour_k)
    nb_ok = np.all(np.isfinite(A_nb), axis=(1, 2))
    A_nb = np.where(nb_ok[:, None, None], A_nb, np.broadcast_to(np.eye(2), (n, 2, 2)))
    return SequenceACs(A=A_nb.copy(), valid=np.zeros(n, bool), ncc=np.full(n, np.nan),
                       A_neighbour=A_nb, neighbour_ok=nb_ok, refined=False,
                       seconds=time.perf_counter() - t0)


# --------------------------------------------------------------------------
# segmentation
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
        """Number of planes found (rows of ``homographies``)."""
        return int(self.homographies.shape[0])


def segment(x1, x2, acs: SequenceACs | None, method: str = DEFAULT_METHOD,
            options: AdelaideOptions = AdelaideOptions(), seed: int = 0) -> Segmentation:
    """Segment correspondences into planes with one method of :func:`methods`.

    Parameters
    ----------
    x1, x2 : (N, 2) correspondences.
    acs : :class:`SequenceACs` (needed by the AC methods).
    method : a key of :func:`methods`.
    options : :class:`AdelaideOptions`.
    seed : seed of the sequential RANSAC.

    Returns
    -------
    Segmentation
    """
    from ..methods import DERIVED_AFFINE_SIGMA_SCALE, get_method
    from ..robust.sequential import segment_planes

    table = methods()
    try:
        spec = table[method]
    except KeyError:
        raise InputError(f"unknown method {method!r} (known: {', '.join(table)})") from None
    solver = get_method(spec.solver)
    x1 = np.asarray(x1, np.float64)
    x2 = np.asarray(x2, np.float64)
    kw = {}
    if solver.needs_acs:
        if acs is None:
            raise InputError(f"method {method!r} needs ACs")
        A, w = acs.for_source(spec.acs)
        kw = dict(affines=A, affine_weights=w)
        if spec.acs == "neighbour":
            # Derived from the points: inflate their estimated σ as for the
            # pipeline's Delaunay ACs (see hafpipe.solvers.problem, "affine_sigma_scale").
            kw["affine_sigma_scale"] = DERIVED_AFFINE_SIGMA_SCALE
    t0 = time.perf_counter()
    res = segment_planes(x1, x2, method=solver.solver, threshold=options.find_threshold,
                         min_support=options.min_support, max_planes=options.max_planes,
                         seed=seed, confidence=options.confidence,
                         max_iterations=options.max_iterations,
                         min_coherence=options.min_coherence,
                         neighbours=options.spatial_neighbours, **kw)
    Hs = [p.H for p in res.planes]
    labels = np.asarray(res.labels)
    if spec.post and Hs:
        Hs, labels = reassign_and_refit(x1, x2, Hs, options.assign_threshold,
                                        options.min_support, options.reassign_iterations)
        Hs, labels = merge_interleaved(
            x1, x2, Hs, labels, options.assign_threshold, options.min_support,
            max_lost=options.merge_max_lost, min_mixing=options.merge_min_mixing,
            neighbours=options.mixing_neighbours, reassign_rounds=options.reassign_iterations)
        if options.spatial_weight > 0 and len(Hs) > 1:
            from ..robust.merge import spatial_reassign
            from ..robust.spatial import neighbourhood_graph

            G = neighbourhood_graph(x1, x2, options.spatial_neighbours)
            Hs, labels = spatial_reassign(x1, x2, Hs, labels, options.assign_threshold,
                                          options.min_support, G, options.spatial_weight,
                                          scale=options.find_threshold,
                                          label_cost=options.merge_label_cost)
    seconds = time.perf_counter() - t0
    H = np.array(Hs, np.float64).reshape(-1, 3, 3)
    return Segmentation(labels=np.asarray(labels, np.int64), homographies=H,
                        n_found_by_ransac=len(res.planes), seconds=seconds)
