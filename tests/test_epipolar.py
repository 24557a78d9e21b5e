"""Epipolar consistency of affine correspondences (Barath, Matas, Hajder, BMVC 2016)."""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe.errors import InputError
from hafpipe.features.epipolar import (affine_epipolar_residual, correct_affines,
                                       correct_points, epipolar_lines)
from hafpipe.geometry import homogeneous
from hafpipe.synthetic import random_plane_scene


def rel_err(A, B):
    return np.linalg.norm(A - B, axis=(1, 2)) / np.linalg.norm(B, axis=(1, 2))


def noisy(rng, s, affine=0.1, point=0.5):
    n = len(s.x1)
    A = s.A @ (np.eye(2) + affine / np.sqrt(2) * rng.standard_normal((n, 2, 2)))
    x1 = s.x1 + point / np.sqrt(2) * rng.standard_normal((n, 2))
    x2 = s.x2 + point / np.sqrt(2) * rng.standard_normal((n, 2))
    return x1, x2, A


@pytest.mark.parametrize("seed", range(5))
def test_constraint_holds_on_exact_data(seed):
    """Aᵀ (F x1)[:2] = −(Fᵀ x2)[:2]: sign and transpose as the data say."""
    s = random_plane_scene(np.random.default_rng(seed))
    l1, l2 = epipolar_lines(s.F, s.x1, s.x2)
    lhs = np.einsum("nrc,nr->nc", s.A, l2[:, :2])
    scale = np.abs(l1[:, :2]).max()
    assert np.abs(lhs + l1[:, :2]).max() < 1e-12 * scale
    assert np.abs(lhs - l1[:, :2]).max() > 1e-3 * scale          # the other sign fails
    assert np.abs(np.einsum("nrc,nc->nr", s.A, l2[:, :2]) + l1[:, :2]).max() > 1e-3 * scale
    assert np.abs(affine_epipolar_residual(s.F, s.x1, s.x2, s.A)).max() < 1e-12


@pytest.mark.parametrize("seed", range(3))
def test_exact_data_unchanged(seed):
    s = random_plane_scene(np.random.default_rng(seed))
    x1c, x2c, Ac = correct_affines(s.F, s.x1, s.x2, s.A)
    np.testing.assert_allclose(x1c, s.x1, atol=1e-9)
    np.testing.assert_allclose(x2c, s.x2, atol=1e-9)
    np.testing.assert_allclose(Ac, s.A, atol=1e-9)
    *_, Aw = correct_affines(s.F, s.x1, s.x2, s.A, cov=np.diag([1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_allclose(Aw, s.A, atol=1e-9)


def test_inconsistent_becomes_consistent():
    rng = np.random.default_rng(1)
    s = random_plane_scene(rng)
    x1, x2, A = noisy(rng, s)
    assert np.linalg.norm(affine_epipolar_residual(s.F, x1, x2, A), axis=1).min() > 1e-4
    x1c, x2c, Ac = correct_affines(s.F, x1, x2, A)
    # Points on the epipolar geometry, affines satisfy both linear constraints.
    F = s.F / np.linalg.norm(s.F)
    alg = np.einsum("ni,ij,nj->n", homogeneous(x2c), F, homogeneous(x1c))
    assert np.abs(alg).max() < 1e-9
    assert np.abs(affine_epipolar_residual(s.F, x1c, x2c, Ac)).max() < 1e-12
    # Residual norm = Frobenius distance moved (the projection is orthogonal).
    r = np.linalg.norm(affine_epipolar_residual(s.F, x1c, x2c, A), axis=1)
    np.testing.assert_allclose(np.linalg.norm(Ac - A, axis=(1, 2)), r, rtol=1e-9)


def test_frobenius_projection_is_closest():
    """Any other consistent A (moved along the epipolar line direction) is farther."""
    rng = np.random.default_rng(2)
    s = random_plane_scene(rng)
    x1, x2, A = noisy(rng, s)
    x1c, x2c, Ac = correct_affines(s.F, x1, x2, A)
    _, l2 = epipolar_lines(s.F, x1c, x2c)
    t = np.stack([-l2[:, 1], l2[:, 0]], 1)
    t /= np.linalg.norm(t, axis=1, keepdims=True)            # direction of the line
    d0 = np.linalg.norm(Ac - A, axis=(1, 2))
    for _ in range(5):
        v = rng.standard_normal((len(A), 2)) * 0.05
        other = Ac + t[:, :, None] * v[:, None, :]             # still satisfies (1)
        assert np.abs(affine_epipolar_residual(s.F, x1c, x2c, other)).max() < 1e-12
        assert np.all(np.linalg.norm(other - A, axis=(1, 2)) >= d0 - 1e-12)


def test_weighted_projection_matches_kkt():
    rng = np.random.default_rng(4)
    s = random_plane_scene(rng, n_points=8)
    x1, x2, A = noisy(rng, s)
    M = rng.standard_normal((8, 4, 4))
    cov = M @ M.transpose(0, 2, 1) + 0.1 * np.eye(4)
    x1c, x2c, Ac = correct_affines(s.F, x1, x2, A, cov=cov)
    l1, l2 = epipolar_lines(s.F, x1c, x2c)
    for i in range(8):
        C = np.array([[l2[i, 0], 0, l2[i, 1], 0], [0, l2[i, 0], 0, l2[i, 1]]])
        W = np.linalg.inv(cov[i])
        # KKT of min (a − a0)ᵀ W (a − a0) s.t. C a = −l1[:2].
        K = np.block([[2 * W, C.T], [C, np.zeros((2, 2))]])
        rhs = np.r_[2 * W @ A[i].ravel(), -l1[i, :2]]
        a = np.linalg.solve(K, rhs)[:4]
        np.testing.assert_allclose(Ac[i].ravel(), a, rtol=1e-7, atol=1e-9)


def test_gain_on_noisy_acs():
    """Projection removes the noise in 2 of A's 4 dimensions: ≈ 1/√2 of the error."""
    rng = np.random.default_rng(6)
    before, after = [], []
    for _ in range(10):
        s = random_plane_scene(rng, n_points=100)
        x1, x2, A = noisy(rng, s, affine=0.1, point=0.5)
        _, _, Ac = correct_affines(s.F, x1, x2, A)
        before.append(rel_err(A, s.A))
        after.append(rel_err(Ac, s.A))
    b, a = np.median(np.concatenate(before)), np.median(np.concatenate(after))
    assert a < 0.8 * b


def test_options_and_degenerate_cases():
    rng = np.random.default_rng(8)
    s = random_plane_scene(rng)
    x1, x2, A = noisy(rng, s)
    x1c, x2c, Ac = correct_affines(s.F, x1, x2, A, points=False)
    np.testing.assert_array_equal(x1c, x1)
    np.testing.assert_array_equal(x2c, x2)
    assert np.abs(affine_epipolar_residual(s.F, x1, x2, Ac)).max() < 1e-12
    # The scale of F does not matter.
    _, _, A10 = correct_affines(10 * s.F, x1, x2, A)
    np.testing.assert_allclose(A10, correct_affines(s.F, x1, x2, A)[2], atol=1e-12)
    # x1 at the epipole of image 1: (1) is void, A unchanged, no NaN.
    _, _, vt = np.linalg.svd(s.F)
    e1 = vt[-1, :2] / vt[-1, 2]
    _, _, Ae = correct_affines(s.F, e1[None], x2[:1], A[:1], points=False)
    np.testing.assert_array_equal(Ae, A[:1])
    y1, y2 = correct_points(s.F, np.zeros((0, 2)), np.zeros((0, 2)))
    assert y1.shape == (0, 2)
    with pytest.raises(InputError):
        correct_affines(np.eye(2), x1, x2, A)
    with pytest.raises(InputError):
        correct_affines(s.F, x1, x2, A, cov=np.eye(3))
    with pytest.raises(InputError):
        correct_affines(s.F, x1, x2[:3], A)
