"""Sequential RANSAC on planted multi-plane scenes: labels against ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe.errors import InputError
from hafpipe.geometry import affine_from_homography, transfer_error
from hafpipe.robust import SegmentationResult, segment_planes
from hafpipe.robust.ransac import RansacResult
from hafpipe.solvers.problem import estimate_homography
from hafpipe.synthetic import project, random_plane_scene


def multi_plane_scene(seed, sizes=(90, 60, 40), n_outliers=40, gap=15.0, plane_gap=None):
    """Several planes seen by one camera pair, with gross outliers.

    Plane k: a random normal through a random point near the origin, points
    uniform on a square of it, projected by the scene's cameras (so every
    plane's H is compatible with the scene's F). Points within ``gap`` px of
    another plane's transfer, and outliers within ``gap`` of any plane, are
    redrawn so that the true labels are unambiguous.
    Returns (x1, x2, A, F, labels, Hs).
    """
    rng = np.random.default_rng(seed)
    base = random_plane_scene(rng, n_points=10)
    while np.linalg.norm(base.t) < 15.0:     # enough baseline for distinct planes
        base = random_plane_scene(rng, n_points=10)
    w, h = 800, 600
    planes = []
    for _ in range(200):
        if len(planes) == len(sizes):
            break
        nw = rng.normal(size=3)
        nw /= np.linalg.norm(nw)
        if abs(nw[2]) < 0.5:            # cameras look along ∓z: avoid grazing planes
            continue
        c = rng.uniform(-4, 4, 3)
        b1 = np.cross(nw, [1.0, 0, 0])
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(nw, b1)
        uv = rng.uniform(-14, 14, (4000, 2))
        X = c + uv[:, :1] * b1 + uv[:, 1:] * b2
        x1, x2 = project(base.P1, X), project(base.P2, X)
        inside = np.all((x1 >= 0) & (x1 < [w, h]) & (x2 >= 0) & (x2 < [w, h]), axis=1)
        if inside.sum() < 500:
            continue
        x1, x2 = x1[inside], x2[inside]
        H = estimate_homography(x1[:50], x2[:50], method="dlt", refine=False)
        # keep planes distinct: most of its points far from every other plane
        if any(np.mean(transfer_error(G, x1, x2) > 2 * gap) < 0.5 for G, _, _ in planes):
            continue
        planes.append((H, x1, x2))
    assert len(planes) == len(sizes), "could not draw distinct planes"
    Hs = [p[0] for p in planes]
    X1, X2, L = [], [], []
    for k, ((H, x1, x2), m) in enumerate(zip(planes, sizes)):
        others = [transfer_error(Hs[j], x1, x2) for j in range(len(Hs)) if j != k]
        limit = gap if plane_gap is None else plane_gap
        clear = np.all(np.stack(others + [np.full(len(x1), np.inf)]) > limit, axis=0)
        pick = np.flatnonzero(clear)[:m]
        assert pick.size == m
        X1.append(x1[pick]), X2.append(x2[pick]), L.append(np.full(m, k))
    o1 = rng.uniform([0, 0], [w, h], (20 * n_outliers, 2))
    o2 = rng.uniform([0, 0], [w, h], (20 * n_outliers, 2))
    far = np.all(np.stack([transfer_error(H, o1, o2) for H in Hs]) > gap, axis=0)
    o1, o2 = o1[far][:n_outliers], o2[far][:n_outliers]
    x1 = np.vstack(X1 + [o1])
    x2 = np.vstack(X2 + [o2])
    labels = np.concatenate(L + [np.full(n_outliers, -1)])
    A = np.concatenate([affine_from_homography(Hs[k], X1[k]) for k in range(len(Hs))]
                       + [rng.normal(0, 1, (n_outliers, 2, 2))])
    order = rng.permutation(labels.size)
    return x1[order], x2[order], A[order], base.F, labels[order], Hs


def assert_same_partition(found, truth):
    """Labels equal up to a permutation of the plane ids (−1 fixed)."""
    assert np.array_equal(found == -1, truth == -1)
    pairs = {(int(a), int(b)) for a, b in zip(found, truth) if a >= 0}
    assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs}), pairs
    return dict(pairs)


@pytest.mark.parametrize("method", ["ha", "haf", "dlt"])
def test_three_planes_labels_match_truth(method):
    x1, x2, A, F, truth, Hs = multi_plane_scene(0)
    res = segment_planes(x1, x2, A, F, method, threshold=1.0, min_support=15, seed=0)
    assert isinstance(res, SegmentationResult)
    assert res.n_planes == 3
    mapping = assert_same_partition(res.labels, truth)
    for k, plane in enumerate(res.planes):
        np.testing.assert_array_equal(plane.inliers, np.flatnonzero(res.labels == k))
        H_true = Hs[mapping[k]]
        assert transfer_error(plane.H, x1[plane.inliers], x2[plane.inliers]).max() < 1e-6
        np.testing.assert_allclose(plane.H, H_true, rtol=1e-6, atol=1e-7 * np.abs(H_true).max())
    # largest plane first (greedy order on exact data)
    assert [len(p.inliers) for p in res.planes] == [90, 60, 40]
    assert res.homographies.shape == (3, 3, 3)


def test_same_seed_same_segmentation():
    x1, x2, A, F, truth, _ = multi_plane_scene(1, sizes=(60, 40), n_outliers=30)
    a = segment_planes(x1, x2, A, F, "ha", threshold=1.0, min_support=15, seed=5)
    b = segment_planes(x1, x2, A, F, "ha", threshold=1.0, min_support=15, seed=5)
    np.testing.assert_array_equal(a.labels, b.labels)
    for p, q in zip(a.planes, b.planes):
        np.testing.assert_array_equal(p.H, q.H)
    assert_same_partition(a.labels, truth)


def test_stopping_rules_and_progress():
    x1, x2, A, F, truth, _ = multi_plane_scene(2, sizes=(70, 50), n_outliers=30)
    calls = []
    res = segment_planes(x1, x2, A, F, "ha", threshold=1.0, min_support=15, max_planes=1,
                         progress=lambda i, r, n: calls.append((i, r, n)))
    assert res.n_planes == 1 and "max_planes" in res.stop_reason
    assert np.array_equal(res.labels >= 0, truth == 0)
    assert len(calls) == 1 and calls[0][0] == 1 and calls[0][2] == truth.size
    assert isinstance(calls[0][1], RansacResult) and calls[0][1].n_inliers == 70

    # no plane has 200 points: every run fails → stop after max_failures
    res = segment_planes(x1, x2, A, F, "ha", threshold=1.0, min_support=100,
                         max_failures=2, max_iterations=200)
    assert res.n_planes == 0 and res.attempts == 2 and "consecutive" in res.stop_reason
    assert np.all(res.labels == -1)

    # after both planes only the 30 outliers remain: fewer than min_support = 40
    res = segment_planes(x1, x2, A, F, "ha", threshold=1.0, min_support=40)
    assert res.n_planes == 2 and "fewer than min_support" in res.stop_reason
    assert_same_partition(res.labels, truth)


def test_reassignment_moves_points_to_their_closest_plane():
    # Points of each plane may lie within the threshold of the other plane
    # (near the intersection line); the greedy first plane takes them, the
    # reassignment must give them back, and the refit makes H exact again.
    thr = 3.0
    x1, x2, A, F, truth, Hs = multi_plane_scene(3, sizes=(150, 100), n_outliers=20,
                                                plane_gap=0.0)
    shared = [np.count_nonzero(transfer_error(Hs[1 - k], x1[truth == k], x2[truth == k]) < thr)
              for k in (0, 1)]
    assert sum(shared) >= 3                      # the scene does exercise the rule
    res = segment_planes(x1, x2, A, F, "ha", threshold=thr, min_support=15, seed=0)
    assert res.n_planes == 2
    mapping = assert_same_partition(res.labels, truth)
    for k, plane in enumerate(res.planes):
        np.testing.assert_allclose(plane.H, Hs[mapping[k]], rtol=1e-6,
                                   atol=1e-7 * np.abs(Hs[mapping[k]]).max())
    assert res.planes[0].support > len(res.planes[0].inliers) or shared[1] == 0


def test_assign_drops_weak_planes_and_reassigns():
    from hafpipe.robust.assign import assign_nearest
    t2 = 1.0
    inf = np.inf
    r2 = np.array([[0.1, 0.1, 0.1, 0.9, 5.0, 5.0, 5.0],
                   [0.5, 5.0, 5.0, 0.2, 0.3, 5.0, 5.0],
                   [5.0, 5.0, 5.0, 5.0, 0.1, 0.5, inf]])
    labels, keep = assign_nearest(r2, t2, min_support=1)
    np.testing.assert_array_equal(labels, [0, 0, 0, 1, 2, 2, -1])
    # min_support 2: plane 1 keeps only one point → dropped; its point goes to plane 0
    labels, keep = assign_nearest(r2, t2, min_support=2)
    assert keep == [0, 2]
    np.testing.assert_array_equal(labels, [0, 0, 0, 0, 2, 2, -1])


def test_assign_drops_the_weakest_first_so_a_drop_can_rescue_a_plane():
    """Planes 1 and 2 get one point each (min_support 2): dropping the
    weakest only (a tie goes to the lowest id) hands plane 1's point to
    plane 2, which then has enough (dropping both at once would lose it)."""
    from hafpipe.robust.assign import assign_nearest
    r = np.array([[0.1, 0.1, 0.1, 5.0, 5.0, 5.0],
                  [5.0, 5.0, 5.0, 0.3, 5.0, 5.0],
                  [5.0, 5.0, 5.0, 0.5, 0.7, 5.0]])
    labels, keep = assign_nearest(r, 1.0, min_support=2)
    assert keep == [0, 2]
    np.testing.assert_array_equal(labels, [0, 0, 0, 2, 2, -1])
    labels, keep = assign_nearest(r, 1.0, min_support=4)
    assert keep == [] and np.all(labels == -1)


@pytest.mark.parametrize("kwargs, match", [
    (dict(min_support=0), "min_support"),
    (dict(max_planes=1.5), "max_planes"),
    (dict(threshold=-1.0), "threshold"),
    (dict(method="ha", affines=None), "needs affines"),
])
def test_bad_parameters(kwargs, match):
    x1, x2, A, F, _, _ = multi_plane_scene(4, sizes=(30,), n_outliers=5)
    args = dict(affines=A, F=F)
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        segment_planes(x1, x2, **args)


@pytest.mark.parametrize("method", ["dlt", "ha"])
def test_many_to_one_matches_are_not_a_plane(method):
    """Matches of many image-1 points to one image-2 point (a repeated
    keypoint, as on the EVD pair 'dum') fit a rank-1 H exactly: that set
    must not come out as a plane (it made the affine stage fail on
    'cannot normalize: all points coincide'); the real plane still does."""
    from hafpipe.robust.sequential import coincident

    rng = np.random.default_rng(3)
    H = np.array([[0.9, 0.1, 20.0], [-0.05, 1.1, 10.0], [1e-4, 2e-4, 1.0]])
    x1p = rng.uniform(50, 750, (60, 2))
    y = np.c_[x1p, np.ones(60)] @ H.T
    x2p = y[:, :2] / y[:, 2:]
    Ap = affine_from_homography(H, x1p)
    x1d = rng.uniform(50, 750, (80, 2))
    x2d = np.tile([400.0, 300.0], (80, 1))
    Ad = np.tile(np.eye(2) * 0.5, (80, 1, 1))
    x1, x2, A = np.vstack([x1p, x1d]), np.vstack([x2p, x2d]), np.vstack([Ap, Ad])
    assert coincident(x1d, x2d, 3.0) and not coincident(x1p, x2p, 3.0)
    res = segment_planes(x1, x2, affines=A if method == "ha" else None, method=method,
                         threshold=3.0, min_support=20, max_planes=4, seed=0)
    for p in res.planes:
        assert not coincident(x1[p.inliers], x2[p.inliers], 3.0)
    assert res.n_planes == 1
    assert set(res.planes[0].inliers.tolist()) == set(range(60))
