"""The compiled kernels (hafpipe.solvers.kernels) against their numpy references.

Exact synthetic data: the compiled and the reference paths give the same
normal equations, LM fits, variance factors, covariances, affine residuals
and RANSAC results to 1e-9; noisy data: the same up to rounding; the same
seed gives the same result. No timings here (those are benchmarks).
"""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe import ransac_homography
from hafpipe.solvers import kernels
from hafpipe.solvers.covariance import fit_covariance
from hafpipe.solvers.problem import prepare
from hafpipe.solvers.refine import _broadcast_weights, _chart, _terms, lm_refine, variance_factors
from hafpipe.synthetic import random_plane_scene

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba not installed")

TOL = 1e-9


@pytest.fixture
def reference(monkeypatch):
    """Switch the callers to the numpy reference for the duration of a test."""
    def switch(on: bool):
        monkeypatch.setattr(kernels, "ENABLED", not on)
    return switch


def _data(seed, n=40, noise=0.0):
    rng = np.random.default_rng(seed)
    sc = random_plane_scene(rng, n_points=n)
    x1 = sc.x1 + rng.normal(0, noise, sc.x1.shape)
    x2 = sc.x2 + rng.normal(0, noise, sc.x2.shape)
    A = sc.A @ (np.eye(2) + rng.normal(0, 0.02 * noise, sc.A.shape))
    return sc, x1, x2, A


def _normalized(method, seed, noise=0.0, n=40):
    sc, x1, x2, A = _data(seed, n, noise)
    pb = prepare(x1, x2, A, sc.F, method, point_sigma=1.0)
    x1n, x2n, An, pw, aw = pb.take()
    Ht = pb.norm.T2 @ sc.H @ np.linalg.inv(pb.norm.T1)
    return pb, x1n, x2n, An, pw, aw, Ht / np.linalg.norm(Ht)


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@pytest.mark.parametrize("method", ["dlt", "3pt", "ha", "haf"])
@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_normal_equations_match_the_jacobian(method, noise):
    pb, x1, x2, A, pw, aw, Ht = _normalized(method, 3, noise)
    rng = np.random.default_rng(1)
    H = Ht + rng.normal(0, 1e-3, (3, 3))                  # off the optimum: r ≠ 0
    pw = pw * rng.uniform(0.5, 1.5, pw.shape)             # unequal weights
    n = len(x1)
    pwb, awb = _broadcast_weights(n, A, pw, aw)
    X = np.column_stack([x1, np.ones(n)])
    _, P = _chart(H, pb.basis)
    r, J = _terms(H, X, x2, A, pwb, awb)
    Jall, Jp = J.reshape(-1, 9) @ P, J[:, :2].reshape(-1, 9) @ P
    has_A = A is not None
    cost, N, g, r2p, Np, rmax = kernels.normal_equations(
        np.ascontiguousarray(H), X, np.ascontiguousarray(x2),
        np.ascontiguousarray(A) if has_A else np.zeros((1, 2, 2)), has_A,
        np.ascontiguousarray(pwb), np.ascontiguousarray(awb if has_A else pwb),
        np.ascontiguousarray(P), True)
    assert cost == pytest.approx(float(np.sum(r ** 2)), rel=TOL)
    assert r2p == pytest.approx(float(np.sum(r[:, :2] ** 2)), rel=TOL)
    assert _rel(N, Jall.T @ Jall) < TOL
    assert _rel(Np, Jp.T @ Jp) < TOL
    assert _rel(g, Jall.T @ r.reshape(-1)) < TOL
    assert rmax == pytest.approx(float(np.max(np.abs(r))), rel=TOL)


def test_a_point_at_infinity_counts_as_the_reference_does():
    pb, x1, x2, A, pw, aw, Ht = _normalized("ha", 4, 1.0)
    n = len(x1)
    pwb, awb = _broadcast_weights(n, A, pw, aw)
    X = np.column_stack([x1, np.ones(n)])
    # put point 0 on the line at infinity of H: h3·x = 0
    h3 = Ht[2]
    X[0, 1] = -(h3[0] * X[0, 0] + h3[2]) / h3[1]
    _, P = _chart(Ht, None)
    r, J = _terms(Ht, X, x2, A, pwb, awb)
    assert np.any(r == 1e6)
    Jall = J.reshape(-1, 9) @ P
    cost, N, g, _, _, rmax = kernels.normal_equations(
        np.ascontiguousarray(Ht), X, np.ascontiguousarray(x2), np.ascontiguousarray(A), True,
        np.ascontiguousarray(pwb), np.ascontiguousarray(awb), np.ascontiguousarray(P), False)
    assert cost == pytest.approx(float(np.sum(r ** 2)), rel=TOL)
    assert _rel(N, Jall.T @ Jall) < TOL
    assert rmax >= 1e6


@pytest.mark.parametrize("method", ["dlt", "3pt", "ha", "haf"])
@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_lm_refine_compiled_equals_reference(method, noise, reference):
    pb, x1, x2, A, pw, aw, Ht = _normalized(method, 5, noise)
    H0 = Ht + np.random.default_rng(2).normal(0, 2e-3, (3, 3))
    out = {}
    for ref in (False, True):
        reference(ref)
        out[ref] = lm_refine(H0, x1, x2, A, pb.basis, pw, aw, factors=True)
    (Hc, fc), (Hr, fr) = out[False], out[True]
    assert _rel(Hc / np.linalg.norm(Hc), Hr / np.linalg.norm(Hr)) < TOL
    for a, b in zip(fc, fr):
        assert (a is None) == (b is None)
        if a is not None:
            assert a == pytest.approx(b, rel=1e-7, abs=1e-12)
    if noise == 0.0:   # exact data: LM reaches the truth
        Hc = Hc / np.linalg.norm(Hc)
        assert _rel(Hc * np.sign(Hc[2, 2]), Ht * np.sign(Ht[2, 2])) < 1e-8


def test_lm_refine_without_a_step_returns_the_start_and_its_factors(reference):
    pb, x1, x2, A, pw, aw, Ht = _normalized("ha", 6, 1.0)
    out = {}
    for ref in (False, True):
        reference(ref)
        out[ref] = lm_refine(Ht, x1, x2, A, None, pw, aw, max_iterations=0, factors=True)
        assert out[ref][0] is Ht
    for a, b in zip(out[False][1], out[True][1]):
        assert a == pytest.approx(b, rel=1e-7)


@pytest.mark.parametrize("method", ["ha", "haf", "3pt"])
def test_variance_factors_and_covariance_compiled_equal_reference(method, reference):
    pb, x1, x2, A, pw, aw, Ht = _normalized(method, 7, 1.0)
    H = lm_refine(Ht, x1, x2, A, pb.basis, pw, aw)
    f, cov = {}, {}
    for ref in (False, True):
        reference(ref)
        f[ref] = variance_factors(H, x1, x2, A, pb.basis, pw, aw)
        cov[ref] = fit_covariance(pb, H)
    for a, b in zip(f[False], f[True]):
        assert (a is None) == (b is None)
        if a is not None:
            assert a == pytest.approx(b, rel=1e-7)
    assert _rel(cov[False].cov, cov[True].cov) < 1e-7 * max(1.0, np.abs(cov[True].cov).max())
    assert cov[False].sigma0 == pytest.approx(cov[True].sigma0, rel=1e-7)
    assert cov[False].sigma0_from == cov[True].sigma0_from


def test_affine_residuals_compiled_equal_reference(reference):
    pb, *_, Ht = _normalized("ha", 8, 1.0)
    idx = np.arange(0, pb.n, 2)
    reference(False)
    a = pb._affine_residuals2(Ht, idx)
    reference(True)
    b = pb._affine_residuals2(Ht, idx)
    assert _rel(a, b) < TOL


@pytest.mark.parametrize("method", ["3pt", "ha", "haf"])
def test_ransac_exact_data_compiled_equals_reference_and_is_repeatable(method, reference):
    sc, x1, x2, A = _data(9, n=60)
    rng = np.random.default_rng(0)
    bad = rng.choice(60, 20, replace=False)                 # 1/3 outliers
    x2 = x2.copy()
    x2[bad] += rng.uniform(-80, 80, (20, 2))
    out = []
    for ref in (False, False, True):
        reference(ref)
        out.append(ransac_homography(x1, x2, A, sc.F, method=method, threshold=2.0, seed=3))
    (a, b, r) = out
    assert np.array_equal(a.inliers, b.inliers) and np.array_equal(a.H, b.H)   # same seed
    assert np.array_equal(a.inliers, r.inliers)
    assert not a.inliers[bad].any()
    assert _rel(a.H, r.H) < TOL
    assert _rel(a.H, sc.H / sc.H[2, 2]) < 1e-8


def test_warm_up_compiles_everything():
    assert kernels.warm_up() >= 0.0


@pytest.mark.parametrize("scoring", ["msac", "magsac"])
def test_scoring_kernel_equals_residuals_and_loss(scoring):
    from hafpipe.robust.homography import HomographyEstimator
    from hafpipe.robust.loss import make_loss

    sc, x1, x2, A = _data(10, n=80, noise=1.0)
    x2 = x2.copy()
    x2[:30] += np.random.default_rng(1).uniform(-30, 30, (30, 2))   # costs at every level
    est = HomographyEstimator(prepare(x1, x2, A, None, "ha"))
    loss = make_loss(scoring, 2.0)
    models, ok = est.solve(np.random.default_rng(2).integers(0, 80, (16, 2)))
    models = models[ok]
    ref = loss.cost_(est.residuals(models))
    out = np.empty_like(ref)
    sums = est.score(models, loss, out)
    assert _rel(out, ref) < TOL
    assert _rel(sums, ref.sum(axis=1)) < TOL
    inf_model = np.zeros((1, 3, 3))            # maps every point to infinity: NaN → the cap
    out1 = np.empty((1, est.n))
    est.score(inf_model, loss, out1)
    assert np.all(out1 == loss.t2)


@pytest.mark.parametrize("method", ["ha", "haf"])
@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_variance_components_compiled_equal_reference(method, noise, reference):
    sc, x1, x2, A = _data(11, n=30, noise=noise)
    if noise:
        A = A @ (np.eye(2) + np.random.default_rng(3).normal(0, 0.03, A.shape))
    pb = prepare(x1, x2, A, sc.F, method, point_sigma=1.0)
    out = {}
    for ref in (False, True):
        reference(ref)
        out[ref] = pb.variance_component_sigma(np.arange(pb.n))
    a, b = out[False], out[True]
    assert (a is None) == (b is None)
    if noise == 0.0:
        assert a is None            # noise-free: nothing to estimate
        return
    assert a.sigma == pytest.approx(b.sigma, rel=TOL)
    assert _rel(a.H, b.H) < TOL
    assert _rel(a.t_weight, b.t_weight) < TOL


def test_bench_robustness_keeps_the_other_sections_of_speed_md(tmp_path):
    from hafpipe.bench.robustness import SPEED_BEGIN, SPEED_END, update_speed_file

    p = tmp_path / "speed.md"
    assert update_speed_file(p, "## A\n\nx\n").startswith("# Speed\n\n" + SPEED_BEGIN)
    p.write_text("# Speed\n\n## Matching\n\nm\n")
    first = update_speed_file(p, "## A\n\nx\n")
    assert first.startswith("# Speed\n\n## Matching\n\nm\n") and SPEED_END in first
    p.write_text(first + "\n## Render\n\nr\n")
    second = update_speed_file(p, "## A\n\ny\n")
    assert "## Matching\n\nm\n" in second and "## Render\n\nr\n" in second
    assert "y" in second and "\nx\n" not in second


def _same_up_to_sign(H, Href):
    """Largest relative difference of homographies (B, 3, 3) defined up to sign."""
    s = np.where(np.sum(H * Href, axis=(-2, -1)) < 0, -1.0, 1.0)[..., None, None]
    return _rel(H * s, Href)


@pytest.mark.parametrize("method", ["dlt", "3pt", "ha", "haf"])
@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_linear_solve_compiled_equals_reference(method, noise, reference):
    # Problem.solve: minimal samples in a batch, LO-sized and tall (QR-first) sets,
    # weighted by a per-member scale; and the points-only reference fit.
    sc, x1, x2, A = _data(12, n=150, noise=noise)
    pb = prepare(x1, x2, A, sc.F, method, point_sigma=1.0)
    rng = np.random.default_rng(4)
    k = pb.solver.sample_size
    cases = [(np.array([rng.choice(150, k, replace=False) for _ in range(40)]), None),
             (rng.choice(150, 14, replace=False), rng.uniform(0.1, 1.0, 14)),
             (np.arange(150), rng.uniform(0.1, 1.0, 150)),
             (np.arange(150), None)]
    for idx, scale in cases:
        out = {}
        for ref in (False, True):
            reference(ref)
            out[ref] = pb.solve(idx, scale, compiled=True)
        (H, ok), (Hr, okr) = out[False], out[True]
        assert np.array_equal(ok, okr)
        assert _same_up_to_sign(H, Hr) < TOL
        if noise == 0.0:
            Hp = pb.to_pixels(H)
            assert _rel(Hp[np.asarray(ok)] if Hp.ndim == 3 else Hp, sc.H / sc.H[2, 2]) < 1e-7
    out = {}
    for ref in (False, True):
        reference(ref)
        out[ref] = pb.reference_fit(np.arange(150), compiled=True)
    assert _same_up_to_sign(out[False], out[True]) < TOL


def test_linear_solve_flags_a_degenerate_sample_as_the_reference_does(reference):
    sc, x1, x2, A = _data(13, n=20)
    x1 = x1.copy()
    x2 = x2.copy()
    x1[1], x2[1] = x1[0], x2[0]                # two copies of one point
    x1[2] = 0.5 * (x1[0] + x1[3])              # three collinear points
    x1[4], x1[5] = 0.5 * (x1[0] + x1[3]) + 0.1 * (x1[3] - x1[0]), x1[3] + (x1[3] - x1[0])
    for method, idx in (("dlt", [[0, 1, 3, 6]]), ("dlt", [[0, 2, 3, 4]]),
                        ("3pt", [[0, 2, 3], [0, 1, 7]])):
        pb = prepare(x1, x2, A, sc.F, method, point_sigma=1.0)
        out = {}
        for ref in (False, True):
            reference(ref)
            out[ref] = pb.solve(np.array(idx), compiled=True)
        assert np.array_equal(out[False][1], out[True][1])
        assert not np.any(out[False][1])


@pytest.mark.parametrize("scoring", ["msac", "magsac"])
def test_evaluate_kernel_equals_residuals_loss_and_weights(scoring):
    from hafpipe.robust.homography import HomographyEstimator
    from hafpipe.robust.loss import make_loss

    sc, x1, x2, A = _data(14, n=80, noise=1.0)
    x2 = x2.copy()
    x2[:30] += np.random.default_rng(1).uniform(-30, 30, (30, 2))
    est = HomographyEstimator(prepare(x1, x2, A, None, "ha"))
    loss = make_loss(scoring, 2.0)
    H, ok = est.solve(np.arange(30, 80)[None])
    raw, row, w, total, n_in = est.evaluate(H[0], loss)
    ref = est.residuals(H)[0]
    assert _rel(raw, ref) < TOL
    assert _rel(row, loss.cost_(ref.copy())) < TOL
    assert _rel(w, loss.weights(ref)) < TOL
    assert total == pytest.approx(float(loss.cost_(ref.copy()).sum()), rel=TOL)
    assert n_in == int(np.count_nonzero(ref < loss.inlier_t2))
    assert 25 <= n_in <= 52                  # the 50 clean points, σ = 1 px, t = 2 px
    raw, row, w, total, n_in = est.evaluate(np.zeros((3, 3)), loss)   # NaN everywhere
    assert np.all(row == loss.t2) and np.all(w == 0.0) and n_in == 0


@pytest.mark.parametrize("method", ["dlt", "3pt", "ha", "haf"])
@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_lm_fit_on_a_subset_compiled_equals_reference(method, noise, reference):
    pb, x1, x2, A, pw, aw, Ht = _normalized(method, 15, noise, n=60)
    rng = np.random.default_rng(5)
    H0 = Ht + rng.normal(0, 1e-3, (3, 3))
    idx = np.sort(rng.choice(60, 45, replace=False))
    for scale in (None, rng.uniform(0.2, 1.0, 45)):
        out = {}
        for ref in (False, True):
            reference(ref)
            out[ref] = pb.lm_fit(H0, idx, scale, pb.initial)
        assert _rel(out[False], out[True]) < TOL
        if noise == 0.0:
            H = out[False] / out[False][2, 2]
            assert _rel(H, Ht / Ht[2, 2]) < 1e-8


def test_compiled_paths_check_their_index_sets():
    """The kernels have no bounds checks: an out-of-range, non-integer or
    mis-sized subset is an InputError on the compiled paths too (it read
    past the arrays before), and a boolean mask means its indices."""
    from hafpipe.errors import InputError

    sc, x1, x2, A = _data(3, n=60)
    pb = prepare(x1, x2, A, None, "ha")
    Hn = pb.solve(np.arange(60), compiled=True)[0]
    with pytest.raises(InputError, match=r"\[0, 60\)"):
        pb.solve(np.arange(10, 70), compiled=True)
    with pytest.raises(InputError, match="one value per index"):
        pb.solve(np.arange(10), np.ones(3), compiled=True)
    with pytest.raises(InputError, match="integers"):
        pb.solve(np.arange(10.0), compiled=True)
    with pytest.raises(InputError, match=r"\[0, 60\)"):
        fit_covariance(pb, Hn, np.arange(10, 70))
    with pytest.raises(InputError, match=r"\[0, 60\)"):
        pb.lm_fit(Hn, np.arange(-1, 20))
    mask = np.zeros(60, bool)
    mask[::2] = True
    got = pb.solve(mask, compiled=True)[0]
    ref = pb.solve(np.flatnonzero(mask), compiled=True)[0]
    np.testing.assert_allclose(got / np.linalg.norm(got), ref / np.linalg.norm(ref), atol=1e-12)
