"""Evaluation metrics on hand-made cases with known answers."""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe.errors import InputError
from hafpipe.metrics import (mean_transfer_error, mean_transfer_error_or_nan, mean_transfer_vs_truth,
                             misclassification, relative_affine_error, rms_transfer_error)

# 3 points on plane 1, 2 on plane 2, 3 gross outliers (AdelaideRMF labels).
TRUE = np.array([1, 1, 1, 2, 2, 0, 0, 0])


@pytest.mark.parametrize("found, expected", [
    ([0, 0, 0, 1, 1, -1, -1, -1], 0.0),          # exact
    ([1, 1, 1, 0, 0, -1, -1, -1], 0.0),          # planes found in the other order
    ([7, 7, 7, 3, 3, -1, -1, -1], 0.0),          # any plane ids
    ([0, 0, -1, 1, 1, -1, -1, -1], 1 / 8),       # an inlier called an outlier
    ([0, 0, 0, 1, 1, 0, -1, -1], 1 / 8),         # an outlier put on a plane
    ([0, 0, 0, 0, 0, -1, -1, -1], 2 / 8),        # the two planes merged
    ([-1] * 8, 5 / 8),                           # nothing found: only outliers right
    ([0] * 8, 5 / 8),                            # everything on one plane
])
def test_misclassification_known_labellings(found, expected):
    assert misclassification(TRUE, np.array(found)) == pytest.approx(expected, abs=1e-15)


def test_misclassification_more_found_planes_than_true():
    # True plane 1 split over found 0 and 1: only one half can match it.
    true = np.array([1, 1, 1, 1, 2, 2, 2, 2])
    found = np.array([0, 0, 1, 1, 2, 2, 2, 2])
    assert misclassification(true, found) == pytest.approx(2 / 8)


def test_misclassification_fewer_found_planes_than_true():
    true = np.array([1, 1, 1, 2, 2, 2, 0, 0])
    found = np.array([0, 0, 0, 0, 0, 0, -1, -1])
    assert misclassification(true, found) == pytest.approx(3 / 8)


def test_misclassification_uses_the_optimal_matching_not_greedy():
    # Overlaps: true 1 ∩ found 0 = 3, true 1 ∩ found 1 = 2, true 2 ∩ found 0 = 2.
    # Greedy (3) leaves true 2 unmatched: 3 correct. Optimal: 2 + 2 = 4 correct.
    true = np.array([1, 1, 1, 1, 1, 2, 2])
    found = np.array([0, 0, 0, 1, 1, 0, 0])
    assert misclassification(true, found) == pytest.approx(3 / 7)


def test_misclassification_is_symmetric_in_plane_ids_and_bounded(rng):
    true = rng.integers(0, 4, 200)
    found = rng.integers(-1, 5, 200)
    e = misclassification(true, found)
    perm = np.array([3, 0, 4, 1, 2])        # relabel found planes 0..4
    found2 = np.where(found >= 0, perm[np.maximum(found, 0)], -1)
    assert 0.0 <= e <= 1.0
    assert misclassification(true, found2) == pytest.approx(e)


def test_misclassification_bad_input():
    with pytest.raises(InputError):
        misclassification([1, 1, 0], [0, 0])
    with pytest.raises(InputError):
        misclassification([], [])


def test_transfer_error_of_a_known_homography():
    # Affine H: x ↦ 2x + (1, −1). (1, 1) ↦ (3, 1).
    H = np.array([[2.0, 0, 1], [0, 2, -1], [0, 0, 1]])
    x1 = np.array([[1.0, 1.0], [1.0, 1.0]])
    x2 = np.array([[3.0, 1.0], [6.0, 5.0]])     # exact, and 3-4-5 away
    assert mean_transfer_error(H, x1, x2) == pytest.approx(2.5)
    assert rms_transfer_error(H, x1, x2) == pytest.approx(np.sqrt(12.5))


def test_transfer_error_projective_and_direction():
    # h31 = 0.01: (100, 50) has w = 2 and maps to (50, 25).
    H = np.array([[1.0, 0, 0], [0, 1, 0], [0.01, 0, 1]])
    x1 = np.array([[100.0, 50.0]])
    assert mean_transfer_error(H, x1, np.array([[50.0, 25.0]])) == pytest.approx(0.0, abs=1e-12)
    # The error is forward only (x2 vs H x1): the inverse does not score 0.
    assert mean_transfer_error(np.linalg.inv(H), x1, np.array([[50.0, 25.0]])) > 10
    # Scale of H is irrelevant.
    assert mean_transfer_error(3.0 * H, x1, np.array([[53.0, 29.0]])) == pytest.approx(5.0)


def test_mean_transfer_error_or_nan_scores_failures_as_nan():
    H = np.array([[2.0, 0, 1], [0, 2, -1], [0, 0, 1]])
    x1 = np.array([[1.0, 1.0], [1.0, 1.0]])
    x2 = np.array([[3.0, 1.0], [6.0, 5.0]])
    assert mean_transfer_error_or_nan(H, x1, x2) == pytest.approx(2.5)
    assert np.isnan(mean_transfer_error_or_nan(None, x1, x2))
    # (100, 0) is mapped to infinity (w = 0): NaN, where the plain mean is not finite.
    Hp = np.array([[1.0, 0, 0], [0, 1, 0], [-0.01, 0, 1]])
    far = np.array([[100.0, 0.0], [1.0, 1.0]])
    assert np.isnan(mean_transfer_error_or_nan(Hp, far, far))


def test_mean_transfer_vs_truth_and_relative_affine_error():
    H_true = np.eye(3)
    H = np.array([[1.0, 0, 3], [0, 1, 4], [0, 0, 1]])        # a 5 px shift
    x1 = np.array([[0.0, 0.0], [10.0, 7.0]])
    assert mean_transfer_vs_truth(H, H_true, x1) == pytest.approx(5.0)
    assert np.isnan(mean_transfer_vs_truth(None, H_true, x1))
    assert np.isnan(mean_transfer_vs_truth(H, H_true, np.zeros((0, 2))))
    J = np.stack([np.eye(2), 2 * np.eye(2)])
    np.testing.assert_allclose(relative_affine_error(1.1 * J, J), [0.1, 0.1], rtol=1e-12)
