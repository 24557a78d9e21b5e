"""ASIFT/SIFT matching with local affine frames, against ground truth.

Synthetic pairs: a procedural texture and its warp by a known homography H,
so every match has a true transfer error ‖x2 − H(x1)‖ and a true local affine
J = ∂H(x)/∂x (``affine_from_homography``). Images are ~300×240 with tilts up
to 2 to keep the whole file at a few seconds on two cores.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from hafpipe import affine_from_homography
from hafpipe.errors import InputError
from hafpipe.features import (Features, MatchConfig, MatchTable, dedup_matches, detect,
                              keypoint_frames, match, match_features, view_offsets,
                              view_params)
from hafpipe.geometry import apply_homography

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"

# Bounds measured on these pairs (values seen: see the comments at each use)
# with a safety margin; they would be ~1 (100 %) with a wrong frame convention.
AC_MEDIAN_BOUND = 0.2


# ---------------------------------------------------------------------------
# Synthetic data
# ---------------------------------------------------------------------------

def texture(rng: np.random.Generator, w: int = 300, h: int = 240) -> np.ndarray:
    """Grey uint8 texture rich in SIFT blobs: multi-scale noise + ellipses."""
    img = np.zeros((h, w), np.float32)
    for sigma, amp in ((1.5, 40.0), (4.0, 60.0), (10.0, 60.0)):
        n = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), sigma)
        img += amp * n / n.std()
    for _ in range(60):
        centre = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        axes = (int(rng.uniform(3, 20)), int(rng.uniform(3, 20)))
        cv2.ellipse(img, centre, axes, rng.uniform(0, 180), 0, 360,
                    float(rng.uniform(-120, 120)), -1)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    return np.clip(128 + img, 0, 255).astype(np.uint8)


def centred(w, h, M):
    """``M`` applied about the image centre."""
    T = np.array([[1, 0, -w / 2], [0, 1, -h / 2], [0, 0, 1.0]])
    return np.linalg.inv(T) @ M @ T


def similarity_perspective(w, h, deg=25.0, s=0.9):
    """Rotation by ``deg``, scale ``s``, a little shear and perspective."""
    c, sn = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    R = np.array([[s * c, -s * sn, 0], [s * sn, s * c, 0], [0, 0, 1]])
    P = np.array([[1, 0.1, 0], [0.05, 1, 0], [0.3 / w, 0.15 / h, 1]])
    return centred(w, h, P @ R)


def tilted(w, h, t=2.0, phi=30.0):
    """Compression by 1/t along the direction ``phi`` (an out-of-plane tilt t)."""
    c, s = np.cos(np.deg2rad(phi)), np.sin(np.deg2rad(phi))
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    P = np.array([[1, 0, 0], [0, 1, 0], [0.2 / w, 0.1 / h, 1]])
    return centred(w, h, P @ R.T @ np.diag([1 / t, 1, 1.0]) @ R)


def warp_pair(H, seed=0):
    img1 = texture(np.random.default_rng(seed))
    h, w = img1.shape
    H = H(w, h)
    return img1, cv2.warpPerspective(img1, H, (w, h), flags=cv2.INTER_LINEAR), H


def rotation_angle(M):
    """(N, 2, 2) → (N,) degrees, the rotation of the nearest similarity."""
    return np.degrees(np.arctan2(M[:, 1, 0] - M[:, 0, 1], M[:, 0, 0] + M[:, 1, 1]))


def ac_errors(m: MatchTable, H):
    """Transfer error (px) and relative AC error ‖A − J‖_F / ‖J‖_F per match."""
    err = np.linalg.norm(apply_homography(H, m.x1) - m.x2, axis=1)
    J = affine_from_homography(H, m.x1)
    rel = np.linalg.norm(m.A - J, axis=(1, 2)) / np.linalg.norm(J, axis=(1, 2))
    return err, rel, J


CFG = MatchConfig(max_tilt=2.0)  # views: t = 1, √2 (4 rolls), 2 (5 rolls)


@pytest.fixture(scope="module")
def rotated():
    """Similarity + perspective warp, features and default matches."""
    img1, img2, H = warp_pair(similarity_perspective)
    f1, f2 = detect(img1, max_tilt=CFG.max_tilt), detect(img2, max_tilt=CFG.max_tilt)
    return dict(img1=img1, img2=img2, H=H, f1=f1, f2=f2, m=match_features(f1, f2, CFG))


@pytest.fixture(scope="module")
def tilt2():
    """A tilt-2 warp: where ASIFT must beat SIFT."""
    img1, img2, H = warp_pair(tilted)
    return dict(img1=img1, img2=img2, H=H, m=match(img1, img2, CFG))


# ---------------------------------------------------------------------------
# Views, offsets, frames
# ---------------------------------------------------------------------------

def test_view_params_follow_the_asift_rule():
    tilts, rolls = view_params(5)
    # 1 frontal view, then 4, 5, 8, 10, 15 rolls at t = √2, 2, 2√2, 4, 4√2
    levels, counts = np.unique(tilts, return_counts=True)  # float32 values, as OpenCV's
    np.testing.assert_allclose(levels, np.sqrt(2.0) ** np.arange(6), rtol=1e-6)
    assert counts.tolist() == [1, 4, 5, 8, 10, 15]
    for t in levels[1:]:
        r = rolls[np.isclose(tilts, t, rtol=1e-6)]
        np.testing.assert_allclose(np.diff(r), 72.0 / t, rtol=1e-5)
        assert r[0] == 0.0 and r[-1] < 180.0
    assert MatchConfig(max_tilt=4.0).n_tilts == 4
    assert MatchConfig(max_tilt=4 * np.sqrt(2)).n_tilts == 5


def test_view_params_reproduce_opencvs_constructor():
    """Our explicit view list gives exactly the keypoints of OpenCV's own list."""
    img = texture(np.random.default_rng(3), 160, 120)
    own = cv2.AffineFeature.create(cv2.SIFT.create(), 3)  # views from the constructor
    kps, _ = own.detectAndCompute(img, None)
    f = detect(img, max_tilt=np.sqrt(2.0) ** 3)
    assert len(kps) == len(f)
    np.testing.assert_array_equal([k.class_id for k in kps], f.view)
    raw = np.array([k.pt for k in kps]) - view_offsets(f.tilts, f.rolls)[f.view]
    np.testing.assert_allclose(raw, f.xy, atol=1e-4)


def test_keypoint_positions_are_unbiased_in_every_view():
    """Blobs at known centres: after ``view_offsets`` every view is centred.

    Raw ``kp.pt`` is off by up to ~2 px along the tilt direction (SIFT's +¼ px
    stretched by t, plus the nearest-neighbour subsampling's ½–1 px).
    """
    rng = np.random.default_rng(0)
    h, w = 200, 240
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.full((h, w), 60.0)
    centres = []
    for y in np.arange(20, h - 19, 28.0):
        for x in np.arange(20, w - 19, 28.0):
            c = (x + rng.uniform(-0.5, 0.5), y + rng.uniform(-0.5, 0.5))
            centres.append(c)
            img += 150 * np.exp(-((xx - c[0]) ** 2 + (yy - c[1]) ** 2) / (2 * 3.0 ** 2))
    centres = np.array(centres)
    f = detect(np.clip(img, 0, 255).astype(np.uint8), max_tilt=4.0)
    d = np.linalg.norm(f.xy[:, None] - centres[None], axis=-1)
    near, dist = d.argmin(axis=1), d.min(axis=1)
    for v in range(len(f.tilts)):
        sel = (f.view == v) & (dist < 3)
        assert sel.sum() >= 10, f"view {v}: too few blobs found"
        offset = np.median(f.xy[sel] - centres[near[sel]], axis=0)
        assert np.all(np.abs(offset) < 0.1), (v, f.tilts[v], f.rolls[v], offset)
    raw_bias = np.linalg.norm(view_offsets(f.tilts, f.rolls), axis=1)
    assert raw_bias.max() > 1.5  # the correction is not a no-op


def test_keypoint_frames_undo_the_view_pose():
    """``L · F = (size/2) R(angle)``: the frame is a rotated disc in the view."""
    rng = np.random.default_rng(1)
    n = 20
    size, angle = rng.uniform(2, 30, n), rng.uniform(0, 360, n)
    tilt, roll = rng.uniform(1, 6, n), rng.uniform(0, 180, n)
    F = keypoint_frames(size, angle, tilt, roll)
    for i in range(n):
        r = np.deg2rad(roll[i])
        L = np.diag([1 / tilt[i], 1]) @ np.array([[np.cos(r), -np.sin(r)],
                                                  [np.sin(r), np.cos(r)]])
        a = np.deg2rad(angle[i])
        expect = size[i] / 2 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        np.testing.assert_allclose(L @ F[i], expect, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.linalg.det(F)), (size / 2) ** 2 * tilt)


# ---------------------------------------------------------------------------
# Matching accuracy against ground truth
# ---------------------------------------------------------------------------

def test_matches_are_correct_and_affines_match_the_jacobian(rotated):
    m, H = rotated["m"], rotated["H"]
    err, rel, J = ac_errors(m, H)
    ok = err < 3
    assert len(m) > 500  # seen: ~1900
    assert ok.mean() > 0.85  # seen: 0.93
    assert np.median(err[ok]) < 0.5  # seen: 0.27 px
    assert np.median(rel[ok]) < AC_MEDIAN_BOUND  # seen: 0.12
    assert np.percentile(rel[ok], 90) < 0.4  # seen: 0.25
    # Orientation and scale of A: a transposed or mirrored frame would fail.
    det_ratio = np.linalg.det(m.A[ok]) / np.linalg.det(J[ok])
    assert abs(np.median(det_ratio) - 1) < 0.05  # seen: 1.01
    dang = (rotation_angle(m.A[ok]) - rotation_angle(J[ok]) + 180) % 360 - 180
    assert np.median(np.abs(dang)) < 5.0  # seen: 2.4°
    assert abs(np.median(dang)) < 1.0  # no systematic rotation
    # The wrong conventions really are far off (the test is discriminating).
    rel_t = np.linalg.norm(np.swapaxes(m.A, 1, 2) - J, axis=(1, 2)) / np.linalg.norm(J, axis=(1, 2))
    assert np.median(rel_t[ok]) > 0.5


def test_asift_beats_sift_on_a_tilted_plane(tilt2):
    m, H = tilt2["m"], tilt2["H"]
    err, rel, _ = ac_errors(m, H)
    ok = err < 3
    assert ok.sum() > 500 and ok.mean() > 0.75  # seen: 1000, 0.84
    assert np.median(rel[ok]) < AC_MEDIAN_BOUND  # seen: 0.14
    assert set(np.unique(m.view1[ok])) != {0}  # tilted views do the work
    sift = match(tilt2["img1"], tilt2["img2"], dict(method="sift"))
    err_s, _, _ = ac_errors(sift, H)
    assert ok.sum() > 5 * (err_s < 3).sum()  # seen: ~1000 vs ~60


def test_sift_mode(rotated):
    m = match(rotated["img1"], rotated["img2"], MatchConfig(method="sift"))
    err, rel, _ = ac_errors(m, rotated["H"])
    ok = err < 3
    assert len(m) > 200 and ok.mean() > 0.9  # seen: 680, 0.97
    assert np.median(rel[ok]) < 0.15  # seen: 0.11
    assert np.all(m.view1 == 0) and np.all(m.view2 == 0)
    f = detect(rotated["img1"], method="sift")
    # A SIFT frame is a similarity: F Fᵀ = (size/2)² I.
    FFt = f.frames @ np.swapaxes(f.frames, 1, 2)
    np.testing.assert_allclose(FFt, (f.size[:, None, None] / 2) ** 2 * np.eye(2), atol=1e-6)
    np.testing.assert_allclose(m.size1, f.size[m.idx1])


def test_no_two_matches_within_the_dedup_radius(rotated):
    m = rotated["m"]
    r = CFG.dedup_radius
    near1 = cKDTree(m.x1).query_pairs(r, output_type="ndarray")  # all pairs ≤ r in image 1
    assert len(near1) > 0  # distinct points this close do exist…
    i, j = near1.T
    assert np.all(np.linalg.norm(m.x2[i] - m.x2[j], axis=1) > r)  # …but not in both images
    assert (m.repeats > 1).mean() > 0.2  # views do repeat matches; seen: ~0.45
    # Without de-duplication there are many more (repeated) matches.
    raw = match_features(rotated["f1"], rotated["f2"], MatchConfig(max_tilt=2.0, dedup_radius=0.0))
    assert len(raw) > 1.3 * len(m)
    assert raw.repeats.sum() >= m.repeats.sum()


def test_dedup_keeps_the_best_ratio():
    x1 = np.array([[10, 10], [10.5, 10], [10, 10.4], [50, 50], [10.3, 30]], float)
    x2 = np.array([[20, 20], [20, 20.5], [20.3, 20], [60, 60], [20, 20.2]], float)
    rank = np.array([0.5, 0.3, 0.7, 0.2, 0.1])
    keep, repeats = dedup_matches(x1, x2, rank, 1.0)
    # 0, 1, 2 coincide in both images: 1 (ratio 0.3) survives; 4 is near in
    # image 2 only, 3 is far: both survive.
    assert keep.tolist() == [False, True, False, True, True]
    assert repeats.tolist() == [0, 3, 0, 1, 1]
    keep0, _ = dedup_matches(x1, x2, rank, 0.0)
    assert keep0.all()


def test_matches_are_sorted_by_ratio_and_pass_the_test(rotated):
    m = rotated["m"]
    assert np.all(np.diff(m.ratio) >= 0)
    assert np.all(m.ratio < CFG.ratio)
    f1, f2 = rotated["f1"], rotated["f2"]
    np.testing.assert_array_equal(m.x1, f1.xy[m.idx1])
    np.testing.assert_array_equal(m.view2, f2.view[m.idx2])
    np.testing.assert_allclose(m.A, f2.frames[m.idx2] @ np.linalg.inv(f1.frames[m.idx1]))
    d = np.linalg.norm(f1.descriptors[m.idx1] - f2.descriptors[m.idx2], axis=1)
    np.testing.assert_allclose(m.distance, d, rtol=1e-4)


def test_mutual_check_is_a_subset_with_more_correct(rotated):
    m = rotated["m"]
    mm = match_features(rotated["f1"], rotated["f2"], MatchConfig(max_tilt=2.0, mutual=True))
    assert 0 < len(mm) < len(m)
    ok = ac_errors(m, rotated["H"])[0] < 3
    ok_mutual = ac_errors(mm, rotated["H"])[0] < 3
    assert ok_mutual.mean() >= ok.mean()


def test_repeatable(rotated):
    again = match_features(rotated["f1"], rotated["f2"], CFG)
    np.testing.assert_array_equal(again.x1, rotated["m"].x1)
    np.testing.assert_array_equal(again.A, rotated["m"].A)


def test_downscaled_matching_reports_original_pixels(rotated):
    img1, H = rotated["img1"], rotated["H"]
    big = cv2.resize(rotated["img2"], None, fx=1.5, fy=1.5, interpolation=cv2.INTER_CUBIC)
    # x_big = (x + ½)·1.5 − ½
    S = np.array([[1.5, 0, 0.25], [0, 1.5, 0.25], [0, 0, 1.0]])
    m = match(img1, big, dict(method="sift", max_image_side=300))
    err, rel, _ = ac_errors(m, S @ H)
    ok = err < 3
    assert ok.mean() > 0.85 and np.median(err[ok]) < 0.5
    assert np.median(rel[ok]) < AC_MEDIAN_BOUND
    assert np.median(m.size2[ok] / m.size1[ok]) == pytest.approx(1.5 * 0.9, rel=0.1)


def test_progress_reports_each_stage(rotated):
    seen = []
    m = match(rotated["img1"], rotated["img2"], dict(method="sift"), progress=seen.append)
    assert [s.split(":")[0] for s in seen] == ["detect1", "detect2", "match"]
    assert seen[2].startswith(f"match: {len(m)} matches")


def test_images_of_different_sizes(rotated):
    crop = np.ascontiguousarray(rotated["img2"][20:200, 30:290])  # x2 − (30, 20)
    m = match(rotated["img1"], crop, dict(method="sift"))
    T = np.array([[1, 0, -30], [0, 1, -20], [0, 0, 1.0]])
    assert (ac_errors(m, T @ rotated["H"])[0] < 3).mean() > 0.85


# ---------------------------------------------------------------------------
# Bad input and degenerate cases
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("bad, message", [
    (np.zeros((0, 40), np.uint8), "empty"),
    (np.zeros((40, 40, 3), np.uint8), "2-D"),
    (np.zeros(40, np.uint8), "2-D"),
    (np.zeros((40, 40), np.float32), "uint8"),
    (np.zeros((40, 40), np.uint16), "uint8"),
    ([[0, 1], [2, 3]], "numpy array"),
    (np.zeros((10, 40), np.uint8), "at least 16 px"),
])
def test_bad_images_raise_input_error(bad, message):
    good = np.zeros((40, 40), np.uint8)
    with pytest.raises(InputError, match=message):
        match(bad, good)
    with pytest.raises(InputError, match=message):
        match(good, bad)
    with pytest.raises(InputError, match=message):
        detect(bad)


@pytest.mark.parametrize("options, message", [
    (dict(ratio=1.5), "ratio"),
    (dict(ratio=0), "ratio"),
    (dict(method="orb"), "method"),
    (dict(max_tilt=0.5), "max_tilt"),
    (dict(max_tilt=100.0), "max_tilt"),
    (dict(mutual=1), "mutual"),
    (dict(n_features=2.5), "n_features"),
    (dict(ratio_neighbours=1), "ratio_neighbours"),
    (dict(max_image_side=8), "max_image_side"),
    (dict(tilt_step=1.0), "tilt_step"),
    (dict(tilted_scale=0.0), "tilted_scale"),
    (dict(tilted_scale=1.5), "tilted_scale"),
    (dict(dedup_radius=float("nan")), "dedup_radius"),
    (dict(threshold=3), "unknown"),
])
def test_bad_config_raises_input_error(options, message):
    with pytest.raises(InputError, match=message):
        MatchConfig.from_dict(options)
    img = np.zeros((40, 40), np.uint8)
    with pytest.raises(InputError, match=message):
        match(img, img, options)


def test_too_few_features_give_empty_matches():
    """No keypoints (flat image) is not an error: the Matches are empty."""
    flat = np.full((64, 64), 128, np.uint8)
    f = detect(flat)
    assert isinstance(f, Features) and len(f) == 0 and f.frames.shape == (0, 2, 2)
    textured = texture(np.random.default_rng(0), 80, 64)
    for a, b in ((flat, flat), (flat, textured), (textured, flat)):
        m = match(a, b, dict(max_tilt=1.0))
        assert len(m) == 0
        assert m.x1.shape == (0, 2) and m.A.shape == (0, 2, 2) and m.ratio.shape == (0,)
    assert len(match(textured, textured, dict(max_tilt=1.0))) > 0


def test_matches_container():
    empty = MatchTable.empty()
    assert len(empty) == 0 and len(empty.correspondences()) == 0
    with pytest.raises(InputError, match="A"):
        MatchTable(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((3, 2, 2)),
                   *[np.zeros(2)] * 9)


def test_subset_and_correspondences(rotated):
    m = rotated["m"]
    sub = m.subset(m.ratio < 0.5)
    assert 0 < len(sub) < len(m) and np.all(sub.ratio < 0.5)
    ac = sub.correspondences()
    np.testing.assert_array_equal(ac.A, sub.A)
    assert ac.has_affines and len(ac) == len(sub)


# ---------------------------------------------------------------------------
# Real image (shared data, skipped where absent)
# ---------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.skipif(not (SHARED / "oxford_affine" / "graf").is_dir(),
                    reason="needs ../shared/data/oxford_affine")
def test_graffiti_1_to_2_against_its_true_homography():
    """Oxford 'graf' 1→2 at half size, H from H1to2p (x2 ≃ H x1)."""
    root = SHARED / "oxford_affine" / "graf"
    imgs = [cv2.imread(str(root / f"img{k}.ppm"), cv2.IMREAD_GRAYSCALE) for k in (1, 2)]
    s = 0.5
    imgs = [cv2.resize(im, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) for im in imgs]
    S = np.array([[s, 0, s / 2 - 0.5], [0, s, s / 2 - 0.5], [0, 0, 1.0]])
    H = S @ np.loadtxt(root / "H1to2p") @ np.linalg.inv(S)
    m = match(*imgs, dict(max_tilt=4.0))
    err, rel, _ = ac_errors(m, H)
    ok = err < 3
    assert ok.sum() > 2000 and ok.mean() > 0.8  # seen: 4400, 0.90
    assert np.median(rel[ok]) < AC_MEDIAN_BOUND  # seen: 0.18


def test_downscaling_below_the_minimum_side_is_an_input_error():
    img = np.zeros((20, 400), np.uint8)
    with pytest.raises(InputError, match="after downscaling"):
        match(img, img, dict(max_image_side=100))


# ---------------------------------------------------------------------------
# Tilted views simulated from a resampled image (match.tilted_scale)
# ---------------------------------------------------------------------------

def test_tilted_scale_keeps_view_0_and_resamples_the_tilted_views(rotated):
    """View 0 is the default's, bit for bit; the tilted views are the default
    detection of the half image, mapped back (x = (x' + ½)/s − ½, F = F'/s)."""
    img = rotated["img1"]
    f = detect(img, max_tilt=2.0, tilted_scale=0.5)
    ref = rotated["f1"]
    v0, r0 = f.view == 0, ref.view == 0
    np.testing.assert_array_equal(f.xy[v0], ref.xy[r0])
    np.testing.assert_array_equal(f.descriptors[v0], ref.descriptors[r0])
    h, w = img.shape
    small = cv2.resize(img, (round(w / 2), round(h / 2)), interpolation=cv2.INTER_AREA)
    g = detect(small, max_tilt=2.0)
    t, gt = ~v0, g.view > 0
    sx, sy = small.shape[1] / w, small.shape[0] / h
    np.testing.assert_array_equal(f.view[t], g.view[gt])
    np.testing.assert_array_equal(f.descriptors[t], g.descriptors[gt])
    np.testing.assert_allclose(f.xy[t], (g.xy[gt] + 0.5) / [sx, sy] - 0.5, atol=1e-12)
    np.testing.assert_allclose(f.frames[t], g.frames[gt] / np.array([sx, sy])[None, :, None],
                               atol=1e-12)
    assert f.image_shape == img.shape
    assert np.array_equal(np.unique(f.view), np.arange(len(f.tilts)))
    assert 0.2 * len(ref) < len(f) < 0.7 * len(ref)  # seen: 0.41


def test_tilted_scale_positions_are_unbiased_in_every_view():
    """Blobs at known centres, tilted views from the half image: each view's
    keypoints centred on the blobs (the offsets taken in the half image).

    Blobs twice the size of the full-scale test's: a blob of σ 3 px is one of
    σ 0.4 px across the half image's t = 4 views, where SIFT itself locates
    it to ±0.15 view px (measured on the half image detected directly)."""
    rng = np.random.default_rng(0)
    h, w = 480, 560
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.full((h, w), 60.0)
    centres = []
    for y in np.arange(48, h - 47, 64.0):
        for x in np.arange(48, w - 47, 64.0):
            c = (x + rng.uniform(-0.5, 0.5), y + rng.uniform(-0.5, 0.5))
            centres.append(c)
            img += 150 * np.exp(-((xx - c[0]) ** 2 + (yy - c[1]) ** 2) / (2 * 6.0 ** 2))
    centres = np.array(centres)
    f = detect(np.clip(img, 0, 255).astype(np.uint8), max_tilt=4.0, tilted_scale=0.5)
    d = np.linalg.norm(f.xy[:, None] - centres[None], axis=-1)
    near, dist = d.argmin(axis=1), d.min(axis=1)
    for v in range(len(f.tilts)):
        sel = (f.view == v) & (dist < 3)
        assert sel.sum() >= 10, f"view {v}: too few blobs found"
        offset = np.median(f.xy[sel] - centres[near[sel]], axis=0)
        assert np.all(np.abs(offset) < 0.15), (v, f.tilts[v], f.rolls[v], offset)  # seen: 0.11


def test_tilted_scale_matches_are_correct_with_their_jacobian(rotated):
    cfg = MatchConfig(max_tilt=2.0, tilted_scale=0.5)
    m = match(rotated["img1"], rotated["img2"], cfg)
    err, rel, J = ac_errors(m, rotated["H"])
    ok = err < 3
    assert len(m) > 300 and ok.mean() > 0.85
    assert np.median(err[ok]) < 0.5
    assert np.median(rel[ok]) < AC_MEDIAN_BOUND
    assert abs(np.median(np.linalg.det(m.A[ok]) / np.linalg.det(J[ok])) - 1) < 0.05


def test_tilted_scale_skipping_views_gives_the_later_views(rotated):
    """Matching on demand detects only the views after the first level's: the
    same keypoints as those views of one detection."""
    from hafpipe.features.asift import _detect

    cfg = MatchConfig(max_tilt=2.0, tilted_scale=0.5)
    full = _detect(rotated["img1"], cfg)
    later = _detect(rotated["img1"], cfg, skip_views=3)
    sel = full.view >= 3
    np.testing.assert_array_equal(later.view, full.view[sel])
    np.testing.assert_array_equal(later.xy, full.xy[sel])
    np.testing.assert_array_equal(later.frames, full.frames[sel])
