"""Every solver in its LIN / Norm / LM form against the synthetic ground truth.

Exact data must give the true H to ~1e-9 (max-abs relative after H[2,2] = 1),
in the minimal and the over-determined case, at large coordinates, in any
order, and covariantly under similarity transforms of the images; LM must
never raise the weighted cost it minimises.
"""
from __future__ import annotations

import numpy as np
import pytest

import hafpipe
from hafpipe import affine_from_homography, estimate_homography
from hafpipe.geometry import apply_homography
from hafpipe.solvers import SOLVERS
from hafpipe.synthetic import random_plane_scene

FORMS = {
    "LIN": dict(normalize=False, refine=False),
    "Norm": dict(normalize=True, refine=False),
    "LM": dict(normalize=True, refine=True),
}
METHODS = list(SOLVERS)  # dlt, 3pt, ha, haf
MINIMAL = {m: SOLVERS[m].sample_size for m in METHODS}  # 4, 3, 2, 1

#: Exact-data tolerance. The LIN forms solve in raw pixels, where the minimal
#: DLT system's condition number reaches ~1e8, so they get two digits of slack.
TOL = {"LIN": 1e-7, "Norm": 1e-9, "LM": 1e-9}

SEEDS = (0, 1, 2, 3)


def scene_for(seed, n_points=50):
    return random_plane_scene(np.random.default_rng(seed), n_points=n_points)


def solve(scene_data, method, form, n=None, **kw):
    x1, x2, A, F = scene_data
    n = len(x1) if n is None else n
    return estimate_homography(x1[:n], x2[:n], A[:n], F, method=method, **FORMS[form], **kw)


def translated(scene, o1, o2):
    """The scene with image i translated by o_i: H' = T2 H T1⁻¹, F' = T2⁻ᵀ F T1⁻¹,
    affines unchanged."""
    T1, T2 = np.eye(3), np.eye(3)
    T1[:2, 2], T2[:2, 2] = o1, o2
    H = T2 @ scene.H @ np.linalg.inv(T1)
    F = np.linalg.inv(T2).T @ scene.F @ np.linalg.inv(T1)
    return (scene.x1 + o1, scene.x2 + o2, scene.A, F / np.linalg.norm(F)), H


def noisy(scene, rng, point_sigma=1.0, affine_sigma=0.02):
    """Noisy points (σ px) and affines (A @ (I + N(0, σ_a))), exact F."""
    x1 = scene.x1 + rng.normal(0, point_sigma, scene.x1.shape)
    x2 = scene.x2 + rng.normal(0, point_sigma, scene.x2.shape)
    A = scene.A @ (np.eye(2) + rng.normal(0, affine_sigma, scene.A.shape))
    return x1, x2, A, scene.F


def exact(scene):
    return scene.x1, scene.x2, scene.A, scene.F


# -- exact data -------------------------------------------------------------------

@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("minimal", [True, False], ids=["minimal", "n50"])
def test_exact_data_gives_true_homography(method, form, minimal, homography_error):
    for seed in SEEDS:
        scene = scene_for(seed)
        n = MINIMAL[method] if minimal else None
        H = solve(exact(scene), method, form, n)
        assert H[2, 2] == 1.0
        assert homography_error(H, scene.H) < TOL[form], (seed, method, form)


@pytest.mark.parametrize("offset", [1e4, 1e5])
@pytest.mark.parametrize("form", ["Norm", "LM"])
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("minimal", [True, False], ids=["minimal", "n50"])
def test_exact_data_at_large_coordinates(method, form, offset, minimal, homography_error):
    for seed in SEEDS[:2]:
        data, H_true = translated(scene_for(seed), np.array([offset, -0.7 * offset]),
                                  np.array([-0.4 * offset, offset]))
        n = MINIMAL[method] if minimal else None
        H = solve(data, method, form, n)
        assert homography_error(H, H_true) < 1e-9, (seed, method, form)


@pytest.mark.parametrize("offset", [1e4, 1e5])
def test_lin_forms_at_large_coordinates_are_right_or_refuse(offset, homography_error):
    """Unnormalized systems at 1e4–1e5 px are numerically rank-deficient for
    DLT/HA (σ8/σ1 ≲ 1e-12): they must raise, never return a wrong matrix. The
    F-constrained 3PT/HAF stay well determined and must be exact."""
    for seed in SEEDS[:2]:
        data, H_true = translated(scene_for(seed), np.array([offset, -0.7 * offset]),
                                  np.array([-0.4 * offset, offset]))
        for method in METHODS:
            for n in (MINIMAL[method], None):
                try:
                    H = solve(data, method, "LIN", n)
                except hafpipe.DegenerateConfigurationError:
                    assert method in ("dlt", "ha") or n == MINIMAL[method], (method, n)
                    continue
                assert homography_error(H, H_true) < 1e-9, (seed, method, n)
        # 50 points with F: must not be refused (the singularity test is
        # frame-independent).
        for method in ("3pt", "haf"):
            assert homography_error(solve(data, method, "LIN"), H_true) < 1e-9


# -- invariances on noisy data -------------------------------------------------------

@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("method", METHODS)
def test_permutation_invariance(method, form, rng, homography_error):
    scene = scene_for(5)
    x1, x2, A, F = noisy(scene, rng)
    perm = rng.permutation(len(x1))
    H = solve((x1, x2, A, F), method, form)
    Hp = solve((x1[perm], x2[perm], A[perm], F), method, form)
    # LM, and the automatic affine σ of HA/HAF (a few LM-based fixed-point steps):
    # the same limit, iterates may differ in the last digits
    tol = 1e-7 if form == "LM" or method in ("ha", "haf") else 1e-10
    assert homography_error(Hp, H) < tol
    assert homography_error(H, scene.H) > 1e-6  # noise was really there


def random_similarity(rng, scale):
    a = rng.uniform(0, 2 * np.pi)
    T = np.eye(3)
    T[:2, :2] = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    T[:2, 2] = rng.uniform(-5e3, 5e3, 2)
    return T


@pytest.mark.parametrize("form", ["Norm", "LM"])
@pytest.mark.parametrize("method", METHODS)
def test_normalized_forms_are_similarity_covariant(method, form, rng, homography_error):
    """Solve after x_i → T_i x_i (A → S2 A S1⁻¹, F → T2⁻ᵀ F T1⁻¹), map back with
    T2⁻¹ H' T1: the same H as on the original data."""
    scene = scene_for(6)
    x1, x2, A, F = noisy(scene, rng)
    T1, T2 = random_similarity(rng, 3.7), random_similarity(rng, 0.21)
    S1, S2 = T1[:2, :2], T2[:2, :2]
    data_t = (apply_homography(T1, x1), apply_homography(T2, x2), S2 @ A @ np.linalg.inv(S1),
              np.linalg.inv(T2).T @ F @ np.linalg.inv(T1))
    # A fixed affine σ (the automatic one takes a median over x/y residual
    # components, which a rotation of the image changes slightly); the point σ
    # is in pixels of image 2, so it scales with T2.
    H = solve((x1, x2, A, F), method, form, point_sigma=1.0, affine_sigma=0.02)
    Ht = solve(data_t, method, form, point_sigma=0.21, affine_sigma=0.02)
    H_back = np.linalg.inv(T2) @ Ht @ T1
    tol = 1e-7 if form == "LM" else 1e-9
    assert homography_error(H_back, H) < tol


def test_auto_weighting_is_covariant_without_rotation(rng, homography_error):
    """Scale + translation leave the automatic affine σ unchanged — to the
    precision of its fixed number of fixed-point steps, which start from a
    default whose balance against the point σ (in pixels) the scaling changes."""
    scene = scene_for(7)
    x1, x2, A, F = noisy(scene, rng)
    T1, T2 = np.diag([2.5, 2.5, 1.0]), np.diag([0.3, 0.3, 1.0])
    T1[:2, 2], T2[:2, 2] = [1e3, -4e2], [-7e2, 2e3]
    data_t = (apply_homography(T1, x1), apply_homography(T2, x2), A * (0.3 / 2.5),
              np.linalg.inv(T2).T @ F @ np.linalg.inv(T1))
    for method in ("ha", "haf"):
        H = solve((x1, x2, A, F), method, "Norm")
        Ht = solve(data_t, method, "Norm")
        assert homography_error(np.linalg.inv(T2) @ Ht @ T1, H) < 1e-5


# -- LM ----------------------------------------------------------------------------

def weighted_cost(H, x1, x2, A, point_sigma, affine_sigma):
    """The cost refine_homography minimises, in pixels:
    Σ‖H(x1)−x2‖²/σ_p² (+ Σ‖J_H(x1)−A‖_F² / (σ_a ‖A‖_F/2)² for affine methods)."""
    cost = np.sum((apply_homography(H, x1) - x2) ** 2) / point_sigma ** 2
    if A is not None:
        sa = affine_sigma * np.linalg.norm(A, axis=(1, 2)) / 2.0
        cost += np.sum(((affine_from_homography(H, x1) - A) / sa[:, None, None]) ** 2)
    return cost


@pytest.mark.parametrize("normalize", [True, False], ids=["Norm+LM", "LIN+LM"])
@pytest.mark.parametrize("method", METHODS)
def test_lm_never_increases_the_weighted_cost(method, normalize, rng):
    point_sigma, affine_sigma = 1.5, 0.03
    uses_A = SOLVERS[method].uses_affines
    lowered = 0
    for seed in (10, 11, 12):
        scene = scene_for(seed)
        x1, x2, A, F = noisy(scene, rng, point_sigma, affine_sigma)
        kw = dict(method=method, normalize=normalize, point_sigma=point_sigma,
                  affine_sigma=affine_sigma)
        H_lin = estimate_homography(x1, x2, A, F, refine=False, **kw)
        H_lm = estimate_homography(x1, x2, A, F, refine=True, **kw)
        A_used = A if uses_A else None
        c_lin = weighted_cost(H_lin, x1, x2, A_used, point_sigma, affine_sigma)
        c_lm = weighted_cost(H_lm, x1, x2, A_used, point_sigma, affine_sigma)
        assert c_lm <= c_lin * (1 + 1e-12), (seed, c_lin, c_lm)
        lowered += c_lm < c_lin * (1 - 1e-9)
    assert lowered >= 2  # LM does something on noisy data


# -- the solver functions themselves (as RANSAC calls them) -------------------------

@pytest.mark.parametrize("offset", [0.0, 1e5])
@pytest.mark.parametrize("method", METHODS)
def test_solvers_are_batched_over_samples(method, offset, homography_error):
    """A batch (B, k) of minimal samples solves in one call, each exactly; the
    degeneracy flag does not depend on where the image origin is."""
    from hafpipe.solvers.problem import rank2
    from hafpipe.geometry import Normalization, plane_compatible_basis

    (x1, x2, A, F), H_true = translated(scene_for(8), np.array([offset, offset]),
                                        np.array([-offset, 0.5 * offset]))
    norm = Normalization.from_points(x1, x2)  # as RANSAC: once, from the whole set
    x1n, x2n, An = norm.points1(x1), norm.points2(x2), norm.affines(A)
    basis = plane_compatible_basis(rank2(norm.fundamental(F)))
    k = MINIMAL[method]
    idx = np.arange(6 * k).reshape(6, k)  # six disjoint minimal samples
    H, ok = SOLVERS[method].solve(x1n[idx], x2n[idx], An[idx], basis, None, None)
    assert H.shape == (6, 3, 3) and ok.shape == (6,) and ok.all()
    for Hb in H:
        assert homography_error(norm.denormalize_homography(Hb), H_true) < 1e-9
