"""RANSAC against ground truth: planted outliers at known indices, exact planes."""
from __future__ import annotations

import numpy as np
import pytest

import hafpipe
from hafpipe.errors import EstimationError, InputError
from hafpipe.solvers.problem import prepare
from hafpipe.geometry import transfer_error
from hafpipe.solvers.refine import _terms, lm_refine
from hafpipe.robust.homography import HomographyEstimator, ransac_homography
from hafpipe.robust.ransac import RansacResult, ransac, required_iterations
from hafpipe.solvers.refine import _residuals, refine_homography
from hafpipe.synthetic import random_plane_scene

METHODS = ["dlt", "3pt", "ha", "haf"]


def planted(seed, n_inliers=60, n_outliers=40, noise=0.0, affine_noise=0.0, gap=20.0):
    """A plane scene with gross outliers at known (shuffled) indices.

    Outliers: random points of image 2 at least ``gap`` px from H(x1), with
    random affines of both orientations. Returns (scene, x1, x2, A, truth mask).
    """
    rng = np.random.default_rng(seed)
    s = random_plane_scene(rng, n_points=n_inliers + n_outliers)
    x1, x2, A = s.x1.copy(), s.x2.copy(), s.A.copy()
    out = rng.permutation(x1.shape[0])[:n_outliers]
    for i in out:
        while True:
            p = rng.uniform([0, 0], [800, 600])
            if np.linalg.norm(p - s.x2[i]) > gap:
                x2[i] = p
                break
        A[i] = rng.normal(0, 1, (2, 2))
    truth = np.ones(x1.shape[0], bool)
    truth[out] = False
    if noise:
        x1[truth] += rng.normal(0, noise, (truth.sum(), 2))
        x2[truth] += rng.normal(0, noise, (truth.sum(), 2))
    if affine_noise:
        A[truth] = A[truth] @ (np.eye(2) + rng.normal(0, affine_noise, (truth.sum(), 2, 2)))
    return s, x1, x2, A, truth


def h_error(H, s):
    """Mean transfer error (px) of H on the scene's exact points."""
    return float(transfer_error(H, s.x1, s.x2).mean())


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scoring", ["msac", "magsac"])
def test_exact_inliers_found_exactly(method, scoring):
    s, x1, x2, A, truth = planted(1)
    r = ransac_homography(x1, x2, A, s.F, method, threshold=2.0, seed=0, scoring=scoring)
    assert r.success and r.reason == ""
    np.testing.assert_array_equal(r.inliers, truth)
    assert r.n_inliers == truth.sum()
    assert h_error(r.H, s) < 1e-6
    assert r.H[2, 2] == pytest.approx(1.0)
    np.testing.assert_allclose(r.H, s.H, rtol=1e-6, atol=1e-8 * np.abs(s.H).max())
    # score = Σ ρ(r²): zero on the inliers, the loss's cap on each outlier
    # (t² for MSAC, (5 t)² for MAGSAC++ with its default cut-off)
    cap = 4.0 if scoring == "msac" else 100.0
    assert r.score == pytest.approx((~truth).sum() * cap, rel=1e-9)
    assert r.residuals.shape == (x1.shape[0],) and np.all(r.residuals[truth] < 1e-12)
    assert 1 <= r.iterations <= 10000 and r.refinements >= 1


@pytest.mark.parametrize("method", METHODS)
def test_unnormalized_lin_forms_also_exact(method):
    """normalize=False (the paper's LIN forms on raw pixels): same inliers, exact H."""
    s, x1, x2, A, truth = planted(1)
    r = ransac_homography(x1, x2, A, s.F, method, threshold=2.0, seed=0, normalize=False)
    np.testing.assert_array_equal(r.inliers, truth)
    assert h_error(r.H, s) < 1e-6


@pytest.mark.parametrize("method", METHODS)
def test_noisy_inliers_recovered(method):
    s, x1, x2, A, truth = planted(2, n_inliers=150, n_outliers=100, noise=0.5,
                                  affine_noise=0.02, gap=30.0)
    r = ransac_homography(x1, x2, A, s.F, method, threshold=3.0, seed=0)
    assert not np.any(r.inliers & ~truth)          # no gross outlier accepted
    assert r.inliers[truth].mean() > 0.9           # σ = 0.5 px: P(‖e‖ > 3 px) ≈ 0
    assert h_error(r.H, s) < 0.5


@pytest.mark.parametrize("scoring", ["msac", "magsac"])
def test_same_seed_same_result(scoring):
    s, x1, x2, A, _ = planted(3, noise=0.3, affine_noise=0.01)
    a = ransac_homography(x1, x2, A, s.F, "ha", seed=7, scoring=scoring)
    b = ransac_homography(x1, x2, A, s.F, "ha", seed=7, scoring=scoring)
    np.testing.assert_array_equal(a.H, b.H)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    assert (a.iterations, a.score, a.refinements) == (b.iterations, b.score, b.refinements)
    # another seed draws other samples but finds the same inlier set, and the
    # final fit on it the same minimum: to LM's convergence tolerance for
    # MSAC, to that of three re-weighting rounds (which start from the
    # seed's own best model) for MAGSAC++
    c = ransac_homography(x1, x2, A, s.F, "ha", seed=8, scoring=scoring)
    np.testing.assert_array_equal(a.inliers, c.inliers)
    rtol = 1e-5 if scoring == "msac" else 1e-3
    np.testing.assert_allclose(a.H, c.H, rtol=rtol, atol=1e-9)
    assert h_error(a.H, s) < 0.2 and h_error(c.H, s) < 0.2


def test_result_is_immutable():
    s, x1, x2, A, _ = planted(4)
    r = ransac_homography(x1, x2, A, method="ha")
    assert isinstance(r, RansacResult) and r.H is r.model
    with pytest.raises(Exception):
        r.iterations = 0
    with pytest.raises(ValueError):
        r.inliers[0] = not r.inliers[0]


def test_exported_at_package_level():
    assert hafpipe.ransac_homography is ransac_homography
    assert "ransac_homography" in hafpipe.__all__


@pytest.mark.parametrize("kwargs, match", [
    (dict(threshold=0.0), "threshold"),
    (dict(threshold=float("nan")), "threshold"),
    (dict(confidence=0.0), "confidence"),
    (dict(confidence=1.5), "confidence"),
    (dict(max_iterations=0), "max_iterations"),
    (dict(max_iterations=2.5), "max_iterations"),
    (dict(method="nope"), "unknown method"),
    (dict(method="ha", affines=None), "needs affines"),
    (dict(method="haf", F=None), "fundamental"),
])
def test_bad_parameters_raise_input_error(kwargs, match):
    s, x1, x2, A, _ = planted(5)
    args = dict(affines=A, F=s.F, method="ha")
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        ransac_homography(x1, x2, **args)


def test_bad_arrays_raise_input_error():
    s, x1, x2, A, _ = planted(5)
    bad = x1.copy()
    bad[3, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        ransac_homography(bad, x2, A)
    with pytest.raises(InputError, match="rows"):
        ransac_homography(x1, x2[:-1], A)
    with pytest.raises(InputError, match="at least 4"):
        ransac_homography(x1[:3], x2[:3], method="dlt")


def test_no_plane_raises_estimation_error():
    rng = np.random.default_rng(6)
    x1 = rng.uniform(0, 800, (40, 2))
    x2 = rng.uniform(0, 800, (40, 2))
    with pytest.raises(EstimationError, match="no model with at least 20 inliers"):
        ransac_homography(x1, x2, method="dlt", threshold=1.0, min_inliers=20,
                          max_iterations=300)


def test_generic_ransac_returns_failure_as_value():
    rng = np.random.default_rng(6)
    x1 = rng.uniform(0, 800, (40, 2))
    x2 = rng.uniform(0, 800, (40, 2))
    est = HomographyEstimator(prepare(x1, x2, method="dlt"))
    r = ransac(est, 1.0, max_iterations=200, min_support=20)
    assert not r.success and r.model is None and "20 inliers" in r.reason
    assert r.iterations == 200 and not r.inliers.any()


def test_residuals_are_squared_pixels_despite_normalization():
    s, x1, x2, A, _ = planted(7)
    problem = prepare(x1, x2, A, None, "ha")
    est = HomographyEstimator(problem)
    T1, T2 = problem.norm.T1, problem.norm.T2
    Hn = T2 @ s.H @ np.linalg.inv(T1)                              # pixels → normalized
    H2 = s.H + np.array([[0, 0, 3.0], [0, 0, 0], [0, 0, 0]])      # shifted along u
    Hn2 = T2 @ H2 @ np.linalg.inv(T1)
    r2 = est.residuals(np.stack([Hn, Hn2]))
    expected = np.stack([transfer_error(s.H, x1, x2), transfer_error(H2, x1, x2)]) ** 2
    np.testing.assert_allclose(r2, expected, rtol=1e-9, atol=1e-12)


def test_sample_ok_orientation():
    s, x1, x2, A, truth = planted(8)
    est_ha = HomographyEstimator(prepare(x1, x2, A, None, "ha"))
    good = np.flatnonzero(truth)[:2]
    flipped = A.copy()
    flipped[good[1]] = flipped[good[1]] @ np.diag([1.0, -1.0])  # reflection: det < 0
    est_flip = HomographyEstimator(prepare(x1, x2, flipped, None, "ha"))
    assert est_ha.sample_ok(good[None])[0]
    assert not est_flip.sample_ok(good[None])[0]
    # DLT: a square onto itself passes, onto a bow-tie (two corners swapped)
    # reverses some of its four triangles but not all.
    sq = np.array([[0, 0], [100, 0], [100, 100], [0, 100.0]])
    bow = sq[[0, 1, 3, 2]]
    sample = np.arange(4)[None]
    assert HomographyEstimator(prepare(sq, sq * 2 + 5, method="dlt")).sample_ok(sample)[0]
    assert HomographyEstimator(prepare(sq, sq[:, ::-1], method="dlt")).sample_ok(sample)[0]
    assert not HomographyEstimator(prepare(sq, bow, method="dlt")).sample_ok(sample)[0]


def test_required_iterations():
    # w = 0.5, m = 4, p = 0.99: log(0.01) / log(1 − 1/16) = 71.4 → 72
    assert required_iterations(50, 100, 4, 0.99, 10**6) == 72
    assert required_iterations(100, 100, 4, 0.99, 1000) == 1
    assert required_iterations(0, 100, 4, 0.99, 1000) == 1000
    assert required_iterations(1, 100, 4, 0.99, 1000) == 1000
    assert required_iterations(50, 100, 2, 1.0, 1000) == 1000


class MeanEstimator:
    """A toy 1-D model (a constant) to test the generic loop in isolation."""

    sample_size = 1

    def __init__(self, y, reject=()):
        self.y = np.asarray(y, float)
        self.n = self.y.size
        self.reject = set(reject)
        self.solved = 0

    def solve(self, idx):
        self.solved += idx.shape[0]
        return self.y[idx[:, 0]].copy(), np.ones(idx.shape[0], bool)

    def residuals(self, models, out=None):
        r = (self.y[None, :] - np.asarray(models)[:, None]) ** 2
        if out is None:
            return r
        out[...] = r
        return out

    def refine(self, inliers, model=None, final=False):
        return float(self.y[inliers].mean()) if inliers.any() else None

    def sample_ok(self, idx):
        return np.array([i not in self.reject for i in idx[:, 0]])


class NoSampleTest:
    """An estimator without the optional ``sample_ok``."""

    sample_size = 1
    n = 3

    def solve(self, idx):
        return np.zeros(len(idx)), np.ones(len(idx), bool)

    def residuals(self, models, out=None):
        return np.zeros((len(models), self.n))

    def refine(self, inliers, model=None, final=False, weights=None, repeat=False):
        return 0.0


def test_estimator_protocol_leaves_sample_ok_optional():
    from hafpipe.robust.ransac import Estimator

    assert isinstance(NoSampleTest(), Estimator)
    assert isinstance(MeanEstimator([1.0, 2.0]), Estimator)
    assert ransac(NoSampleTest(), 0.5, max_iterations=5, seed=0).success


def test_generic_loop_adaptive_stop_and_counts():
    y = np.r_[np.full(80, 5.0), np.linspace(100, 200, 20)]
    est = MeanEstimator(y)
    r = ransac(est, 0.5, confidence=0.99, max_iterations=1000, seed=0)
    assert r.success and r.model == 5.0 and r.inliers.sum() == 80
    # w = 0.8, m = 1, p = 0.99 → k = ⌈log 0.01 / log 0.2⌉ = 3; the loop stops at
    # the first sample that is both an inlier and at least the third.
    k = required_iterations(80, 100, 1, 0.99, 1000)
    assert k == 3
    first_inlier = int(np.argmax(np.random.default_rng(0).integers(0, 100, 1000) < 80))
    assert r.iterations == max(k, first_inlier + 1)
    # confidence 1 evaluates exactly max_iterations samples, whatever the batch size.
    for b in (1, 7, 64):
        r = ransac(MeanEstimator(y), 0.5, confidence=1.0, max_iterations=150, seed=1,
                   batch_size=b)
        assert r.iterations == 150


def test_generic_loop_batch_size_does_not_change_samples():
    # Without LO the result is exactly that of the one-sample-at-a-time loop.
    rng = np.random.default_rng(9)
    y = np.r_[rng.normal(0, 0.1, 30), rng.uniform(5, 50, 70)]
    results = [ransac(MeanEstimator(y), 0.3, confidence=0.95, max_iterations=500, seed=3,
                      batch_size=b, lo_iterations=0, final_refine=False) for b in (1, 5, 64)]
    for r in results[1:]:
        assert r.iterations == results[0].iterations
        assert r.model == results[0].model


def test_sample_ok_rejections_count_as_iterations():
    y = np.r_[np.full(10, 1.0), np.full(90, 50.0)]
    est = MeanEstimator(y, reject=range(10, 100))   # only inlier samples pass
    r = ransac(est, 0.5, confidence=1.0, max_iterations=40, seed=0, min_support=5)
    assert r.iterations == 40 and r.model == 1.0
    assert 0 < est.solved < 40                     # rejected samples were not solved


def test_lm_matches_refine_cost_and_minimum():
    s, x1, x2, A, truth = planted(10, n_inliers=80, n_outliers=0, noise=0.7,
                                  affine_noise=0.03)
    for method in ("ha", "haf", "dlt", "3pt"):
        p = prepare(x1, x2, A, s.F, method, point_sigma=0.7)
        H0, ok = p.solve()
        X = np.column_stack([p.x1, np.ones(p.n)])
        Au = p.A
        r, J = _terms(H0, X, p.x2, Au, p.point_w, p.affine_w)
        ref = _residuals(H0, p.x1, p.x2, Au, p.point_w, p.affine_w)
        mine = r[:, :2].ravel() if Au is None else np.r_[r[:, :2].ravel(), r[:, 2:].ravel()]
        np.testing.assert_allclose(mine, ref, rtol=1e-12, atol=1e-12)
        # Jacobian against central differences
        eps = 1e-6
        for k in (0, 4, 7, 8):
            d = np.zeros(9)
            d[k] = eps
            rp, _ = _terms(H0 + d.reshape(3, 3), X, p.x2, Au, p.point_w, p.affine_w)
            rm, _ = _terms(H0 - d.reshape(3, 3), X, p.x2, Au, p.point_w, p.affine_w)
            np.testing.assert_allclose(J[:, :, k], (rp - rm) / (2 * eps), rtol=1e-5,
                                       atol=1e-6 * np.abs(J).max())

        def cost(H):
            e = _residuals(H, p.x1, p.x2, Au, p.point_w, p.affine_w)
            return float(e @ e)
        Hl = lm_refine(H0, p.x1, p.x2, Au, p.basis, p.point_w, p.affine_w)
        Hs = refine_homography(H0, p.x1, p.x2, Au, p.basis, p.point_w, p.affine_w)
        assert cost(Hl) < cost(H0)
        assert cost(Hl) <= cost(Hs) * (1 + 1e-8)
        if p.basis is not None:   # stays compatible with F: H − M = e2 vᵀ
            M, e = p.basis
            np.testing.assert_allclose(np.cross(e, (Hl - M).T), 0, atol=1e-9 * np.abs(Hl).max())


def test_iterations_grow_with_outliers():
    low = planted(11, n_inliers=80, n_outliers=20)
    high = planted(11, n_inliers=30, n_outliers=70)
    it = [ransac_homography(x1, x2, A, s.F, "dlt", seed=0).iterations
          for s, x1, x2, A, _ in (low, high)]
    assert it[0] < it[1]
    # with exact data the final support is the truth, so the bound is met
    # the loop only stops once the bound of its best support (≤ the truth) is met
    s, x1, x2, A, truth = high
    r = ransac_homography(x1, x2, A, s.F, "dlt", seed=0, confidence=0.99)
    assert r.iterations >= required_iterations(int(truth.sum()), truth.size, 4, 0.99, 10000)


def test_robustness_bench_command_writes_tables(tmp_path):
    from click.testing import CliRunner

    from hafpipe.bench.robustness import cv2_implied_iterations, make_trial
    from hafpipe.cli import cli

    # OpenCV's RANSACUpdateNumIters: w = 0.5, m = 4, p = 0.999 → round(107.03)
    assert cv2_implied_iterations(500, 1000, 0.999, 10**6) == 107
    t = make_trial(0, 0.7, n=200)
    assert t.x1.shape == (200, 2) and t.clean1.shape == (60, 2)
    np.testing.assert_allclose(transfer_error(t.H, t.clean1, t.clean2), 0, atol=1e-6)

    out = tmp_path / "bench"
    res = CliRunner().invoke(cli, ["bench", "robustness", "--out", str(out), "--seeds", "2",
                                   "--points", "200", "--outliers", "50,80",
                                   "--speed-trials", "2", "--blas-threads", "0"])
    assert res.exit_code == 0, res.output
    rows = (out / "robustness.csv").read_text().splitlines()
    assert rows[0].startswith("outlier_ratio,seed,method")
    from hafpipe.bench.robustness import METHODS
    assert len(METHODS) == 7 and len(rows) == 1 + 2 * 2 * len(METHODS)
    md = (out / "robustness.md").read_text()
    assert "| HA-RSC |" in md and "| HA-RSC (MSAC) |" in md
    speed = (out / "speed.md").read_text()
    from hafpipe.solvers import kernels
    assert "× cv2 MAGSAC" in speed and "| cv2 RANSAC |" in speed
    assert ("| HA-RSC (numpy reference) |" in speed) == kernels.AVAILABLE


def test_min_iterations_floor_overrides_adaptive_stop():
    """Clean data stops after a few samples, unless a floor is asked for."""
    from hafpipe.robust.ransac import ransac

    s = random_plane_scene(np.random.default_rng(3), n_points=60)
    est = HomographyEstimator(prepare(s.x1, s.x2, s.A, None, "ha"))
    quick = ransac(est, 2.0, seed=0)
    floored = ransac(est, 2.0, seed=0, min_iterations=120)
    assert quick.iterations < 120 <= floored.iterations
    assert floored.n_inliers == quick.n_inliers == 60


def test_sample_test_is_a_property_of_the_solver():
    """HomographyEstimator.sample_ok runs the test its solver declares: a DLT
    with no test accepts the bow-tie sample that the "triangles" test rejects."""
    from dataclasses import replace

    from hafpipe.solvers import SOLVERS
    from hafpipe.solvers.problem import Problem

    assert {m: s.sample_test for m, s in SOLVERS.items()} == {
        "dlt": "triangles", "3pt": None, "ha": "affine_det", "haf": "affine_det"}
    sq = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]])
    bow = sq[[0, 1, 3, 2]]
    sample = np.arange(4)[None]
    assert not HomographyEstimator(prepare(sq, bow, method="dlt")).sample_ok(sample)[0]
    plain = replace(SOLVERS["dlt"], sample_test=None)
    pb = prepare(sq, bow, method="dlt")
    est = HomographyEstimator(Problem(plain, sq, bow, normalization=pb.norm))
    assert est.sample_ok(sample)[0]


def test_robust_package_exports():
    import hafpipe
    from hafpipe import robust

    assert robust.ransac_homography is ransac_homography is hafpipe.ransac_homography
    assert robust.HomographyEstimator is HomographyEstimator


@pytest.mark.parametrize("method", ["ha", "haf"])
def test_points_only_lo_fits_ignore_the_affines(method):
    """``lo_fit="points"``: an LO fit of exact points is exact whatever the
    affines say; the joint fit (the default) is pulled by wrong affines."""
    s, x1, x2, A, truth = planted(5)
    bad = A.copy()
    bad[truth] = A[truth] @ np.array([[1.3, 0.2], [-0.1, 0.8]])   # every AC wrong
    problem = prepare(x1, x2, bad, s.F, method, True, 1.0, 0.05, None)
    errors = {}
    for lo_fit in ("points", "joint"):
        est = HomographyEstimator(problem, lo_fit=lo_fit)
        Hn = est.refine(truth, final=False)
        errors[lo_fit] = h_error(est.to_pixels(Hn), s)
    assert errors["points"] < 1e-6
    assert errors["joint"] > 1e-2
    # too few points for a points-only fit: the solver's own rows
    few = np.zeros_like(truth)
    few[np.flatnonzero(truth)[:3]] = True
    np.testing.assert_array_equal(HomographyEstimator(problem, lo_fit="points").refine(few),
                                  HomographyEstimator(problem, lo_fit="joint").refine(few))
    assert HomographyEstimator(problem, lo_fit="points").lo_sample_size == \
        7 * (3 if method == "haf" else 4)
    assert HomographyEstimator(problem).lo_sample_size == 7 * problem.solver.sample_size


def test_lo_fit_is_checked():
    s, x1, x2, A, _ = planted(6)
    with pytest.raises(InputError, match="lo_fit"):
        ransac_homography(x1, x2, A, method="ha", lo_fit="affine")
