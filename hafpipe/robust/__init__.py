"""Robust estimation: generic batched LO-RANSAC and sequential multi-plane RANSAC.

* :func:`ransac` — generic over the small :class:`Estimator` protocol, with
  MSAC or MAGSAC++ scoring (:mod:`hafpipe.robust.loss`);
* :class:`HomographyEstimator`, :func:`ransac_homography` — plane homographies
  from points / affine correspondences with any solver of
  :data:`hafpipe.solvers.SOLVERS`;
* :func:`segment_planes` — sequential RANSAC around the same :func:`ransac`.
"""
from .ransac import (Estimator, HomographyEstimator, RansacResult, ransac,
                     ransac_homography, required_iterations)
from .sequential import Plane, SegmentationResult, segment_planes

__all__ = ["Estimator", "HomographyEstimator", "RansacResult", "ransac",
           "ransac_homography", "required_iterations", "Plane", "SegmentationResult",
           "segment_planes"]
