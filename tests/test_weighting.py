"""The automatic affine σ (variance-component estimation) against the noise it
was given, from hundreds of ACs down to a handful."""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe import estimate_homography
from hafpipe.solvers.problem import prepare
from hafpipe.geometry import transfer_error
from hafpipe.solvers.refine import variance_factors
from hafpipe.synthetic import perturb_affines, random_plane_scene


def model_noise(rng, n, sigma_p=1.0, sigma_rel=0.03, method="ha"):
    """A scene whose noise follows the weighting model exactly: x2 with σ_p px per
    coordinate, each affine entry with σ_rel·‖A‖_F/2."""
    s = random_plane_scene(rng, n_points=n)
    x2 = s.x2 + rng.normal(0, sigma_p, s.x2.shape)
    A = perturb_affines(s.A, sigma_rel, rng.normal(0, 1, s.A.shape))
    return s, s.x1, x2, A


def test_perturb_affines_has_the_relative_error_it_is_given(rng):
    s = random_plane_scene(rng, n_points=4000)
    noise = rng.standard_normal(s.A.shape)
    for sigma in (0.01, 0.03):
        dA = perturb_affines(s.A, sigma, noise) - s.A
        rel = np.linalg.norm(dA, axis=(1, 2)) / np.linalg.norm(s.A, axis=(1, 2))
        assert np.sqrt(np.mean(rel ** 2)) == pytest.approx(sigma, rel=0.03)
    np.testing.assert_array_equal(perturb_affines(s.A, 0.0, noise), s.A)


@pytest.mark.parametrize("method", ["ha", "haf"])
def test_variance_factors_are_one_at_the_true_weights(rng, method):
    s, x1, x2, A = model_noise(rng, 400)
    pb = prepare(x1, x2, A, s.F, method, True, 1.0, 0.03)
    H = pb.fit(refine=True)
    _, _, A_n, pw, aw = pb.take()
    fp, fa = variance_factors(H, pb.x1, pb.x2, A_n, pb.basis, pw, aw)
    assert fp == pytest.approx(1.0, rel=0.12)
    assert fa == pytest.approx(1.0, rel=0.12)


@pytest.mark.parametrize("method", ["ha", "haf"])
@pytest.mark.parametrize("sigma_rel", [0.01, 0.05])
def test_sigma_estimate_with_many_acs(rng, method, sigma_rel):
    s, x1, x2, A = model_noise(rng, 180, sigma_rel=sigma_rel)
    pb = prepare(x1, x2, A, s.F, method, True, 1.0, None)
    sigma, H, t_weight = pb.variance_component_sigma()
    # the scale of the t model (ν = 4), a little below the σ of Gaussian data
    assert 0.8 * sigma_rel < sigma < 1.0 * sigma_rel
    assert np.median(t_weight) == pytest.approx(0.9, abs=0.1)
    assert np.all(pb.initial.t_weight == 1.0)       # the problem itself is unchanged
    assert transfer_error(pb.to_pixels(H), s.x1, s.x2).mean() < 0.3   # the fit at that σ


def test_sigma_estimate_of_a_large_set_uses_a_spread_subset(rng):
    """Above VCE_MAX_ACS the estimate comes from a subset: the same σ within
    sampling error, whatever the order, t weights for every AC, and no fit."""
    from hafpipe.solvers.problem import VCE_MAX_ACS

    s, x1, x2, A = model_noise(rng, 3 * VCE_MAX_ACS, sigma_rel=0.03)
    pb = prepare(x1, x2, A, None, "ha", True, 1.0, None)
    sigma, H, t_weight = pb.variance_component_sigma()
    assert H is None and 0.8 * 0.03 < sigma < 0.03
    assert np.all(t_weight != 1.0)
    perm = rng.permutation(len(x1))
    pp = prepare(x1[perm], x2[perm], A[perm], None, "ha", True, 1.0, None)
    assert pp.variance_component_sigma()[0] == pytest.approx(sigma, rel=1e-6)
    est = pb.estimate_affine_sigma()
    assert est.estimated and est.fit is None     # (after the outlier gate: another σ)


def test_sigma_estimate_is_not_biased_by_few_acs(rng):
    """Six ACs: a fit absorbs most of the point noise, but the redundancy
    correction keeps the median estimate near the truth (a plain ratio of
    residuals would be several times too large)."""
    est = []
    for _ in range(200):
        s, x1, x2, A = model_noise(rng, 6, sigma_rel=0.03)
        pb = prepare(x1, x2, A, None, "ha", True, 1.0, None)
        v = pb.variance_component_sigma()
        if v is not None:
            est.append(v[0])
    assert len(est) > 150
    assert np.median(est) == pytest.approx(0.03, rel=0.3)


def test_exact_data_keep_the_default_sigma(scene):
    pb = prepare(scene.x1, scene.x2, scene.A, None, "ha", True, 1.0, None)
    assert pb.variance_component_sigma() is None
    est = pb.estimate_affine_sigma()
    assert not est.estimated and est.weighting.sigma == pb.affine_sigma


def test_estimated_sigma_is_nearly_as_good_as_the_true_one(rng):
    """The sparse regime (eval vgg's): six ACs of 3 % error. HA with the σ
    estimated from those six is within 10 % of HA told the true σ, and beats
    the DLT of the same six points."""
    err = {"auto": [], "true": [], "dlt": []}
    for _ in range(150):
        s, x1, x2, A = model_noise(rng, 6, sigma_rel=0.03)
        for m in err:
            try:
                if m == "dlt":
                    H = estimate_homography(x1, x2, method="dlt")
                else:
                    H = estimate_homography(x1, x2, A, method="ha",
                                            affine_sigma=0.03 if m == "true" else None)
                err[m].append(float(transfer_error(H, s.x1, s.x2).mean()))
            except ValueError:
                err[m].append(np.inf)
    med = {m: np.median(v) for m, v in err.items()}
    assert med["auto"] < 1.1 * med["true"]
    assert med["auto"] < 0.9 * med["dlt"]


@pytest.mark.parametrize("method", ["ha", "haf"])
def test_lm_factors_equal_the_standalone_ones(rng, method):
    """lm_refine(factors=True) reuses its last Jacobian: same numbers as
    variance_factors at its result, and the same H as without factors."""
    from hafpipe.solvers.refine import lm_refine

    s, x1, x2, A = model_noise(rng, 40)
    pb = prepare(x1, x2, A, s.F, method, True, 1.0, 0.05)
    H0 = pb.solve()[0]
    _, _, A_n, pw, aw = pb.take()
    H, f = lm_refine(H0, pb.x1, pb.x2, A_n, pb.basis, pw, aw, factors=True)
    assert np.allclose(H, lm_refine(H0, pb.x1, pb.x2, A_n, pb.basis, pw, aw))
    ref = variance_factors(H, pb.x1, pb.x2, A_n, pb.basis, pw, aw)
    assert np.allclose(f, ref, rtol=1e-6)


def test_t_weights_discount_a_bad_affine_among_few(rng, monkeypatch):
    """Five ACs (too few for a points-only check), one affine 30 % off: the t
    model gives it a small weight and the others nearly full ones, and the H
    is better than with the Gaussian model (median over 60 planes)."""
    import hafpipe.solvers.problem as est

    def run(tdof):
        monkeypatch.setattr(est, "AFFINE_T_DOF", tdof)
        errors, w_bad, w_good = [], [], []
        r = np.random.default_rng(5)
        for _ in range(60):
            s, x1, x2, A = model_noise(r, 5, sigma_rel=0.02)
            A[0] = A[0] @ (np.eye(2) + r.normal(0, 0.3, (2, 2)))
            pb = prepare(x1, x2, A, None, "ha", True, 1.0, None)
            H, wt = pb.fit_weighted(refine=True)
            errors.append(float(transfer_error(pb.to_pixels(H), s.x1, s.x2).mean()))
            w_bad.append(wt.t_weight[0])
            w_good.append(np.median(wt.t_weight[1:]))
        return np.median(errors), np.median(w_bad), np.median(w_good)

    e_t, bad, good = run(4.0)
    e_gauss, _, _ = run(0.0)
    assert bad < 0.3 < 0.8 < good
    assert e_t < 0.9 * e_gauss


def test_problem_is_immutable_and_sigma_is_a_value(rng):
    """The σ estimate comes back as a value; the Problem and its arrays never change."""
    s, x1, x2, A = model_noise(rng, 60, sigma_rel=0.03)
    pb = prepare(x1, x2, A, None, "ha", True, 1.0, None)
    before = pb.affine_w.copy()
    est = pb.estimate_affine_sigma()
    assert est.estimated and est.weighting is not pb.initial
    assert est.weighting.sigma != pb.affine_sigma
    np.testing.assert_array_equal(pb.affine_w, before)
    with pytest.raises(AttributeError):
        pb.affine_sigma_scale = 2.0
    with pytest.raises(ValueError):
        pb.x1[0, 0] = 1.0
    # fits from the returned weighting use it: a solve at it differs from one at the initial
    Hi, _ = pb.solve()
    Hw, _ = pb.solve(weighting=est.weighting)
    assert not np.allclose(Hi, Hw, rtol=0, atol=1e-15)


def test_weighting_leaves_the_callers_arrays_writable():
    from hafpipe.solvers.weighting import AffineWeighting

    gate, t = np.ones(4), np.full(4, 0.5)
    wt = AffineWeighting(0.1, gate, t, None)
    gate[0] = 0.0                       # the caller's array is still its own
    assert gate.flags.writeable and t.flags.writeable
    assert not wt.gate.flags.writeable and not wt.t_weight.flags.writeable
    with pytest.raises(ValueError):
        wt.t_weight[0] = 2.0
