"""Feature detection and matching: ASIFT/SIFT matches carrying local affines.

See :mod:`hafpipe.features.asift` for the geometry of the simulated views and
of the keypoint frames (``A = F2 · F1⁻¹``).
"""
from .asift import (METHODS, Features, MatchConfig, Matches, dedup_matches, detect,
                    keypoint_frames, match, match_features, view_offsets, view_params)

__all__ = [
    "METHODS", "Features", "MatchConfig", "Matches", "dedup_matches", "detect",
    "keypoint_frames", "match", "match_features", "view_offsets", "view_params",
]
