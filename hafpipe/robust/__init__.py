"""Robust estimation: generic batched LO-RANSAC and sequential multi-plane RANSAC.

* :mod:`.ransac` — :func:`ransac`, generic over the small :class:`Estimator`
  protocol, with MSAC or MAGSAC++ scoring (:mod:`hafpipe.robust.loss`);
* :mod:`.homography` — :class:`HomographyEstimator`, :func:`ransac_homography`:
  plane homographies from points / affine correspondences with any solver of
  :data:`hafpipe.solvers.SOLVERS`;
* :mod:`.sequential` — :func:`segment_planes`, sequential RANSAC around the
  same :func:`ransac`;
* :mod:`.assign` — :func:`assign_nearest`, the one nearest-plane assignment
  of the segmentation and of :mod:`.merge` (reassignment and merging of planes).

Scoring defaults: ``ransac`` MSAC, ``ransac_homography`` MAGSAC++,
``segment_planes`` MSAC (each signature says so).
"""
from .assign import assign_nearest
from .homography import HomographyEstimator, default_min_inliers, ransac_homography
from .ransac import Estimator, RansacResult, ransac, required_iterations
from .sequential import Plane, SegmentationResult, segment_planes

__all__ = ["Estimator", "HomographyEstimator", "RansacResult", "ransac",
           "ransac_homography", "default_min_inliers", "required_iterations", "Plane",
           "SegmentationResult", "segment_planes", "assign_nearest"]
