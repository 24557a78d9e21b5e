"""Cameras: decomposition of P, relative pose, F, essential pose, triangulation."""
from pathlib import Path

import numpy as np
import pytest

from hafpipe.errors import DegenerateConfigurationError, InputError
from hafpipe.geometry import fundamental_from_pose, homogeneous
from hafpipe.geometry.cameras import (Camera, camera_from_P, fundamental_from_cameras,
                                      pose_from_essential, relative_pose, triangulate_optimal)
from hafpipe.synthetic import look_at, project, random_plane_scene


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def random_K(rng):
    return np.array([[rng.uniform(500, 1500), rng.uniform(-5, 5), rng.uniform(200, 600)],
                     [0.0, rng.uniform(500, 1500), rng.uniform(150, 450)],
                     [0.0, 0.0, 1.0]])


def random_camera(rng):
    return Camera(random_K(rng), random_rotation(rng), rng.normal(size=3) * 10)


# --- Camera ----------------------------------------------------------------

def test_camera_P_and_projection():
    rng = np.random.default_rng(0)
    cam = random_camera(rng)
    X = rng.normal(size=(5, 3)) * 5
    x = homogeneous(X) @ cam.P.T
    np.testing.assert_allclose(cam.project(X), x[:, :2] / x[:, 2:], rtol=1e-12)
    np.testing.assert_allclose(cam.to_camera(cam.centre[None]), 0.0, atol=1e-9)


def test_camera_is_immutable_and_copies():
    K = np.diag([800.0, 800.0, 1.0])
    cam = Camera(K, np.eye(3), np.zeros(3))
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
    K[0, 0] = 5.0                      # the caller's array stays writable
    assert cam.K[0, 0] == 800.0


@pytest.mark.parametrize("K, R, match", [
    (np.diag([-800.0, 800.0, 1.0]), np.eye(3), "positive focal"),
    (np.diag([800.0, 800.0, 2.0]), np.eye(3), r"\[2, 2\]"),
    (np.array([[800.0, 0, 0], [1.0, 800, 0], [0, 0, 1]]), np.eye(3), "upper triangular"),
    (np.diag([800.0, 800.0, 1.0]), 2 * np.eye(3), "not a rotation"),
    (np.diag([800.0, 800.0, 1.0]), np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]),
     "not a rotation"),
])
def test_camera_rejects_bad_matrices(K, R, match):
    with pytest.raises(InputError, match=match):
        Camera(K, R, np.zeros(3))


# --- camera_from_P -----------------------------------------------------------

def points_in_front(rng, cam, n=20):
    Xc = np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(10, 20, n)]
    return (Xc - cam.t) @ cam.R          # world points with those camera coordinates


@pytest.mark.parametrize("scale", [1.0, 1e-6, 3e4, -1.0, -3e4])
def test_camera_from_P_recovers_K_R_t(scale):
    rng = np.random.default_rng(1)
    for _ in range(20):
        cam = random_camera(rng)
        X = points_in_front(rng, cam)
        # With points, cheirality fixes the sign of P; without, P's sign is kept.
        for got in [camera_from_P(scale * cam.P, points=X)] + \
                ([camera_from_P(scale * cam.P)] if scale > 0 else []):
            np.testing.assert_allclose(got.K, cam.K, rtol=1e-9)
            np.testing.assert_allclose(got.R, cam.R, atol=1e-10)
            np.testing.assert_allclose(got.t, cam.t, rtol=1e-8, atol=1e-8)
            assert not got.mirrored and got.K[2, 2] == 1.0
            assert np.all(got.to_camera(X)[:, 2] > 0)


def test_camera_from_P_keeps_the_sign_of_P():
    """−P is the camera K [−R | −t] of a mirrored world, seeing the other side."""
    rng = np.random.default_rng(13)
    cam = random_camera(rng)
    got = camera_from_P(-cam.P)
    assert got.mirrored
    np.testing.assert_allclose(got.K, cam.K, rtol=1e-9)
    np.testing.assert_allclose(got.R, -cam.R, atol=1e-10)
    np.testing.assert_allclose(got.P, -cam.P, rtol=1e-9, atol=1e-9)


def test_mirrored_world_frame():
    """Cameras whose world frame is mirrored (det P[:, :3] < 0, as in the Oxford
    'Model House' data): the points stay in front and the relative pose is
    the one of the unmirrored scene."""
    rng = np.random.default_rng(14)
    S = np.diag([1.0, 1.0, -1.0])
    s = random_plane_scene(rng)
    cams = [camera_from_P(P) for P in (s.P1, s.P2)]
    mirrored = [Camera(c.K, c.R @ S, c.t) for c in cams]    # world X → S X
    Xm = s.X @ S
    for c, m in zip(cams, mirrored):
        assert np.linalg.det(m.P[:, :3]) < 0
        np.testing.assert_allclose(m.project(Xm), c.project(s.X), atol=1e-9)
        got = camera_from_P(m.P)
        assert got.mirrored and np.all(got.to_camera(Xm)[:, 2] > 0)
    R, t = relative_pose(mirrored[0].P, mirrored[1].P)
    np.testing.assert_allclose(R, s.R, atol=1e-12)
    np.testing.assert_allclose(t, s.t, atol=1e-9)
    np.testing.assert_allclose(fundamental_from_cameras(mirrored[0], mirrored[1]), s.F,
                               atol=1e-12)
    with pytest.raises(InputError, match="handedness"):
        relative_pose(cams[0], mirrored[1])


def test_camera_from_P_of_synthetic_scene():
    s = random_plane_scene(np.random.default_rng(2))
    for P in (s.P1, s.P2):
        cam = camera_from_P(P, points=s.X)
        # P = K[R|t] exactly, not just up to scale (synthetic P has K[2,2] = 1).
        np.testing.assert_allclose(cam.P, P, rtol=1e-10, atol=1e-8)


@pytest.mark.parametrize("P, match", [
    (np.zeros((3, 4)), "zeros"),
    (np.ones((3, 3)), "shape"),
    (np.full((3, 4), np.nan), "NaN"),
    (np.hstack([np.ones((3, 3)), np.ones((3, 1))]), "singular"),
])
def test_camera_from_P_rejects_bad_P(P, match):
    with pytest.raises(InputError, match=match):
        camera_from_P(P)


# --- relative pose and F ----------------------------------------------------

def test_relative_pose_matches_scene():
    rng = np.random.default_rng(3)
    for _ in range(10):
        s = random_plane_scene(rng)
        for c1, c2 in ((s.P1, s.P2),
                       (camera_from_P(-s.P1, points=s.X), camera_from_P(5 * s.P2))):
            R, t = relative_pose(c1, c2)
            np.testing.assert_allclose(R, s.R, atol=1e-12)
            np.testing.assert_allclose(t, s.t, atol=1e-9)
        # The relation X2 = R X1 + t on the scene's points.
        X1 = s.X @ camera_from_P(s.P1).R.T + camera_from_P(s.P1).t
        X2 = s.X @ camera_from_P(s.P2).R.T + camera_from_P(s.P2).t
        np.testing.assert_allclose(X1 @ R.T + t, X2, atol=1e-9)


def test_fundamental_from_cameras_equals_pose_formula_with_sign():
    rng = np.random.default_rng(4)
    for _ in range(10):
        c1, c2 = random_camera(rng), random_camera(rng)
        R, t = relative_pose(c1, c2)
        F_pose = fundamental_from_pose(c1.K, c2.K, R, t)
        for a, b in ((1.0, 1.0), (2.0, 1e3), (1e-3, 1.0), (-1.0, 1.0), (1.0, -5.0)):
            # F ∝ b²/a: only the sign of P1 shows in the sign of F.
            F = fundamental_from_cameras(a * c1.P, b * c2.P)
            np.testing.assert_allclose(F, np.sign(a) * F_pose, atol=1e-12)
        X = rng.normal(size=(10, 3)) * 3 + c1.centre + 20 * c1.R[2]
        x1, x2 = c1.project(X), c2.project(X)
        algebraic = np.einsum("ni,ij,nj->n", homogeneous(x2), F_pose, homogeneous(x1))
        assert np.abs(algebraic).max() < 1e-9 * np.abs(homogeneous(x1)).max() ** 2


def test_fundamental_from_cameras_coincident_centres():
    rng = np.random.default_rng(5)
    c1 = random_camera(rng)
    c2 = Camera(random_K(rng), random_rotation(rng) @ c1.R, np.zeros(3))
    c2 = Camera(c2.K, c2.R, -c2.R @ c1.centre)
    with pytest.raises(DegenerateConfigurationError, match="coincide"):
        fundamental_from_cameras(c1, c2)


# --- essential matrix pose ---------------------------------------------------

def general_scene(rng, n=60, noise=0.0):
    """Two different cameras looking at a 3D point cloud (not a plane)."""
    K1, K2 = random_K(rng), random_K(rng)
    C2 = np.array([3.0, 0.5, -1.0])
    R2 = look_at(C2, np.array([0.0, 0.0, 20.0]), 0.2)
    R1 = np.eye(3)
    X = rng.uniform([-5, -4, 15], [5, 4, 25], (n, 3))
    c1, c2 = Camera(K1, R1, np.zeros(3)), Camera(K2, R2, -R2 @ C2)
    x1 = c1.project(X) + rng.normal(scale=noise, size=(n, 2))
    x2 = c2.project(X) + rng.normal(scale=noise, size=(n, 2))
    R, t = relative_pose(c1, c2)
    return K1, K2, R, t, x1, x2, X


def test_pose_from_essential_recovers_pose():
    rng = np.random.default_rng(6)
    K1, K2, R, t, x1, x2, _ = general_scene(rng)
    est = pose_from_essential(K1, K2, x1, x2)
    np.testing.assert_allclose(est.R, R, atol=1e-5)
    np.testing.assert_allclose(est.t, t / np.linalg.norm(t), atol=1e-5)
    assert est.inliers.all()
    R_, t_, E, inl = est                          # unpacks like a tuple
    assert E.shape == (3, 3)


def test_pose_from_essential_with_noise_and_outliers():
    rng = np.random.default_rng(7)
    K1, K2, R, t, x1, x2, _ = general_scene(rng, n=120, noise=0.3)
    x2[:20] = rng.uniform(0, 800, (20, 2))
    est = pose_from_essential(K1, K2, x1, x2, threshold=1.5)
    angle = np.arccos(np.clip((np.trace(est.R.T @ R) - 1) / 2, -1, 1))
    assert np.degrees(angle) < 0.5
    assert np.degrees(np.arccos(est.t @ t / np.linalg.norm(t))) < 3.0
    assert est.inliers[20:].mean() > 0.9 and est.inliers[:20].mean() < 0.3


def test_pose_from_essential_too_few_points():
    rng = np.random.default_rng(8)
    K1, K2, R, t, x1, x2, _ = general_scene(rng, n=4)
    with pytest.raises(InputError, match="at least 5"):
        pose_from_essential(K1, K2, x1, x2)


# --- triangulation -----------------------------------------------------------

def test_triangulate_optimal_exact_and_noisy():
    rng = np.random.default_rng(9)
    K1, K2, R, t, x1, x2, X = general_scene(rng)
    Xt, x1c, x2c = triangulate_optimal(K1, K2, R, t, x1, x2)
    np.testing.assert_allclose(Xt, X, rtol=1e-8)
    np.testing.assert_allclose(x1c, x1, atol=1e-6)
    # Noisy: corrected points satisfy the epipolar constraint and are the
    # projections of the triangulated points.
    x1n = x1 + rng.normal(scale=1.0, size=x1.shape)
    x2n = x2 + rng.normal(scale=1.0, size=x2.shape)
    Xt, x1c, x2c = triangulate_optimal(K1, K2, R, t, x1n, x2n)
    F = fundamental_from_pose(K1, K2, R, t)
    alg = np.einsum("ni,ij,nj->n", homogeneous(x2c), F, homogeneous(x1c))
    assert np.abs(alg).max() < 1e-9
    np.testing.assert_allclose(project(K1 @ np.hstack([np.eye(3), np.zeros((3, 1))]), Xt),
                               x1c, atol=1e-6)
    assert np.linalg.norm(x1c - x1n, axis=1).max() < 5.0


HOUSE = Path(__file__).resolve().parents[1].parent / "shared/data/vgg/model_house"


@pytest.mark.shared_data
@pytest.mark.skipif(not HOUSE.exists(), reason="needs ../shared/data (vgg/model_house)")
def test_model_house_cameras():
    """Real projection matrices with a mirrored world frame (det P[:, :3] < 0)."""
    X = np.loadtxt(HOUSE / "3D/house.p3d")
    cams = [camera_from_P(np.loadtxt(HOUSE / f"3D/house.00{k}.P")) for k in range(3)]
    for c in cams:
        assert c.mirrored
        assert np.all(c.to_camera(X)[:, 2] > 0)
    R, t = relative_pose(cams[0], cams[2])
    assert np.linalg.det(R) == pytest.approx(1.0)
    # The reconstructed points satisfy X2 = R X1 + t.
    np.testing.assert_allclose(cams[0].to_camera(X) @ R.T + t, cams[2].to_camera(X),
                               atol=1e-9)
    # F from the cameras agrees with the pose formula.
    F = fundamental_from_cameras(cams[0], cams[2])
    np.testing.assert_allclose(F, fundamental_from_pose(cams[0].K, cams[2].K, R, t),
                               atol=1e-12)


def test_triangulate_optimal_corrects_points_opencv_cannot():
    """cv2.correctMatches asserts (solvePoly) for the whole batch on some
    points; measured on the EVD pair 'face' (EXIF focal, near-planar pose).
    hafpipe's own correction (Lindstrom's iteration) corrects that point as
    well as the others, onto F exactly, at no higher cost than OpenCV's."""
    import cv2

    from hafpipe.geometry.cameras import triangulate_optimal

    K = np.array([[9.57795993e+03, 0.0, 4.995e+02], [0.0, 9.57795993e+03, 3.745e+02],
                  [0.0, 0.0, 1.0]])
    R = np.array([[0.73623477, -0.67647223, 0.01853846],
                  [-0.67665147, -0.73628431, 0.00531089],
                  [0.01005691, -0.01645414, -0.99981404]])
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt                          # a rotation to double precision
    t = np.array([-0.01023722, 0.01757063, 0.99979321])
    F = fundamental_from_pose(K, K, R, t)
    bad1, bad2 = np.array([[596.125618174052, 583.4710301288429]]), \
        np.array([[663.1412730997372, 264.6856994628906]])
    good1, good2 = np.array([[500.0, 380.0]]), np.array([[510.0, 371.0]])
    x1, x2 = np.vstack([good1, bad1]), np.vstack([good2, bad2])
    X, x1c, x2c = triangulate_optimal(K, K, R, t, x1, x2)
    assert X.shape == (2, 3) and np.all(np.isfinite(X))
    Fn = F / np.linalg.norm(F)
    for i in range(2):                  # both pairs onto F exactly
        assert abs(np.append(x2c[i], 1) @ Fn @ np.append(x1c[i], 1)) < 1e-12
    a, b = cv2.correctMatches(F, good1[None], good2[None])
    ours = np.sum((x1c[0] - good1[0]) ** 2) + np.sum((x2c[0] - good2[0]) ** 2)
    theirs = np.sum((a.reshape(2) - good1[0]) ** 2) + np.sum((b.reshape(2) - good2[0]) ** 2)
    assert ours <= theirs + 1e-9        # (here far lower: OpenCV's root is off by ≈ 50 px)
