"""Feature detection and matching, and the affines that come with the matches.

* ASIFT/SIFT matches carrying local affines: :mod:`.asift` (detection,
  :func:`match`; the geometry of the simulated views and of the keypoint
  frames ``A = F2 · F1⁻¹``), :mod:`.match_config`, :mod:`.views`,
  :mod:`.matching`;
* :mod:`.delaunay` — Delaunay meshes and grid thinning of the matched points
  (the one home of both rules) and the affines derived from them;
* :mod:`.refine_affine` — photometric refinement of ACs (batched
  Lucas–Kanade in :mod:`.lk`, ECC in :mod:`.ecc`, patch sampling in
  :mod:`.patches`, options and result in :mod:`.refine_options`);
* :mod:`.epipolar` — epipolar consistency of ACs.
"""
from .asift import (METHODS, Features, MatchConfig, MatchTable, dedup_matches, detect,
                    keypoint_frames, match, match_features, view_offsets, view_params)

__all__ = [
    "METHODS", "Features", "MatchConfig", "MatchTable", "dedup_matches", "detect",
    "keypoint_frames", "match", "match_features", "view_offsets", "view_params",
]
