"""Geometry against ground truth: the Jacobian of a homography (eqs. 9–13),
the synthetic scene, normalization, and the paper's linear systems (eqs. 5–8)
with the paper's misprints shown by tests (eq. 7: rows 1 and 4 of the printed
matrix; the normalization of the appendix, eqs. 14–19, reduces to the chain
rule)."""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe import affine_from_homography
from hafpipe.geometry import (Normalization, apply_homography, epipole2,
                              plane_compatible_basis, skew)
from hafpipe.solvers import haf
from hafpipe.solvers._linear import affine_rows, point_rows
from hafpipe.synthetic import random_plane_scene


def numerical_jacobian(H, x1, step=1e-3):
    """Central differences of x1 → H(x1): J[i, r, c] = ∂x2_r/∂x1_c, (N, 2, 2)."""
    J = np.empty((len(x1), 2, 2))
    for c in range(2):
        dx = np.zeros(2)
        dx[c] = step
        J[:, :, c] = (apply_homography(H, x1 + dx) - apply_homography(H, x1 - dx)) / (2 * step)
    return J


def perturbed_affines(rng, A, sigma):
    """A @ (I + N(0, σ)) per affine: the paper's near-identity affine noise."""
    return A @ (np.eye(2) + rng.normal(0.0, sigma, A.shape))


# -- eqs. 9–13 -----------------------------------------------------------------

def test_affine_from_homography_is_the_jacobian(rng):
    # A generic projective H (strong perspective terms) at points of an image.
    H = np.array([[1.1, 0.2, 30.0], [-0.15, 0.9, -12.0], [4e-4, -3e-4, 1.0]])
    x1 = rng.uniform([0, 0], [800, 600], (40, 2))
    A = affine_from_homography(H, x1)
    J = numerical_jacobian(H, x1)
    assert A.shape == (40, 2, 2)
    np.testing.assert_allclose(A, J, rtol=1e-7, atol=1e-9 * np.abs(J).max())


def test_affine_from_homography_is_scale_free_and_batched(rng):
    Hs = np.stack([random_plane_scene(rng, 5).H for _ in range(3)])  # (3, 3, 3)
    x1 = rng.uniform([0, 0], [800, 600], (3, 7, 2))
    A = affine_from_homography(Hs, x1)
    assert A.shape == (3, 7, 2, 2)
    for b in range(3):
        np.testing.assert_allclose(A[b], numerical_jacobian(Hs[b], x1[b]), rtol=1e-7,
                                   atol=1e-12)
        # H is projective: any non-zero scale gives the same Jacobian.
        np.testing.assert_allclose(affine_from_homography(-3.7 * Hs[b], x1[b]), A[b],
                                   rtol=1e-12, atol=1e-15)


# -- the synthetic ground truth ---------------------------------------------------

def test_scene_ground_truth_is_consistent(scene):
    """x2 = H(x1), x2ᵀ F x1 = 0, A = ∂x2/∂x1, and H is compatible with F."""
    np.testing.assert_allclose(apply_homography(scene.H, scene.x1), scene.x2, atol=1e-9)
    x1h = np.c_[scene.x1, np.ones(len(scene.x1))]
    x2h = np.c_[scene.x2, np.ones(len(scene.x2))]
    # Epipolar residual relative to ‖x1‖‖x2‖ (F has unit norm).
    epi = np.einsum("ni,ij,nj->n", x2h, scene.F, x1h)
    scale = np.linalg.norm(x1h, axis=1) * np.linalg.norm(x2h, axis=1)
    assert np.abs(epi / scale).max() < 1e-13
    np.testing.assert_allclose(scene.A, numerical_jacobian(scene.H, scene.x1), rtol=1e-7,
                               atol=1e-12)
    # Eq. 2: [e2]× H ∝ F.
    e2 = epipole2(scene.F)
    G = skew(e2) @ scene.H
    lam = np.sum(G * scene.F)  # F has unit norm
    np.testing.assert_allclose(G, lam * scene.F, atol=1e-12 * np.abs(G).max())


def test_true_homography_lies_in_the_compatible_family(scene):
    """H_true = c (M + e2 vᵀ) for some c, v (Hartley & Zisserman, result 13.3)."""
    M, e = plane_compatible_basis(scene.F)
    E = np.kron(e[:, None], np.eye(3))  # vec(e vᵀ) = E v
    G = np.c_[scene.H.reshape(9, 1), -E]
    sol, *_ = np.linalg.lstsq(G, M.reshape(9), rcond=None)
    c, v = 1.0 / sol[0], sol[1:]
    np.testing.assert_allclose(c * (M + np.outer(e, v)), scene.H, atol=1e-9)


# -- normalization (the paper's appendix, eqs. 14–19: the chain rule) -------------

def test_normalization_maps_points_affines_and_F_consistently(scene):
    norm = Normalization.from_points(scene.x1, scene.x2)
    x1n, x2n = norm.points1(scene.x1), norm.points2(scene.x2)
    # Hartley: centroid at the origin, mean distance √2.
    for x in (x1n, x2n):
        np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-12)
        assert np.linalg.norm(x, axis=1).mean() == pytest.approx(np.sqrt(2.0))
    Hn = norm.T2 @ scene.H @ np.linalg.inv(norm.T1)
    np.testing.assert_allclose(apply_homography(Hn, x1n), x2n, atol=1e-12)
    # A' = S2 A S1⁻¹ is the Jacobian of H' at the normalized points.
    np.testing.assert_allclose(norm.affines(scene.A), affine_from_homography(Hn, x1n),
                               rtol=1e-10, atol=1e-12)
    # F' = T2⁻ᵀ F T1⁻¹, unit norm, satisfied by the normalized points.
    Fn = norm.fundamental(scene.F)
    assert np.linalg.norm(Fn) == pytest.approx(1.0)
    x1h, x2h = np.c_[x1n, np.ones(len(x1n))], np.c_[x2n, np.ones(len(x2n))]
    assert np.abs(np.einsum("ni,ij,nj->n", x2h, Fn, x1h)).max() < 1e-12
    # Round trip.
    np.testing.assert_allclose(norm.denormalize_homography(Hn), scene.H, atol=1e-9)


# -- HA rows (eq. 5 and the matrix of eq. 7) --------------------------------------

def printed_eq7_affine_rows(x1, x2, A):
    """The four affine rows of eq. 7 exactly as the paper prints them, (N, 4, 9)."""
    u1, v1, u2, v2 = x1[:, 0], x1[:, 1], x2[:, 0], x2[:, 1]
    a11, a12, a21, a22 = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
    z, o = np.zeros_like(u1), np.ones_like(u1)
    rows = [
        [o, z, z, z, z, z, -(u2 + a11 * u1), a11 * v1, -a11],   # misprint: +a11 v1
        [z, o, z, z, z, z, -a12 * u1, -(u2 + a12 * v1), -a12],
        [z, z, z, o, z, z, -(v2 + a21 * u1), -a21 * v1, -a21],
        [z, z, z, z, o, z, -a11 * u1, -(v2 + a22 * v1), -a22],  # misprint: −a11 u1
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=1)


def eq5_affine_rows(x1, x2, A):
    """The affine rows written out from eq. 5 (= eqs. 9, 11–13 times s), (N, 4, 9)."""
    rows = printed_eq7_affine_rows(x1, x2, A).copy()
    rows[:, 0, 7] = -A[:, 0, 0] * x1[:, 1]  # h32: −a11 v1
    rows[:, 3, 6] = -A[:, 1, 1] * x1[:, 0]  # h31: −a22 u1
    return rows


def relative_row_residual(rows, H):
    """|row · h| / (‖row‖ ‖h‖) for rows (N, R, 9), shape (N, R)."""
    h = H.reshape(9)
    return np.abs(rows @ h) / (np.linalg.norm(rows, axis=-1) * np.linalg.norm(h))


def test_ha_rows_vanish_for_exact_data_and_printed_eq7_does_not(scene, homography_error):
    rows = affine_rows(scene.x1, scene.x2, scene.A)
    assert rows.shape == (50, 4, 9)
    np.testing.assert_allclose(rows, eq5_affine_rows(scene.x1, scene.x2, scene.A),
                               rtol=0, atol=0)
    assert relative_row_residual(rows, scene.H).max() < 1e-12
    assert relative_row_residual(point_rows(scene.x1, scene.x2), scene.H).max() < 1e-12

    # In normalized coordinates every term of a row is O(1), so a wrong
    # coefficient shows (≥ 1e-5, vs 1e-12 for exact rows) rather than being hidden
    # by the large h13 of pixel coordinates.
    norm = Normalization.from_points(scene.x1, scene.x2)
    x1n, x2n, An = norm.points1(scene.x1), norm.points2(scene.x2), norm.affines(scene.A)
    Hn = norm.T2 @ scene.H @ np.linalg.inv(norm.T1)
    assert relative_row_residual(affine_rows(x1n, x2n, An), Hn).max() < 1e-12
    printed = relative_row_residual(printed_eq7_affine_rows(x1n, x2n, An), Hn)
    assert printed[:, [1, 2]].max() < 1e-12          # rows 2 and 3 are printed right
    assert np.median(printed[:, 0]) > 1e-5            # row 1: +a11 v1 is wrong
    assert np.median(printed[:, 3]) > 1e-5            # row 4: −a11 u1 is wrong

    # Solved from two exact ACs, the corrected rows give H and the printed ones do not.
    def solve(aff_rows, i):
        B = np.concatenate([aff_rows.reshape(-1, 9), point_rows(x1n[i], x2n[i]).reshape(-1, 9)])
        return np.linalg.svd(B)[2][-1].reshape(3, 3)

    i = [3, 29]
    assert homography_error(solve(affine_rows(x1n[i], x2n[i], An[i]), i), Hn) < 1e-9
    assert homography_error(solve(printed_eq7_affine_rows(x1n[i], x2n[i], An[i]), i), Hn) > 1e-5


# -- HAF rows: the paper's eq. 8 ---------------------------------------------------

def paper_eq8(x1, x2, A, F):
    """C (4N, 3) and d (4N,) of eq. 8 with e2 = (ex, ey, 1) and λ = 1."""
    e = epipole2(F)
    ex, ey = e[0] / e[2], e[1] / e[2]
    u1, v1, u2, v2 = x1[:, 0], x1[:, 1], x2[:, 0], x2[:, 1]
    a11, a12, a21, a22 = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
    C = np.stack([
        np.stack([a11 * u1 + u2 - ex, a11 * v1, a11], axis=-1),
        np.stack([a12 * u1, a12 * v1 + u2 - ex, a12], axis=-1),
        np.stack([a21 * u1 + v2 - ey, a21 * v1, a21], axis=-1),
        np.stack([a22 * u1, a22 * v1 + v2 - ey, a22], axis=-1),
    ], axis=1).reshape(-1, 3)
    one = np.ones_like(u1)
    d = np.stack([F[1, 0] * one, F[1, 1] * one, -F[0, 0] * one, -F[0, 1] * one],
                 axis=1).reshape(-1)
    return C, d, ex, ey


def paper_eq4(h3, F, ex, ey):
    """H from its third row by eq. 4 (λ = 1)."""
    return np.stack([ex * h3 + F[1], ey * h3 - F[0], h3])


def test_haf_affine_rows_reduce_to_eq8(scene):
    """Substituting eq. 4 into the library's affine rows gives −C y = −d."""
    C, d, ex, ey = paper_eq8(scene.x1, scene.x2, scene.A, scene.F)
    e = np.array([ex, ey, 1.0])
    M = np.stack([scene.F[1], -scene.F[0], np.zeros(3)])  # eq. 4 with h3 = 0
    E = np.kron(e[:, None], np.eye(3))
    B = affine_rows(scene.x1, scene.x2, scene.A).reshape(-1, 9)
    np.testing.assert_allclose(B @ E, -C, rtol=1e-12, atol=1e-12 * np.abs(C).max())
    np.testing.assert_allclose(B @ M.reshape(9), d, rtol=1e-12, atol=1e-15)


def test_eq8_from_one_exact_ac_gives_the_true_homography(scene, homography_error):
    for i in (0, 17, 42):
        C, d, ex, ey = paper_eq8(scene.x1[i:i + 1], scene.x2[i:i + 1], scene.A[i:i + 1],
                                 scene.F)
        h3 = np.linalg.pinv(C) @ d
        assert homography_error(paper_eq4(h3, scene.F, ex, ey), scene.H) < 1e-9


def test_haf_affine_part_equals_eq8_least_squares_on_noisy_affines(scene, rng,
                                                                   homography_error):
    """With its point rows switched off, the library's HAF is eq. 8's C⁺d."""
    A = perturbed_affines(rng, scene.A, 0.05)
    C, d, ex, ey = paper_eq8(scene.x1, scene.x2, A, scene.F)
    H_paper = paper_eq4(np.linalg.pinv(C) @ d, scene.F, ex, ey)
    H_lib, ok = haf(scene.x1, scene.x2, A, plane_compatible_basis(scene.F),
                    point_weight=0.0, affine_weight=None)
    assert ok
    assert homography_error(H_lib, H_paper) < 1e-9
    assert homography_error(H_paper, scene.H) > 1e-4  # the noise did matter


def test_grid_delaunay_affines_exact_on_a_plane(scene):
    """Each point gets its coarse triangle's 3PT affine: exact on exact data."""
    from hafpipe.features.delaunay import grid_delaunay_affines

    p, A, tri = grid_delaunay_affines(scene.x1, scene.x2, scene.F, cell=60.0)
    assert len(p) > 0.5 * len(scene.x1) and len(np.unique(p)) == len(p)
    np.testing.assert_allclose(A, scene.A[p], rtol=0, atol=1e-9 * np.abs(scene.A).max())
