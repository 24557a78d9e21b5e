"""The RANSAC losses (MSAC, MAGSAC++) against their definitions, and RANSAC with
MAGSAC++ scoring against ground truth."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.stats import chi2

from hafpipe.errors import InputError
from hafpipe.robust.loss import MagsacLoss, MsacLoss, make_loss
from hafpipe.robust.homography import ransac_homography

sys.path.insert(0, str(Path(__file__).parent))
from test_ransac import h_error, planted  # noqa: E402


def test_msac_is_the_truncated_quadratic():
    loss = MsacLoss(2.0)
    r2 = np.array([0.0, 1.0, 3.99, 4.0, 25.0, np.nan, np.inf])
    assert np.array_equal(loss.cost_(r2.copy()), [0.0, 1.0, 3.99, 4.0, 4.0, 4.0, 4.0])
    assert loss.t2 == loss.inlier_t2 == loss.inlier_cost == 4.0
    assert np.array_equal(loss.weights(r2), [1, 1, 1, 0, 0, 0, 0])


@pytest.mark.parametrize("dof", [2, 4])
def test_magsac_weight_is_the_marginal_over_sigma(dof):
    """w(r) ∝ ∫ g(r | σ) dσ over σ ∈ [0, σ_max]: the density g of the residual
    norm, ∝ σ^-ν r^(ν−1) exp(−r²/2σ²) and zero beyond kσ, marginalised (MAGSAC++)."""
    tau_max = 10.0
    loss = MagsacLoss(2.0, tau_max, dof=dof)
    k = np.sqrt(chi2.ppf(0.99, dof))
    s_max = tau_max / k

    def marginal(r):
        g = lambda s: s ** -dof * r ** (dof - 1) * np.exp(-r * r / (2 * s * s))  # noqa: E731
        return quad(g, r / k, s_max, limit=200)[0]

    r = np.array([0.3, 1.0, 2.5, 5.0, 8.0, 9.9])
    ref = np.array([marginal(v) for v in r])
    got = loss.weights(r ** 2)
    # the table is normalised to w(0) = 1: compare shapes
    assert np.allclose(got / got[0], ref / ref[0], rtol=2e-3, atol=1e-5)
    assert loss.weights(np.array([0.0]))[0] == pytest.approx(1.0)
    assert np.all(loss.weights(np.array([tau_max ** 2, 200.0, np.nan])) == 0)


def test_magsac_loss_integrates_its_weight():
    """ρ' = w·r (IRLS), i.e. ρ(r) ∝ ∫₀^{r²} w d(r²); ρ(0) = 0, ρ(τ_max) = τ_max²."""
    loss = MagsacLoss(2.0, 10.0)
    r2 = np.linspace(0, 100, 20001)
    w = loss.weights(r2)
    integral = np.concatenate([[0], np.cumsum((w[1:] + w[:-1]) / 2 * np.diff(r2))])
    rho = loss.cost_(r2.copy())
    assert rho[0] == 0 and rho[-1] == pytest.approx(100.0)
    assert np.allclose(rho / 100.0, integral / integral[-1], atol=1e-4)
    assert np.all(np.diff(rho) >= 0)
    assert np.array_equal(loss.cost_(np.array([150.0, np.nan, np.inf])), [100.0] * 3)


def test_magsac_inlier_cost_separates_the_inliers():
    loss = MagsacLoss(2.0)                        # cut-off 5 × 2 px by default
    assert loss.max_threshold == 10.0
    r = np.array([0.0, 1.0, 1.999, 2.001, 5.0, 9.99, 12.0])
    cost = loss.cost_(r ** 2)
    assert np.array_equal(cost < loss.inlier_cost, r < 2.0)


@pytest.mark.parametrize("args, match", [
    (("huber", 2.0), "unknown scoring"),
    (("magsac", 2.0, 1.0), "at least the inlier threshold"),
    (("magsac", -1.0), "positive"),
    (("msac", 2.0, float("nan")), "positive"),
])
def test_make_loss_rejects_bad_input(args, match):
    with pytest.raises(InputError, match=match):
        make_loss(*args)


def test_magsac_is_more_accurate_than_msac_on_gaussian_noise():
    """σ = 1 px, threshold 3 px: MSAC's fit drops the inliers' tails, MAGSAC++
    weighs them in; over 12 planes with 50 % outliers its median error is lower."""
    errors = {"msac": [], "magsac": []}
    for seed in range(12):
        s, x1, x2, A, truth = planted(seed, n_inliers=100, n_outliers=100, noise=1.0,
                                      affine_noise=0.02)
        for scoring in errors:
            r = ransac_homography(x1, x2, A, method="ha", threshold=3.0, seed=seed,
                                  scoring=scoring)
            errors[scoring].append(h_error(r.H, s))
            assert np.mean(r.inliers[~truth]) < 0.05     # the outliers stay out
    assert np.median(errors["magsac"]) < 0.9 * np.median(errors["msac"])


def test_magsac_reports_inliers_at_the_threshold_not_the_cutoff():
    s, x1, x2, A, truth = planted(5, noise=1.0)
    r = ransac_homography(x1, x2, method="dlt", threshold=2.0, seed=1, scoring="magsac",
                          max_threshold=8.0)
    assert np.array_equal(r.inliers, r.residuals < 4.0)
    assert r.score <= len(x1) * 64.0


def test_ransac_homography_rejects_a_bad_scoring():
    s, x1, x2, A, truth = planted(0)
    with pytest.raises(InputError, match="unknown scoring"):
        ransac_homography(x1, x2, method="dlt", scoring="lmeds")
