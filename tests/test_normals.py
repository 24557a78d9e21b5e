"""Surface normals from affine correspondences and from homographies."""
import numpy as np
import pytest

from hafpipe.errors import DegenerateConfigurationError, InputError
from hafpipe.geometry import affine_from_homography, homography_from_plane
from hafpipe.geometry.cameras import triangulate_optimal
from hafpipe.geometry.normals import (angle_between, normal_from_homography, normals_from_affines,
                                      robust_mean_normal)
from hafpipe.synthetic import default_intrinsics, random_plane_scene


def scenes(seed, n=10, **kw):
    rng = np.random.default_rng(seed)
    return [random_plane_scene(rng, **kw) for _ in range(n)]


def calib(s):
    return s.K1, s.K2, s.R, s.t


# --- normals_from_affines ------------------------------------------------------

@pytest.mark.parametrize("method", ["optimal", "linear"])
def test_exact_affines_give_true_normal(method):
    for s in scenes(0):
        n = normals_from_affines(*calib(s), s.x1, s.x2, s.A, method=method)
        assert n.shape == (len(s.x1), 3)
        assert angle_between(n, s.normal).max() < 1e-6
        # Orientation: d = nᵀX > 0, as in the scene (and homography_from_plane).
        X, _, _ = triangulate_optimal(*calib(s), s.x1, s.x2)
        assert np.all(np.einsum("nj,nj->n", n, X) > 0)


def test_exact_affines_with_different_cameras_and_given_X():
    rng = np.random.default_rng(1)
    K2 = default_intrinsics(f=1200.0, width=1600, height=1200)
    K2[0, 1] = 3.0
    s = random_plane_scene(rng)
    H = homography_from_plane(s.K1, K2, s.R, s.t, s.normal, s.d)
    x2 = (np.c_[s.x1, np.ones(len(s.x1))] @ H.T)
    x2 = x2[:, :2] / x2[:, 2:]
    A = affine_from_homography(H, s.x1)
    X, _, _ = triangulate_optimal(s.K1, K2, s.R, s.t, s.x1, x2)
    for X_arg in (None, X):
        n = normals_from_affines(s.K1, K2, s.R, s.t, s.x1, x2, A, X=X_arg)
        assert angle_between(n, s.normal).max() < 1e-6


def test_large_scene_scale_is_irrelevant():
    s = scenes(2, n=1)[0]
    k = 1e4        # the same scene in other units: t and the points scale
    n = normals_from_affines(s.K1, s.K2, s.R, k * s.t, s.x1, s.x2, s.A)
    assert angle_between(n, s.normal).max() < 1e-6


def test_noisy_affines_degrade_gracefully():
    rng = np.random.default_rng(3)
    med = {}
    for sigma in (0.0, 0.005, 0.02, 0.05):
        errs = {"optimal": [], "linear": []}
        for s in scenes(4, n=10):
            A = s.A + sigma * rng.normal(size=s.A.shape) * np.abs(s.A).mean()
            for m in errs:
                errs[m].append(angle_between(
                    normals_from_affines(*calib(s), s.x1, s.x2, A, method=m), s.normal))
        med[sigma] = {m: np.degrees(np.median(np.concatenate(e))) for m, e in errs.items()}
    # Monotone in the noise, small for small noise, and never NaN.
    o = [med[s]["optimal"] for s in sorted(med)]
    assert o == sorted(o)
    assert med[0.005]["optimal"] < 1.0 and med[0.05]["optimal"] < 15.0
    assert med[0.05]["optimal"] <= 1.1 * med[0.05]["linear"]


def test_optimal_method_minimises_the_affine_error():
    """Closed form n ∝ (CᵀC)⁻¹m beats the linear solution on ‖A(n) − A‖_F."""
    rng = np.random.default_rng(5)
    for s in scenes(6, n=5):
        A = s.A * (1 + 0.05 * rng.normal(size=s.A.shape))
        X, x1c, _ = triangulate_optimal(*calib(s), s.x1, s.x2)
        res = {}
        for m in ("optimal", "linear"):
            n = normals_from_affines(*calib(s), s.x1, s.x2, A, X=X, method=m)
            r = []
            for i in range(len(X)):
                H = homography_from_plane(*calib(s), n[i], n[i] @ X[i])
                r.append(np.linalg.norm(affine_from_homography(H, x1c[i:i + 1])[0] - A[i]))
            res[m] = np.array(r)
        assert np.all(res["optimal"] <= res["linear"] * (1 + 1e-9) + 1e-12)
        # …and is a local minimum: perturbing n increases the error.
        i = 0
        n0 = normals_from_affines(*calib(s), s.x1, s.x2, A, X=X)[i]
        base = res["optimal"][i]
        for _ in range(10):
            p = n0 + 1e-3 * rng.normal(size=3)
            p /= np.linalg.norm(p)
            H = homography_from_plane(*calib(s), p, p @ X[i])
            assert np.linalg.norm(affine_from_homography(H, x1c[i:i + 1])[0] - A[i]) >= base


def test_points_behind_a_camera_give_nan_rows():
    s = scenes(7, n=1)[0]
    X, _, _ = triangulate_optimal(*calib(s), s.x1, s.x2)
    X[3] = -X[3]
    X[5] = np.nan
    n = normals_from_affines(*calib(s), s.x1, s.x2, s.A, X=X)
    assert np.isnan(n[[3, 5]]).all()
    ok = np.delete(np.arange(len(n)), [3, 5])
    assert angle_between(n[ok], s.normal).max() < 1e-6


def test_bad_input():
    s = scenes(8, n=1)[0]
    with pytest.raises(InputError, match="shape"):
        normals_from_affines(*calib(s), s.x1, s.x2, s.A[:3])
    with pytest.raises(InputError, match="method"):
        normals_from_affines(*calib(s), s.x1, s.x2, s.A, method="nope")
    A = s.A.copy()
    A[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        normals_from_affines(*calib(s), s.x1, s.x2, A)
    with pytest.raises(InputError, match="X must have shape"):
        normals_from_affines(*calib(s), s.x1, s.x2, s.A, X=np.zeros((2, 3)))


# --- normal_from_homography -------------------------------------------------------

def test_normal_from_homography_exact_any_scale():
    for s in scenes(9):
        for k in (1.0, -3.0, 1e-5):
            n, d = normal_from_homography(k * s.H, *calib(s))
            assert angle_between(n, s.normal) < 1e-9
            assert d > 0 and abs(d - s.d) < 1e-9 * s.d


def test_normal_from_homography_agrees_with_affines():
    s = scenes(10, n=1)[0]
    n_h, _ = normal_from_homography(s.H, *calib(s))
    n_a = normals_from_affines(*calib(s), s.x1, s.x2, s.A)
    assert angle_between(n_a, n_h).max() < 1e-6


def test_normal_from_homography_degenerate():
    s = scenes(11, n=1)[0]
    with pytest.raises(DegenerateConfigurationError, match="pure rotation"):
        normal_from_homography(s.H, s.K1, s.K2, s.R, np.zeros(3))
    Hinf = s.K2 @ s.R @ np.linalg.inv(s.K1)
    with pytest.raises(DegenerateConfigurationError, match="infinity"):
        normal_from_homography(Hinf, *calib(s))
    with pytest.raises(DegenerateConfigurationError, match="λ"):
        # A rank-one matrix K2 t wᵀ K1⁻¹: no R component.
        normal_from_homography(s.K2 @ np.outer(s.t, [0.1, 0.2, 0.3]) @ np.linalg.inv(s.K1),
                               *calib(s))


# --- robust_mean_normal ------------------------------------------------------------

def perturbed(rng, n0, count, sigma):
    v = n0 + sigma * rng.normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_robust_mean_normal_ignores_outliers():
    rng = np.random.default_rng(12)
    n0 = np.array([0.3, -0.2, 0.9])
    n0 /= np.linalg.norm(n0)
    good = perturbed(rng, n0, 70, 0.02)
    bad = perturbed(rng, -n0 + np.array([1.0, 0, 0]), 30, 0.3)
    m, spread = robust_mean_normal(np.vstack([good, bad]))
    assert np.degrees(angle_between(m, n0)) < 1.0
    mean = np.vstack([good, bad]).mean(0)
    assert np.degrees(angle_between(mean, n0)) > 5.0      # the mean is pulled away
    assert 0 < spread < np.radians(10)


def test_robust_mean_normal_weights_nan_and_exact():
    n0 = np.array([0.0, 0.0, 1.0])
    V = np.array([n0, n0, [1.0, 0.0, 0.0], [np.nan, 0, 0], [0.0, 0.0, 0.0]])
    m, spread = robust_mean_normal(V)
    np.testing.assert_allclose(m, n0, atol=1e-9)
    assert spread < 1e-9
    m, _ = robust_mean_normal(V, weights=[0.1, 0.1, 5.0, 1.0, 1.0])
    np.testing.assert_allclose(m, [1.0, 0.0, 0.0], atol=1e-6)


def test_robust_mean_normal_bad_input():
    with pytest.raises(InputError, match="no finite"):
        robust_mean_normal(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="shape"):
        robust_mean_normal(np.ones((3, 2)))
    with pytest.raises(InputError, match="non-negative"):
        robust_mean_normal(np.eye(3), weights=[1, -1, 1])
