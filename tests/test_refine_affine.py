"""Photometric AC refinement on synthetically warped, self-made textures."""
from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from hafpipe.errors import InputError
from hafpipe.features.refine_affine import RefineOptions, RefineStatus, refine_affines
from hafpipe.geometry import affine_from_homography, apply_homography

SIZE = (400, 300)  # width, height
H_TRUE = np.array([[0.92, 0.12, 14.0], [-0.08, 1.04, 6.0], [3e-4, -2e-4, 1.0]])


def texture(rng, shape):
    """Band-pass noise in [0, 1]: detail at 1.5, 4 and 12 px."""
    img = np.zeros(shape, np.float32)
    for sigma in (1.5, 4.0, 12.0):
        n = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), sigma)
        img += n / n.std()
    return (img - img.min()) / (img.max() - img.min())


def warp(img, H):
    return cv2.warpPerspective(img, H, SIZE, flags=cv2.INTER_CUBIC)


def inner_points(rng, H, n, margin=40):
    w, h = SIZE
    x1 = rng.uniform([margin, margin], [w - margin, h - margin], (4 * n, 2))
    y = apply_homography(H, x1)
    ok = (y[:, 0] > margin) & (y[:, 0] < w - margin) & (y[:, 1] > margin) & (y[:, 1] < h - margin)
    return x1[ok][:n]


def perturbed(rng, H, x1, affine=0.15, point=1.0):
    n = len(x1)
    A = affine_from_homography(H, x1)
    E = affine / np.sqrt(2) * rng.standard_normal((n, 2, 2))
    x2 = apply_homography(H, x1) + point / np.sqrt(2) * rng.standard_normal((n, 2))
    return x2, A @ (np.eye(2) + E)


def rel_err(A, B):
    return np.linalg.norm(A - B, axis=(1, 2)) / np.linalg.norm(B, axis=(1, 2))


@pytest.fixture(scope="module")
def pair():
    rng = np.random.default_rng(7)
    img1 = texture(rng, SIZE[::-1])
    return img1, warp(img1, H_TRUE)


@pytest.fixture(scope="module")
def acs():
    rng = np.random.default_rng(11)
    x1 = inner_points(rng, H_TRUE, 150)
    x2, A = perturbed(rng, H_TRUE, x1)
    return x1, x2, A


@pytest.mark.parametrize("photometric", [True, False])
def test_lk_recovers_known_affine(pair, acs, photometric):
    img1, img2 = pair
    x1, x2, A0 = acs
    A_true = affine_from_homography(H_TRUE, x1)
    assert np.median(rel_err(A0, A_true)) > 0.08          # the start is really off
    r = refine_affines(img1, img2, x1, x2, A0, patch_radius=15, photometric=photometric)
    ok = r.accepted
    assert ok.mean() > 0.9
    e = rel_err(r.A[ok], A_true[ok])
    assert np.median(e) < 0.01 and np.percentile(e, 90) < 0.02
    pe = np.linalg.norm(r.x2[ok] - apply_homography(H_TRUE, x1[ok]), axis=1)
    assert np.median(pe) < 0.1
    np.testing.assert_array_equal(r.x1, x1)                # x1 is kept fixed
    np.testing.assert_array_equal(r.A_initial, A0)
    assert np.all(r.ncc[ok] > 0.95) and np.all(r.converged[ok])
    assert np.all(np.isfinite(r.cov_A[ok])) and np.all(np.diagonal(r.cov_A[ok], 0, 1, 2) > 0)
    acs_out = r.correspondences()
    assert len(acs_out) == ok.sum()


def test_gain_bias_change_is_absorbed(pair, acs):
    img1, img2 = pair
    x1, x2, A0 = acs
    A_true = affine_from_homography(H_TRUE, x1)
    r = refine_affines(img1, 0.6 * img2 + 0.25, x1, x2, A0, 15, photometric=True)
    ok = r.accepted
    assert ok.mean() > 0.9
    assert np.median(rel_err(r.A[ok], A_true[ok])) < 0.01


def test_ecc_recovers_known_affine(pair, acs):
    img1, img2 = pair
    x1, x2, A0 = (a[:20] for a in acs)
    A_true = affine_from_homography(H_TRUE, x1)
    r = refine_affines(img1, img2, x1, x2, A0, 15, method="ecc")
    ok = r.accepted
    assert r.method == "ecc" and ok.mean() > 0.8
    assert np.median(rel_err(r.A[ok], A_true[ok])) < 0.01


def test_per_ac_radius_and_scale_change():
    """Radii from 6 to 40 px and image 2 at half scale (pyramid levels)."""
    rng = np.random.default_rng(3)
    img1 = texture(rng, SIZE[::-1])
    H = np.array([[0.5, 0.05, 90.0], [-0.04, 0.52, 70.0], [1e-4, 0.0, 1.0]])
    img2 = warp(img1, H)
    x1 = inner_points(rng, H, 80, margin=60)
    x2, A0 = perturbed(rng, H, x1, 0.1, 0.5)
    radius = rng.uniform(6, 40, len(x1))
    r = refine_affines(img1, img2, x1, x2, A0, patch_radius=radius)
    ok = r.accepted
    assert ok.mean() > 0.8
    assert np.median(rel_err(r.A[ok], affine_from_homography(H, x1[ok]))) < 0.02


def test_low_texture_and_noise_patches_rejected():
    rng = np.random.default_rng(5)
    h, w = SIZE[::-1]
    img1 = texture(rng, (h, w))
    img1[:, : w // 2] = 0.5                                   # flat left half
    img2 = img1.copy()
    # Right half of image 2: independent noise (no true correspondence).
    img2[:, w // 2:] = rng.random((h, w - w // 2)).astype(np.float32)
    img1[:, w // 2:] = rng.random((h, w - w // 2)).astype(np.float32)
    x1 = np.array([[60.0, 80.0], [100.0, 150.0], [300.0, 100.0], [320.0, 200.0]])
    A0 = np.repeat(np.eye(2)[None], 4, axis=0)
    r = refine_affines(img1, img2, x1, x1 + 0.3, A0, 12)
    assert r.status[0] == r.status[1] == RefineStatus.LOW_TEXTURE
    assert not r.accepted[2:].any()
    assert r.counts()["accepted"] == 0


def test_drift_and_border_rejections(pair):
    img1, img2 = pair
    x1 = np.array([[150.0, 150.0], [5.0, 150.0]])
    A = affine_from_homography(H_TRUE, x1)
    x2 = apply_homography(H_TRUE, x1) + [1.0, 0.0]
    r = refine_affines(img1, img2, x1, x2, A, 15, max_shift=0.5)
    assert r.status[0] == RefineStatus.POINT_DRIFT             # converged, but moved 1 px
    assert np.linalg.norm(r.x2[0] - apply_homography(H_TRUE, x1[:1])[0]) < 0.1
    assert r.status[1] == RefineStatus.OUT_OF_BOUNDS           # patch leaves image 1


def test_blocks_do_not_change_results(pair, acs):
    img1, img2 = pair
    x1, x2, A0 = (a[:60] for a in acs)
    r1 = refine_affines(img1, img2, x1, x2, A0, 15)
    r2 = refine_affines(img1, img2, x1, x2, A0, 15, block_size=16)
    np.testing.assert_array_equal(r1.status, r2.status)
    np.testing.assert_allclose(r1.A, r2.A, atol=1e-6)


def test_uint8_and_colour_inputs(pair, acs):
    img1, img2 = pair
    x1, x2, A0 = (a[:10] for a in acs)
    u1, u2 = ((im * 255).round().astype(np.uint8) for im in (img1, img2))
    r = refine_affines(cv2.cvtColor(u1, cv2.COLOR_GRAY2BGR), u2, x1, x2, A0, 15)
    assert r.accepted.mean() > 0.8


def test_input_errors(pair):
    img1, img2 = pair
    x = np.zeros((3, 2)) + 100
    A = np.repeat(np.eye(2)[None], 3, axis=0)
    with pytest.raises(InputError):
        refine_affines(img1, img2, x, x[:2], A)
    with pytest.raises(InputError):
        refine_affines(img1, img2, x, x, A[:, :1])
    with pytest.raises(InputError):
        refine_affines(img1, img2, x, x, A, patch_radius=[5, 5])
    with pytest.raises(InputError):
        refine_affines(img1, img2, x, x, A, patch_radius=1.0)
    with pytest.raises(InputError):
        refine_affines(img1, img2, x, x, A, no_such_option=1)
    with pytest.raises(InputError):
        RefineOptions(method="sift")
    with pytest.raises(InputError):
        refine_affines(img1[:, :, None, None], img2, x, x, A)
    empty = refine_affines(img1, img2, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)))
    assert len(empty) == 0


def test_affine_speed_command_writes_tables(tmp_path):
    from hafpipe.cli.bench.speed import affine_speed_command

    res = CliRunner().invoke(affine_speed_command,
                             ["--n", "40", "--ecc-n", "5", "--repeats", "1", "--no-graf",
                              "--planes", "2", "--radius", "10", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    with open(tmp_path / "affine_speed.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == ["lk", "ecc"]
    for r in rows:
        assert float(r["err_median"]) < 0.5 * float(r["err_init_median"])
    with open(tmp_path / "epipolar_gain.csv") as f:
        epi = list(csv.DictReader(f))
    assert all(float(r["err_median_after"]) < float(r["err_median_before"]) for r in epi)
