"""``hafpipe eval vgg``: dataset reader, ground-truth planes and homographies,
selection, both protocols on exact data, the report files and the CLI.

The synthetic sequences are written by the tests in the VGG layout: the
building corner of :mod:`hafpipe.synthetic.rendered` (two walls and the ground)
seen by three cameras, 3D points sampled on the planes, their exact
projections as the corners (shuffled per view, with distractor corners) and
an nview table with ``*`` where a point is hidden.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe.geometry.cameras import camera_from_P
from hafpipe.datasets.vgg import read_sequence
from hafpipe.errors import InputError
from hafpipe import report
from hafpipe.datasets import vgg_truth
from hafpipe.eval import vgg, vgg_methods
from hafpipe.geometry import affine_from_homography, apply_homography
from hafpipe.synthetic.rendered import corner_scene, patch_textures, ray_cast, render_view

HOUSE = Path(__file__).resolve().parents[1].parent / "shared/data/vgg/model_house"
SIZE = (320, 240)
MIRROR = np.diag([-1.0, 1.0, 1.0])


# --------------------------------------------------------------------------
# a synthetic VGG-layout sequence
# --------------------------------------------------------------------------
def _scene_and_cameras():
    kw = dict(image_size=SIZE, focal=(330.0, 340.0),
              principal=((159.5, 119.5), (161.0, 121.0)), supersampling=1,
              pixels_per_metre=30.0)
    s1 = corner_scene(azimuths_deg=(-8.0, 0.0), **kw)
    s2 = corner_scene(azimuths_deg=(0.0, 8.0), **kw)
    return s1, [s1.camera1, s1.camera2, s2.camera2]


def _visible(scene, cam, X, label):
    """(N,) bool: X projects inside the image and is the nearest surface there."""
    xh = np.column_stack([X, np.ones(len(X))]) @ cam.P.T
    x = xh[:, :2] / xh[:, 2:]
    inside = np.all((x >= 5) & (x <= np.array(SIZE) - 6), axis=1) & (xh[:, 2] > 0)
    hit, _, _ = ray_cast(scene, cam, x[:, 0], x[:, 1])
    return inside & (hit == label), x


def _sample_points(scene, cams, rng, per_patch=60):
    """(N, 3) scene points on the patches, visible in at least two views, and their patch."""
    X, label = [], []
    for k, p in enumerate(scene.patches):
        ab = rng.uniform(0.0, 0.5, (40 * per_patch, 2)) * np.array(p.size)
        cand = p.origin + np.outer(ab[:, 0], p.axis_u) + np.outer(ab[:, 1], p.axis_v)
        seen = sum(_visible(scene, c, cand, np.full(len(cand), k))[0].astype(int) for c in cams)
        # Away from the other planes (points on an intersection belong to both).
        far = np.all([np.abs((cand - q.origin) @ q.normal) > 0.5
                      for j, q in enumerate(scene.patches) if j != k], axis=0)
        X.append(cand[(seen >= 2) & far][:per_patch])
        label.append(np.full(len(X[-1]), k))
    return np.concatenate(X), np.concatenate(label)


def write_sequence(root: Path, *, mirrored=False, images=True, noise=0.0, seed=0,
                   star=True, name="synth"):
    """Write a 3-view VGG-layout sequence; returns (scene, cameras, X_world, patch label)."""
    rng = np.random.default_rng(seed)
    scene, cams = _scene_and_cameras()
    X, label = _sample_points(scene, cams, rng)
    M = MIRROR if mirrored else np.eye(3)
    Xw = X @ M.T                                   # world = mirrored scene frame
    (root / "3D").mkdir(parents=True)
    (root / "2D").mkdir()
    table = np.full((len(X), len(cams)), -1, np.int64)
    textures = patch_textures(scene) if images else None
    if images:
        (root / "images").mkdir()
    for v, cam in enumerate(cams):
        P = cam.P @ np.diag([*np.diag(M), 1.0])    # P_world X_w = P_scene X
        np.savetxt(root / "3D" / f"{name}.{v:03d}.P", P)
        vis, x = _visible(scene, cam, X, label)
        seen = np.flatnonzero(vis)
        seen = seen[rng.random(len(seen)) > 0.05]   # a few unmatched by the tracker
        extra = rng.uniform([0, 0], SIZE, (15, 2))  # corners of no 3D point
        corners = np.concatenate([x[seen] + rng.normal(0, noise, (len(seen), 2)), extra])
        order = rng.permutation(len(corners))
        pos = np.empty_like(order)
        pos[order] = np.arange(len(order))
        np.savetxt(root / "2D" / f"{name}.{v:03d}.corners", corners[order], fmt="%.9f")
        table[seen, v] = pos[:len(seen)]
        if images:
            img, _ = render_view(scene, cam, textures, view_seed=v)
            cv2.imwrite(str(root / "images" / f"{name}.{v:03d}.png"), img)
    np.savetxt(root / "3D" / f"{name}.p3d", Xw, fmt="%.12f")
    lines = [" ".join(("*" if star else "-1") if i < 0 else str(i) for i in row)
             for row in table]
    (root / "2D" / f"{name}.nview-corners").write_text("\n".join(lines) + "\n")
    return scene, cams, Xw, label


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    """A rendered, exact, mirrored synthetic sequence (module-wide: rendering once)."""
    root = tmp_path_factory.mktemp("seq") / "synth"
    scene, cams, X, label = write_sequence(root, mirrored=True)
    return root, scene, cams, X, label


def _angle_deg(a, b):
    return np.degrees(np.arccos(min(1.0, abs(float(a @ b)) / np.linalg.norm(a) /
                                    np.linalg.norm(b))))


# --------------------------------------------------------------------------
# dataset reader
# --------------------------------------------------------------------------
def test_read_sequence_layout(synth):
    root = synth[0]
    seq = read_sequence(root)
    assert [v.id for v in seq.views] == ["000", "001", "002"]
    assert [(a.id, b.id) for a, b in seq.pairs()] == [("000", "001"), ("001", "002")]
    table = seq.track_table()
    assert table.shape == (len(synth[3]), 3) and (table < 0).any()
    np.testing.assert_array_equal(seq.corner_tracks(seq.views[1], table), table[:, 1])
    assert seq.projection(seq.views[0]).shape == (3, 4)


def test_read_sequence_3d_line_segments(tmp_path):
    """``3D/*.l3d``: the segments' endpoints as written; absent → InputError."""
    root = tmp_path / "lines"
    write_sequence(root, images=False)
    (root / "images").mkdir()
    cv2.imwrite(str(root / "images" / "synth.000.png"), np.zeros((8, 8), np.uint8))
    with pytest.raises(InputError, match="no 3D line segments.*l3d or <name>.l3d"):
        read_sequence(root).segments3d()
    L = np.array([[0.0, 0.0, 0.0, 0.0, 1.5, 0.0], [1.0, -2.0, 3.0, 4.0, 5.0, -6.25]])
    np.savetxt(root / "3D" / "synth.l3d", L)
    seq = read_sequence(root)
    assert seq.l3d == root / "3D" / "synth.l3d"
    np.testing.assert_array_equal(seq.segments3d(), L)
    (root / "3D" / "synth.l3d").write_text("1 2 3\n")
    with pytest.raises(InputError, match="6 finite numbers"):
        read_sequence(root).segments3d()


def test_read_sequence_variants(tmp_path):
    """``NNN.P`` beside the images, ``-1`` markers, only the ``~`` nview file."""
    root = tmp_path / "flat"
    root.mkdir()
    img = np.zeros((32, 32), np.uint8)
    P = np.hstack([np.eye(3), np.ones((3, 1))])
    for v in range(3):
        cv2.imwrite(str(root / f"{v:03d}.pgm"), img)
        np.savetxt(root / f"{v:03d}.P", P)
        np.savetxt(root / f"{v:03d}.corners", [[1.0, 2.0], [3.0, 4.0]])
    (root / "x.nview-corners~").write_text("0 * 1\n1 0 -1\n")
    seq = read_sequence(root)
    assert len(seq.pairs()) == 2 and seq.nview.name == "x.nview-corners~"
    np.testing.assert_array_equal(seq.track_table(), [[0, -1, 1], [1, 0, -1]])
    # A view without P is not paired when the others have one.
    (root / "001.P").unlink()
    assert [(a.id, b.id) for a, b in read_sequence(root).pairs()] == [("000", "002")]
    # A corner index beyond the corners file is a clear error.
    (root / "x.nview-corners~").write_text("0 * 7\n")
    seq = read_sequence(root)
    with pytest.raises(InputError, match="beyond"):
        seq.corner_tracks(seq.views[-1])
    with pytest.raises(InputError, match="not found"):
        read_sequence(tmp_path / "missing")


# --------------------------------------------------------------------------
# ground truth
# --------------------------------------------------------------------------
def test_fit_world_planes_recovers_planted_planes():
    rng = np.random.default_rng(1)
    normals = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.6, 0, 0.8]])
    ds = [2.0, -1.0, 4.0]
    pts, lab = [], []
    for k, (n, d) in enumerate(zip(normals, ds)):
        B = np.linalg.svd(n[None])[2][1:]          # in-plane basis
        uv = rng.uniform(-3, 3, (80 - 20 * k, 2))
        pts.append(n * d + uv @ B + rng.normal(0, 0.005, (len(uv), 1)) * n)
        lab.append(np.full(len(uv), k))
    pts.append(rng.uniform(-4, 4, (15, 3)))         # clutter
    lab.append(np.full(15, -1))
    X, lab = np.concatenate(pts), np.concatenate(lab)
    planes = vgg_truth.fit_world_planes(X, vgg_truth.TruthOptions(plane_threshold=0.01))
    assert len(planes) == 3
    for k, p in enumerate(planes):
        assert _angle_deg(p.n, normals[k]) < 0.5
        assert p.n @ normals[k] * p.d == pytest.approx(ds[k], abs=0.01)
        found = set(p.points.tolist())
        planted = set(np.flatnonzero(lab == k).tolist())
        assert len(found & planted) >= len(planted) - 2     # near the intersections
        assert len(found - planted) <= 3                    # clutter that happens to be close
    # Same seed, same planes.
    again = vgg_truth.fit_world_planes(X, vgg_truth.TruthOptions(plane_threshold=0.01))
    for a, b in zip(planes, again):
        np.testing.assert_array_equal(a.points, b.points)


def test_parallel_ghost_plane_is_rejected():
    """A second plane within plane_min_angle_deg of a bigger one is not accepted."""
    rng = np.random.default_rng(2)
    uv = rng.uniform(-3, 3, (200, 2))
    big = np.column_stack([uv[:120], np.zeros(120)])
    offset = np.column_stack([uv[120:], np.full(80, 1.0)])   # parallel, 1 unit away
    planes = vgg_truth.fit_world_planes(np.concatenate([big, offset]),
                                  vgg_truth.TruthOptions(plane_threshold=0.01))
    assert len(planes) == 1 and len(planes[0].points) == 120


@pytest.mark.parametrize("mirrored", [False, True])
def test_plane_homography_matches_scene_truth(mirrored):
    """The world plane moved into camera-1 coordinates gives the scene's H exactly."""
    scene, cams = _scene_and_cameras()
    M = MIRROR if mirrored else np.eye(3)
    Pw = [c.P @ np.diag([*np.diag(M), 1.0]) for c in cams[:2]]
    c1, c2 = camera_from_P(Pw[0]), camera_from_P(Pw[1])
    assert c1.mirrored == mirrored
    for patch in scene.patches:
        n_w = M @ patch.normal
        d_w = float(n_w @ (M @ patch.origin))
        H = vgg_truth.plane_homography(c1, c2, n_w, d_w)
        H_true = scene.homography(patch)
        np.testing.assert_allclose(H / H[2, 2], H_true / H_true[2, 2], rtol=0, atol=1e-9)


def test_pair_truth_floor_is_zero_on_exact_corners(synth):
    root, scene, cams, X, label = synth
    seq = read_sequence(root)
    planes = vgg_truth.fit_world_planes(seq.points3d())
    assert len(planes) == 3
    v1, v2 = seq.pairs()[0]
    truth = vgg_truth.pair_truth(seq, v1, v2, planes, seq.points3d(), seq.track_table())
    assert len(truth.planes) == 3
    for p in truth.planes:
        assert p.floor_px < 1e-6 and p.fit_floor_px < 1e-6
        assert p.consistency_px < 1e-6
        assert len(p.x1) >= 12
    # F from the P files: x2ᵀ F x1 = 0 on every ground-truth corner match.
    x1 = np.concatenate([p.x1 for p in truth.planes])
    x2 = np.concatenate([p.x2 for p in truth.planes])
    h = lambda x: np.column_stack([x, np.ones(len(x))])  # noqa: E731
    alg = np.einsum("ni,ij,nj->n", h(x2), truth.F, h(x1))
    assert np.abs(alg).max() < 1e-6


def test_read_truth_hands_out_every_pair(synth):
    root = synth[0]
    gt = vgg_truth.read_truth(root, pairs=1)
    assert gt.name == "synth" and len(gt.planes) == 3 and len(gt.view_pairs) == 1
    truths = list(gt.pairs())
    assert [t.name for t in truths] == ["000-001"]
    assert len(truths[0].planes) == 3 and max(p.floor_px for p in truths[0].planes) < 1e-6
    with pytest.raises(InputError, match="not found"):
        vgg_truth.read_truth(root / "missing")


def test_bundled_sample_reader():
    from hafpipe.datasets.sample import read_sample
    from hafpipe.geometry import apply_homography

    s = read_sample()
    assert s.image1.is_file() and s.camera2.is_file() and len(s.truth.planes) == 3
    # Points on plane k seen in image 1 are labelled k; its H maps them onto image 2.
    h, w = s.labels(1).shape
    grid = np.stack(np.meshgrid(np.arange(5, w, 17.0), np.arange(5, h, 13.0)), -1).reshape(-1, 2)
    k = s.plane_of(grid)
    assert set(np.unique(k)) <= {-1, 0, 1, 2} and (k >= 0).mean() > 0.5
    lab2 = s.labels(2)
    for j, p in enumerate(s.truth.planes):
        x2 = np.rint(apply_homography(p.H, grid[k == j])).astype(int)
        inside = np.all((x2 >= 0) & (x2 < [w, h]), axis=1)
        # Mapped by the plane's true H, they land on the same plane in image 2
        # (but where the other wall hides it).
        assert np.mean(lab2[x2[inside, 1], x2[inside, 0]] == p.id) > 0.9


def test_pair_truth_drops_badly_reprojected_corners(tmp_path):
    root = tmp_path / "noisy"
    write_sequence(root, seed=3)
    # Move one corner of view 000 far away: its match must leave the ground truth.
    c = root / "2D" / "synth.000.corners"
    seq = read_sequence(root)
    table = seq.track_table()
    pid = int(np.flatnonzero((table[:, 0] >= 0) & (table[:, 1] >= 0))[0])
    corners = np.loadtxt(c)
    corners[table[pid, 0]] += 25.0
    np.savetxt(c, corners)
    planes = vgg_truth.fit_world_planes(seq.points3d())
    truth = vgg_truth.pair_truth(seq, *seq.pairs()[0], planes, seq.points3d(), table)
    assert all(pid not in p.points for p in truth.planes)
    assert max(p.floor_px for p in truth.planes) < 1e-6


# --------------------------------------------------------------------------
# selection and both protocols on exact correspondences
# --------------------------------------------------------------------------
def _exact_correspondences(truth, rng, per_plane=80, outliers=40):
    """Correspondences on each plane (inside its corners' hull), exact affines, outliers."""
    x1, x2, A, lab = [], [], [], []
    for k, p in enumerate(truth.planes):
        lo, hi = p.x1.min(axis=0), p.x1.max(axis=0)
        y1 = rng.uniform(lo, hi, (per_plane, 2))
        x1.append(y1)
        x2.append(apply_homography(p.H, y1))
        A.append(affine_from_homography(p.H, y1))
        lab.append(np.full(per_plane, k))
    y1 = rng.uniform([0, 0], SIZE, (3 * outliers, 2))
    y2 = y1 + rng.uniform(-30, 30, (3 * outliers, 2))
    # Gross outliers only: at least 10 px from every plane's transfer.
    far = np.all([np.linalg.norm(apply_homography(p.H, y1) - y2, axis=1) > 10
                  for p in truth.planes], axis=0)
    y1, y2 = y1[far][:outliers], y2[far][:outliers]
    x1.append(y1)
    x2.append(y2)
    A.append(np.tile(np.eye(2), (len(y1), 1, 1)))
    lab.append(np.full(len(y1), -1))
    return (np.concatenate(x1), np.concatenate(x2), np.concatenate(A), np.concatenate(lab))


def test_select_on_planes_is_exact(synth):
    root = synth[0]
    seq = read_sequence(root)
    planes = vgg_truth.fit_world_planes(seq.points3d())
    truth = vgg_truth.pair_truth(seq, *seq.pairs()[0], planes, seq.points3d(), seq.track_table())
    x1, x2, _, lab = _exact_correspondences(truth, np.random.default_rng(4))
    sel = vgg.select_on_planes(truth, x1, x2)
    for k, idx in enumerate(sel):
        planted = np.flatnonzero(lab == k)
        np.testing.assert_array_equal(idx, planted)


def _injected(truth_by_pair):
    def correspondences(v1, v2):
        x1, x2, A, _ = _exact_correspondences(truth_by_pair[f"{v1.id}-{v2.id}"],
                                              np.random.default_rng(int(v1.id)))
        return vgg.PairCorrespondences(x1, x2, A, A.copy(), x2.copy())
    return correspondences


def test_evaluate_exact_data_all_methods_reach_the_floor(synth, tmp_path):
    """Exact correspondences and corners: every estimate is exact; report files check out."""
    root = synth[0]
    seq = read_sequence(root)
    planes = vgg_truth.fit_world_planes(seq.points3d())
    truths = {f"{a.id}-{b.id}": vgg_truth.pair_truth(seq, a, b, planes, seq.points3d(),
                                               seq.track_table()) for a, b in seq.pairs()}
    json_path = tmp_path / "res" / "vgg.json"
    md = vgg.run(root, tmp_path / "out", methods=["opencv", "magsac", "dlt", "3pt", "ha", "haf"],
                 config=vgg.VGGConfig(pairs=1, draws=3, seed=0, ks=(2, 4, 10)),
                 json_path=json_path, correspondences=_injected(truths))
    doc = json.loads(json_path.read_text())
    assert set(doc) >= {"per_plane", "relative_to_opencv", "floor_px", "sparse"}
    assert doc["floor_px"] < 1e-6
    dense = {(r["plane"], r["method"]): r["rms_px"] for r in doc["per_plane"]}
    assert {p for p, _ in dense} == {"P0", "P1", "P2"}
    assert {m for _, m in dense} == {"opencv", "magsac", "3pt"} | {
        f"{m}@{s}" for m in ("ha", "haf") for s in vgg.SOURCES}
    ours = [v for (p, m), v in dense.items() if m not in ("opencv", "magsac")]
    assert max(ours) < 1e-6                      # hafpipe's solvers: exact
    assert max(dense.values()) < 1e-3            # OpenCV: exact up to its own tolerance
    assert set(doc["relative_to_opencv"]) == {m for _, m in dense}
    sp = doc["sparse"]
    assert set(sp["ha@asift"]) == {"2", "4", "10"} and set(sp["dlt"]) == {"4", "10"}
    real = {m: v for m, v in sp.items() if vgg_methods.parse(m).source not in vgg.SIMULATED}
    assert max(v for m in real.values() for v in m.values()) < 1e-6
    # Simulated ACs on exact points: the error is the ACs' own, first order in σ
    # (one noise draw scaled to both σ), so 3 % errs about 3× as much as 1 %.
    for m in ("ha", "haf"):
        for k in ("2", "4", "10"):
            lo, hi = sp[f"{m}@sim1"][k], sp[f"{m}@sim3"][k]
            assert 0 < lo and 2.5 < hi / lo < 3.5, (m, k, lo, hi)
    # Markdown and long-format CSV beside it.
    text = md.read_text()
    assert "## Dense: summary over planes" in text and "| HA (refined) |" in text
    assert "`hafpipe eval vgg" in text and "cores" in text
    csv_lines = (md.parent / "vgg.csv").read_text().splitlines()
    assert csv_lines[0] == "protocol,pair,plane,method,k,draw,rms_px,n"
    n_sparse = sum(line.startswith("sparse,") for line in csv_lines)
    # 3 planes × 3 draws × (k=2: S ha + S haf; k=4, 10: + 2 dlt + 2 3pt), S sources
    S = len(vgg.SOURCES) + len(vgg.SIMULATED)
    assert n_sparse == 3 * 3 * (2 * S + 2 * (2 * S + 4))


def test_rhe_edges():
    from hafpipe.methods import rhe_edges

    rng = np.random.default_rng(5)
    x = rng.uniform(0, 400, (300, 2))
    idx = np.arange(100, 300)
    e = rhe_edges(x, idx, max_edges=60, min_edge_px=20.0, seed=0)
    assert e.shape == (60, 2) and np.all(e[:, 0] < e[:, 1])
    assert np.isin(e, idx).all()
    assert np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1).min() >= 20.0
    np.testing.assert_array_equal(e, rhe_edges(x, idx, 60, 20.0, seed=0))
    assert rhe_edges(x, idx[:2], 60, 20.0).shape == (0, 2)


def test_expand_methods():
    dense, sparse = vgg.expand_methods(["ha@refined", "rhe", "dlt"])
    assert dense == ["ha@refined", "rhe-avg", "rhe-min", "rhe", "rhe-edge"]
    assert sparse == ["dlt", "dlt@refined", "ha@refined"]
    # The registry's alias of the NCC pick selects that figure alone.
    assert vgg.expand_methods(["rhe-ncc", "rhe-min"]) == (["rhe-min", "rhe"], [])
    with pytest.raises(InputError, match="unknown method"):
        vgg.expand_methods(["sift"])


def test_builtin_specs_are_the_tables():
    """The specs and labels the registry order yields are the pre-redesign
    tables (DENSE_LABELS / SPARSE_LABELS; RHE's NCC figure now keyed rhe)."""
    dense = {s: vgg_methods.dense_label(s) for s in vgg_methods.dense_specs()}
    assert dense == {
        "opencv": "OpenCV RSC", "magsac": "OpenCV USAC_MAGSAC", "3pt": "3PT RSC",
        **{f"{m}@{s}": f"{m.upper()} RSC ({s})" for m in ("ha", "haf") for s in vgg.SOURCES},
        "rhe-avg": "RHE AVG", "rhe-min": "RHE MIN", "rhe": "RHE NCC",
        "rhe-edge": "RHE edge NCC"}
    assert list(dense) == ["opencv", "magsac", "3pt", "ha@delaunay", "ha@delaunay-grid",
                           "ha@asift", "ha@refined", "haf@delaunay", "haf@delaunay-grid",
                           "haf@asift", "haf@refined", "rhe-avg", "rhe-min", "rhe", "rhe-edge"]
    sparse = {s: (vgg_methods.sparse_label(s), vgg_methods.min_k(s))
              for s in vgg_methods.sparse_specs()}
    assert sparse == {
        "dlt": ("DLT", 4), "dlt@refined": ("DLT (refined points)", 4),
        "3pt": ("3PT", 3), "3pt@refined": ("3PT (refined points)", 3),
        **{f"ha@{s}": (f"HA ({s})", 2) for s in vgg.SOURCES},
        **{f"haf@{s}": (f"HAF ({s})", 1) for s in vgg.SOURCES},
        **{f"{m}@{s}": (f"{m.upper()} (simulated ACs, {100 * sig:.0f} %)", k)
           for m, k in (("ha", 2), ("haf", 1)) for s, sig in vgg.SIMULATED.items()}}
    assert list(sparse) == ["dlt", "dlt@refined", "3pt", "3pt@refined"] + [
        f"{m}@{s}" for m in ("ha", "haf") for s in vgg.SOURCES] + [
        f"{m}@{s}" for m in ("ha", "haf") for s in vgg.SIMULATED]
    assert vgg_methods.families() == ["opencv", "magsac", "dlt", "3pt", "ha", "haf", "rhe"]
    assert vgg_methods.ratio_pairs() == [("ha", "dlt"), ("haf", "3pt")]


def test_sparse_sample_size_falls_back_to_the_solver():
    """A method registered with a solver but no sample_size: the solver's
    minimal sample; with neither, it is left out of the sparse protocol."""
    from hafpipe.methods import REGISTRY, Method, register, unregister
    from hafpipe.solvers import SOLVERS

    register(Method("toy-dlt", "DLT under another name (test)", REGISTRY["dlt"].estimate,
                    frozenset({"points"}), solver="dlt"))
    try:
        assert vgg_methods.min_k("toy-dlt") == SOLVERS["dlt"].sample_size == 4
        assert "toy-dlt@refined" in vgg_methods.sparse_specs()
        assert vgg_methods.sparse_left_out() == []
    finally:
        unregister("toy-dlt")
    register(Method("toy-none", "a solver hafpipe does not know (test)",
                    REGISTRY["dlt"].estimate, frozenset({"points"}), solver="no-such-solver"))
    try:
        assert vgg_methods.sample_size(REGISTRY["toy-none"]) is None
        assert vgg_methods.sparse_left_out() == ["toy-none"]
        assert not any(s.startswith("toy-none") for s in vgg_methods.sparse_specs())
        assert "toy-none" in vgg_methods.dense_specs()
    finally:
        unregister("toy-none")


def test_report_helpers(tmp_path):
    assert report.fmt(float("nan")) == "—" and report.fmt(float("inf")) == "∞"
    assert report.fmt(1.23456) == "1.235"
    text = report.csv_text([{"a": 1, "b": float("nan")}, {"a": 2, "c": "x"}])
    assert text.splitlines() == ["a,b,c", "1,,", "2,,x"]
    assert report.json_safe({"v": [1.0, float("inf")]}) == {"v": [1.0, None]}
    paths = report.write_report(tmp_path / "o", "t", "# t\n", [{"x": 1}], {"y": float("nan")})
    assert json.loads(paths["json"].read_text()) == {"y": None}
    assert paths["md"].read_text() == "# t\n" and paths["csv"].read_text() == "x\n1\n"
    assert report.markdown_table(["m", "v"], [["a", 1]]).splitlines()[1] == "|---|---:|"


# --------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------
def test_cli_real_matcher_on_rendered_sequence(synth, tmp_path, capsys):
    """The real command (ASIFT, fast preset) on the rendered pair; cache reused."""
    from hafpipe.cli import main

    root = synth[0]
    out, js = tmp_path / "out", tmp_path / "vgg.json"
    args = ["eval", "vgg", str(root), "--out", str(out), "--json", str(js), "--pairs", "1",
            "--config", "fast", "--draws", "2", "--methods", "opencv,magsac,ha,haf,dlt"]
    main(["-q", *args])
    doc = json.loads(js.read_text())
    assert doc["floor_px"] < 1e-6
    vals = [r["rms_px"] for r in doc["per_plane"]]
    # 3 planes × (opencv, magsac, and ha, haf with every AC source)
    assert len(vals) == 3 * (2 + 2 * len(vgg.SOURCES)) and all(v is not None for v in vals)
    best = {}
    for r in doc["per_plane"]:
        best[r["plane"]] = min(best.get(r["plane"], np.inf), r["rms_px"])
    assert max(best.values()) < 1.0                 # rendered images: sub-pixel
    cache = out / "cache" / "vgg-synth"
    assert (cache / "000-001.matches.npz").is_file()
    mtime = (cache / "000-001.matches.npz").stat().st_mtime_ns
    main(["-q", *args])
    assert (cache / "000-001.matches.npz").stat().st_mtime_ns == mtime
    assert json.loads(js.read_text()) == doc          # same seeds, same numbers


def test_cli_bad_directory(tmp_path, capsys):
    from hafpipe.cli import main

    with pytest.raises(SystemExit) as ex:
        main(["eval", "vgg", str(tmp_path / "nope"), "--out", str(tmp_path)])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sequence directory not found" in err[0]


def test_cli_group_lists_vgg():
    from click.testing import CliRunner

    from hafpipe.cli import cli

    res = CliRunner().invoke(cli, ["eval", "--help"])
    assert res.exit_code == 0 and "vgg" in res.output


# --------------------------------------------------------------------------
# real data
# --------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.shared_data
def test_model_house_first_pair(tmp_path):
    if not HOUSE.exists():
        pytest.skip("needs ../shared/data/vgg/model_house")
    seq = read_sequence(HOUSE)
    X = seq.points3d()
    planes = vgg_truth.fit_world_planes(X)
    truth = vgg_truth.pair_truth(seq, *seq.pairs()[0], planes, X, seq.track_table())
    # Wall, ground, roof: mirrored cameras, sub-pixel to ~1.5 px floors.
    assert len(truth.planes) == 3
    assert all(p.consistency_px < 1e-6 and p.floor_px < 1.6 for p in truth.planes)
    md = vgg.run(HOUSE, tmp_path, methods=["opencv", "magsac", "3pt", "haf"],
                 config=vgg.VGGConfig(pairs=1, draws=3, ks=(4, 10)),
                 json_path=tmp_path / "v.json")
    doc = json.loads((tmp_path / "v.json").read_text())
    assert all(r["rms_px"] is not None and r["rms_px"] < 5.0 for r in doc["per_plane"])
    assert "## Sparse" in md.read_text()
