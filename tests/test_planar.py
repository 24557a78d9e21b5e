"""The planar-vs-general scene decision of the fundamental stage and what
the later stages do with it: on one plane (plus outliers) F is not
determined, the decision says "planar", the segment stage searches every
match instead of F's inliers, and 3PT/HAF are skipped with the reason; on
two planes of a 3D scene it says "general" and nothing changes."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from hafpipe.config import load_config
from hafpipe.geometry import affine_from_homography, apply_homography
from hafpipe.io.runfiles import Fundamental
from hafpipe.pipeline import run_pipeline
from hafpipe.stages.fundamental import gric, robust_fundamental, sampson_distance, scene_model

H_TRUE = np.array([[0.8, 0.15, 40.0], [-0.1, 0.9, 25.0], [4e-4, -2e-4, 1.0]])
W, H_IMG = 640, 480


def _section(**kw):
    return {**load_config(None)["fundamental"], **kw}


def one_plane(rng, n=300, n_out=300, noise=0.7):
    """Matches of one plane (Gaussian noise in image 2) and uniform outliers."""
    x1 = rng.uniform([20, 20], [W - 20, H_IMG - 20], (n, 2))
    x2 = apply_homography(H_TRUE, x1) + rng.normal(0, noise, (n, 2))
    o1 = rng.uniform(0, [W, H_IMG], (n_out, 2))
    o2 = rng.uniform(0, [W, H_IMG], (n_out, 2))
    return np.vstack([x1, o1]), np.vstack([x2, o2]), np.arange(n + n_out) < n


def plane_affines(rng, x1, on):
    """ACs as a matcher gives them: the plane's Jacobian (+2 % noise) on the
    plane, random elsewhere."""
    A = rng.normal(0, 0.7, (len(x1), 2, 2))
    A[on] = affine_from_homography(H_TRUE, x1[on]) * (1 + rng.normal(0, 0.02, (on.sum(), 2, 2)))
    return A


def two_planes(rng, n=250, n_out=150, noise=0.3):
    """A 3D scene: two planes seen by a translating and rotating camera."""
    K = np.array([[700.0, 0, W / 2], [0, 700.0, H_IMG / 2], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.05, -0.2, 0.03]))[0]
    t = np.array([1.0, 0.1, 0.05])
    X = []
    for nrm, d in ((np.array([0.0, 0, 1]), 6.0), (np.array([0.8, 0, 0.6]), 5.0)):
        b1 = np.cross(nrm, [0, 1.0, 0])
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(nrm, b1)
        uv = rng.uniform(-2.5, 2.5, (n, 2))
        X.append(nrm * d + uv[:, :1] * b1 + uv[:, 1:] * b2)
    X = np.vstack(X)
    p1 = (K @ X.T).T
    p2 = (K @ (X @ R.T + t).T).T
    x1, x2 = p1[:, :2] / p1[:, 2:], p2[:, :2] / p2[:, 2:] + rng.normal(0, noise, (2 * n, 2))
    o1 = rng.uniform(0, [W, H_IMG], (n_out, 2))
    o2 = rng.uniform(0, [W, H_IMG], (n_out, 2))
    return np.vstack([x1, o1]), np.vstack([x2, o2])


def _decide(x1, x2, affines=None, **kw):
    sec = _section(**kw)
    cv2.setRNGSeed(0)
    F = robust_fundamental(x1, x2, sec)
    inl = sampson_distance(F, x1, x2) < sec["threshold"]
    return scene_model(x1, x2, F, inl, sec, affines=affines)


def test_one_plane_is_planar():
    rng = np.random.default_rng(0)
    x1, x2, on = one_plane(rng)
    model, ev, H = _decide(x1, x2, plane_affines(rng, x1, on))
    assert model == "planar", ev
    assert ev["n_h_inliers"] >= 250
    np.testing.assert_allclose(apply_homography(H, x1[:5]), apply_homography(H_TRUE, x1[:5]),
                               atol=2.0)
    json.dumps(ev)                                   # JSON-ready evidence


def test_two_planes_are_general():
    x1, x2 = two_planes(np.random.default_rng(1))
    model, ev, _ = _decide(x1, x2)
    assert model == "general", ev
    assert ev["share_f_explained_by_h"] < 0.85


def test_matches_kept_by_the_verified_homography_are_planar():
    """Matching on demand that kept only its verified H's matches: planar by
    construction, whatever F's extra support (here two planes' matches)."""
    from hafpipe.stages.fundamental import kept_by_homography

    x1, x2 = two_planes(np.random.default_rng(1))
    sec = _section()
    cv2.setRNGSeed(0)
    F = robust_fundamental(x1, x2, sec)
    inl = sampson_distance(F, x1, x2) < sec["threshold"]
    model, ev, _ = scene_model(x1, x2, F, inl, sec, kept_by_h=True)
    assert model == "planar" and "verified homography" in ev["rule"]
    level = {"max_tilt": 8.0, "matches": 900}
    assert kept_by_homography({"escalated": True, "levels": [{}, {**level, "kept": 80}]})
    assert not kept_by_homography({"escalated": True, "levels": [{}, {**level, "kept": 900}]})
    assert not kept_by_homography({"escalated": False, "levels": [level]})
    assert not kept_by_homography(None)


def test_forced_model_keeps_the_evidence():
    rng = np.random.default_rng(2)
    x1, x2, on = one_plane(rng)
    model, ev, _ = _decide(x1, x2, plane_affines(rng, x1, on), model="general")
    assert model == "general" and "auto: planar" in ev["rule"]


def test_gric_prefers_the_simpler_model_on_equal_residuals():
    e2 = np.full(100, 0.25)
    assert gric(e2, 1.0, 2, 8) < gric(e2, 1.0, 3, 7)


def test_fundamental_file_round_trip(tmp_path):
    f = Fundamental(F=np.eye(3) / np.sqrt(3), inliers=np.ones(5, bool), source="magsac",
                    calibrated=False, model="planar", evidence={"rule": "x", "n_h_inliers": 4},
                    plane_H=H_TRUE, fingerprint="abc")
    g = Fundamental.load(f.save(tmp_path / "fundamental.npz"))
    assert g.model == "planar" and g.evidence == {"rule": "x", "n_h_inliers": 4}
    np.testing.assert_allclose(g.plane_H, H_TRUE)
    assert g.f_undetermined
    old = Fundamental(F=np.eye(3) / np.sqrt(3), inliers=np.ones(5, bool), source="magsac",
                      calibrated=False, fingerprint="abc")
    h = Fundamental.load(old.save(tmp_path / "old.npz"))
    assert h.model is None and not h.f_undetermined


@pytest.fixture
def planar_run(tmp_path):
    """A run on external matches of one plane + outliers (uncalibrated)."""
    rng = np.random.default_rng(5)
    x1, x2, on = one_plane(rng, n=200, n_out=200, noise=0.9)
    img = (rng.uniform(0, 255, (H_IMG, W))).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    cv2.imwrite(str(tmp_path / "b.png"), img)
    txt = tmp_path / "m.txt"
    np.savetxt(txt, np.hstack([x1, x2]), fmt="%.4f")
    cfg = load_config(None, ['estimate.methods=["opencv", "ha", "haf", "3pt"]', 'segment.method="dlt"',
                             "render.render_3d=false"])
    return tmp_path, txt, cfg, on, x1, x2


def test_planar_run_segments_every_match_and_skips_f_methods(planar_run):
    tmp_path, txt, cfg, on, x1, x2 = planar_run
    out = tmp_path / "run"
    run_pipeline(tmp_path / "a.png", tmp_path / "b.png", out, cfg, matches_file=txt,
                 until="estimate")
    with np.load(out / "fundamental.npz") as d:
        assert str(d["model"]) == "planar"
        f_inliers = d["inliers"]
    with np.load(out / "planes.npz") as d:
        labels = d["labels"]
    plane = labels == 0
    # The plane holds (nearly) every true match, not only F's inliers.
    assert plane[on].mean() > 0.95
    assert (plane & ~f_inliers).sum() > 0 or f_inliers[on].all()
    est = json.loads((out / "estimates.json").read_text())
    methods = est["planes"][0]["methods"]
    for name in ("haf", "3pt"):
        assert methods[name]["H"] is None and "planar scene" in methods[name]["error"]
    assert methods["ha"]["H"] is not None
    summ = json.loads((out / "summary.json").read_text())
    assert summ["fundamental"]["model"] == "planar"
    assert summ["fundamental"]["evidence"]["n_h_inliers"] >= 150


def test_forced_general_keeps_todays_f_filter(planar_run):
    tmp_path, txt, cfg, on, x1, x2 = planar_run
    out = tmp_path / "run-general"
    cfg = load_config(None, ['estimate.methods=["opencv", "ha"]', 'segment.method="dlt"',
                             "render.render_3d=false", 'fundamental.model="general"'])
    run_pipeline(tmp_path / "a.png", tmp_path / "b.png", out, cfg, matches_file=txt,
                 until="segment")
    with np.load(out / "fundamental.npz") as d:
        f_inliers = d["inliers"]
        assert str(d["model"]) == "general"
    with np.load(out / "planes.npz") as d:
        labels = d["labels"]
    assert np.all(labels[~f_inliers] == -1)
