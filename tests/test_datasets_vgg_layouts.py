"""The VGG multi-view reader on every variant of the layout the authors
publish (Model House ``house.000.P`` in ``3D/``, the college sets' prefix-less
``001.P`` in ``2D/``, Corridor's ``bt.`` prefix, everything in one folder,
``*`` or ``-1`` for unseen corners, only the ``nview-corners~`` backup), each
written by the test into a temporary folder from one known ground truth; the
one-line errors of incomplete layouts; and, where ``../shared/data`` is
present, Model House through a prefix-less copy made of symlinks.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe.datasets import vgg_truth
from hafpipe.datasets.vgg import read_sequence
from hafpipe.errors import InputError
from hafpipe.eval import vgg
from hafpipe.geometry import affine_from_homography, apply_homography

HOUSE = Path(__file__).resolve().parents[1].parent / "shared/data/vgg/model_house"
W, H = 96, 72


# --------------------------------------------------------------------------
# one ground truth: 3 cameras, 3D points on two planes, shuffled corners
# --------------------------------------------------------------------------
def _rot(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _truth(seed=0, n_views=3):
    """(Ps, X, corners per view, table with −1 where unseen, l3d)."""
    rng = np.random.default_rng(seed)
    K = np.array([[90.0, 0.0, 47.5], [0.0, 92.0, 35.5], [0.0, 0.0, 1.0]])
    Ps = []
    for v in range(n_views):
        R = _rot(1, 4.0 * v) @ _rot(0, -2.0 * v)
        t = np.array([-0.3 * v, 0.05 * v, 0.1 * v])
        Ps.append(K @ np.hstack([R, t[:, None]]))
    # Two planes: z = 6 (a wall) and y = 1 (the ground), 40 points each.
    a = rng.uniform(-1.5, 1.5, (40, 2))
    wall = np.column_stack([a[:, 0], a[:, 1] * 0.6, np.full(40, 6.0)])
    b = rng.uniform(-1.5, 1.5, (40, 2))
    ground = np.column_stack([b[:, 0], np.full(40, 1.0), 5.0 + b[:, 1]])
    X = np.vstack([wall, ground])
    table = np.full((len(X), n_views), -1, np.int64)
    corners = []
    for v, P in enumerate(Ps):
        xh = np.column_stack([X, np.ones(len(X))]) @ P.T
        x = xh[:, :2] / xh[:, 2:]
        seen = np.flatnonzero(rng.random(len(X)) > 0.1)       # some unseen per view
        extra = rng.uniform([0, 0], [W, H], (7, 2))             # corners of no 3D point
        c = np.vstack([x[seen], extra])
        order = rng.permutation(len(c))
        pos = np.empty_like(order)
        pos[order] = np.arange(len(order))
        corners.append(c[order])
        table[seen, v] = pos[:len(seen)]
    l3d = rng.normal(0, 1, (5, 6))
    return Ps, X, corners, table, l3d


TRUTH = _truth()


def _table_text(table, unseen):
    return "".join(" ".join(unseen if i < 0 else str(i) for i in row) + "\n" for row in table)


def write_layout(root: Path, *, prefix: str | None, first: int = 0, P_dir="3D",
                 corners_dir="2D", named_dir="3D", nview_dir="2D", image_dir="images",
                 ext=".pgm", unseen="*", nview_name="nview-corners", truth=TRUTH):
    """Write the ground truth in one VGG layout; ``None`` dirs leave that file out."""
    Ps, X, corners, table, l3d = truth
    pre = f"{prefix}." if prefix else ""

    def where(sub):
        d = root if sub == "." else root / sub
        d.mkdir(parents=True, exist_ok=True)
        return d

    for v, P in enumerate(Ps):
        vid = f"{first + v:03d}"
        if image_dir is not None:
            img = np.full((H, W), 40 + 60 * v, np.uint8)
            cv2.imwrite(str(where(image_dir) / f"{pre}{vid}{ext}"), img)
        if P_dir is not None:
            (where(P_dir) / f"{pre}{vid}.P").write_text(
                "\n".join(" ".join(repr(float(x)) for x in row) for row in P) + "\n")
        if corners_dir is not None:
            np.savetxt(where(corners_dir) / f"{pre}{vid}.corners", corners[v], fmt="%.17g")
    if named_dir is not None:
        np.savetxt(where(named_dir) / f"{pre}p3d", X, fmt="%.17g")
        np.savetxt(where(named_dir) / f"{pre}l3d", l3d, fmt="%.17g")
    if nview_dir is not None:
        (where(nview_dir) / f"{pre}{nview_name}").write_text(_table_text(table, unseen))
    return root


#: The published variants (name → write_layout keywords).
LAYOUTS = {
    # Model House: house.NNN.pgm in images/, house.NNN.P, house.p3d in 3D/, '-1' table
    "model_house": dict(prefix="house", unseen="-1"),
    # Model House as distributed: only the '*' backup house.nview-corners~
    "model_house_backup": dict(prefix="house", nview_name="nview-corners~"),
    # Merton College I–III, Library: images/001.jpg, 2D/001.P, 2D/001.corners,
    # 2D/nview-corners with '*', 3D/p3d, 3D/l3d — no prefix, views from 001
    "merton": dict(prefix=None, first=1, P_dir="2D", ext=".jpg"),
    # Wadham-style, one folder: 001.png, 001.P, 001.corners, nview-corners, p3d
    "flat": dict(prefix=None, first=1, P_dir=".", corners_dir=".", named_dir=".",
                 nview_dir=".", image_dir=".", ext=".png", unseen="-1"),
    # Corridor: a prefix (bt) that is not the folder's name, images in the folder
    "corridor": dict(prefix="bt", image_dir="."),
    # prefix-less with the cameras in 3D/, the table in 3D/ too
    "plain_3d": dict(prefix=None, nview_dir="3D", ext=".png"),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_every_layout_reads_the_ground_truth(tmp_path, layout):
    kw = LAYOUTS[layout]
    root = write_layout(tmp_path / layout, **kw)
    Ps, X, corners, table, l3d = TRUTH
    seq = read_sequence(root)
    first = kw.get("first", 0)
    assert [v.id for v in seq.views] == [f"{first + v:03d}" for v in range(3)]
    assert len(seq.pairs()) == 2
    assert all(v.image is not None and v.P is not None and v.corners is not None
               for v in seq.views)
    for v, view in enumerate(seq.views):
        np.testing.assert_array_equal(seq.projection(view), Ps[v])      # exact round trip
        np.testing.assert_array_equal(seq.corners(view), corners[v])
        assert seq.view_column(view) == v
    np.testing.assert_array_equal(seq.points3d(), X)
    np.testing.assert_array_equal(seq.segments3d(), l3d)
    np.testing.assert_array_equal(seq.track_table(), table)
    # The correspondences: every seen 3D point's corner is its projection.
    for v, view in enumerate(seq.views):
        tr = seq.corner_tracks(view)
        seen = tr >= 0
        xh = np.column_stack([X[seen], np.ones(seen.sum())]) @ Ps[v].T
        np.testing.assert_allclose(seq.corners(view)[tr[seen]], xh[:, :2] / xh[:, 2:],
                                   atol=1e-9)
    assert seq.missing() == []


def test_every_layout_gives_the_same_truth(tmp_path):
    """Ground-truth planes, H and corner matches do not depend on the layout."""
    ref = None
    for layout in sorted(LAYOUTS):
        gt = vgg_truth.read_truth(write_layout(tmp_path / layout, **LAYOUTS[layout]))
        got = [(p.name.split("-"), [(q.name, q.H, q.x1, q.x2, q.points) for q in p.planes])
               for p in gt.pairs()]
        assert len(got) == 2 and all(len(planes) == 2 for _, planes in got)
        flat = [(q[0], *q[1:]) for _, planes in got for q in planes]
        if ref is None:
            ref = flat
            continue
        for a, b in zip(ref, flat):
            assert a[0] == b[0]
            for u, w in zip(a[1:], b[1:]):
                np.testing.assert_array_equal(u, w)


def test_a_view_in_both_folders_and_two_prefixes_first_found_wins(tmp_path):
    root = write_layout(tmp_path / "s", prefix=None)
    # the same camera beside the images and in 3D/: the folder itself comes first
    P_other = np.hstack([np.eye(3), np.ones((3, 1))])
    np.savetxt(root / "000.P", P_other)
    # p3d and house.p3d: sorted names in one folder, "house.p3d" < "p3d"
    np.savetxt(root / "3D" / "house.p3d", TRUTH[1] + 1.0)
    seq = read_sequence(root)
    assert seq.views[0].P == root / "000.P"
    assert seq.p3d == root / "3D" / "house.p3d"


def test_unseen_markers_star_and_minus_one_mixed(tmp_path):
    root = write_layout(tmp_path / "s", prefix=None)
    lines = (root / "2D" / "nview-corners").read_text().splitlines()
    lines = [ln.replace("*", "-1", 1) if k % 2 else ln for k, ln in enumerate(lines)]
    (root / "2D" / "nview-corners").write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(read_sequence(root).track_table(), TRUTH[3])
    (root / "2D" / "nview-corners").write_text("0 x 1\n")
    with pytest.raises(InputError, match=r"nview-corners:1: .*\* or -1"):
        read_sequence(root).track_table()


# --------------------------------------------------------------------------
# incomplete layouts: one line naming what is missing and what was looked for
# --------------------------------------------------------------------------
def test_no_images_names_what_was_looked_for(tmp_path):
    root = write_layout(tmp_path / "s", prefix=None, image_dir=None)
    with pytest.raises(InputError) as ex:
        read_sequence(root)
    msg = str(ex.value)
    assert "no images" in msg and "NNN.<ext> or <name>.NNN.<ext>" in msg and "\n" not in msg


def test_incomplete_layout_is_one_line_listing_everything_missing(tmp_path):
    root = write_layout(tmp_path / "s", prefix=None, named_dir=None, nview_dir=None)
    (root / "2D" / "001.corners").unlink()
    with pytest.raises(InputError) as ex:
        vgg_truth.read_truth(root)
    msg = str(ex.value)
    assert "\n" not in msg and "incomplete VGG sequence" in msg
    assert "no corners for view 001 (looked for NNN.corners or <name>.NNN.corners" in msg
    assert "no 3D points (looked for p3d or <name>.p3d in 3D/, 2D/ or the folder)" in msg
    assert "no corner matches (looked for nview-corners or <name>.nview-corners" in msg
    # Before this reader, a prefix-less p3d was "no .p3d file": now it is found.
    np.savetxt(root / "3D" / "p3d", TRUTH[1])
    with pytest.raises(InputError) as ex:
        vgg_truth.read_truth(root)
    assert "3D points" not in str(ex.value)
    seq = read_sequence(root)
    with pytest.raises(InputError, match="no corners for view 001 .looked for"):
        seq.corners(seq.views[1])


def test_uncalibrated_layout_names_the_P_files(tmp_path):
    root = write_layout(tmp_path / "s", prefix=None, P_dir=None)
    with pytest.raises(InputError, match=r"no projection matrices \(looked for NNN.P or "
                                         r"<name>.NNN.P in 3D/, 2D/ or the folder\)"):
        vgg_truth.read_truth(root)


def test_cli_incomplete_layout_exit_2_one_line(tmp_path, capsys):
    from hafpipe.cli import main

    root = write_layout(tmp_path / "s", prefix=None, named_dir=None)
    with pytest.raises(SystemExit) as ex:
        main(["eval", "vgg", str(root), "--out", str(tmp_path / "out")])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no 3D points (looked for p3d" in err[0]


# --------------------------------------------------------------------------
# real data: Model House through a prefix-less copy made of symlinks
# --------------------------------------------------------------------------
def _prefixless_house(dst: Path) -> Path:
    """Model House as the college sets are published: 000.pgm, 3D/000.P, 3D/p3d,
    2D/000.corners, 2D/nview-corners (the original '*' table) — symlinks only."""
    for sub in ("images", "2D", "3D"):
        (dst / sub).mkdir(parents=True)
    for p in sorted((HOUSE / "images").glob("house.*.pgm")):
        (dst / "images" / p.name.removeprefix("house.")).symlink_to(p)
    for p in sorted((HOUSE / "3D").iterdir()):
        if p.name.startswith("house."):
            (dst / "3D" / p.name.removeprefix("house.")).symlink_to(p)
    for p in sorted((HOUSE / "2D").glob("house.*.corners")):
        (dst / "2D" / p.name.removeprefix("house.")).symlink_to(p)
    (dst / "2D" / "nview-corners").symlink_to(HOUSE / "2D" / "house.nview-corners~")
    return dst


def _house_correspondences(truth_by_pair):
    """Deterministic correspondences of a pair from its ground truth (no matcher)."""
    def correspondences(v1, v2):
        t = truth_by_pair[f"{v1.id}-{v2.id}"]
        rng = np.random.default_rng(int(v1.id))
        x1, x2, A = [], [], []
        for p in t.planes:
            lo, hi = p.x1.min(axis=0), p.x1.max(axis=0)
            y1 = rng.uniform(lo, hi, (60, 2))
            x1.append(y1)
            x2.append(apply_homography(p.H, y1) + rng.normal(0, 0.3, y1.shape))
            A.append(affine_from_homography(p.H, y1))
        x1, x2, A = (np.concatenate(a) for a in (x1, x2, A))
        return vgg.PairCorrespondences(x1, x2, A, A.copy(), x2.copy())
    return correspondences


@pytest.mark.shared_data
def test_model_house_prefixless_copy_evaluates_the_same(tmp_path):
    if not HOUSE.is_dir():
        pytest.skip("needs ../shared/data/vgg/model_house")
    copy = _prefixless_house(tmp_path / "model_house")
    a, b = read_sequence(HOUSE), read_sequence(copy)
    assert [v.id for v in a.views] == [v.id for v in b.views]
    assert b.p3d.name == "p3d" and b.nview.name == "nview-corners"
    np.testing.assert_array_equal(a.points3d(), b.points3d())
    np.testing.assert_array_equal(a.track_table(), b.track_table())   # '-1' file vs '*' file
    np.testing.assert_array_equal(a.segments3d(), b.segments3d())
    config = vgg.VGGConfig(pairs=2, draws=3, ks=(3, 4))
    gt = vgg_truth.read_truth(HOUSE, config, config.pairs)
    truths = {t.name: t for t in gt.pairs()}
    docs = []
    for root in (HOUSE, copy):
        js = tmp_path / f"{root.name}-{len(docs)}.json"
        vgg.run(root, tmp_path / f"out{len(docs)}", methods=["opencv", "dlt", "3pt", "ha"],
                config=config, json_path=js, correspondences=_house_correspondences(truths))
        docs.append(json.loads(js.read_text()))
    for key in ("per_plane", "floor_px", "sparse", "sparse_excess", "relative_to_opencv"):
        assert docs[0][key] == docs[1][key], key
    assert len(docs[0]["per_plane"]) >= 6                     # 2 pairs × 3 planes


@pytest.mark.slow
@pytest.mark.shared_data
def test_model_house_prefixless_copy_cli_real_matcher(tmp_path):
    """``hafpipe eval vgg`` with the real matcher: the same JSON on both layouts
    (one shared match cache: the images are the same bytes)."""
    from hafpipe.cli import main

    if not HOUSE.is_dir():
        pytest.skip("needs ../shared/data/vgg/model_house")
    copy = _prefixless_house(tmp_path / "model_house")
    docs = []
    for k, root in enumerate((HOUSE, copy)):
        js = tmp_path / f"v{k}.json"
        main(["-q", "eval", "vgg", str(root), "--out", str(tmp_path / f"out{k}"), "--pairs", "1",
              "--draws", "2", "--methods", "opencv,ha", "--cache", str(tmp_path / "cache"),
              "--json", str(js)])
        docs.append(json.loads(js.read_text()))
    for key in ("per_plane", "floor_px", "sparse"):
        assert docs[0][key] == docs[1][key], key
