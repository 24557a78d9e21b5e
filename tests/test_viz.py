"""Rendering layer: overlays checked pixel by pixel, normals against projected
ground truth, PLY/GLB round trips through trimesh, and an off-screen PNG."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest

from hafpipe.errors import HafpipeError, InputError
from hafpipe.synthetic import default_intrinsics, look_at
from hafpipe.features.delaunay import delaunay_triangles, grid_thin
from hafpipe.viz import (OUTLIER_RGB, PALETTE_RGB, build_scene, caption_strip,
                         draw_legend, draw_matches, draw_normals, draw_plane_meshes,
                         export_scene, label_colors_bgr, label_colors_rgb,
                         normals_overlay_pair, plane_caption, plane_color_bgr,
                         plane_color_rgb, project_normal_arrows, render_scene_png,
                         side_by_side)
from hafpipe.viz import scene_png
from hafpipe.viz.colors import darker

BG = 40  # dark background: every palette colour differs from it clearly


def _proj(K, X):
    x = X @ K.T
    return x[:, :2] / x[:, 2:3]


def corner_scene(rng, n_per_plane=(120, 100, 80), n_outliers=30, size=(800, 600)):
    """Two perpendicular walls meeting at a vertical edge, and a floor.

    Camera 1 is at the origin looking along +z (y down); camera 2 is 1.2 to the
    right and turned 8° toward the corner. Returns a dict with K, R, t,
    X (camera-1 frame), x1, x2, labels (−1: outliers with random x2), the
    unit normals per plane (facing the cameras), the image size and two
    images painted with the planes.
    """
    w, h = size
    K = default_intrinsics(width=w, height=h)
    s2 = np.sqrt(0.5)
    corner = np.array([0.0, 0.0, 8.0])
    planes = {  # id: (origin, in-plane axis u, in-plane axis v, u range, v range, normal)
        0: (corner, np.array([-s2, 0, s2]), np.array([0, 1.0, 0]), (0.2, 5.0), (-3.0, 2.0),
            np.array([-s2, 0, -s2])),
        1: (corner, np.array([s2, 0, s2]), np.array([0, 1.0, 0]), (0.2, 5.0), (-3.0, 2.0),
            np.array([s2, 0, -s2])),
        2: (np.array([0, 2.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), (-3.0, 3.0),
            (5.5, 7.8), np.array([0, -1.0, 0])),
    }
    C2 = np.array([1.2, -0.2, 0.0])
    R = look_at(C2, corner + np.array([0.4, 0, 0]), np.pi)   # roll π: y down, upright
    t = -R @ C2

    def inside(x):
        return (x[:, 0] > 5) & (x[:, 0] < w - 5) & (x[:, 1] > 5) & (x[:, 1] < h - 5)

    Xs, labels = [], []
    for k, (o, u, v, ur, vr, n) in planes.items():
        pts = []
        while sum(len(p) for p in pts) < n_per_plane[k]:
            a = rng.uniform(*ur, 200)
            b = rng.uniform(*vr, 200)
            P = o + a[:, None] * u + b[:, None] * v
            if k == 2:  # floor: in front of both walls
                P = P[P[:, 2] < 8.0 - np.abs(P[:, 0]) - 0.2]
            P = P[inside(_proj(K, P)) & inside(_proj(K, P @ R.T + t))]
            pts.append(P)
        Xs.append(np.vstack(pts)[: n_per_plane[k]])
        labels.append(np.full(n_per_plane[k], k))
    X = np.vstack(Xs)
    labels = np.concatenate(labels)
    x1, x2 = _proj(K, X), _proj(K, X @ R.T + t)
    # outliers: points of the walls region with a random wrong match
    Xo = np.column_stack([rng.uniform(-2, 2, n_outliers), rng.uniform(-2, 1.5, n_outliers),
                          rng.uniform(7, 10, n_outliers)])
    xo1 = _proj(K, Xo)
    xo2 = np.column_stack([rng.uniform(20, w - 20, n_outliers),
                           rng.uniform(20, h - 20, n_outliers)])
    ok = inside(xo1)
    X = np.vstack([X, Xo[ok]])
    x1 = np.vstack([x1, xo1[ok]])
    x2 = np.vstack([x2, xo2[ok]])
    labels = np.concatenate([labels, np.full(ok.sum(), -1)])

    def paint(Kc, Rc, tc):
        img = np.zeros((h, w, 3), np.uint8)
        img[:] = np.linspace(235, 190, h)[:, None, None].astype(np.uint8)      # sky
        noise = rng.normal(0, 1, (h, w)).astype(np.float32)
        noise = cv2.GaussianBlur(noise, (0, 0), 1.5) * 40
        tones = {0: (150, 160, 175), 1: (120, 135, 150), 2: (95, 110, 105)}
        for k in (2, 0, 1):
            o, u, v, ur, vr, _n = planes[k]
            quad = np.array([o + a * u + b * v for a, b in
                             ((ur[0], vr[0]), (ur[1], vr[0]), (ur[1], vr[1]), (ur[0], vr[1]))])
            if k == 2:
                quad = np.array([[-2.5, 2, 5.5], [2.5, 2, 5.5], [0.2, 2, 7.8], [-0.2, 2, 7.8]])
            q = _proj(Kc, quad @ Rc.T + tc)
            cv2.fillPoly(img, [np.round(q).astype(np.int32)], tones[k], cv2.LINE_AA)
        img = np.clip(img.astype(np.float32) + noise[:, :, None], 0, 255).astype(np.uint8)
        return img

    return dict(K=K, R=R, t=t, X=X, x1=x1, x2=x2, labels=labels,
                normals={k: p[5] for k, p in planes.items()}, size=size,
                img1=paint(K, np.eye(3), np.zeros(3)), img2=paint(K, R, t))


@pytest.fixture
def corner(rng):
    return corner_scene(rng)


def _blank(w=400, h=300):
    return np.full((h, w, 3), BG, np.uint8)


def _close(pixel, bgr, tol=40):
    return np.abs(pixel.astype(int) - np.asarray(bgr, int)).max() <= tol


# --------------------------------------------------------------------------- colors
def test_palette_distinct_outliers_grey_and_orders():
    pal = np.array(PALETTE_RGB, float)
    d = np.linalg.norm(pal[:, None] - pal[None], axis=2) + np.eye(len(pal)) * 1e3
    assert d.min() > 60                               # distinguishable pairwise
    assert not any(max(c) - min(c) < 30 for c in PALETTE_RGB)   # no grey in the palette
    assert plane_color_rgb(-1) == plane_color_rgb(-7) == OUTLIER_RGB
    assert plane_color_bgr(1) == tuple(reversed(plane_color_rgb(1)))
    assert plane_color_rgb(len(PALETTE_RGB)) == plane_color_rgb(0)   # cycles
    lab = np.array([0, 1, -1, 13])
    assert np.array_equal(label_colors_bgr(lab), label_colors_rgb(lab)[:, ::-1])
    assert label_colors_rgb(lab, alpha=200).shape == (4, 4)
    assert tuple(label_colors_rgb(lab)[2]) == OUTLIER_RGB


# --------------------------------------------------------------------------- matches
def test_draw_matches_different_sizes_and_colours_at_points():
    img1, img2 = _blank(400, 300), _blank(320, 360)
    x1 = np.array([[100.0, 150], [200, 200], [300, 100], [350, 250]])
    x2 = np.array([[50.0, 300], [150, 100], [250, 200], [280, 330]])
    labels = np.array([0, 1, 2, -1])
    before = img1.copy()
    out = draw_matches(img1, img2, x1, x2, labels, legend=False)
    assert out.shape == (360, 720, 3) and out.dtype == np.uint8
    assert np.array_equal(img1, before)               # drew on a copy
    for p, q, k in zip(x1, x2, labels):
        c = plane_color_bgr(k)
        for u, v in (p, q + [400, 0]):
            assert _close(out[int(v), int(u)], c), (k, out[int(v), int(u)], c)
    # image 1 untouched away from the drawing; padding below it (image 2 is taller)
    assert np.all(out[5, 5] == BG)
    assert np.all(out[340, 10] == 32)


def test_draw_matches_subsamples_and_legend():
    rng = np.random.default_rng(1)
    x1 = rng.uniform(50, 350, (2000, 2))
    labels = np.repeat([0, 1, -1], [1000, 700, 300])
    out_few = draw_matches(_blank(), _blank(), x1, x1, labels, max_lines=50)
    out_all = draw_matches(_blank(), _blank(), x1, x1, labels, max_lines=None)
    assert out_few.shape == out_all.shape == (300, 800, 3)
    # fewer matches drawn → more untouched background
    assert np.sum(np.all(out_few == BG, axis=2)) > np.sum(np.all(out_all == BG, axis=2))
    # the legend box (near-white) is drawn in a corner
    bare = draw_matches(_blank(), _blank(), x1, x1, labels, max_lines=50, legend=False)
    changed = np.any(out_few != bare, axis=2)
    assert changed.sum() > 500 and np.sum(out_few[changed].mean(axis=1) > 200) > 300


def test_draw_matches_bad_inputs():
    img = _blank()
    x = np.zeros((5, 2))
    with pytest.raises(InputError):
        draw_matches(img, img, x, np.zeros((4, 2)))
    with pytest.raises(InputError):
        draw_matches(img, img, np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(InputError):
        draw_matches(img, img, x, x, labels=np.zeros(4, int))
    with pytest.raises(InputError):
        draw_matches(img[:, :, :2], img, x, x)
    with pytest.raises(InputError):
        draw_matches("not an image", img, x, x)
    with pytest.raises(InputError):
        draw_matches(img, img, np.full((5, 2), np.nan), x)


def test_side_by_side_vertical_offset_and_grey_input():
    canvas, off = side_by_side(np.full((100, 50), 7, np.uint8), _blank(80, 60), "vertical")
    assert canvas.shape == (160, 80, 3) and np.array_equal(off, [0, 100])
    assert np.all(canvas[50, 20] == 7) and np.all(canvas[120, 70] == BG)
    with pytest.raises(InputError):
        side_by_side(_blank(), _blank(), "diagonal")


# --------------------------------------------------------------------------- meshes
def test_delaunay_drops_long_edges_and_covered_points():
    g = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2) * 10
    far = np.vstack([g, [[200.0, 20]]])
    tri = delaunay_triangles(far, drop_degenerate=True)
    assert len(tri) == 32 and tri.max() < 25           # the far point's slivers are gone
    assert len(delaunay_triangles(np.array([[0.0, 0], [1, 1], [2, 2], [3, 3]]))) == 0
    assert len(delaunay_triangles(g[:2])) == 0
    assert len(delaunay_triangles(g, exclude=[[2.0, 5.0]])) == 31   # the triangle covering it


def test_grid_thin_keeps_the_first_or_the_central_point_per_square():
    x = np.array([[1.0, 1], [5, 5], [9, 1], [12, 3], [15, 15]])
    # origin at the minimum (1, 1): squares of 10 → {0, 1, 2, 3} and {4}
    assert grid_thin(x, 10.0).tolist() == [0, 3, 4]
    # pixel-aligned squares: [0, 10)² holds 0, 1, 2; [10, 20)×[0, 10) holds 3
    assert grid_thin(x, 10.0, origin=(0, 0)).tolist() == [0, 3, 4]
    assert grid_thin(x, 10.0, origin=(0, 0), pick="centre").tolist() == [1, 3, 4]
    lab = np.array([0, 1, 0, -1, 1])                    # per plane; outliers dropped
    assert grid_thin(x, 10.0, lab, origin=(0, 0)).tolist() == [0, 1, 4]
    with pytest.raises(InputError):
        grid_thin(x, 0.0)
    with pytest.raises(InputError):
        grid_thin(x, 1.0, pick="last")


def test_delaunay_degenerate_rule_is_explicit():
    sq = np.array([[0.0, 0], [10, 0], [10, 10], [0, 10], [5, 1e-9]])   # a sliver on the base
    all_tri = delaunay_triangles(sq, 10.0)
    kept = delaunay_triangles(sq, 10.0, drop_degenerate=True)
    assert len(kept) == len(all_tri) - 1
    assert len(delaunay_triangles(sq, max_edge=5.0)) == 0


def test_draw_plane_meshes_fill_colour_and_untouched_elsewhere():
    img = _blank()
    x = np.array([[50.0, 50], [150, 50], [50, 150], [150, 150],       # plane 0
                  [250.0, 150], [350, 150], [300, 250],               # plane 1
                  [380.0, 20]])                                       # outlier
    labels = np.array([0, 0, 0, 0, 1, 1, 1, -1])
    out = draw_plane_meshes(img, x, labels, alpha=0.5, legend=False)
    assert out.shape == img.shape
    for k, centre in ((0, (110, 90)), (1, (300, 185))):
        expected = 0.5 * np.array(plane_color_bgr(k)) + 0.5 * BG
        assert _close(out[centre[1], centre[0]], expected, tol=6), k
    assert np.all(out[280, 10] == BG) and np.all(out[200, 100] == BG)
    assert _close(out[20, 380], plane_color_bgr(-1))   # outlier dot
    # triangles given explicitly (global indices): only the lower-left half of plane 0
    out2 = draw_plane_meshes(img, x, labels, {0: np.array([[0, 2, 3]])}, alpha=0.5,
                             legend=False)
    assert _close(out2[130, 70], 0.5 * np.array(plane_color_bgr(0)) + 0.5 * BG, tol=6)
    assert np.all(out2[60, 130] == BG)
    with pytest.raises(InputError):
        draw_plane_meshes(img, x, labels, {0: np.array([[0, 2, 99]])})
    with pytest.raises(InputError):
        draw_plane_meshes(img, x, labels[:-1])


# --------------------------------------------------------------------------- normals
def _camera1_points(scene):
    """World points of a PlaneScene in camera-1 coordinates (P1 = K [R1 | t1])."""
    Rt1 = np.linalg.inv(scene.K1) @ scene.P1
    return scene.X @ Rt1[:, :3].T + Rt1[:, 3]


def test_normal_arrows_are_projected_3d_segments(scene):
    X1 = _camera1_points(scene)
    n = scene.normal                      # camera-1 frame, oriented so d > 0 …
    n_cam = -n if n @ X1.mean(0) > 0 else n   # … the arrow must face camera 1
    L = 5.0
    base, tip, valid = project_normal_arrows(scene.x1, n, scene.K1, X=X1, length=L)
    assert valid.all()
    np.testing.assert_allclose(base, scene.x1)
    np.testing.assert_allclose(tip, _proj(scene.K1, X1 + L * n_cam), atol=1e-8)
    # image 2: R X + t and R n
    base2, tip2, _ = project_normal_arrows(scene.x2, -n, scene.K2, scene.R, scene.t, X=X1,
                                           length=L)
    X2 = X1 @ scene.R.T + scene.t
    np.testing.assert_allclose(tip2, _proj(scene.K2, X2 + L * (scene.R @ n_cam)), atol=1e-8)
    # without X: same image direction, from depth-1 points on the rays
    _, tip3, _ = project_normal_arrows(scene.x1, n, scene.K1)
    d_true = tip - base
    d_ray = tip3 - base
    cos = np.einsum("ij,ij->i", d_true, d_ray) / (np.linalg.norm(d_true, axis=1)
                                                  * np.linalg.norm(d_ray, axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_draw_normals_arrow_points_the_right_way(scene):
    X1 = _camera1_points(scene)
    img = np.full((600, 800, 3), BG, np.uint8)
    i = int(np.argmin(np.linalg.norm(scene.x1 - [400, 300], axis=1)))
    base, tip, _ = project_normal_arrows(scene.x1[i:i + 1], scene.normal, scene.K1,
                                         X=X1[i:i + 1], length=8.0)
    assert np.linalg.norm(tip - base) > 40             # a visible arrow
    out = draw_normals(img, scene.x1[i:i + 1], scene.normal, scene.K1, X=X1[i:i + 1],
                       length=8.0, draw_points=False, legend=False)
    colour = plane_color_bgr(0)
    along = base[0] + 0.6 * (tip[0] - base[0])
    behind = base[0] - 0.6 * (tip[0] - base[0])
    assert _close(out[int(round(along[1])), int(round(along[0]))], colour)
    assert np.all(out[int(round(behind[1])), int(round(behind[0]))] == BG)
    head = base[0] + 0.97 * (tip[0] - base[0])
    assert not np.all(out[int(round(head[1])), int(round(head[0]))] == BG)


def test_draw_normals_thins_and_pair_layouts(corner):
    c = corner
    sel = c["labels"] >= 0
    keep = grid_thin(c["x1"], 60.0, c["labels"], origin=(0, 0), pick="centre")
    assert len(keep) < sel.sum() and np.all(c["labels"][keep] >= 0)
    for k in range(3):                                  # ≤ 1 arrow per cell per plane
        cells = np.floor(c["x1"][keep[c["labels"][keep] == k]] / 60.0)
        assert len(np.unique(cells, axis=0)) == len(cells)
    small2 = c["img2"][:500, :700]
    x2 = np.clip(c["x2"], 0, 690)
    out = normals_overlay_pair(c["img1"], small2, c["x1"], x2, c["normals"], c["K"], c["R"],
                               c["t"], X=c["X"], labels=c["labels"], legend=False)
    assert out.shape == (600, 1500, 3)
    out_v = normals_overlay_pair(c["img1"], small2, c["x1"], x2, c["normals"], c["K"], c["R"],
                                 c["t"], X=c["X"], labels=c["labels"], layout="vertical")
    assert out_v.shape[1:] == (800, 3) and 1100 < out_v.shape[0] < 1300   # + caption strip
    assert np.all(out_v[-3, 400] == 255) or out_v[-3].mean() > 200


def test_normals_bad_inputs(scene):
    X1 = _camera1_points(scene)
    img = np.full((600, 800, 3), BG, np.uint8)
    with pytest.raises(InputError):
        draw_normals(img, scene.x1, np.ones(2), scene.K1)
    with pytest.raises(InputError):
        draw_normals(img, scene.x1, np.ones((3, 3)), scene.K1)
    with pytest.raises(InputError):
        draw_normals(img, scene.x1, scene.normal, np.eye(2))
    with pytest.raises(InputError):
        draw_normals(img, scene.x1, {0: scene.normal}, scene.K1)      # mapping needs labels
    with pytest.raises(InputError):
        draw_normals(img, scene.x1, scene.normal, scene.K1, X=X1[:, :2])
    with pytest.raises(InputError):
        draw_normals(img, scene.x1, scene.normal, scene.K1, R=scene.R, X=X1)   # t missing
    with pytest.raises(InputError):
        draw_normals(img, scene.x1, np.zeros(3), scene.K1)
    for step in (0, -5.0, np.nan):      # the message names the caller's parameter
        with pytest.raises(InputError, match="step must be > 0"):
            draw_normals(img, scene.x1, scene.normal, scene.K1, X=X1, step=step)


def test_caption_texts_and_legend():
    lab = np.array([0, 0, 1, -1])
    s2 = np.sqrt(0.5)
    entries = plane_caption(lab, {0: [-s2, 0, -s2], 1: [s2, 0, -s2]},
                            true_normals={0: [-s2, 0, -s2]})
    texts = [t for _, t in entries]
    assert texts[0].startswith("plane 0: 2 pts") and "err 0.0°" in texts[0]
    assert "outliers: 1" in texts and "angle(p0,p1) = 90.0°" in texts
    img = draw_legend(_blank(), entries, corner="bottom-right")
    assert img[-10, -10].mean() > 150 and np.all(img[10, 10] == BG)
    # auto: avoids the corner full of points
    crowded = np.column_stack([np.linspace(0, 400, 50), np.full(50, 60.0)])   # top half
    img = draw_legend(_blank(), entries, avoid=crowded)
    assert np.all(img[:150] == BG) and img[150:].mean() > BG + 20
    strip = caption_strip(_blank(), entries)
    assert strip.shape[0] > 300 and np.all(strip[:300] == BG) and strip[300:].mean() > 200


# --------------------------------------------------------------------------- 3D
def _scene_inputs(c):
    return dict(points3d=c["X"], labels=c["labels"], normals_per_plane=c["normals"],
                cameras=[(c["K"], np.eye(3), np.zeros(3)), (c["K"], c["R"], c["t"])])


def test_build_scene_patches_lie_on_planes_and_face_camera(corner):
    scene = build_scene(**_scene_inputs(corner))
    names = set(scene.geometry)
    assert {"points", "patch_0", "patch_1", "patch_2", "normal_0", "camera_0",
            "camera_1"} <= names
    assert len(scene.geometry["points"].vertices) == len(corner["X"])
    for k, n in corner["normals"].items():
        patch = scene.geometry[f"patch_{k}"]
        d = scene.metadata["hafpipe"]["planes"][str(k)]["d"]
        np.testing.assert_allclose(patch.vertices @ n, d, atol=1e-9)
        np.testing.assert_allclose(patch.vertex_normals, np.tile(n, (len(patch.vertices), 1)))
        assert np.all(patch.face_normals @ n > 0.999)     # wound like the normal
        assert np.all(patch.visual.vertex_colors[:, :3] == plane_color_rgb(k))
    # a normal given pointing away from the cameras is flipped toward them
    flipped = build_scene(corner["X"], corner["labels"], {0: -corner["normals"][0]})
    np.testing.assert_allclose(flipped.metadata["hafpipe"]["planes"]["0"]["normal"],
                               corner["normals"][0])


def test_export_ply_and_glb_round_trip(corner, tmp_path):
    import trimesh

    scene = build_scene(**_scene_inputs(corner))
    n = len(corner["X"])
    meshes = [g for k, g in scene.geometry.items() if k.startswith(("patch_", "normal_"))]
    n_mesh = sum(len(m.vertices) for m in meshes)
    ply = export_scene(scene, tmp_path / "planes.ply")
    back = trimesh.load(ply, process=False)
    assert len(back.vertices) == n + n_mesh
    np.testing.assert_allclose(back.vertices[:n], corner["X"], atol=1e-6)
    assert np.array_equal(back.visual.vertex_colors[:n, :3], label_colors_rgb(corner["labels"]))
    assert len(back.faces) == sum(len(m.faces) for m in meshes)
    for k, nk in corner["normals"].items():               # points carry their plane's normal
        np.testing.assert_allclose(back.vertex_normals[:n][corner["labels"] == k],
                                   np.tile(nk, ((corner["labels"] == k).sum(), 1)), atol=1e-6)
    assert np.all(back.vertex_normals[:n][corner["labels"] < 0] == 0)
    glb = export_scene(scene, tmp_path / "planes.glb")
    sc = trimesh.load(glb, process=False)
    assert len(sc.geometry["points"].vertices) == n
    assert np.array_equal(sc.geometry["points"].colors[:, :3], label_colors_rgb(corner["labels"]))
    assert len(sc.geometry["patch_1"].vertices) == len(scene.geometry["patch_1"].vertices)
    assert np.all(sc.geometry["patch_1"].visual.vertex_colors[:, :3] == plane_color_rgb(1))
    assert sorted(os.listdir(tmp_path)) == ["planes.glb", "planes.ply"]   # no temp files left
    with pytest.raises(InputError):
        export_scene(scene, tmp_path / "planes.obj")
    with pytest.raises(InputError):
        export_scene(scene, tmp_path / "missing" / "planes.ply")


def test_build_scene_point_normals_and_colours(corner):
    c = corner
    pn = np.array([c["normals"].get(int(k), [0, 0, 1.0]) for k in c["labels"]])
    grey = np.full((len(c["X"]), 3), 200, np.uint8)
    scene = build_scene(c["X"], c["labels"], c["normals"], point_normals=pn, colors=grey,
                        max_point_normals=90)
    segs = scene.geometry["point_normals"]
    assert len(segs.entities) == 90                       # 30 per plane
    v = segs.vertices.reshape(-1, 2, 3)
    d = (v[:, 1] - v[:, 0]) / np.linalg.norm(v[:, 1] - v[:, 0], axis=1, keepdims=True)
    for k, n in c["normals"].items():                      # segment i of plane k is along n_k
        rgb = np.array(darker(plane_color_rgb(k), 0.6))
        mine = np.all(segs.colors[:, :3] == rgb, axis=1)
        assert mine.sum() == 30 and np.allclose(d[mine] @ n, 1.0)
    assert np.all(scene.geometry["points"].colors[:, :3] == 200)


def test_build_scene_bad_inputs(corner):
    X, lab = corner["X"], corner["labels"]
    with pytest.raises(InputError):
        build_scene(X[:, :2], lab)
    with pytest.raises(InputError):
        build_scene(X, lab[:-1])
    with pytest.raises(InputError):
        build_scene(X, lab, point_normals=np.ones((3, 3)))
    with pytest.raises(InputError):
        build_scene(X, lab, colors=np.zeros((len(X), 2)))
    with pytest.raises(InputError):
        build_scene(np.zeros((0, 3)), np.zeros(0, int))
    with pytest.raises(InputError):
        build_scene(X, lab, cameras=[np.eye(3)])


def test_render_png_written_and_not_blank(corner, tmp_path):
    path = render_scene_png(_scene_inputs(corner), tmp_path / "planes.png", size=(320, 240))
    img = cv2.imread(str(path))
    assert img.shape == (240, 320, 3)
    assert img.std() > 10
    # plane colours appear: some strongly red and some strongly blue-ish pixels
    b, g, r = (img[:, :, i].astype(int) for i in range(3))
    assert np.sum((r - g > 60) & (r - b > 30)) > 50          # plane 0 red
    assert np.sum((b - r > 60)) > 50                          # plane 2 blue
    assert os.listdir(tmp_path) == ["planes.png"]
    with pytest.raises(InputError):
        render_scene_png(_scene_inputs(corner), tmp_path / "planes.jpg")
    with pytest.raises(InputError):
        render_scene_png(_scene_inputs(corner), tmp_path / "x.png", view="nowhere")


def test_render_without_context_is_a_clear_error(corner, tmp_path, monkeypatch):
    monkeypatch.setattr(scene_png, "_render_context_error",
                        lambda: "VTK cannot create an off-screen OpenGL context (test)")
    with pytest.raises(HafpipeError, match="off-screen OpenGL context") as exc:
        render_scene_png(_scene_inputs(corner), tmp_path / "planes.png", size=(64, 64))
    assert "\n" not in str(exc.value)
    assert not (tmp_path / "planes.png").exists()


def test_context_probe_catches_osmesa_fallback(tmp_path):
    """The real failure: an X window requested without a display makes VTK fall
    back to OSMesa, which segfaults at the first render when libOSMesa is absent."""
    import ctypes.util

    if ctypes.util.find_library("OSMesa") is not None:
        pytest.skip("libOSMesa is installed here: the fallback would work")
    code = textwrap.dedent("""
        from hafpipe.viz.scene_png import _render_context_error
        print(_render_context_error())
    """)
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkXOpenGLRenderWindow"
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-500:]
    assert "libOSMesa is not installed" in res.stdout
