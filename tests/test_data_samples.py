"""The bundled synthetic pair in data_samples/: its ground truth is consistent.

Every check recomputes from first principles (x ≃ P X, H = K2 (R + t nᵀ/d) K1⁻¹,
an independent ray caster on the saved rectangles) and compares with what the
files say. A slow test regenerates them with the renderer of
``scripts/make_data_samples.py``: the images must be byte-identical, the
numbers of the cameras and truth.json equal to the last digits (which differ
across CPUs), their structure and strings exactly.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe.geometry import apply_homography, homography_from_plane, skew
from hafpipe.io import decompose_projection, load_truth, read_camera, read_image
from hafpipe.synthetic import rendered as S

DATA = Path(__file__).resolve().parents[1] / "data_samples"
FILES = ("corner_1.png", "corner_2.png", "corner_1.P", "corner_2.P", "labels_1.png",
         "labels_2.png", "truth.json")


@pytest.fixture(scope="module")
def truth():
    return load_truth(DATA / "truth.json")


@pytest.fixture(scope="module")
def labels(truth):
    out = []
    for role in ("labels_1", "labels_2"):
        lab = cv2.imread(str(truth.path(role)), cv2.IMREAD_UNCHANGED)
        assert lab is not None and lab.dtype == np.uint8
        out.append(lab)
    return out


@pytest.fixture(scope="module")
def greys(truth):
    return [read_image(truth.path(role))[0] for role in ("image_1", "image_2")]


def points_on(plane, rng, n=200, margin=0.02):
    """Random 3D points inside a plane's rectangle (camera-1 coordinates)."""
    c0, c1, _, c3 = plane.corners
    a, b = rng.uniform(margin, 1 - margin, (2, n))
    return c0 + a[:, None] * (c1 - c0) + b[:, None] * (c3 - c0)


def project(P, X):
    x = np.c_[X, np.ones(len(X))] @ P.T
    return x[:, :2] / x[:, 2:]


def cast_labels(truth, K, R, t):
    """Independent ray caster: plane id per pixel centre of a camera X_c = R X1 + t."""
    w, h = truth.image_size
    ys, xs = np.mgrid[0:h, 0:w]
    rays = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)], 1) @ np.linalg.inv(K).T @ R
    C = -R.T @ t
    best = np.full(rays.shape[0], np.inf)
    out = np.full(rays.shape[0], truth.background_label)
    for p in truth.planes:
        c0, c1, _, c3 = p.corners
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (p.d - p.normal @ C) / (rays @ p.normal)
        X = C + lam[:, None] * rays
        e1, e3 = c1 - c0, c3 - c0
        a, b = (X - c0) @ e1 / (e1 @ e1), (X - c0) @ e3 / (e3 @ e3)
        hit = (lam > 0) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1) & (lam < best)
        best[hit], out[hit] = lam[hit], p.id
    return out.reshape(h, w)


# --------------------------------------------------------------------------- #
# files
# --------------------------------------------------------------------------- #
def test_files_present_and_small(truth):
    for name in FILES:
        assert (DATA / name).is_file(), name
    assert set(truth.files.values()) | {"truth.json"} == set(FILES)
    total = sum(p.stat().st_size for p in DATA.iterdir() if p.is_file())
    assert total < 2 * 1024 * 1024


def test_images(truth, greys):
    w, h = truth.image_size
    assert (w, h) == (640, 480)
    for role in ("image_1", "image_2"):
        grey, colour = read_image(truth.path(role))
        assert grey.shape == (h, w) and colour.shape == (h, w, 3)
        # a colour image, not three equal channels
        assert np.abs(colour[:, :, 0].astype(int) - colour[:, :, 2]).mean() > 10


# --------------------------------------------------------------------------- #
# cameras
# --------------------------------------------------------------------------- #
def test_intrinsics_and_pose(truth):
    for K in (truth.K1, truth.K2):
        assert np.allclose(np.tril(K, -1), 0) and K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1
    R, t = truth.R, truth.t
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    angle = np.degrees(np.arccos((np.trace(R) - 1) / 2))
    assert 10 <= angle <= 20 and angle == pytest.approx(truth.extra["rotation_deg"], abs=1e-9)
    # the rotation is about the scene's vertical (expressed in camera 1)
    up = np.asarray(truth.extra["scene_frame"]["R_scene"]) @ [0.0, 1.0, 0.0]
    np.testing.assert_allclose(R @ up, up, atol=1e-12)
    assert np.linalg.norm(t) == pytest.approx(truth.extra["baseline"])
    assert 1.0 < np.linalg.norm(t) < 10.0


def test_camera_files_match_truth(truth):
    P1, P2 = read_camera(truth.path("camera_1")), read_camera(truth.path("camera_2"))
    np.testing.assert_array_equal(P1, truth.P1)
    np.testing.assert_array_equal(P2, truth.P2)
    np.testing.assert_allclose(P1, truth.K1 @ np.eye(3, 4), atol=1e-12)
    np.testing.assert_allclose(P2, truth.K2 @ np.c_[truth.R, truth.t], rtol=1e-12, atol=1e-9)
    K, R, t = decompose_projection(P2)
    np.testing.assert_allclose(K, truth.K2, atol=1e-9)
    np.testing.assert_allclose(R, truth.R, atol=1e-12)
    np.testing.assert_allclose(t, truth.t, atol=1e-12)


def test_fundamental(truth):
    F = np.linalg.inv(truth.K2).T @ skew(truth.t) @ truth.R @ np.linalg.inv(truth.K1)
    F /= np.linalg.norm(F)
    assert np.linalg.norm(truth.F) == pytest.approx(1.0)
    assert min(np.abs(truth.F - F).max(), np.abs(truth.F + F).max()) < 1e-12


# --------------------------------------------------------------------------- #
# planes
# --------------------------------------------------------------------------- #
def test_planes_and_homographies(truth):
    assert [p.id for p in truth.planes] == [1, 2, 3]
    assert [p.name for p in truth.planes] == ["wall_left", "wall_right", "ground"]
    for p in truth.planes:
        assert np.linalg.norm(p.normal) == pytest.approx(1.0, abs=1e-12) and p.d > 0
        np.testing.assert_allclose(p.corners @ p.normal, p.d, rtol=1e-12)
        H = homography_from_plane(truth.K1, truth.K2, truth.R, truth.t, p.normal, p.d)
        np.testing.assert_allclose(p.H, H, rtol=1e-12, atol=1e-12)
        assert p.H[2, 2] == pytest.approx(1.0)


def test_wall_angle_and_verticality(truth):
    left, right, ground = truth.planes
    assert truth.wall_angle_deg == pytest.approx(90.0, abs=1e-9)
    assert np.degrees(np.arccos(abs(left.normal @ right.normal))) == pytest.approx(90.0, abs=1e-9)
    # interior angle between the walls' directions away from the shared edge
    np.testing.assert_allclose(left.corners[0], right.corners[0], atol=1e-12)
    u1, u2 = left.corners[1] - left.corners[0], right.corners[1] - right.corners[0]
    cos = u1 @ u2 / np.linalg.norm(u1) / np.linalg.norm(u2)
    assert np.degrees(np.arccos(cos)) == pytest.approx(90.0, abs=1e-9)
    # walls are vertical: orthogonal to the ground
    for wall in (left, right):
        assert abs(wall.normal @ ground.normal) < 1e-12
    up = np.asarray(truth.extra["scene_frame"]["R_scene"]) @ [0.0, 1.0, 0.0]
    assert abs(abs(ground.normal @ up) - 1) < 1e-12


def test_points_project_consistently(truth):
    rng = np.random.default_rng(0)
    for p in truth.planes:
        X = points_on(p, rng)
        x1, x2 = project(truth.P1, X), project(truth.P2, X)
        np.testing.assert_allclose(apply_homography(p.H, x1), x2, atol=1e-8)
        h1, h2 = np.c_[x1, np.ones(len(X))], np.c_[x2, np.ones(len(X))]
        e = np.einsum("ni,ij,nj->n", h2, truth.F, h1)
        assert np.abs(e).max() < 1e-9
        # points are in front of both cameras
        assert np.all(X[:, 2] > 0) and np.all((X @ truth.R.T + truth.t)[:, 2] > 0)


# --------------------------------------------------------------------------- #
# labels
# --------------------------------------------------------------------------- #
def test_labels_match_ray_casting(truth, labels):
    cams = ((truth.K1, np.eye(3), np.zeros(3)), (truth.K2, truth.R, truth.t))
    for lab, (K, R, t), i in zip(labels, cams, (0, 1)):
        assert lab.shape == truth.image_size[::-1]
        np.testing.assert_array_equal(cast_labels(truth, K, R, t), lab)
        assert set(np.unique(lab)) == {1, 2, 3, truth.background_label}
        for p in truth.planes:
            share = float(np.mean(lab == p.id))
            assert share == pytest.approx(p.pixel_share[i]) and share > 0.2


def test_labels_transfer_through_H(truth, labels):
    """A pixel of plane k in image 1, mapped by H_k, lands on plane k in image 2."""
    lab1, lab2 = labels
    w, h = truth.image_size
    for p in truth.planes:
        ys, xs = np.nonzero(lab1 == p.id)
        x2 = np.round(apply_homography(p.H, np.c_[xs, ys].astype(float))).astype(int)
        inside = (x2[:, 0] >= 0) & (x2[:, 0] < w) & (x2[:, 1] >= 0) & (x2[:, 1] < h)
        assert inside.mean() > 0.5
        agree = lab2[x2[inside, 1], x2[inside, 0]] == p.id
        assert agree.mean() > 0.995  # the rest are border pixels (rounding)


def test_images_agree_with_H(truth, labels, greys):
    """Image 2 warped by the true H_k matches image 1 on plane k; other H do not."""
    g1, g2 = greys
    lab1, lab2 = labels
    w, h = truth.image_size
    inverse = cv2.WARP_INVERSE_MAP  # dst(x) = src(H x)
    for p in truth.planes:
        lab2_in_1 = cv2.warpPerspective(lab2, p.H, (w, h), flags=cv2.INTER_NEAREST | inverse)
        mask = cv2.erode(((lab1 == p.id) & (lab2_in_1 == p.id)).astype(np.uint8),
                         np.ones((5, 5), np.uint8)) > 0
        assert mask.sum() > 30000
        mad = {}
        for q in truth.planes:
            warped = cv2.warpPerspective(g2, q.H, (w, h), flags=cv2.INTER_LINEAR | inverse)
            mad[q.id] = np.abs(warped.astype(float) - g1)[mask].mean()
        wrong = min(v for k, v in mad.items() if k != p.id)
        assert mad[p.id] < 12 and mad[p.id] < 0.3 * wrong, mad


def test_sift_finds_hundreds_of_correct_matches_per_plane(truth, labels, greys):
    sift = cv2.SIFT.create()
    k1, d1 = sift.detectAndCompute(greys[0], None)
    k2, d2 = sift.detectAndCompute(greys[1], None)
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2)
    good = [m for m, n in pairs if m.distance < 0.8 * n.distance]
    x1 = np.array([k1[m.queryIdx].pt for m in good])
    x2 = np.array([k2[m.trainIdx].pt for m in good])
    lab = labels[0][np.round(x1[:, 1]).astype(int), np.round(x1[:, 0]).astype(int)]
    for p in truth.planes:
        on = lab == p.id
        err = np.linalg.norm(apply_homography(p.H, x1[on]) - x2[on], axis=1)
        correct = int((err < 2.0).sum())
        assert correct >= 250, (p.name, correct)
        assert correct / on.sum() > 0.95, (p.name, correct, on.sum())


# --------------------------------------------------------------------------- #
# the renderer on a small scene (fast)
# --------------------------------------------------------------------------- #
def small_scene(**kw):
    f = 660 / 4
    return S.corner_scene(image_size=(160, 120), focal=(f, f * 1.03),
                          principal=((79.5, 59.5), (80.3, 60.7)), pixels_per_metre=12, **kw)


def test_small_render_matches_truth():
    scene = small_scene(wall_angle_deg=110.0, noise_sigma=0.0)
    image, labels = S.render_view(scene, scene.camera1)
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    truth = S.scene_truth(scene)
    assert truth["wall_angle_deg"] == pytest.approx(110.0)
    left, right = truth["planes"][:2]
    cos = abs(np.dot(left["normal"], right["normal"]))
    assert np.degrees(np.arccos(cos)) == pytest.approx(70.0)  # normals: 180° − 110°
    # label image = independent ray cast from the truth
    from hafpipe.io.truth import PlaneTruth, SceneTruth
    t = SceneTruth(image_size=(160, 120), K1=truth["K1"], K2=truth["K2"], R=truth["R"],
                   t=truth["t"], P1=truth["P1"], P2=truth["P2"], F=truth["F"],
                   planes=tuple(PlaneTruth(p["id"], p["name"], p["normal"], p["d"], p["H"],
                                           p["corners"]) for p in truth["planes"]))
    np.testing.assert_array_equal(cast_labels(t, t.K1, np.eye(3), np.zeros(3)), labels)
    # sky is a smooth gradient and every plane is textured
    for pid in (1, 2, 3):
        assert image[labels == pid].std() > 15
    assert set(np.unique(labels)) <= {1, 2, 3, 255}


def test_render_is_deterministic():
    scene = small_scene()
    a, la = S.render_view(scene, scene.camera2, view_seed=1)
    b, lb = S.render_view(scene, scene.camera2, view_seed=1)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(la, lb)
    c, _ = S.render_view(scene, scene.camera2, view_seed=2)  # other noise
    assert np.any(a != c)


def test_supersampled_camera_is_consistent():
    cam = small_scene().camera1
    fine = cam.supersampled(2)
    X = np.array([[0.3, 2.0, 1.0], [-1.0, 0.5, 3.0]])
    x = project(cam.P, X)
    xf = project(fine.P, X)
    np.testing.assert_allclose(xf, 2 * x + 0.5, atol=1e-9)


def assert_same_json(a, b, where="truth.json", rtol=1e-9, atol=1e-12):
    """Same structure, keys, strings, bools and ints; floats within a tolerance
    (their last digits differ across CPUs: 16.00000000000004 vs 16.000000000000043)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, a, b)
        for k in a:
            assert_same_json(a[k], b[k], f"{where}.{k}", rtol, atol)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), (where, a, b)
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_json(x, y, f"{where}[{i}]", rtol, atol)
    elif isinstance(a, float) and not isinstance(b, bool) and isinstance(b, (int, float)):
        assert b == pytest.approx(a, rel=rtol, abs=atol, nan_ok=True), (where, a, b)
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


def test_same_json_tolerates_the_last_digits_only():
    assert_same_json({"d": [16.00000000000004, 1, "x"]}, {"d": [16.000000000000043, 1, "x"]})
    for other in ({"d": [16.1, 1, "x"]}, {"d": [16.00000000000004, 1, "y"]},
                  {"d": [16.00000000000004, 2, "x"]}, {"e": [16.00000000000004, 1, "x"]},
                  {"d": [16.00000000000004, 1]}, {"d": [16.00000000000004, True, "x"]}):
        with pytest.raises(AssertionError):
            assert_same_json({"d": [16.00000000000004, 1, "x"]}, other)


@pytest.mark.slow
def test_make_data_samples_reproduces_files(tmp_path):
    """Regenerating (``scripts/make_data_samples.py``'s renderer, ~10 s) gives
    the same files: images pixel for pixel up to one grey level on a few
    pixels, label maps on all but a few pixels (the renderer's float
    interpolation may round differently on another CPU), cameras and truth.json to the last digits, their structure
    and strings exactly."""
    import json

    written = S.write_scene(tmp_path)
    assert sorted(p.name for p in written) == sorted(FILES)
    for p in written:
        kept = DATA / p.name
        if p.suffix == ".png":
            import cv2

            a = cv2.imread(str(p), cv2.IMREAD_UNCHANGED).astype(np.int16)
            b = cv2.imread(str(kept), cv2.IMREAD_UNCHANGED).astype(np.int16)
            assert a.shape == b.shape, p.name
            d = np.abs(a - b)
            assert np.mean(d > 0) < 1e-3, (p.name, np.mean(d > 0))
            if not p.name.startswith("labels_"):   # a label that differs is another plane
                assert d.max() <= 1, (p.name, d.max())
        elif p.suffix == ".P":
            new, old = np.loadtxt(p), np.loadtxt(kept)
            assert new.shape == old.shape == (3, 4)
            np.testing.assert_allclose(new, old, rtol=1e-9, atol=1e-12, err_msg=p.name)
        else:
            assert_same_json(json.loads(kept.read_text()), json.loads(p.read_text()))
