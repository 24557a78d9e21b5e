"""Options, status codes and result of :func:`hafpipe.features.refine_affine.refine_affines`."""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ..errors import InputError
from ..types import AffineCorrespondences

__all__ = ["RefineStatus", "RefineOptions", "RefinedACs", "METHOD_NAMES"]

#: Names of the refinement methods (:data:`hafpipe.features.refine_affine.METHODS`).
METHOD_NAMES = ("lk", "ecc")


class RefineStatus(IntEnum):
    """Why an AC was accepted or rejected (first failed check wins)."""

    ACCEPTED = 0
    OUT_OF_BOUNDS = 1      # a patch leaves image 1 or image 2
    LOW_TEXTURE = 2        # template's weaker gradient direction too flat (aperture problem)
    DEGENERATE = 3         # A not invertible / flipped, or the warp blew up
    NOT_CONVERGED = 4      # no convergence within max_iterations
    POINT_DRIFT = 5        # x2 moved more than max_shift pixels
    AFFINE_DRIFT = 6       # ‖A − A_initial‖_F / ‖A_initial‖_F > max_affine_change
    LOW_NCC = 7            # final normalized cross-correlation below min_ncc


@dataclass(frozen=True)
class RefineOptions:
    """Settings of :func:`hafpipe.features.refine_affine.refine_affines` (all thresholds live here).

    Attributes
    ----------
    method : {"lk", "ecc"}
        One of :data:`METHOD_NAMES`, a key of
        :data:`hafpipe.features.refine_affine.METHODS`. "lk" is the default: equally
        accurate and 3–4× faster per AC (``hafpipe bench affine-speed``).
    photometric : bool
        LK only: estimate a per-AC gain and bias (I2 ≈ g·I1 + b) jointly with
        the warp. ECC is invariant to them by construction.
    levels : int ≥ 1
        LK only: coarse-to-fine stages (1 = finest only). ECC runs on the
        finest stage (its own ``gaussFiltSize`` smoothing aside).
    max_samples : int
        Grid half-width R cap; R = min(max_samples, ceil(max radius)).
    min_samples : int
        Smallest grid half-width of a coarse stage.
    max_iterations, coarse_iterations : int
        Gauss–Newton iterations at the finest stage / at each coarse stage.
        For ECC, its iteration cap (ECC does not report how many it used:
        ``RefinedACs.iterations`` then holds the cap).
    tol : float
        Convergence: largest motion of the patch (centre + corners) caused by
        one update, in image-1 pixels.
    window_sigma : float or None
        Gaussian weighting of the patch, σ as a fraction of the radius
        (None = flat window).
    min_ncc : float
        Reject ACs whose final NCC is lower.
    max_shift : float
        Reject ACs whose x2 moved more than this (pixels of image 2).
    max_affine_change : float
        Reject ACs with ‖A − A_initial‖_F / ‖A_initial‖_F above this.
    min_texture : float
        Reject templates whose structure tensor's smaller eigenvalue, as an
        RMS gradient (intensity per pixel, images in [0, 1]), is below this.
    ecc_gauss_size : int
        ``gaussFiltSize`` of ``findTransformECC`` (odd, ≥ 1).
    block_size : int
        ACs processed together (memory ≈ block_size · 9 · (2R+1)² floats).
    """

    method: str = "lk"
    photometric: bool = True
    levels: int = 2
    max_samples: int = 15
    min_samples: int = 4
    max_iterations: int = 30
    coarse_iterations: int = 10
    tol: float = 0.01
    window_sigma: float | None = None
    min_ncc: float = 0.8
    max_shift: float = 3.0
    max_affine_change: float = 0.5
    min_texture: float = 2e-3
    ecc_gauss_size: int = 1
    block_size: int = 2048

    def __post_init__(self):
        if self.method not in METHOD_NAMES:
            raise InputError(f"method must be one of {sorted(METHOD_NAMES)}, "
                             f"got {self.method!r}")
        for name in ("levels", "max_samples", "min_samples", "max_iterations", "block_size"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if self.coarse_iterations < 0:
            raise InputError(f"coarse_iterations must be ≥ 0, got {self.coarse_iterations}")
        for name in ("tol", "max_shift", "max_affine_change"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.window_sigma is not None and not self.window_sigma > 0:
            raise InputError(f"window_sigma must be > 0 or None, got {self.window_sigma}")
        if self.ecc_gauss_size < 1 or self.ecc_gauss_size % 2 == 0:
            raise InputError(f"ecc_gauss_size must be odd and ≥ 1, got {self.ecc_gauss_size}")


@dataclass(frozen=True)
class RefinedACs:
    """Result of :func:`hafpipe.features.refine_affine.refine_affines`, one row per input AC.

    Rejected ACs are kept, with their reason in ``status``.

    Attributes
    ----------
    x1 : (N, 2) float64 — unchanged points of image 1.
    x2 : (N, 2) float64 — refined points of image 2 (the image of x1).
    A : (N, 2, 2) float64 — refined Jacobians ∂x2/∂x1.
    A_initial, x2_initial : the inputs.
    ncc : (N,) float64 — final normalized cross-correlation of the patches
        (NaN where never evaluated).
    converged : (N,) bool — the iteration met ``tol``.
    iterations : (N,) int — Gauss–Newton (or ECC) iterations, all stages.
    residual : (N,) float64 — RMS intensity residual after the best gain/bias.
    status : (N,) int — :class:`RefineStatus` codes.
    cov_A : (N, 4, 4) float64 — Gauss–Newton covariance of the row-major
        vec(A) = (a11, a12, a21, a22): σ² H⁻¹ propagated. Its shape is
        meaningful (e.g. for ``correct_affines(..., cov=cov_A)``); its scale
        is optimistic (measured 2–4× too small with image noise: neighbouring
        bilinear samples are correlated and the template is noisy too).
    cov_x2 : (N, 2, 2) float64 — same for x2, in pixels².
    method : str — the method used.

    Rows that were rejected keep their last estimate for diagnosis: select
    with :attr:`accepted` or :meth:`correspondences`.
    """

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    A_initial: np.ndarray
    x2_initial: np.ndarray
    ncc: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    cov_A: np.ndarray
    cov_x2: np.ndarray
    method: str

    def __len__(self) -> int:
        return self.x1.shape[0]

    @property
    def accepted(self) -> np.ndarray:
        """(N,) bool: passed every check."""
        return self.status == RefineStatus.ACCEPTED

    def correspondences(self, accepted_only: bool = True) -> AffineCorrespondences:
        """The refined ACs as :class:`~hafpipe.types.AffineCorrespondences`."""
        idx = np.flatnonzero(self.accepted) if accepted_only else slice(None)
        return AffineCorrespondences(self.x1[idx], self.x2[idx], self.A[idx])

    def counts(self) -> dict[str, int]:
        """Number of ACs per status name."""
        return {s.name.lower(): int(np.sum(self.status == s)) for s in RefineStatus}
