"""RHE — rotary homography estimation (Barath & Hajder, section 3).

With calibrated cameras (``X2 = R X1 + t``), two point correspondences are
triangulated to p1, p2 (camera-1 frame, Hartley–Sturm optimal correction).
Every plane through the segment p1p2 is one rotation angle α about it, and
induces ``H_α = K2 (R + t n_αᵀ/d_α) K1⁻¹``; α is chosen by photo-consistency:
the normalized cross-correlation (NCC) of the patches around the two point
projections in image 1 with image 2 sampled through H_α.

Parametrisation of the pencil of planes. With ``u = (p2 − p1)/‖p2 − p1‖``,
``e_a = (p1 × p2)/‖p1 × p2‖`` (normal of the plane through the segment *and*
camera 1's centre) and ``e_b = u × e_a`` oriented so that ``e_bᵀ p1 > 0``::

    n_α = cos α · e_a + sin α · e_b,    d_α = n_αᵀ p1 = sin α · e_bᵀ p1,
    H_α ∝ d_α K2 R K1⁻¹ + K2 t n_αᵀ K1⁻¹ = cos α · G_a + sin α · G_b,
    G_a = K2 t e_aᵀ K1⁻¹,   G_b = K2 ((e_bᵀp1) R + t e_bᵀ) K1⁻¹.

So α ∈ (0, π) covers every plane of the pencil once (n and −n are the same
plane), ``d_α > 0`` throughout (the orientation of :mod:`hafpipe.geometry.normals`),
α = π/2 is the plane facing camera 1 most directly and the excluded end
points α → 0, π are the plane seen edge-on by camera 1. Because H_α is
linear in (cos α, sin α), the pixels of both patches are mapped for many α
at once by two precomputed 3-vectors per pixel.

Search (:func:`rhe`): ``coarse`` angles on a uniform grid, the best
``candidates`` local maxima of the score (the pencil is periodic in α with
period π) each re-sampled with ``fine`` angles over ± one coarse step — both
grids on patches sub-sampled every ``coarse_stride`` pixels — and Brent's
bounded scalar minimisation (golden section + parabolic steps) on the full
patches over ± one fine step around the best. :func:`rhe_bruteforce` is the
paper's exhaustive loop — angle by angle, patch by patch — kept as a
reference.

Score of an angle: the mean of the two patches' NCC (the paper sums them).
Patches are the ``patch_size``² pixels of image 1 centred on the pixel
nearest each (corrected) point, mapped through the full H_α (not its local
affine approximation). Image conventions: grey images, pixel centres at
integer coordinates (OpenCV's), bilinear sampling by ``cv2.remap`` (1/32 px
sub-pixel grid). Patch pixels outside either image, or whose plane point is
behind a camera, are masked out of the NCC; an angle at which either patch
keeps less than ``min_valid`` of its pixels is invalid (score −1).

Modules: :mod:`.pencil` (the 1-DoF plane parametrisation and
:func:`homography_of_angle`), :mod:`.ncc` (patches and the batched masked
NCC scorer), :mod:`.search` (the coarse-to-fine search: :func:`rhe`,
:func:`rhe_many`), :mod:`.bruteforce` (the paper's exhaustive loop).
"""
from .bruteforce import rhe_bruteforce
from .ncc import INVALID_SCORE, prepare_image
from .pencil import homography_of_angle
from .search import RHEOptions, RHEResult, rhe, rhe_many

__all__ = ["RHEResult", "RHEOptions", "rhe", "rhe_many", "rhe_bruteforce",
           "homography_of_angle", "prepare_image", "INVALID_SCORE"]
