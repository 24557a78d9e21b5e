"""Matching two feature sets: FLANN k-NN, a spatially aware ratio test, de-duplication.

Lowe's ratio test against the nearest *spatially distinct* rival (repeats of
a point across simulated views are not rivals), an optional mutual check,
then the greedy de-duplication of the point pairs repeated across views (the
best ratio is kept). Each match's local affine is ``A = F2 · F1⁻¹`` of its
keypoints' frames.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..threads import threads
from ..types import AffineCorrespondences
from .match_config import MatchConfig, _as_config

if TYPE_CHECKING:
    from .asift import Features

__all__ = ["MatchTable", "dedup_matches", "match_features"]

_FLANN_KDTREE = 1  # cvflann::FLANN_INDEX_KDTREE


@dataclass(frozen=True)
class MatchTable:
    """Putative affine correspondences between two images, as the matcher found them.

    The matcher's full record (descriptor distances, views, keypoint
    indices); the match stage keeps x1, x2, A, ratio and size1 of it in a
    :class:`hafpipe.io.runfiles.MatchSet`, and a user's match file is read
    as a :class:`hafpipe.io.matches.Matches` (points and labels only).

    Attributes
    ----------
    x1, x2 : (N, 2) float64 — matched points in image 1 and image 2 (pixels).
    A : (N, 2, 2) float64 — local affine transformation ``F2 · F1⁻¹`` of each
        match, an estimate of the Jacobian of x1 → x2 (``A[i, r, c] =
        ∂x2_r/∂x1_c``).
    ratio : (N,) float64 — Lowe ratio d1/d2 (smaller is more distinctive).
    distance : (N,) float64 — L2 descriptor distance of the match.
    view1, view2 : (N,) int32 — simulated view of each keypoint (0 = the
        image itself; always 0 for plain SIFT).
    size1, size2 : (N,) float64 — keypoint diameter in the original image,
        area-equivalent (2·√|det F|).
    repeats : (N,) int64 — how many candidate matches (simulated-view pairs)
        were merged into this one by the de-duplication. A quality cue: on a
        synthetic warp the median AC error was 0.20 for repeats = 1 and 0.12
        for repeats ≥ 3.
    idx1, idx2 : (N,) int64 — indices into the :class:`Features` matched.

    Rows are sorted by ratio (best first).
    """

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    ratio: np.ndarray
    distance: np.ndarray
    view1: np.ndarray
    view2: np.ndarray
    size1: np.ndarray
    size2: np.ndarray
    repeats: np.ndarray
    idx1: np.ndarray
    idx2: np.ndarray

    def __post_init__(self):
        n = np.asarray(self.x1).shape[0] if np.ndim(self.x1) else -1
        shapes = {"x1": (n, 2), "x2": (n, 2), "A": (n, 2, 2)}
        for name in ("x1", "x2", "A"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != shapes[name]:
                raise InputError(f"MatchTable.{name} must have shape {shapes[name]}, "
                                 f"got {a.shape}")
            object.__setattr__(self, name, a)
        for name, dtype in (("ratio", np.float64), ("distance", np.float64),
                            ("view1", np.int32), ("view2", np.int32),
                            ("size1", np.float64), ("size2", np.float64),
                            ("repeats", np.int64), ("idx1", np.int64), ("idx2", np.int64)):
            a = np.asarray(getattr(self, name)).astype(dtype, copy=False)
            if a.shape != (n,):
                raise InputError(f"MatchTable.{name} must have shape ({n},), got {a.shape}")
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return self.x1.shape[0]

    @classmethod
    def empty(cls) -> "MatchTable":
        """No matches (N = 0), with every field of the right shape and dtype."""
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)),
                   z, z, z, z, z, z, z, z, z)

    def subset(self, idx) -> "MatchTable":
        """Matches selected by an index array or boolean mask."""
        return MatchTable(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def correspondences(self) -> AffineCorrespondences:
        """As the solvers' container (x1, x2, A)."""
        return AffineCorrespondences(self.x1, self.x2, self.A)


def _flann_knn(train: np.ndarray, query: np.ndarray, k: int, cfg: MatchConfig):
    """k nearest neighbours of each query row among the train rows (FLANN KD-forest).

    Returns (indices (M, k) int64, distances (M, k) float64 L2), sorted by
    distance. ``k`` is clipped to the number of train rows.
    """
    k = min(k, train.shape[0])
    cv2.setRNGSeed(int(cfg.seed))  # the forest's random split dimensions
    index = cv2.flann_Index(train, dict(algorithm=_FLANN_KDTREE, trees=int(cfg.flann_trees)))
    idx, d2 = _knn_search(index, query, k, int(cfg.flann_checks))
    idx = idx.astype(np.int64)
    d = np.sqrt(np.maximum(d2.astype(np.float64), 0.0))  # FLANN's L2 is squared
    # FLANN marks missing neighbours with −1 (tiny train sets): treat as infinitely far.
    bad = idx < 0
    if bad.any():
        idx[bad] = 0
        d[bad] = np.inf
    order = np.argsort(d, axis=1, kind="stable")
    return np.take_along_axis(idx, order, 1), np.take_along_axis(d, order, 1)


#: Fewest queries of one FLANN search task (smaller sets are searched in one call).
_QUERIES_PER_TASK = 4096


def _knn_search(index, query: np.ndarray, k: int, checks: int):
    """``index.knnSearch`` of the query rows, in blocks on a thread pool.

    OpenCV's FLANN searches on one thread and releases the GIL, and each
    query's search is independent of the others: the blocks, searched on
    :func:`hafpipe.threads.threads` threads and joined in order, give the
    same neighbours and distances as one call (tested).
    """
    workers = min(threads(), -(-query.shape[0] // _QUERIES_PER_TASK))
    if workers <= 1:
        return index.knnSearch(query, k, params=dict(checks=checks))
    blocks = np.array_split(np.arange(query.shape[0]), 4 * workers)

    def search(rows):
        return index.knnSearch(query[rows[0]:rows[-1] + 1], k, params=dict(checks=checks))

    with ThreadPoolExecutor(workers, thread_name_prefix="hafpipe-flann") as pool:
        parts = list(pool.map(search, blocks))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _ratio_test(idx: np.ndarray, d: np.ndarray, xy_train: np.ndarray,
                radius: float) -> np.ndarray:
    """Lowe ratio d1/d2 with a spatially distinct second neighbour.

    ``d2`` is the distance of the first neighbour (after the best) lying more
    than ``radius`` pixels from the best one in the train image; when none of
    the k neighbours does, the k-th distance is used (a lower bound on the
    true d2, so the ratio errs on the side of rejection).
    """
    m, k = idx.shape
    if k < 2:
        return np.full(m, np.inf)
    far = np.linalg.norm(xy_train[idx[:, 1:]] - xy_train[idx[:, :1]], axis=-1) > radius
    first = np.where(far.any(axis=1), far.argmax(axis=1) + 1, k - 1)
    d2 = d[np.arange(m), first]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = d[:, 0] / d2  # d2 = inf (no rival at all) gives 0
    r[np.isnan(r)] = 1.0  # 0/0: two identical descriptors at different places
    return r


def dedup_matches(x1: np.ndarray, x2: np.ndarray, rank: np.ndarray,
                  radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy suppression of repeated point pairs.

    Visits the matches by increasing ``rank`` (ties broken by index) and keeps
    one unless a kept match lies within ``radius`` of it in image 1 *and* in
    image 2. Afterwards no two kept matches are within ``radius`` in both
    images.

    Parameters
    ----------
    x1, x2 : (N, 2) matched points.
    rank : (N,) — smaller is better (e.g. the ratio).
    radius : pixels; 0 removes only exact repeats.

    Returns
    -------
    keep : (N,) bool mask.
    repeats : (N,) int — for a kept match, 1 + the number of matches it
        suppressed (how many simulated-view pairs found it); 0 for the others.
    """
    n = x1.shape[0]
    keep = np.ones(n, dtype=bool)
    repeats = np.ones(n, dtype=np.int64)
    if n < 2:
        return keep, repeats
    # Candidates: all four coordinates within the radius (L∞ box in 4-D), then
    # the exact test — Euclidean distance within the radius in each image.
    pairs = cKDTree(np.hstack([x1, x2])).query_pairs(radius, p=np.inf,
                                                     output_type="ndarray")
    if pairs.shape[0] == 0:
        return keep, repeats
    i, j = pairs[:, 0], pairs[:, 1]
    close = (np.linalg.norm(x1[i] - x1[j], axis=1) <= radius) & \
            (np.linalg.norm(x2[i] - x2[j], axis=1) <= radius)
    i, j = i[close], j[close]
    if i.size == 0:
        return keep, repeats
    order = np.lexsort((np.arange(n), rank))
    pos = np.empty(n, np.int64)
    pos[order] = np.arange(n)
    # Orient each pair better → worse, then visit in rank order.
    better = np.where(pos[i] < pos[j], i, j)
    worse = np.where(pos[i] < pos[j], j, i)
    s = np.argsort(pos[better], kind="stable")
    better, worse = better[s], worse[s]
    starts = np.searchsorted(pos[better], np.arange(n))
    ends = np.searchsorted(pos[better], np.arange(n), side="right")
    for p in np.flatnonzero(ends > starts):  # matches with a worse neighbour
        b = order[p]
        if keep[b]:
            w = worse[starts[p]:ends[p]]
            repeats[b] += np.count_nonzero(keep[w])
            keep[w] = False
    repeats[~keep] = 0
    return keep, repeats


def match_features(features1: Features, features2: Features, config=None) -> MatchTable:
    """Match two feature sets: FLANN + ratio test, optional mutual check, dedup.

    Parameters
    ----------
    features1, features2 : from :func:`detect`.
    config : :class:`MatchConfig`, a mapping of its options, or None.

    Returns
    -------
    MatchTable sorted by ratio; empty when image 1 has no keypoint, image 2
    fewer than two (no ratio test), or nothing passes the tests.
    """
    cfg = _as_config(config)
    f1, f2 = features1, features2
    if len(f1) < 1 or len(f2) < 2:
        return MatchTable.empty()
    idx, d = _flann_knn(f2.descriptors, f1.descriptors, cfg.ratio_neighbours, cfg)
    ratio = _ratio_test(idx, d, f2.xy, cfg.same_point_radius)
    i1 = np.flatnonzero(ratio < cfg.ratio)
    i2 = idx[i1, 0]
    if cfg.mutual and i1.size:
        # Best match of each candidate image-2 keypoint, back in image 1: it
        # must be (a view of) the same image-1 point.
        back, _ = _flann_knn(f1.descriptors, f2.descriptors[i2], 1, cfg)
        ok = np.linalg.norm(f1.xy[back[:, 0]] - f1.xy[i1], axis=1) <= cfg.same_point_radius
        i1, i2 = i1[ok], i2[ok]
    if i1.size == 0:
        return MatchTable.empty()
    r, dist = ratio[i1], d[i1, 0]
    keep, repeats = dedup_matches(f1.xy[i1], f2.xy[i2], np.lexsort((dist, r)).argsort(),
                                  cfg.dedup_radius)
    i1, i2, r, dist, repeats = i1[keep], i2[keep], r[keep], dist[keep], repeats[keep]
    order = np.lexsort((dist, r))
    i1, i2, r, dist, repeats = i1[order], i2[order], r[order], dist[order], repeats[order]
    # Both frames map the same canonical patch into their image: x1 = F1 u,
    # x2 = F2 u (locally), hence ∂x2/∂x1 = F2 F1⁻¹.
    A = f2.frames[i2] @ np.linalg.inv(f1.frames[i1])
    return MatchTable(x1=f1.xy[i1], x2=f2.xy[i2], A=A, ratio=r, distance=dist,
                      view1=f1.view[i1], view2=f2.view[i2],
                      size1=f1.scale[i1], size2=f2.scale[i2],
                      repeats=repeats, idx1=i1, idx2=i2)
