"""Geometry of two views: the conventions, cameras and surface normals.

:mod:`~hafpipe.geometry.twoview`
    homographies, affines as their Jacobians, F, epipoles, normalization,
    triangulation — the conventions every other module uses (re-exported
    here: ``from hafpipe.geometry import transfer_error``).
:mod:`~hafpipe.geometry.cameras`
    calibrated cameras: K, R, t, relative pose, F from cameras, optimal
    triangulation.
:mod:`~hafpipe.geometry.normals`
    surface normals from affine correspondences and from H.
"""
from .twoview import (Normalization, affine_from_homography, apply_homography, epipole2,
                      fundamental_from_pose, homogeneous, homography_from_plane,
                      normalize_homography, optimal_correction, plane_compatible_basis, rank2,
                      sampson_error, similarity_normalization, skew, transfer_error, triangulate)

__all__ = [
    "Normalization", "affine_from_homography", "apply_homography", "epipole2",
    "fundamental_from_pose", "homogeneous", "homography_from_plane", "normalize_homography",
    "optimal_correction", "plane_compatible_basis", "rank2", "sampson_error",
    "similarity_normalization", "skew", "transfer_error", "triangulate",
]
