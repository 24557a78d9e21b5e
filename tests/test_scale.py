"""Matching at a working size, results in the original pixels; the memory guard.

Large images are matched downscaled (``match.max_image_side``, the working
size) and every match, affine and later stage is expressed in the original
images: ``x = (x' + ½)/s − ½`` and ``A_full = S2 A S1⁻¹`` with
``S = diag(1/sx, 1/sy)`` each image's factor back to full size.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe import affine_from_homography
from hafpipe.bench.scale_inputs import resample_matrix, size_for_megapixels, write_scaled_sample
from hafpipe.config import DEFAULTS, load_config
from hafpipe.errors import InputError
from hafpipe.features import MatchConfig
from hafpipe.features.asift import (WORKING_SIZE, Features, match, match_features, matches_in,
                                    working_scale)
from hafpipe.geometry import apply_homography
from hafpipe.io.runfiles import MatchSet, RunInputs
from hafpipe.stages import match as match_stage
from hafpipe.stages.fundamental import sampson_distance
from hafpipe.memory import (asift_bytes, check_memory, decode_bytes, memory_limit,
                            overlay_bytes, refine_bytes)

from test_asift import texture, tilted

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"


def hafpipe(*args):
    return subprocess.run([sys.executable, "-m", "hafpipe", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


# --------------------------------------------------------------------------- working size

def test_default_working_size_and_its_range():
    assert MatchConfig().max_image_side == WORKING_SIZE == DEFAULTS["match"]["max_image_side"]
    assert 1600 <= WORKING_SIZE <= 2000
    # the bundled sample and the data sets of ../shared/data (≤ 1712 px) are matched as they are
    assert WORKING_SIZE >= 1712


@pytest.mark.parametrize("shape, side, size", [
    ((4000, 6000), 1800, (1800, 1200)),     # 24 MP, 3:2
    ((6000, 4000), 1800, (1200, 1800)),     # portrait
    ((4243, 5657), 1800, (1800, 1350)),
    ((1712, 1368), 1800, (1368, 1712)),     # below the working size: unchanged
    ((1800, 1000), 1800, (1000, 1800)),     # exactly the working size: unchanged
    ((4000, 6000), 0, (6000, 4000)),        # 0: never downscale
])
def test_working_scale(shape, side, size):
    got, sx, sy = working_scale(shape, side)
    assert got == size
    assert sx == pytest.approx(size[0] / shape[1], abs=0) and sy == size[1] / shape[0]
    if size == (shape[1], shape[0]):
        assert (sx, sy) == (1.0, 1.0)
    else:
        assert max(size) == side


def _features(rng, n, shape):
    xy = rng.uniform(0, 100, (n, 2))
    frames = rng.normal(size=(n, 2, 2)) + 3 * np.eye(2)
    z = np.zeros(n)
    return Features(xy, frames, rng.normal(size=(n, 128)).astype(np.float32),
                    np.zeros(n, np.int32), z + 4, z, z, np.ones(1), np.zeros(1), shape)


def test_points_and_frames_back_to_the_original_pixels(rng):
    f = _features(rng, 50, (120, 160))
    sx, sy = 0.25, 0.4
    g = f.to_original(sx, sy, (300, 640))
    # x' = (x + ½)·s − ½  ⇔  x = (x' + ½)/s − ½
    np.testing.assert_allclose((g.xy + 0.5) * [sx, sy] - 0.5, f.xy, atol=1e-12)
    np.testing.assert_allclose(g.frames, np.diag([1 / sx, 1 / sy]) @ f.frames, atol=1e-12)
    assert g.image_shape == (300, 640)
    # sizes follow the frames: 2·√|det F| scales by 1/√(sx·sy)
    np.testing.assert_allclose(g.scale, f.scale / math.sqrt(sx * sy), rtol=1e-12)


def test_affines_of_matches_scale_with_both_images_factors(rng):
    f1, f2 = _features(rng, 40, (120, 160)), _features(rng, 40, (100, 90))
    m = match_features(f1, f2, MatchConfig(ratio=1.0))
    assert len(m) > 5
    (s1x, s1y), (s2x, s2y) = (0.5, 0.4), (0.25, 0.3)
    o1 = f1.to_original(s1x, s1y, (300, 320))
    o2 = f2.to_original(s2x, s2y, (333, 360))
    full = matches_in(m, o1, o2)
    S1, S2 = np.diag([1 / s1x, 1 / s1y]), np.diag([1 / s2x, 1 / s2y])
    np.testing.assert_allclose(full.A, S2 @ m.A @ np.linalg.inv(S1), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(full.x1, o1.xy[m.idx1])
    np.testing.assert_allclose(full.x2, o2.xy[m.idx2])
    np.testing.assert_array_equal(full.ratio, m.ratio)
    with pytest.raises(InputError, match="beyond"):
        matches_in(m, dataclasses.replace(o1, xy=o1.xy[:1], frames=o1.frames[:1]), o2)


def test_matching_two_differently_scaled_images_against_a_known_affine_warp():
    """Image 1 upsampled 2×, image 2 3×, both matched at 300 px: points and
    affines in the full-size pixels agree with T2 H T1⁻¹ (and its Jacobian)."""
    img = texture(np.random.default_rng(3))
    h, w = img.shape
    H = tilted(w, h, t=1.6, phi=20.0)
    img2 = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR)
    big1 = cv2.resize(img, (2 * w, 2 * h), interpolation=cv2.INTER_CUBIC)
    big2 = cv2.resize(img2, (3 * w, 3 * h), interpolation=cv2.INTER_CUBIC)
    H_full = resample_matrix(3, 3) @ H @ np.linalg.inv(resample_matrix(2, 2))
    m = match(big1, big2, dict(max_tilt=2.0, max_image_side=w))
    assert len(m) > 100
    err = np.linalg.norm(apply_homography(H_full, m.x1) - m.x2, axis=1)
    ok = err < 3 * 3
    assert ok.mean() > 0.8
    assert np.median(err[ok]) < 3 * 0.5          # half a working pixel, in image-2 pixels
    J = affine_from_homography(H_full, m.x1[ok])
    rel = np.linalg.norm(m.A[ok] - J, axis=(1, 2)) / np.linalg.norm(J, axis=(1, 2))
    assert np.median(rel) < 0.2                  # as at full size (test_asift: 0.12–0.18)
    # scale of the frames: image 2 is 1.5× image 1 here
    assert np.median(m.size2[ok] / m.size1[ok]) == pytest.approx(1.5 * 0.9, rel=0.15)


def test_small_images_are_matched_unchanged():
    img = texture(np.random.default_rng(4))
    a = match(img, img[::-1].copy(), dict(method="sift", max_image_side=0))
    b = match(img, img[::-1].copy(), dict(method="sift", max_image_side=max(img.shape)))
    for k in ("x1", "x2", "A", "ratio", "size1"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


# --------------------------------------------------------------------------- memory guard

def test_memory_limit_from_config_or_the_system(monkeypatch):
    assert memory_limit({"memory": {"max_mb": 3}}) == (3 << 20, "memory.max_mb = 3")
    limit, source = memory_limit({"memory": {"max_mb": 0}})
    if limit is not None:
        assert "MemAvailable" in source and limit > 0
    import hafpipe.memory as mem

    monkeypatch.setattr(mem, "available_bytes", lambda: None)
    assert memory_limit({"memory": {"max_mb": 0}}) == (None, "no limit")
    check_memory("match", 1e30, {"memory": {"max_mb": 0}}, "x", "y")   # no limit known


def test_check_memory_refuses_in_one_line_naming_the_options():
    cfg = {"memory": {"max_mb": 100}}
    check_memory("match", 100 << 20, cfg, "ASIFT", "match.max_image_side")
    with pytest.raises(InputError) as exc:
        check_memory("match", (100 << 20) + 1, cfg, "ASIFT on images of 6000×4000 px",
                     "match.max_image_side")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("match: ASIFT on images of 6000×4000 px")
    assert "match.max_image_side" in msg and "memory.max_mb" in msg


def test_estimates_grow_with_pixels_and_matches():
    assert decode_bytes((4000, 6000), 10) == 4 * 24_000_000 + 10
    small, big = asift_bytes([(1200, 1800)] * 2), asift_bytes([(4000, 6000)] * 2)
    assert big > 10 * small
    assert asift_bytes([(4000, 6000)] * 2) > 8e9 > asift_bytes([working_scale(
        (4000, 6000), WORKING_SIZE)[0][::-1]] * 2)    # issue 11: 24 MP passed 8 GB
    assert refine_bytes([(4000, 6000)] * 2, 10, 31, 2048) < refine_bytes(
        [(4000, 6000)] * 2, 5000, 31, 2048)
    assert overlay_bytes([(1000, 1500)]) < overlay_bytes([(4000, 6000)])
    assert load_config(None, ["memory.max_mb=1"])["memory"]["max_mb"] == 1
    with pytest.raises(InputError, match=r"memory\.max_mb = -1"):
        load_config(None, ["memory.max_mb=-1"])


@pytest.fixture(scope="module")
def upsampled(tmp_path_factory):
    """The sample 2× upsampled (1280×960, cameras P' = T P): above a 640 px working size."""
    return write_scaled_sample(tmp_path_factory.mktemp("up2"), 4 * 0.3072)


def test_match_stage_refuses_before_matching_when_memory_is_short(upsampled, tmp_path):
    out = tmp_path / "run"
    r = hafpipe("-q", "run", upsampled.image1, upsampled.image2, "--out", out,
                "--set", "memory.max_mb=1")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "match: ASIFT on images of" in lines[0] and "match.max_image_side" in lines[0]
    assert "memory.max_mb = 1" in lines[0]
    assert not (out / "matches.npz").exists()


def test_upsampled_pair_gives_h_in_full_resolution_pixels(upsampled, tmp_path):
    """2× upsampled sample matched at 640 px: H in the 1280×960 pixels matches the
    truth scaled, H' = T H T⁻¹; overlays at a 700 px display size; the render
    guard refuses with its own option."""
    assert upsampled.size == (1280, 960)
    out = tmp_path / "run"
    r = hafpipe("-q", "run", upsampled.image1, upsampled.image2, "--cameras",
                upsampled.camera1, upsampled.camera2, "--out", out, "--config", "fast",
                "--set", "match.max_image_side=640", "--set", "render.overlay_max_side=700",
                "--set", "render.export_3d=false")
    assert r.returncode == 0, r.stderr
    truth = json.loads((SAMPLES / "truth.json").read_text())
    T = upsampled.T
    m = np.load(out / "matches.npz")
    assert m["x1"][:, 0].max() > 700 and m["x1"][:, 1].max() > 500    # full-size pixels
    # Matched at half size: the pixel thresholds of the later stages double.
    assert float(m["pixel_scale"]) == 2.0
    f = np.load(out / "fundamental.npz")
    fast = load_config("fast")
    sampson = sampson_distance(f["F"], m["x1"], m["x2"])
    assert np.array_equal(f["inliers"], sampson < 2.0 * fast["fundamental"]["threshold"])
    s = json.loads((out / "summary.json").read_text())
    assert s["n_planes"] >= 3
    errors = []
    for p in s["planes"]:
        x1 = m["x1"][p["inliers"]]
        best = math.inf
        for tp in truth["planes"]:
            Ht = T @ np.array(tp["H"]) @ np.linalg.inv(T)
            for H in p["H"].values():
                if H is not None:
                    e = np.mean(np.linalg.norm(apply_homography(np.array(H), x1)
                                               - apply_homography(Ht, x1), axis=1))
                    best = min(best, e)
        errors.append(best)
    assert max(errors) < 1.0, errors          # full-size pixels (0.5 px at 640 in the sample run)
    png = cv2.imread(str(out / "render" / "matches.png"))
    assert png.shape[1] == 2 * 700
    r = hafpipe("render", "--out", out, "--config", "fast", "--set", "match.max_image_side=640",
                "--set", "render.overlay_max_side=0", "--set", "render.export_3d=false",
                "--set", "memory.max_mb=8")
    assert r.returncode == 2 and "render.overlay_max_side" in r.stderr, r.stderr


def test_pixel_scale_is_the_larger_downscaling_factor(tmp_path):
    """MatchSet.pixel_scale: original pixels per matched pixel; stored only when ≠ 1."""
    inputs = RunInputs(image1={"path": "a", "sha256": "0", "width": 3600, "height": 2400},
                       image2={"path": "b", "sha256": "1", "width": 1200, "height": 900})
    assert match_stage.pixel_scale(inputs, 1800) == pytest.approx(2.0)
    assert match_stage.pixel_scale(inputs, 900) == pytest.approx(4.0)
    assert match_stage.pixel_scale(inputs, 0) == 1.0 and match_stage.pixel_scale(inputs, 4000) == 1.0
    x = np.zeros((4, 2)) + np.arange(4)[:, None]
    kw = dict(x1=x, x2=x, A=np.full((4, 2, 2), np.nan), ratio=np.zeros(4), size1=np.ones(4),
              labels=np.full(4, -1), source="asift", fingerprint="f")
    one, two = MatchSet(**kw), MatchSet(**kw, pixel_scale=2.0)
    one.save(tmp_path / "one.npz")
    two.save(tmp_path / "two.npz")
    assert "pixel_scale" not in np.load(tmp_path / "one.npz").files   # full-size files unchanged
    assert MatchSet.load(tmp_path / "one.npz").pixel_scale == 1.0
    assert MatchSet.load(tmp_path / "two.npz").pixel_scale == 2.0
    assert two.threshold(1.5) == 3.0 and one.threshold(1.5) == 1.5
    for bad in (0.5, math.nan, math.inf):
        with pytest.raises(InputError, match="pixel_scale"):
            MatchSet(**kw, pixel_scale=bad)


# --------------------------------------------------------------------------- the benchmark

def test_scaled_sample_cameras_follow_the_pixels(tmp_path):
    """P' = T P with x' = (x + ½)·s − ½: a point of the scene projects where the
    resized image shows it; 0.3 MP is the sample itself."""
    from hafpipe.io.cameras import read_camera

    same = write_scaled_sample(tmp_path / "s", 0.3)
    assert same.size == (640, 480)
    assert same.image1.read_bytes() == (SAMPLES / "corner_1.png").read_bytes()
    assert same.camera2.read_bytes() == (SAMPLES / "corner_2.P").read_bytes()
    big = write_scaled_sample(tmp_path / "b", 1.0)
    assert big.size == size_for_megapixels((480, 640), 1.0) == (1155, 866)
    P, Pb = read_camera(SAMPLES / "corner_2.P"), read_camera(big.camera2)
    X = np.array([0.3, -0.2, 9.0, 1.0])
    x, xb = P @ X, Pb @ X
    x, xb = x[:2] / x[2], xb[:2] / xb[2]
    s = np.array([1155 / 640, 866 / 480])
    np.testing.assert_allclose(xb, (x + 0.5) * s - 0.5, atol=1e-9)
    img = cv2.imread(str(big.image1))
    assert img.shape == (866, 1155, 3)
    again = write_scaled_sample(tmp_path / "b", 1.0)       # kept, not rewritten
    assert again.image1.stat().st_mtime_ns == big.image1.stat().st_mtime_ns


def test_child_peak_memory_is_the_childs_own(tmp_path):
    """Not the parent's: this test process may be larger than the small child."""
    from hafpipe.bench.scale import run_child

    (tmp_path / "bigalloc.py").write_text(
        "import numpy as np\na = np.ones(300_000_000 // 8)\nprint(a.sum() > 0)\n")
    (tmp_path / "smallone.py").write_text("print(1)\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(ROOT)]))
    ballast = np.ones(400_000_000 // 8)              # the parent: > 400 MB resident
    big = run_child([sys.executable, "-m", "bigalloc"], env=env, capture=True)
    small = run_child([sys.executable, "-m", "smallone"], env=env, capture=True)
    assert ballast.sum() > 0
    assert big.returncode == 0 and big.stdout.strip() == "True", big.stderr
    assert small.returncode == 0 and small.stdout.strip() == "1", small.stderr
    if Path("/proc/self/status").exists():
        assert 300e6 < big.peak_rss < 400e6 and small.peak_rss < 100e6
    assert big.seconds > 0


def test_bench_commands_have_examples():
    for name in ("scale", "working-size"):
        r = hafpipe("bench", name, "--help")
        assert r.returncode == 0 and "Example" in r.stdout, r.stdout
    r = hafpipe("bench", "scale", "--modes", "nope", "--sizes", "0.3", "--out", "/nonexistent")
    assert r.returncode == 2 and "unknown mode" in r.stderr
