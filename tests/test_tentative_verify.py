"""RootSIFT, the FGINN matcher and the verification of matching on demand,
on exact synthetic data."""
from __future__ import annotations

import numpy as np

from hafpipe.features.tentative import rootsift
from hafpipe.features.verify import distinct_count, local_optimisation, verify_homography
from hafpipe.geometry import apply_homography

H = np.array([[0.6, 0.05, 40.0], [-0.1, 1.1, 12.0], [4e-4, -1e-4, 1.0]])


def test_rootsift_is_the_hellinger_embedding():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0, 1, (2, 128))
    ra, rb = rootsift(np.vstack([a, b]))
    np.testing.assert_allclose(np.linalg.norm(ra), 1.0, atol=1e-6)
    hellinger = np.sum(np.sqrt(a / a.sum() * b / b.sum()))
    np.testing.assert_allclose(np.sum((ra - rb) ** 2), 2 - 2 * hellinger, atol=1e-5)
    assert not rootsift(np.zeros((1, 128))).any()


def test_distinct_count_counts_each_point_once():
    x = np.array([[0, 0], [1, 1], [2, 0], [100, 100], [200, 0]], float)
    assert distinct_count(x, x + 5, radius=8) == 3
    # Apart in image 1 but one point in image 2: one.
    assert distinct_count(x[[0, 3]], np.zeros((2, 2)), radius=8) == 1
    assert distinct_count(np.zeros((0, 2)), np.zeros((0, 2))) == 0


def planted(rng, n_plane=40, n_cluster=60, n_out=900):
    """Ranked matches: a spread plane (H) of n_plane among the first 200, a
    cluster of n_cluster repeats of three points (consistent with a wrong
    affine map), the rest random."""
    x1 = rng.uniform(0, 800, (n_plane, 2))
    plane = (x1, apply_homography(H, x1) + rng.normal(0, 0.3, (n_plane, 2)))
    c1 = np.repeat(rng.uniform(300, 500, (3, 2)), n_cluster // 3, 0) \
        + rng.normal(0, 1.0, (n_cluster, 2))
    cluster = (c1, c1 * 0.5 + 250.0)
    out = (rng.uniform(0, 800, (n_out, 2)), rng.uniform(0, 800, (n_out, 2)))
    x1 = np.vstack([out[0][:100], plane[0], out[0][100:160], cluster[0], out[0][160:]])
    x2 = np.vstack([out[1][:100], plane[1], out[1][100:160], cluster[1], out[1][160:]])
    return x1, x2


def test_verification_finds_the_spread_plane_not_the_cluster():
    rng = np.random.default_rng(1)
    x1, x2 = planted(rng)
    v = verify_homography(x1, x2)
    assert v.H is not None and v.n_distinct >= 35
    on = np.zeros(len(x1), bool)
    on[100:140] = True
    assert np.all(v.inliers[on]) and v.inliers.sum() <= 45
    probe = rng.uniform(0, 800, (50, 2))
    err = np.linalg.norm(apply_homography(v.H, probe) - apply_homography(H, probe), axis=1)
    assert err.max() < 1.5


def test_local_optimisation_recovers_an_exact_plane():
    rng = np.random.default_rng(2)
    x1 = rng.uniform(0, 800, (60, 2))
    x2 = apply_homography(H, x1)
    rough = H.copy()
    rough[0, 2] += 1.5                       # 1.5 px off
    G, inl, d = local_optimisation(rough, x1, x2, 3.0)
    assert inl.all() and d == distinct_count(x1, x2)
    np.testing.assert_allclose(apply_homography(G, x1), x2, atol=1e-4)  # cv2 DLT, float32 parts


def test_verification_of_too_few_matches():
    v = verify_homography(np.zeros((3, 2)), np.zeros((3, 2)))
    assert v.H is None and v.n_inliers == 0 and v.n_distinct == 0
