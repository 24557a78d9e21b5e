"""Optimal point correction onto F (Hartley & Sturm's cost, Lindstrom's
iteration) against exact data, the constraint, and OpenCV's correctMatches."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from hafpipe.geometry import fundamental_from_pose, homogeneous, optimal_correction

K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])


def _pose(w, t):
    return cv2.Rodrigues(np.asarray(w, dtype=np.float64))[0], np.asarray(t, dtype=np.float64)


def _cost(x1, x2, y1, y2):
    return np.sum((y1 - x1) ** 2, axis=1) + np.sum((y2 - x2) ** 2, axis=1)


def _residual(F, y1, y2):
    Fn = F / np.linalg.norm(F)
    return np.abs(np.einsum("ni,ni->n", homogeneous(y2), homogeneous(y1) @ Fn.T))


def _scene(rng, R, t, n=2000):
    X = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(4, 8, n)]
    x1 = X @ K.T
    x2 = (X @ R.T + t) @ K.T
    return x1[:, :2] / x1[:, 2:], x2[:, :2] / x2[:, 2:]


def test_exact_pairs_are_unchanged():
    rng = np.random.default_rng(0)
    R, t = _pose([0.05, 0.2, -0.03], [1.0, 0.1, 0.2])
    x1, x2 = _scene(rng, R, t)
    y1, y2 = optimal_correction(fundamental_from_pose(K, K, R, t), x1, x2)
    np.testing.assert_allclose(y1, x1, atol=1e-7)
    np.testing.assert_allclose(y2, x2, atol=1e-7)


@pytest.mark.parametrize("sigma", [0.5, 2.0, 20.0])
def test_noisy_pairs_reach_the_optimum_at_least_as_well_as_opencv(sigma):
    """Sideways motion (epipoles outside the image): the corrected pairs lie
    on F to rounding and their cost is never above correctMatches' (whose
    polynomial root is itself slightly off on many points)."""
    rng = np.random.default_rng(1)
    R, t = _pose([0.1, 0.02, -0.1], [1.0, 0.1, 0.0])
    F = fundamental_from_pose(K, K, R, t)
    x1, x2 = _scene(rng, R, t)
    x1 = x1 + rng.normal(0, sigma, x1.shape)
    x2 = x2 + rng.normal(0, sigma, x2.shape)
    y1, y2 = optimal_correction(F, x1, x2)
    assert _residual(F, y1, y2).max() < 1e-12
    c1, c2 = cv2.correctMatches(F, x1[None], x2[None])
    ours, theirs = _cost(x1, x2, y1, y2), _cost(x1, x2, c1.reshape(-1, 2), c2.reshape(-1, 2))
    assert np.all(ours <= theirs + 1e-9 * (1 + theirs))
    # and the two are the same correction, up to OpenCV's rounding
    np.testing.assert_allclose(y1, c1.reshape(-1, 2), atol=1e-2)


def test_epipole_inside_the_image_stays_within_a_hair_of_opencv():
    """Forward motion puts the epipole in the image, where the cost has
    local minima: the iteration may take the nearest one (documented)."""
    rng = np.random.default_rng(2)
    R, t = _pose([0.02, 0.01, -0.05], [0.0, 0.0, 1.0])
    F = fundamental_from_pose(K, K, R, t)
    x1, x2 = _scene(rng, R, t)
    x1 = x1 + rng.normal(0, 1.0, x1.shape)
    x2 = x2 + rng.normal(0, 1.0, x2.shape)
    y1, y2 = optimal_correction(F, x1, x2)
    assert _residual(F, y1, y2).max() < 1e-10
    c1, c2 = cv2.correctMatches(F, x1[None], x2[None])
    theirs = _cost(x1, x2, c1.reshape(-1, 2), c2.reshape(-1, 2))
    assert np.all(_cost(x1, x2, y1, y2) <= theirs + 1e-6)


def test_pairs_at_the_epipoles_and_empty_input():
    R, t = _pose([0.0, 0.1, 0.0], [0.0, 0.0, 1.0])
    F = fundamental_from_pose(K, K, R, t)
    e1 = np.linalg.svd(F)[2][-1]
    e2 = np.linalg.svd(F.T)[2][-1]
    x1 = np.array([e1[:2] / e1[2], [300.0, 200.0]])
    x2 = np.array([e2[:2] / e2[2], [310.0, 190.0]])
    y1, y2 = optimal_correction(F, x1, x2)
    assert np.all(np.isfinite(y1)) and np.all(np.isfinite(y2))
    np.testing.assert_allclose(y1[0], x1[0], atol=1e-6)   # already on F: nothing to move
    assert _residual(F, y1, y2).max() < 1e-10
    z1, z2 = optimal_correction(F, np.zeros((0, 2)), np.zeros((0, 2)))
    assert z1.shape == (0, 2) and z2.shape == (0, 2)


def test_gross_mismatches_are_never_corrected_worse_than_opencv():
    """Random pairs (every one a gross mismatch) under random poses: the
    iteration can stop in a local minimum or find no real root there, so
    OpenCV's polynomial is tried too and the closer correction kept; a pair
    off F is one that neither corrects."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        R, t = _pose(rng.normal(0, 0.3, 3), rng.normal(0, 1, 3))
        F = fundamental_from_pose(K, K, R, t)
        x1, x2 = rng.uniform(0, 640, (200, 2)), rng.uniform(0, 640, (200, 2))
        y1, y2 = optimal_correction(F, x1, x2)
        assert np.all(np.isfinite(y1)) and np.all(np.isfinite(y2))
        ours = _cost(x1, x2, y1, y2)
        for i in range(len(x1)):
            try:
                a, b = cv2.correctMatches(F, x1[None, i:i + 1], x2[None, i:i + 1])
            except cv2.error:
                a = b = np.full((1, 1, 2), np.nan)
            a, b = a.reshape(1, 2), b.reshape(1, 2)
            if np.all(np.isfinite(a)) and _residual(F, a, b)[0] < 1e-9:
                assert ours[i] <= _cost(x1[i:i + 1], x2[i:i + 1], a, b)[0] + 1e-6
                assert _residual(F, y1[i:i + 1], y2[i:i + 1])[0] < 1e-9
            elif _residual(F, y1[i:i + 1], y2[i:i + 1])[0] >= 1e-9:
                assert np.array_equal(y1[i], x1[i]) and np.array_equal(y2[i], x2[i])
