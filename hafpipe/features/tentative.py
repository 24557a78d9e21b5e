"""Tentative correspondences of matching on demand: RootSIFT descriptors and
the MODS first-geometrically-inconsistent-neighbour rule.

* **RootSIFT** (Arandjelović, Zisserman, "Three things everyone should know
  to improve object retrieval", CVPR 2012): each SIFT descriptor L1-normalised
  and square-rooted, so that the Euclidean distance of two of them compares
  them as the Hellinger kernel does (``‖√a − √b‖² = 2 − 2 Σ √(aᵢbᵢ)`` for
  unit-L1 a, b). The result has unit L2 norm.
* **First geometrically inconsistent nearest neighbour** (FGINN; Mishkin,
  Matas, Perdoch, "MODS", CVIU 141, 2015, §3.2): the rival of Lowe's ratio
  test is the nearest descriptor whose keypoint lies farther than a few
  pixels (MODS: 10 px) from the nearest one's, since the repeats of one
  point across simulated views are no rivals. :func:`match_features`'s
  ratio test already takes its rival so (``same_point_radius`` among
  ``ratio_neighbours`` neighbours); the escalated levels of matching on
  demand use :data:`FGINN_RADIUS` and :data:`FGINN_NEIGHBOURS`, since with
  tilts up to 8 a point has more repeats than the four neighbours searched
  by default.

Measured on the seven EVD pairs (max_tilt 8, matches within 5 px of the H
of the verified correspondences, plain SIFT rule → RootSIFT + FGINN): adam
and face alike; cafe 57 → 76, cat 16 → 18, dum 104 → 127, fox 77 → 101,
with 20 % fewer tentative matches.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .matching import MatchTable, match_features

__all__ = ["FGINN_RADIUS", "FGINN_NEIGHBOURS", "rootsift", "with_rootsift", "match_fginn"]

#: Pixels (working image): a neighbour nearer than this to the nearest one's
#: keypoint is the same point, no rival (MODS's 10 px).
FGINN_RADIUS = 10.0

#: Neighbours searched for the first geometrically inconsistent one.
FGINN_NEIGHBOURS = 10


def rootsift(descriptors: np.ndarray) -> np.ndarray:
    """RootSIFT of (N, D) non-negative descriptors (float32, unit L2 rows;
    an all-zero row stays zero)."""
    d = np.asarray(descriptors, np.float64)
    s = np.abs(d).sum(axis=1, keepdims=True)
    d = np.sqrt(np.abs(d) / np.where(s > 0, s, 1.0))
    return np.ascontiguousarray(d, dtype=np.float32)


def with_rootsift(features):
    """The same :class:`~hafpipe.features.asift.Features` with RootSIFT descriptors."""
    return dataclasses.replace(features, descriptors=rootsift(features.descriptors))


def match_fginn(features1, features2, cfg, root: bool = True,
                radius: float = FGINN_RADIUS, neighbours: int = FGINN_NEIGHBOURS
                ) -> MatchTable:
    """:func:`~hafpipe.features.matching.match_features` with RootSIFT and the
    FGINN rival at ``radius`` px among ``neighbours`` neighbours (the other
    options, ratio included, are ``cfg``'s)."""
    f1, f2 = (with_rootsift(features1), with_rootsift(features2)) if root \
        else (features1, features2)
    cfg = dataclasses.replace(cfg, same_point_radius=float(radius),
                              ratio_neighbours=int(max(neighbours, cfg.ratio_neighbours)))
    return match_features(f1, f2, cfg)
