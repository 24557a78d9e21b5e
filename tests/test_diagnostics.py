"""Suspicious results: identical images, matches outside the images, normals
from too little parallax or from a degenerate F (hafpipe.diagnostics), and
their warnings in summary.json and on stderr."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe import diagnostics
from hafpipe.geometry import fundamental_from_pose

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])


def rotation_y(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def project(K, R, t, X):
    x = (K @ (X @ R.T + t).T).T
    return x[:, :2] / x[:, 2:]


@pytest.fixture
def plane_points(rng):
    """200 points of the plane Z = 5 in front of camera 1."""
    return np.c_[rng.uniform(-1, 1, (200, 2)), np.full(200, 5.0)]


def test_identical_images_by_bytes_or_by_motion(rng):
    x1 = rng.uniform(0, 600, (100, 2))
    assert "same file" in diagnostics.identical_images(x1, x1 + 40, same_bytes=True)
    assert "look identical" in diagnostics.identical_images(x1, x1 + rng.normal(0, 0.1, x1.shape))
    assert diagnostics.identical_images(x1, x1 + [3.0, 0.0]) is None
    assert diagnostics.identical_images(np.zeros((0, 2)), np.zeros((0, 2))) is None


def test_matches_outside_counts_beyond_the_margin(rng):
    x = rng.uniform(0, 639, (50, 2)) * [1, 479 / 639]
    assert diagnostics.matches_outside(x, x, (640, 480), (640, 480)) is None
    border = np.array([[-0.5 - 0.9 * diagnostics.OUTSIDE_MARGIN_PX, 10.0],
                       [639.5 + 0.9 * diagnostics.OUTSIDE_MARGIN_PX, 479.5]])
    assert diagnostics.matches_outside(border, border, (640, 480), (640, 480)) is None
    far = x.copy()
    far[:7] += [1000.0, 0.0]
    w = diagnostics.matches_outside(x, far, (640, 480), (640, 480))
    assert w.startswith("7 of 50 matches lie outside")


def test_parallax_is_the_angle_between_the_rays():
    """A point at depth Z on the optical axis, camera 2 moved by b along x: atan(b / Z)."""
    X = np.array([[0.0, 0.0, 4.0]])
    t = np.array([-1.0, 0.0, 0.0])  # X2 = X1 + t: camera 2 centre at x = +1
    x1, x2 = project(K, np.eye(3), np.zeros(3), X), project(K, np.eye(3), t, X)
    assert diagnostics.parallax_deg(K, K, np.eye(3), x1, x2)[0] == pytest.approx(
        np.degrees(np.arctan(1 / 4)), abs=1e-9)
    # A pure rotation has none, whatever the rotation.
    R = rotation_y(20)
    x2r = project(K, R, np.zeros(3), X)
    assert diagnostics.parallax_deg(K, K, R, x1, x2r)[0] == pytest.approx(0, abs=1e-6)


def test_weak_normals_flags_a_plane_seen_without_parallax(plane_points):
    R, labels = rotation_y(5), np.zeros(len(plane_points), int)
    x1 = project(K, np.eye(3), np.zeros(3), plane_points)
    x2_rot = project(K, R, np.zeros(3), plane_points)
    (w,) = diagnostics.weak_normals(K, K, R, x1, x2_rot, labels, [0])
    assert w.startswith("plane 0: median triangulation angle 0.00°")
    x2 = project(K, R, np.array([-0.5, 0, 0]), plane_points)  # 0.5 at 5 m: ≈ 5.7°
    assert diagnostics.weak_normals(K, K, R, x1, x2, labels, [0]) == []


def test_degenerate_fundamental(rng):
    R, t = rotation_y(5), np.array([-0.5, 0.0, 0.1])
    F = fundamental_from_pose(K, K, R, t)
    n = 100
    inliers = np.ones(n, bool)
    mixed = np.r_[np.zeros(60, int), np.ones(40, int)]
    assert diagnostics.degenerate_fundamental(F, K, K, inliers, mixed) == []
    (w,) = diagnostics.degenerate_fundamental(F, K, K, inliers, np.r_[np.zeros(95, int),
                                                                      -np.ones(5, int)])
    assert "planar scene" in w and "plane 0" in w
    bad = np.linalg.inv(K).T @ np.diag([1.0, 0.1, 0.0]) @ np.linalg.inv(K)
    (w,) = diagnostics.degenerate_fundamental(bad, K, K, inliers, mixed)
    assert "inconsistent with the intrinsics" in w and "0.10" in w


def hafpipe(*args):
    return subprocess.run([sys.executable, "-m", "hafpipe", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


def test_a_run_on_two_copies_of_one_image_warns(tmp_path):
    """The same picture saved twice (different bytes, same pixels): exit 0, but the
    summary and stderr say the images are identical."""
    copy = tmp_path / "copy.png"
    cv2.imwrite(str(copy), cv2.imread(str(SAMPLES / "corner_1.png")),
                [cv2.IMWRITE_PNG_COMPRESSION, 0])
    assert copy.read_bytes() != (SAMPLES / "corner_1.png").read_bytes()
    out = tmp_path / "o"
    r = hafpipe("run", SAMPLES / "corner_1.png", copy, "--out", out,
                "--set", "match.max_tilt=1", "--set", "render.overlays=false",
                "--set", "render.render_3d=false", "--set", "render.export_3d=false")
    assert r.returncode == 0, r.stderr
    assert "the images look identical" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["warnings"]) == 1 and "look identical" in summary["warnings"][0]

