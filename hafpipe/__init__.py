"""hafpipe — planes of a scene from two images via local affine correspondences.

Public API::

    estimate_homography(x1, x2, affines=None, F=None, method="ha", ...)
    ransac_homography(x1, x2, affines=None, F=None, method="ha", ...)
        → RansacResult (.H, .inliers, .covariance: HomographyCovariance)
    homography_covariance(H, x1, x2, ...): the covariance of a given H
    normal_covariance(H, cov, K1, K2, R, t): the normal's, from it
    hafpipe.methods: the method registry (parse_method, REGISTRY, register)
    affine_from_homography(H, x1)

Conventions: x2 ≃ H x1; ``affines[i, r, c] = ∂x2_r/∂x1_c``; x2ᵀ F x1 = 0.
"""
from .errors import DegenerateConfigurationError, EstimationError, HafpipeError, InputError
from .solvers.problem import estimate_homography
from .geometry import affine_from_homography
from .types import AffineCorrespondences
from .robust.homography import ransac_homography
from .robust.ransac import RansacResult
from .solvers.covariance import HomographyCovariance, homography_covariance
from .geometry.normals import normal_covariance

__version__ = "0.1.0"

__all__ = [
    "estimate_homography", "affine_from_homography", "AffineCorrespondences",
    "HafpipeError", "InputError", "DegenerateConfigurationError", "EstimationError",
    "ransac_homography", "RansacResult", "HomographyCovariance", "homography_covariance",
    "normal_covariance",
]
