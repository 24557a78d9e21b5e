"""RHE (rotary homography estimation) on rendered textured planes."""
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from hafpipe.bench.rhe_speed import procedural_texture, rhe_speed, textured_plane_pair
from hafpipe.cli.bench.speed import rhe_speed_command
from hafpipe.errors import DegenerateConfigurationError, InputError
from hafpipe.geometry import transfer_error
from hafpipe.geometry.normals import angle_between
from hafpipe.solvers.rhe import (RHEOptions, homography_of_angle, rhe, rhe_bruteforce,
                                 rhe_many)

GRAF = Path(__file__).resolve().parents[1].parent / "shared/data/oxford_affine/graf/img1.ppm"

#: Coarse search resolution of the default options (π / 36 = 5°).
COARSE_STEP = np.pi / 36


def far_pairs(rng, x1, count, min_dist=60.0, border=0):
    pairs = []
    while len(pairs) < count:
        i, j = rng.choice(len(x1), 2, replace=False)
        if np.linalg.norm(x1[i] - x1[j]) >= min_dist:
            pairs.append((i, j))
    return np.array(pairs)


@pytest.fixture(scope="module")
def rendered():
    """Three rendered planes with their images (procedural textures)."""
    out = []
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        scene, im1, im2 = textured_plane_pair(rng)
        out.append((scene, im1, im2, far_pairs(rng, scene.x1, 4)))
    return out


def calib(s):
    return s.K1, s.K2, s.R, s.t


def true_alpha(scene, i, j):
    """Angle of the true plane in RHE's parametrisation of the pencil."""
    H, n, d = homography_of_angle(*calib(scene), scene.x1[[i, j]], scene.x2[[i, j]], 1.0)
    # Recover e_a, e_b from two angles of the pencil: n_α = cos α e_a + sin α e_b.
    _, n0, _ = homography_of_angle(*calib(scene), scene.x1[[i, j]], scene.x2[[i, j]], 0.0)
    _, n90, _ = homography_of_angle(*calib(scene), scene.x1[[i, j]], scene.x2[[i, j]],
                                    np.pi / 2)
    return np.mod(np.arctan2(scene.normal @ n90, scene.normal @ n0), np.pi)


# --- accuracy ---------------------------------------------------------------------

def test_rhe_recovers_the_plane_of_a_rendered_pair(rendered):
    for scene, im1, im2, pairs in rendered:
        for i, j in pairs:
            r = rhe(im1, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]])
            assert r.ok, r.reason
            # Far inside the coarse resolution (5°); the pencil angle and the
            # normal angle agree because the true normal is ⊥ p1p2.
            err = angle_between(r.normal, scene.normal)
            assert err < 0.2 * COARSE_STEP
            dal = abs((r.alpha - true_alpha(scene, i, j) + np.pi / 2) % np.pi - np.pi / 2)
            assert dal < 0.2 * COARSE_STEP
            assert r.d > 0 and r.normal @ r.X[0] > 0          # d > 0 convention
            assert np.median(transfer_error(r.H, scene.x1, scene.x2)) < 0.5
            assert r.score > 0.95 and r.ncc.shape == (2,)


def test_rhe_plane_is_consistent_with_normals_module(rendered):
    """One orientation convention everywhere: RHE, H → (n, d), ACs → n."""
    from hafpipe.geometry import affine_from_homography
    from hafpipe.geometry.normals import normal_from_homography, normals_from_affines

    scene, im1, im2, pairs = rendered[1]
    i, j = pairs[0]
    r = rhe(im1, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]])
    n, d = normal_from_homography(r.H, *calib(scene))
    assert angle_between(n, r.normal) < 1e-9 and d == pytest.approx(r.d, rel=1e-9)
    x1 = scene.x1[[i, j]]
    na = normals_from_affines(*calib(scene), x1, scene.x2[[i, j]],
                              affine_from_homography(r.H, x1), X=r.X)
    assert angle_between(na, r.normal).max() < 1e-6


def test_rhe_with_noisy_points_still_finds_the_plane(rendered):
    rng = np.random.default_rng(7)
    scene, im1, im2, pairs = rendered[0]
    for i, j in pairs:
        x1 = scene.x1[[i, j]] + rng.normal(scale=0.5, size=(2, 2))
        x2 = scene.x2[[i, j]] + rng.normal(scale=0.5, size=(2, 2))
        r = rhe(im1, im2, *calib(scene), x1, x2)
        assert r.ok
        assert np.degrees(angle_between(r.normal, scene.normal)) < 5.0
        assert np.median(transfer_error(r.H, scene.x1, scene.x2)) < 3.0


def test_rhe_patch_partly_outside_the_images():
    from hafpipe.geometry import apply_homography

    for seed in range(11, 30):
        rng = np.random.default_rng(seed)
        scene, im1, im2 = textured_plane_pair(rng)
        # Points 8 px from a border of image 1 (their 61-px patches are cut)
        # whose match lies well inside image 2.
        u = np.linspace(40, 760, 30)
        v = np.linspace(40, 560, 30)
        cand = np.vstack([np.c_[np.full(30, 8.0), v], np.c_[np.full(30, 791.0), v],
                          np.c_[u, np.full(30, 8.0)], np.c_[u, np.full(30, 591.0)]])
        y = apply_homography(scene.H, cand)
        inside = (y[:, 0] > 60) & (y[:, 0] < 740) & (y[:, 1] > 60) & (y[:, 1] < 540)
        if inside.any():
            break
    x1a = cand[np.flatnonzero(inside)[0]]
    j = int(np.argmax(np.linalg.norm(scene.x1 - x1a, axis=1)))
    x1 = np.vstack([x1a, scene.x1[j]])
    x2 = np.vstack([apply_homography(scene.H, x1a[None])[0], scene.x2[j]])
    r = rhe(im1, im2, *calib(scene), x1, x2)
    assert r.ok
    # Looser than inside the image: the rendering blends black into image 2
    # along the edge of image 1's footprint, right through the cut patch.
    assert np.degrees(angle_between(r.normal, scene.normal)) < 3.0
    assert np.median(transfer_error(r.H, scene.x1, scene.x2)) < 1.5
    # More than min_valid of the cut patch must be visible; else it fails.
    r = rhe(im1, im2, *calib(scene), x1, x2, min_valid=0.9)
    assert not r.ok and "keeps the patches" in r.reason


def test_return_scores_profile(rendered):
    scene, im1, im2, pairs = rendered[1]
    i, j = pairs[0]
    r = rhe(im1, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]], return_scores=True)
    assert r.alphas.shape == r.scores.shape and len(r.alphas) >= 36
    assert np.all(np.diff(r.alphas) >= 0) and r.alphas.min() >= 0 and r.alphas.max() < np.pi
    # The profile peaks at the answer, and the refinement only improved it.
    assert abs(r.alphas[np.argmax(r.scores)] - r.alpha) < COARSE_STEP
    assert r.n_evaluations > len(r.alphas)


# --- fast vs brute force ------------------------------------------------------------

def test_fast_and_bruteforce_agree(rendered):
    step = np.radians(1.0)
    for scene, im1, im2, pairs in rendered[:2]:
        i, j = pairs[0]
        args = (im1, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]])
        fast, brute = rhe(*args), rhe_bruteforce(*args, step=step, return_scores=True)
        assert fast.ok and brute.ok
        assert brute.n_evaluations == len(brute.alphas) == 180
        dal = abs((fast.alpha - brute.alpha + np.pi / 2) % np.pi - np.pi / 2)
        assert dal <= step
        # The refined optimum scores at least as well as the best grid angle.
        assert fast.score >= brute.score - 1e-5
        np.testing.assert_allclose(fast.ncc, brute.ncc, atol=1e-3)


def test_bruteforce_and_fast_score_the_same_function(rendered):
    """Per-angle scores of the two implementations coincide (float32 vs 64)."""
    scene, im1, im2, pairs = rendered[2]
    i, j = pairs[1]
    args = (im1, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]])
    brute = rhe_bruteforce(*args, step=np.pi / 18, return_scores=True)
    fast = rhe(*args, coarse=18, fine=0, candidates=1, coarse_stride=1, return_scores=True)
    np.testing.assert_allclose(fast.alphas, brute.alphas, atol=1e-12)
    valid = brute.scores > -1
    assert valid.sum() >= 10
    np.testing.assert_allclose(fast.scores[valid], brute.scores[valid], atol=2e-3)


def test_many_angles_at_once_are_chunked(rendered):
    """A coarse grid larger than one cv2.remap map (< 32767 rows) still works."""
    scene, im1, im2, pairs = rendered[0]
    i, j = pairs[0]
    args = (im1, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]])
    big = rhe(*args, patch_size=121, coarse=400, coarse_stride=1, fine=0)
    ref = rhe(*args)
    assert big.ok and abs(big.alpha - ref.alpha) < np.radians(0.5)


def test_rhe_many_matches_single_calls(rendered):
    scene, im1, im2, pairs = rendered[0]
    many = rhe_many(im1, im2, *calib(scene), scene.x1, scene.x2, pairs[:2])
    for r, (i, j) in zip(many, pairs[:2]):
        one = rhe(im1, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]])
        assert r.ok and one.ok
        assert r.alpha == pytest.approx(one.alpha, abs=1e-12)
        np.testing.assert_allclose(r.H, one.H, atol=1e-12)
    assert rhe_many(im1, im2, *calib(scene), scene.x1, scene.x2,
                    np.zeros((0, 2), int)) == []


# --- degenerate and bad input -------------------------------------------------------

def test_identical_points_fail_with_reason(rendered):
    scene, im1, im2, _ = rendered[0]
    x1, x2 = scene.x1[[0, 0]], scene.x2[[0, 0]]
    for r in (rhe(im1, im2, *calib(scene), x1, x2),
              rhe_bruteforce(im1, im2, *calib(scene), x1, x2)):
        assert not r.ok and "coincide" in r.reason and r.H is None


def test_points_behind_camera_fail_with_reason(rendered):
    scene, im1, im2, _ = rendered[0]
    # Camera-1 points behind camera 1 (negative depth), projected exactly.
    X = np.array([[1.0, 0.5, -30.0], [-2.0, 1.0, -31.0]])
    x1 = X @ scene.K1.T
    x1 = x1[:, :2] / x1[:, 2:]
    x2 = (X @ scene.R.T + scene.t) @ scene.K2.T
    x2 = x2[:, :2] / x2[:, 2:]
    r = rhe(im1, im2, *calib(scene), x1, x2)
    assert not r.ok and "behind" in r.reason


def test_textureless_patch_fails(rendered):
    scene, im1, im2, pairs = rendered[0]
    i, j = pairs[0]
    flat = np.full_like(im1, 0.5)
    r = rhe(flat, im2, *calib(scene), scene.x1[[i, j]], scene.x2[[i, j]])
    assert not r.ok and "textureless" in r.reason


def test_homography_of_angle_degenerate(rendered):
    scene = rendered[0][0]
    with pytest.raises(DegenerateConfigurationError, match="coincide"):
        homography_of_angle(*calib(scene), scene.x1[[0, 0]], scene.x2[[0, 0]], 1.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(patch_size=2), "patch_size"),
    (dict(coarse=2), "coarse"),
    (dict(fine=-1), "fine"),
    (dict(min_valid=0.0), "min_valid"),
    (dict(coarse_stride=0), "coarse_stride"),
])
def test_bad_options(kwargs, match):
    with pytest.raises(InputError, match=match):
        RHEOptions(**kwargs)


def test_bad_input(rendered):
    scene, im1, im2, pairs = rendered[0]
    i, j = pairs[0]
    x1, x2 = scene.x1[[i, j]], scene.x2[[i, j]]
    with pytest.raises(InputError, match="grey"):
        rhe(np.dstack([im1] * 3), im2, *calib(scene), x1, x2)
    with pytest.raises(InputError, match="x1_pair"):
        rhe(im1, im2, *calib(scene), scene.x1[:3], x2)
    with pytest.raises(InputError, match="NaN"):
        rhe(im1, im2, *calib(scene), np.full((2, 2), np.nan), x2)
    with pytest.raises(InputError, match="pairs"):
        rhe_many(im1, im2, *calib(scene), scene.x1, scene.x2, np.array([[0, 99]]))
    with pytest.raises(InputError, match="pairs"):
        rhe_many(im1, im2, *calib(scene), scene.x1, scene.x2, np.array([[0.0, 1.0]]))


# --- texture, rendering, bench -------------------------------------------------------

def test_procedural_texture_is_deterministic():
    a = procedural_texture(np.random.default_rng(0), (64, 48))
    b = procedural_texture(np.random.default_rng(0), (64, 48))
    assert a.shape == (48, 64) and a.dtype == np.float32
    assert a.min() == 0.0 and a.max() == 1.0
    np.testing.assert_array_equal(a, b)


def test_rendered_pair_follows_the_true_homography():
    scene, im1, im2 = textured_plane_pair(np.random.default_rng(3))
    import cv2
    back = cv2.warpPerspective(im2, np.linalg.inv(scene.H), (800, 600))
    # Where image 2 saw the plane, warping it back reproduces image 1.
    mask = cv2.warpPerspective(np.ones_like(im2), np.linalg.inv(scene.H), (800, 600)) > 0.999
    assert mask.mean() > 0.2
    assert np.median(np.abs(back - im1)[mask]) < 0.02


def test_rhe_speed_bench_small():
    res = rhe_speed(n_pairs=2, brute_step_deg=3.0, seed=1)
    assert res.n_pairs == 2 and res.ratio > 1.0
    assert res.fast_normal_err_deg < 1.0 and res.max_alpha_diff_deg <= 3.0
    assert "speed-up" in res.table()


def test_rhe_speed_command(tmp_path):
    out = tmp_path / "bench"
    result = CliRunner().invoke(rhe_speed_command, ["--pairs", "1", "--brute-step", "5",
                                                    "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "speed-up" in result.output
    assert "speed-up" in (out / "rhe_speed.md").read_text()


@pytest.mark.shared_data
@pytest.mark.skipif(not GRAF.exists(), reason="needs ../shared/data (oxford_affine/graf)")
def test_rhe_on_graffiti_texture():
    rng = np.random.default_rng(21)
    scene, im1, im2 = textured_plane_pair(rng, texture=GRAF)
    pairs = far_pairs(rng, scene.x1, 3)
    for r in rhe_many(im1, im2, *calib(scene), scene.x1, scene.x2, pairs):
        assert r.ok
        assert np.degrees(angle_between(r.normal, scene.normal)) < 2.0
        assert np.median(transfer_error(r.H, scene.x1, scene.x2)) < 1.0


HOUSE = Path(__file__).resolve().parents[1].parent / "shared/data/vgg/model_house"


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.skipif(not HOUSE.exists(), reason="needs ../shared/data (vgg/model_house)")
def test_rhe_on_model_house_wall():
    """Real images: RHE on point pairs of the plane fitted to the 3D points."""
    import cv2

    from hafpipe.geometry.cameras import camera_from_P, relative_pose

    a, b = 0, 2
    c1, c2 = (camera_from_P(np.loadtxt(HOUSE / f"3D/house.00{k}.P")) for k in (a, b))
    R, t = relative_pose(c1, c2)
    X = np.loadtxt(HOUSE / "3D/house.p3d")
    table = np.loadtxt(HOUSE / "2D/house.nview-corners").astype(int)
    corners = [np.loadtxt(HOUSE / f"2D/house.00{k}.corners") for k in (a, b)]
    images = [cv2.imread(str(HOUSE / f"images/house.00{k}.pgm"), cv2.IMREAD_GRAYSCALE)
              for k in (a, b)]
    seen = (table[:, a] >= 0) & (table[:, b] >= 0)
    x1, x2 = corners[0][table[seen, a]], corners[1][table[seen, b]]
    X1 = c1.to_camera(X[seen])
    # The largest plane of the 3D points (RANSAC, then least squares).
    rng = np.random.default_rng(0)
    best = None
    for _ in range(1000):
        s = X1[rng.choice(len(X1), 3, replace=False)]
        n = np.cross(s[1] - s[0], s[2] - s[0])
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        inl = np.abs(X1 @ n - n @ s[0]) < 0.004 * np.linalg.norm(s[0])
        if best is None or inl.sum() > best.sum():
            best = inl
    c = X1[best].mean(0)
    n = np.linalg.svd(X1[best] - c)[2][-1]
    n = n if n @ c > 0 else -n
    idx = np.flatnonzero(best)
    pairs = np.array([(i, j) for i in idx for j in idx
                      if i < j and np.linalg.norm(x1[i] - x1[j]) > 40])
    pairs = pairs[rng.choice(len(pairs), 12, replace=False)]
    res = rhe_many(images[0], images[1], c1.K, c2.K, R, t, x1, x2, pairs)
    assert all(r.ok for r in res)
    err = np.degrees([angle_between(r.normal, n) for r in res])
    assert np.median(err) < 10.0 and err.min() < 2.0
    rms = [np.sqrt(np.mean(transfer_error(r.H, x1[best], x2[best]) ** 2)) for r in res]
    assert min(rms) < 2.0


# --- the pick among candidate planes: photo-consistency over the plane ------------

def test_plane_consistency_prefers_the_true_plane_over_its_pencil(rendered):
    """A wrong plane of an edge's pencil passes through both end points, so
    patches near them still correlate; over the whole plane it misaligns."""
    from hafpipe.solvers.rhe.consistency import plane_consistency

    for scene, im1, im2, pairs in rendered:
        i, j = pairs[0]
        a = true_alpha(scene, i, j)
        Hs = np.stack([homography_of_angle(*calib(scene), scene.x1[[i, j]], scene.x2[[i, j]],
                                           a + d)[0] for d in (0.0, 0.3, -0.5)])
        centres = scene.x1[np.random.default_rng(0).choice(len(scene.x1), 24, replace=False)]
        s = plane_consistency(im1, im2, Hs, centres, patch_size=31)
        assert s[0] > 0.99                      # rendered exactly: only resampling
        assert np.all(s[1:] < s[0] - 0.05)


def test_plane_consistency_invalid_and_bad_input(rendered):
    from hafpipe.solvers.rhe import INVALID_SCORE
    from hafpipe.solvers.rhe.consistency import plane_consistency

    scene, im1, im2, _ = rendered[0]
    away = np.array([[1, 0, 1e5], [0, 1, 0], [0, 0, 1.0]])   # maps every patch off image 2
    assert plane_consistency(im1, im2, away[None], scene.x1[:5])[0] == INVALID_SCORE
    with pytest.raises(InputError, match="Hs"):
        plane_consistency(im1, im2, np.eye(3), scene.x1[:5])
    with pytest.raises(InputError, match="points"):
        plane_consistency(im1, im2, np.eye(3)[None], np.zeros((0, 2)))
    with pytest.raises(InputError, match="patch_size"):
        plane_consistency(im1, im2, np.eye(3)[None], scene.x1[:5], patch_size=2)


def test_rhe_picks_by_the_plane_not_the_edge(rendered):
    from hafpipe.methods import RHECandidates

    scene, im1, im2, _ = rendered[0]
    res = [type("R", (), {"score": s, "H": np.eye(3)})() for s in (0.9, 0.5, 0.7)]
    c = RHECandidates(res, np.array([3.0, 1.0, 2.0]), 3, np.array([0.2, 0.4, 0.95]))
    assert (c.pick("ncc"), c.pick("edge"), c.pick("rms")) == (2, 0, 1)
    with pytest.raises(InputError, match="pick"):
        c.pick("best")
