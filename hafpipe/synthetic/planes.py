"""Synthetic two-view plane scenes with exact ground truth.

This is the generator of the paper's section 4.1, used by the solver tests
and the synthetic benchmark: two cameras whose centres lie on a 30×30 square
60 units from the origin, looking at the origin with a random roll, and a
random plane through the origin. Ground truth: H, F, the affines (Jacobians
of H) at the projected points, R, t, K, the plane. Cameras and planes follow
the model of :mod:`hafpipe.synthetic.model`, shared with the rendered sample.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import affine_from_homography, fundamental_from_pose, homography_from_plane
from ..io.cameras import projection_matrix
from .model import default_intrinsics, look_at, plane_in_camera, project, two_view_pose


@dataclass(frozen=True)
class PlaneScene:
    """A calibrated pair observing one plane (camera 1 frame: ``X1 = R1 Xw + t1``)."""

    K1: np.ndarray
    K2: np.ndarray
    R: np.ndarray          # camera 2 relative to camera 1: X2 = R X1 + t
    t: np.ndarray
    P1: np.ndarray         # 3×4 projection matrices (world → image)
    P2: np.ndarray
    normal: np.ndarray     # plane nᵀ X1 = d in camera-1 coordinates, ‖n‖ = 1
    d: float
    H: np.ndarray          # x2 ≃ H x1, H[2,2] = 1
    F: np.ndarray          # x2ᵀ F x1 = 0, unit norm
    X: np.ndarray          # (N, 3) world points on the plane
    x1: np.ndarray         # (N, 2) exact projections
    x2: np.ndarray
    A: np.ndarray          # (N, 2, 2) exact affines at x1


def random_plane_scene(rng: np.random.Generator, n_points=50, plane_half_size=12.0,
                       square=30.0, distance=60.0, K=None, min_obliquity=0.25,
                       image_size=(800, 600)) -> PlaneScene:
    """Draw a scene as in the paper's section 4.1.

    Camera centres: uniform on the ``square``×``square`` plane z = ``distance``;
    each looks at the origin with a uniform random roll. Plane: through the
    origin with a uniformly random normal, redrawn while it is seen at a
    grazing angle (|cos| < ``min_obliquity``) by either camera. Points:
    uniform on a ``2·plane_half_size`` square of the plane, redrawn until all
    project inside both images. The draws, in order per attempt: camera 1's
    centre (2 uniforms) and roll, camera 2's, the normal (3 normals), then the
    points — callers' figures depend on this order.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_points : int
    plane_half_size : float
        Half side of the square of the plane the points are drawn from.
    square : float
        Side of the square of camera centres.
    distance : float
        Height ``z`` of the camera centres above the origin.
    K : (3, 3), optional
        Intrinsics of both cameras; default :func:`default_intrinsics` of
        ``image_size``.
    min_obliquity : float
        Smallest |cos| between the plane normal and either camera's view
        direction of the origin.
    image_size : (width, height)

    Returns
    -------
    PlaneScene

    Raises
    ------
    RuntimeError
        No valid scene in 1000 attempts.
    """
    K = default_intrinsics(width=image_size[0], height=image_size[1]) if K is None else K
    w, h = image_size
    for _ in range(1000):
        Rs, ts, Cs = [], [], []
        for _cam in range(2):
            C = np.array([*(rng.uniform(-square / 2, square / 2, 2)), distance])
            R = look_at(C, np.zeros(3), rng.uniform(0, 2 * np.pi))
            Rs.append(R), ts.append(-R @ C), Cs.append(C)
        nw = rng.normal(size=3)
        nw /= np.linalg.norm(nw)
        if min(abs(nw @ (C / np.linalg.norm(C))) for C in Cs) < min_obliquity:
            continue
        # In-plane basis and points.
        b1 = np.cross(nw, [1.0, 0, 0] if abs(nw[0]) < 0.9 else [0, 1.0, 0])
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(nw, b1)
        uv = rng.uniform(-plane_half_size, plane_half_size, (n_points, 2))
        X = uv[:, :1] * b1 + uv[:, 1:] * b2
        P1 = projection_matrix(K, Rs[0], ts[0])
        P2 = projection_matrix(K, Rs[1], ts[1])
        x1 = project(P1, X)
        x2 = project(P2, X)
        inside = all(np.all((x[:, 0] >= 0) & (x[:, 0] < w) & (x[:, 1] >= 0) & (x[:, 1] < h))
                     for x in (x1, x2))
        if not inside:
            continue
        R, t = two_view_pose(Rs[0], ts[0], Rs[1], ts[1])
        n1, d = plane_in_camera(Rs[0], ts[0], nw)   # plane nwᵀ Xw = 0 → n1ᵀ X1 = n1ᵀ t1
        H = homography_from_plane(K, K, R, t, n1, d)
        return PlaneScene(K1=K, K2=K, R=R, t=t, P1=P1, P2=P2, normal=n1, d=d, H=H,
                          F=fundamental_from_pose(K, K, R, t), X=X, x1=x1, x2=x2,
                          A=affine_from_homography(H, x1))
    raise RuntimeError("could not draw a valid scene in 1000 attempts")


def perturb_affines(A, sigma_rel, noise):
    """Affines with relative error σ: ``A + σ·‖A‖_F/2 · noise``.

    ``noise`` is (N, 2, 2) standard normal, passed in so that callers can
    reuse one draw at several σ (common random numbers). Each entry gets an
    error of standard deviation ``σ‖A‖_F/2``, so ``E‖ΔA‖²_F = σ²‖A‖²_F``:
    the error model behind :mod:`hafpipe.solvers.problem`'s affine weighting, and
    the simulated AC sources of ``hafpipe eval vgg``.

    Parameters
    ----------
    A : (N, 2, 2) float
        Exact affines.
    sigma_rel : float
        Relative error σ.
    noise : (N, 2, 2) float
        Standard normal draws.

    Returns
    -------
    (N, 2, 2) float64
    """
    A = np.asarray(A, dtype=np.float64)
    scale = sigma_rel * np.linalg.norm(A, axis=(1, 2)) / 2
    return A + np.asarray(noise, dtype=np.float64) * scale[:, None, None]
