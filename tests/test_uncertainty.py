"""The first-order covariance of H and its propagation (hafpipe.solvers.covariance,
hafpipe.geometry.normals.normal_covariance), checked against ground truth:
exact data, Monte Carlo spread, finite differences, the run's JSON fields."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from hafpipe.geometry import apply_homography
from hafpipe.geometry.normals import (angle_between, normal_covariance, normal_from_homography,
                                      normal_sigma_deg)
from hafpipe.robust.homography import ransac_homography
from hafpipe.solvers.covariance import homography_covariance, unit_vector
from hafpipe.stages.estimate import uncertainty_fields
from hafpipe.stages.summary import plane_uncertainty
from hafpipe.synthetic import perturb_affines, random_plane_scene

SAMPLES = Path(__file__).resolve().parents[1] / "data_samples"
METHODS = ("dlt", "3pt", "ha", "haf")


def noisy(scene, rng, sigma, affine_rel=0.05):
    x1 = scene.x1 + rng.normal(0, sigma, scene.x1.shape)
    x2 = scene.x2 + rng.normal(0, sigma, scene.x2.shape)
    A = perturb_affines(scene.A, affine_rel, rng.normal(size=scene.A.shape))
    return x1, x2, A


@pytest.mark.parametrize("method", METHODS)
def test_covariance_vanishes_on_nearly_exact_data(method):
    rng = np.random.default_rng(3)
    scene = random_plane_scene(rng, n_points=30)
    x1, x2, A = noisy(scene, rng, 1e-6, 1e-8)
    r = ransac_homography(x1, x2, A, scene.F, method=method, threshold=1.0)
    c = r.covariance
    assert c is not None and c.cov.shape == (9, 9)
    assert c.dof == (3 if method in ("3pt", "haf") else 8)
    assert np.abs(c.cov @ c.unit).max() < 1e-6 * np.abs(c.cov).max()    # tangent to ‖u‖ = 1
    # σ̂₀ comes from the residuals: a micro-pixel of noise gives micro-pixel σ
    assert c.transfer_sigma(scene.x1).max() < 1e-4
    assert np.allclose(c.H, r.H)


@pytest.mark.parametrize("method", ["dlt", "haf"])
def test_predicted_transfer_covariance_matches_monte_carlo(method):
    rng = np.random.default_rng(11)
    scene = random_plane_scene(rng, n_points=30)
    test = scene.x1[:4]
    sigma, draws = 1.0, 120
    d2, err2, pred2 = [], [], []
    for k in range(draws):
        x1, x2, A = noisy(scene, rng, sigma)
        r = ransac_homography(x1, x2, A, scene.F, method=method, threshold=4 * sigma, seed=k)
        C = r.covariance.transfer_covariance(test)
        e = apply_homography(r.H, test) - apply_homography(scene.H, test)
        d2.append([v @ np.linalg.pinv(S, rcond=1e-8) @ v for v, S in zip(e, C)])
        err2.append(np.sum(e ** 2, axis=1))
        pred2.append(C[:, 0, 0] + C[:, 1, 1])
    # F-compatible H moves a point along its epipolar line only: rank-1 transfer
    dof = 1 if method == "haf" else 2
    d2 = np.asarray(d2)
    cover1 = np.mean(d2 < chi2.ppf(0.6827, dof))
    cover2 = np.mean(d2 < chi2.ppf(0.9545, dof))
    assert 0.58 < cover1 < 0.78 and 0.88 < cover2 < 0.99
    ratio = np.sqrt(np.mean(pred2) / np.mean(err2))
    assert 0.8 < ratio < 1.25


def test_normal_propagation_matches_finite_differences_and_monte_carlo():
    rng = np.random.default_rng(5)
    scene = random_plane_scene(rng, n_points=30)
    x1, x2, A = noisy(scene, rng, 1.0)
    c = ransac_homography(x1, x2, A, scene.F, method="ha", threshold=4.0).covariance
    K1, K2, R, t = scene.K1, scene.K2, scene.R, scene.t
    n0, _, cov_n = normal_covariance(c.H, c.cov, K1, K2, R, t)
    assert np.allclose(n0, normal_from_homography(c.H, K1, K2, R, t)[0])
    # an independent Jacobian: central differences on each of the 9 entries of u,
    # a step of 10⁻³ of that entry's σ (the entries' scales differ by 10⁶ in pixels)
    u = c.unit
    J = np.empty((3, 9))
    for i in range(9):
        du = np.zeros(9)
        du[i] = 1e-3 * np.sqrt(c.cov[i, i])
        J[:, i] = (normal_from_homography((u + du).reshape(3, 3), K1, K2, R, t)[0]
                   - normal_from_homography((u - du).reshape(3, 3), K1, K2, R, t)[0]) / (2 * du[i])
    ref = J @ c.cov @ J.T
    assert np.allclose(cov_n, ref, rtol=1e-4, atol=1e-6 * np.abs(ref).max())
    assert abs(cov_n @ n0 @ n0) < 1e-8 * np.trace(cov_n)        # tangent to the sphere
    # Monte Carlo of the map itself: draws of u from N(u, cov) give the same spread
    G = c.factor()
    samples = u + (G @ rng.normal(size=(G.shape[1], 4000))).T
    ns = np.array([normal_from_homography(s.reshape(3, 3), K1, K2, R, t)[0] for s in samples])
    rms = np.degrees(np.sqrt(np.mean(angle_between(ns, n0) ** 2)))
    assert np.isclose(rms, normal_sigma_deg(cov_n), rtol=0.08)


def test_homography_covariance_of_a_given_H_equals_the_fit_s():
    rng = np.random.default_rng(8)
    scene = random_plane_scene(rng, n_points=40)
    x1, x2, _ = noisy(scene, rng, 0.5)
    r = ransac_homography(x1, x2, method="dlt", threshold=3.0, point_sigma=1.5)
    inl = r.inliers
    c = homography_covariance(r.H, x1[inl], x2[inl], method="dlt", point_sigma=1.5)
    assert np.allclose(c.cov, r.covariance.cov, rtol=1e-6, atol=1e-12)
    # and the covariance does not depend on the coordinates: image 1 shifted
    # and scaled, H conjugated, the same transfer σ at the same points
    S = np.array([[2.0, 0, 30], [0, 2.0, -10], [0, 0, 1]])
    y1 = x1 * 2.0 + [30, -10]
    c3 = homography_covariance(r.H @ np.linalg.inv(S), y1[inl], x2[inl], method="dlt",
                               point_sigma=1.5)
    assert np.allclose(c3.transfer_sigma(y1), c.transfer_sigma(x1), rtol=1e-6)
    assert np.allclose(unit_vector(r.H), c.unit)


def test_json_fields_of_an_estimate_and_a_summary_plane():
    rng = np.random.default_rng(2)
    scene = random_plane_scene(rng, n_points=30)
    x1, x2, A = noisy(scene, rng, 0.5)
    r = ransac_homography(x1, x2, A, scene.F, method="haf", threshold=2.0)
    f = uncertainty_fields(r.covariance, x1[r.inliers])
    assert np.array(f["cov"]).shape == (9, 9) and f["cov_gauge"] == "family3"
    assert f["cov_dof"] == 3 and f["cov_sigma0_from"] == "points"
    s = f["transfer_sigma_px"]
    assert 0 < s["median"] <= s["max"] < 1.0
    assert uncertainty_fields(None, x1) == {"cov": None, "transfer_sigma_px": None}
    rec = {"id": 0, "methods": {"haf": {"H": r.H.tolist(), **f}, "rhe": {"H": None}}}
    u = plane_uncertainty(rec, {"method": "haf", "normal_sigma_deg": 0.5})
    assert u == {"method": "haf", "normal_sigma_deg": 0.5, "transfer_sigma_px": s}
    assert plane_uncertainty(rec, None)["normal_sigma_deg"] is None
    json.dumps(f)


@pytest.mark.slow
def test_run_writes_the_uncertainty_fields(tmp_path):
    from click.testing import CliRunner

    from hafpipe.cli.app import cli

    for p in SAMPLES.iterdir():
        shutil.copy(p, tmp_path / p.name)
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, [
        "-q", "run", str(tmp_path / "corner_1.png"), str(tmp_path / "corner_2.png"),
        "--cameras", str(tmp_path / "corner_1.P"), str(tmp_path / "corner_2.P"),
        "--out", str(out), "--config", "fast", "--until", "normals",
        "--set", 'estimate.methods=["dlt", "haf"]'])
    assert r.exit_code == 0, r.output
    est = json.loads((out / "estimates.json").read_text())
    nrm = {p["id"]: p for p in json.loads((out / "normals.json").read_text())["planes"]}
    summ = json.loads((out / "summary.json").read_text())
    truth = json.loads((SAMPLES / "truth.json").read_text())["planes"]
    for plane in est["planes"]:
        for e in plane["methods"].values():
            assert np.array(e["cov"]).shape == (9, 9)
            assert 0 < e["transfer_sigma_px"]["median"] <= e["transfer_sigma_px"]["max"]
        n = nrm[plane["id"]]
        assert 0 < n["normal_sigma_deg"] < 1.0 and np.array(n["normal_cov"]).shape == (3, 3)
        # the rendered sample's normals are within a few predicted σ of the truth
        err = min(np.degrees(angle_between(np.array(n["normal"]), np.array(t["normal"])))
                  for t in truth)
        assert err < 10 * n["normal_sigma_deg"] + 0.05
    for p in summ["planes"]:
        u = p["uncertainty"]
        assert u["method"] == p["normal_method"] == "haf"
        assert u["normal_sigma_deg"] == nrm[p["id"]]["normal_sigma_deg"]
        assert set(u["transfer_sigma_px"]) == {"median", "max"}


def test_ellipses_drawn_magnified_and_along_the_major_axis():
    from hafpipe.viz import draw_transfer_ellipses, ellipse_magnification

    covs = np.array([[[0.02 ** 2, 0.0], [0.0, 0.005 ** 2]]] * 2)
    assert ellipse_magnification(covs) == 200.0       # 0.02 px × 200 = 4 px ≤ 8 px
    assert ellipse_magnification(covs * 1e6) == 1.0   # 20 px: no shrinking
    img = np.zeros((120, 160), np.uint8)
    out, k = draw_transfer_ellipses(img, np.array([[40.0, 60.0], [120.0, 60.0]]), covs,
                                    np.array([0, 1]), legend=False)
    assert k == 200.0 and out.shape == (120, 160, 3)
    drawn = np.argwhere(out.any(axis=2))
    near = drawn[np.abs(drawn[:, 1] - 40) < 20]
    # semi-axes 4 px (u) and 1 px (v): wide, flat
    assert 6 <= np.ptp(near[:, 1]) <= 12 and np.ptp(near[:, 0]) <= 6
    with pytest.raises(Exception, match="covs must have shape"):
        draw_transfer_ellipses(img, np.zeros((2, 2)), np.zeros((3, 2, 2)))


def test_bench_uncertainty_command_writes_its_table(tmp_path):
    from click.testing import CliRunner

    from hafpipe.cli.app import cli

    r = CliRunner().invoke(cli, ["-q", "bench", "uncertainty", "--scenes", "2", "--draws", "3",
                                 "--sigmas", "1", "--no-real", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    md = (tmp_path / "uncertainty.md").read_text()
    assert "--scenes 2 --draws 3 --sigmas 1 --no-real" in md
    for method in ("DLT", "3PT", "HA", "HAF"):
        assert f"| {method} | 1 | 6 |" in md       # 2 scenes × 3 draws, each regime
    rows = (tmp_path / "uncertainty.csv").read_text().splitlines()
    assert rows[0].startswith("regime,method,sigma,n,") and len(rows) == 1 + 8
