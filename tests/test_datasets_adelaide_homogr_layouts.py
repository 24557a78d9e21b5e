"""The AdelaideRMF and homogr readers on every layout their authors publish,
each written by the test into a temporary folder from one known ground truth:

* AdelaideRMF — one folder per sequence (``.mat`` + ``_pts.txt`` + PNG, the
  copy in ``../shared/data``); the authors' flat ``adelaidermf/<seq>.mat``
  with or without images in the ``.mat``, with the original images in
  ``adelaidermf_images/<seq>/img1.jpg``; ``_pts.txt`` with PNG or JPG images
  (``<seq>A``/``<seq>B``, ``<seq>1``/``<seq>2``, ``img1``/``img2``); points
  only (the evaluation runs the image-free methods);
* homogr — one folder per pair (``_model.txt``, ``_pts.txt``,
  ``_vpts.mat``); the authors' flat folder of ``nameA.*``, ``nameB.*``,
  ``name_vpts.mat`` (with or without ``model``, beside a ``vpts_old/``);
  ``_model.txt`` only (scored on a grid).

Where ``../shared/data`` is present, copies in the authors' layouts made of
symlinks evaluate to the same numbers as the original folders.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.io import savemat

from hafpipe.cli import main as hafpipe_main
from hafpipe.datasets import adelaide as ds_adelaide
from hafpipe.datasets import homogr as ds_homogr
from hafpipe.errors import InputError
from hafpipe.eval import adelaide, homogr
from hafpipe.eval.pairs import PairMatches
from hafpipe.geometry import affine_from_homography, apply_homography
from hafpipe.io.matches import read_homogr_vpts

SHARED = Path(__file__).resolve().parents[1].parent / "shared/data"
W, H = 200, 150
H1 = np.array([[1.02, 0.03, 5.0], [-0.02, 0.99, 3.0], [2e-5, 1e-5, 1.0]])
H2 = np.array([[0.85, -0.2, 50.0], [0.2, 0.85, -20.0], [-2e-4, 1e-4, 1.0]])
H_AB = np.array([[0.95, 0.06, 9.0], [-0.04, 1.02, 5.0], [1e-4, -5e-5, 1.0]])


def _texture(seed, w=W, h=H):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    return ((img - img.min()) / (img.max() - img.min()) * 255).astype(np.uint8)


# --------------------------------------------------------------------------
# AdelaideRMF
# --------------------------------------------------------------------------
def _adelaide_truth(seed=0):
    """(g1, g2, x1, x2, labels): two planes (left/right half) and outliers."""
    rng = np.random.default_rng(seed)
    g1 = _texture(seed)
    g2 = np.where(np.arange(W)[None, :] < W // 2,
                  cv2.warpPerspective(g1, H1, (W, H)), cv2.warpPerspective(g1, H2, (W, H)))
    xs, ys, labs = [], [], []
    for k, (Hk, lo, hi) in enumerate(((H1, 15, W // 2 - 20), (H2, W // 2 + 20, W - 30)), 1):
        x = np.column_stack([rng.uniform(lo, hi, 30), rng.uniform(15, H - 20, 30)])
        xs.append(x)
        ys.append(apply_homography(Hk, x))
        labs.append(np.full(30, k))
    xs.append(rng.uniform(10, [W - 10, H - 10], (20, 2)))
    ys.append(rng.uniform(10, [W - 10, H - 10], (20, 2)))
    labs.append(np.zeros(20, int))
    return g1, g2, np.vstack(xs), np.vstack(ys), np.concatenate(labs)


ADELAIDE = _adelaide_truth()


def _rgb(g):
    return np.repeat(g[:, :, None], 3, axis=2)


def _write_mat(path: Path, truth=ADELAIDE, images=True):
    g1, g2, x1, x2, lab = truth
    ones = np.ones((len(x1), 1))
    doc = {"data": np.hstack([x1, ones, x2, ones]).T, "label": lab[None, :].astype(float),
           "score": np.ones((1, len(x1)))}
    if images:
        doc.update(img1=_rgb(g1), img2=_rgb(g2))
    path.parent.mkdir(parents=True, exist_ok=True)
    savemat(path, doc)


def _write_pts(path: Path, truth=ADELAIDE):
    g1, g2, x1, x2, lab = truth
    ones = np.ones((len(x1), 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.hstack([x1, ones, x2, ones, lab[:, None]]), fmt="%.17g")


def _write_images(folder: Path, n1: str, n2: str, ext=".png", truth=ADELAIDE):
    folder.mkdir(parents=True, exist_ok=True)
    for name, g in ((n1, truth[0]), (n2, truth[1])):
        cv2.imwrite(str(folder / f"{name}{ext}"), g, [cv2.IMWRITE_JPEG_QUALITY, 98])


def _adelaide_layout(root: Path, layout: str) -> Path:
    """Write sequence ``s`` in one layout; returns the data-set folder to read."""
    if layout == "per_folder":                # the copy in ../shared/data
        _write_mat(root / "s" / "s.mat")
        _write_pts(root / "s" / "s_pts.txt")
        _write_images(root / "s", "sA", "sB")
    elif layout == "authors_mat":             # adelaidermf/s.mat with img1/img2
        _write_mat(root / "adelaidermf" / "s.mat")
        root = root / "adelaidermf"
    elif layout == "authors_images_folder":   # adelaidermf/s.mat + adelaidermf_images/s/img1.jpg
        _write_mat(root / "adelaidermf" / "s.mat", images=False)
        _write_images(root / "adelaidermf_images" / "s", "img1", "img2", ".jpg")
        root = root / "adelaidermf"
    elif layout == "pts_jpg":                 # s/s_pts.txt + s1.jpg, s2.jpg
        _write_pts(root / "s" / "s_pts.txt")
        _write_images(root / "s", "s1", "s2", ".jpg")
    elif layout == "pts_png_flat":            # s_pts.txt, sA.png, sB.png side by side
        _write_pts(root / "s_pts.txt")
        _write_images(root, "sA", "sB")
    elif layout == "pts_img12":               # s/s_pts.txt + img1.png, img2.png
        _write_pts(root / "s" / "s_pts.txt")
        _write_images(root / "s", "img1", "img2")
    elif layout == "mat_points_only":         # s.mat without images, nothing else
        _write_mat(root / "s.mat", images=False)
    elif layout == "pts_points_only":
        _write_pts(root / "s" / "s_pts.txt")
    else:
        raise AssertionError(layout)
    return root


ADELAIDE_LAYOUTS = ["per_folder", "authors_mat", "authors_images_folder", "pts_jpg",
                    "pts_png_flat", "pts_img12", "mat_points_only", "pts_points_only"]


@pytest.mark.parametrize("layout", ADELAIDE_LAYOUTS)
def test_adelaide_every_layout_reads_the_ground_truth(tmp_path, layout):
    g1, g2, x1, x2, lab = ADELAIDE
    (seq,) = ds_adelaide.find_sequences(_adelaide_layout(tmp_path, layout))
    assert seq.name == "s"
    m, r1, r2 = ds_adelaide.read_sequence(seq)
    np.testing.assert_array_equal(m.x1, x1)          # .mat and %.17g text: exact
    np.testing.assert_array_equal(m.x2, x2)
    np.testing.assert_array_equal(m.labels, lab)
    if layout.endswith("points_only"):
        assert not seq.has_images and r1 is None and r2 is None
        return
    assert seq.has_images
    for got, want in ((r1, g1), (r2, g2)):
        assert got.shape == want.shape and got.dtype == np.uint8
        if "jpg" in layout or "images_folder" in layout:
            assert np.abs(got.astype(int) - want).mean() < 2.0   # JPEG, quality 98
        else:
            np.testing.assert_array_equal(got, want)


def test_adelaide_authors_folder_of_many_sequences(tmp_path):
    root = tmp_path / "H"
    for k, name in enumerate(("sene", "barrsmith", "neem")):
        _write_mat(root / f"{name}.mat", _adelaide_truth(k))
    savemat(root / "notes.mat", {"x": np.ones(3)})           # another .mat: not a sequence
    seqs = ds_adelaide.find_sequences(root)
    assert [s.name for s in seqs] == ["barrsmith", "neem", "sene"]
    assert all(s.root == root and s.mat_images and s.image1 is None for s in seqs)
    m = ds_adelaide.read_sequence(seqs[2])[0]
    np.testing.assert_array_equal(m.x1, _adelaide_truth(0)[2])
    assert [s.name for s in ds_adelaide.find_sequences(root, ["neem"])] == ["neem"]


def test_adelaide_image_files_of_another_size_give_way_to_the_mat(tmp_path, caplog):
    _write_mat(tmp_path / "s" / "s.mat")
    for n in ("sA", "sB"):   # e.g. the original camera images, at twice the size
        cv2.imwrite(str(tmp_path / "s" / f"{n}.png"), np.zeros((2 * H, 2 * W), np.uint8))
    (seq,) = ds_adelaide.find_sequences(tmp_path)
    _, g1, g2 = ds_adelaide.read_sequence(seq)
    np.testing.assert_array_equal(g1, ADELAIDE[0])
    assert "differ in size" in caplog.text


def test_adelaide_matches_outside_the_image_files_are_an_error(tmp_path):
    _write_pts(tmp_path / "s" / "s_pts.txt")
    for n in ("sA", "sB"):
        cv2.imwrite(str(tmp_path / "s" / f"{n}.png"), np.zeros((H // 2, W // 2), np.uint8))
    (seq,) = ds_adelaide.find_sequences(tmp_path)
    with pytest.raises(InputError, match="outside .*sA.png .100×75.: not the images"):
        ds_adelaide.read_sequence(seq)


def test_adelaide_a_homogr_folder_is_not_a_sequence(tmp_path):
    """The homogr pairs share the ``_pts.txt`` format, but their labels mark
    validation points: ``eval adelaide`` on them used to segment them."""
    _write_pair(tmp_path / "p", "p")
    with pytest.raises(InputError, match="no AdelaideRMF sequence.*is a homogr pair"):
        ds_adelaide.find_sequences(tmp_path)


def test_adelaide_a_mat_without_data_in_its_own_folder_is_an_error(tmp_path):
    (tmp_path / "s").mkdir()
    savemat(tmp_path / "s" / "s.mat", {"x": np.ones(3)})
    with pytest.raises(InputError, match=r"s.mat: no variable 'data'"):
        ds_adelaide.find_sequences(tmp_path)


def test_adelaide_eval_points_only_runs_the_image_free_methods(tmp_path, capsys):
    """A points-only sequence: the default run leaves out the refined-AC methods
    (listed as skipped); asking for one of them is a one-line error."""
    _write_mat(tmp_path / "d" / "a" / "a.mat")                # with images
    _write_mat(tmp_path / "d" / "b" / "b.mat", _adelaide_truth(1), images=False)
    paths = adelaide.run(tmp_path / "d", tmp_path / "out",
                         config=adelaide.AdelaideConfig(seeds=1))
    doc = json.loads(paths["json"].read_text())
    need = {m for m, spec in adelaide.methods().items() if spec.acs == "refined"}
    assert need and set(doc["skipped"]) == need
    assert set(doc["methods"]) == set(adelaide.methods()) - need
    assert doc["method"] == "dlt"
    for m in doc["methods"]:
        assert set(doc["methods"][m]["per_sequence"]) == {"a", "b"}
    assert doc["sequences"]["b"]["ac_valid_inliers"] is None
    assert "Skipped: `ha`" in paths["md"].read_text()
    capsys.readouterr()
    with pytest.raises(SystemExit) as ex:
        hafpipe_main(["eval", "adelaide", str(tmp_path / "d"), "--out", str(tmp_path / "o2"),
                      "--methods", "dlt,ha", "--seeds", "1"])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "b has no images" in err[0] and "choose among dlt" in err[0]


def test_adelaide_eval_same_numbers_in_every_layout(tmp_path):
    """The image-free methods give the same errors whatever the layout."""
    docs = []
    for layout in ("per_folder", "authors_mat", "mat_points_only", "pts_jpg"):
        root = _adelaide_layout(tmp_path / layout, layout)
        paths = adelaide.run(root, tmp_path / f"out-{layout}",
                             methods=["dlt-plain", "dlt", "ha-neighbour"],
                             config=adelaide.AdelaideConfig(seeds=2))
        docs.append(json.loads(paths["json"].read_text())["methods"])
    strip = [{m: {k: v for k, v in d[m]["per_sequence"]["s"].items() if k != "seconds"}
              for m in d} for d in docs]
    assert all(s == strip[0] for s in strip[1:])
    assert strip[0]["dlt"]["misclassification"] < 0.05


@pytest.mark.shared_data
def test_adelaide_authors_layout_by_symlinks_evaluates_the_same(tmp_path):
    """``H/<seq>.mat`` side by side (images from the .mat) = the shared copy."""
    src = SHARED / "adelaidermf_h"
    if not (src / "sene").is_dir():
        pytest.skip("needs ../shared/data/adelaidermf_h")
    names = ["hartley", "sene"]
    flat = tmp_path / "H"
    flat.mkdir()
    for n in names:
        (flat / f"{n}.mat").symlink_to(src / n / f"{n}.mat")
    pts = tmp_path / "pts"          # the _pts.txt files and PNG images side by side
    pts.mkdir()
    for n in names:
        for f in (f"{n}_pts.txt", f"{n}A.png", f"{n}B.png"):
            (pts / f).symlink_to(src / n / f)
    for a, b in zip(ds_adelaide.find_sequences(src, names), ds_adelaide.find_sequences(flat)):
        ma, ga, _ = ds_adelaide.read_sequence(a)
        mb, gb, _ = ds_adelaide.read_sequence(b)
        np.testing.assert_array_equal(ma.x1, mb.x1)
        np.testing.assert_array_equal(ma.labels, mb.labels)
        np.testing.assert_array_equal(ga, gb)               # PNG = the .mat's img1
    cfg = adelaide.AdelaideConfig(seeds=1)
    run = lambda root, out, seqs=None: json.loads(adelaide.run(  # noqa: E731
        root, tmp_path / out, methods=["ha", "dlt-plain"], config=cfg,
        sequences=seqs)["json"].read_text())
    ref, got = run(src, "o1", names), run(flat, "o2")
    for m in ("ha", "dlt-plain"):
        for n in names:
            a, b = ref["methods"][m]["per_sequence"][n], got["methods"][m]["per_sequence"][n]
            assert a["misclassification_per_seed"] == b["misclassification_per_seed"], (m, n)
    # The text file (3 decimals) gives the same labels; dlt-plain within a point or two.
    txt = run(pts, "o3")
    for n in names:
        a = ref["methods"]["dlt-plain"]["per_sequence"][n]["misclassification"]
        assert abs(txt["methods"]["dlt-plain"]["per_sequence"][n]["misclassification"] - a) \
            < 0.02


# --------------------------------------------------------------------------
# homogr
# --------------------------------------------------------------------------
def _homogr_truth(seed=3):
    rng = np.random.default_rng(seed)
    ga = _texture(seed, 240, 180)
    gb = cv2.warpPerspective(ga, H_AB, (240, 180))
    xa = rng.uniform(30, [210, 150], (8, 2))
    return ga, gb, xa, apply_homography(H_AB, xa)


HOMOGR = _homogr_truth()


def _write_pair(folder: Path, name: str, *, model=True, pts=True, vpts=True, vpts_model=True,
                ext_b=".png", truth=HOMOGR):
    ga, gb, xa, xb = truth
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f"{name}A.png"), ga)
    cv2.imwrite(str(folder / f"{name}B{ext_b}"), gb, [cv2.IMWRITE_JPEG_QUALITY, 98])
    H_ba = np.linalg.inv(H_AB)
    H_ba = H_ba / H_ba[2, 2]
    if model:
        (folder / f"{name}_model.txt").write_text(
            "\n".join(" ".join(repr(float(v)) for v in row) for row in H_ba) + "\n")
    ones = np.ones((len(xa), 1))
    if pts:
        tent = np.hstack([xa + 1, ones, xb - 2, ones, np.zeros((len(xa), 1))])
        rows = np.vstack([np.hstack([xa, ones, xb, ones, ones]), tent])
        np.savetxt(folder / f"{name}_pts.txt", rows, fmt="%.17g")
    if vpts:
        v = {"pts": np.hstack([xa, ones, xb, ones]).T,
             "imsize": np.array([[ga.shape[0], ga.shape[1]]], np.uint16)}
        if vpts_model:
            v["model"] = H_ba
        savemat(folder / f"{name}_vpts.mat", {"validation": v})


def test_homogr_vpts_reader(tmp_path):
    """``validation.pts`` 6×N (A first) and ``validation.model`` as written."""
    _write_pair(tmp_path, "p", model=False, pts=False)
    m, model = read_homogr_vpts(tmp_path / "p_vpts.mat")
    np.testing.assert_array_equal(m.x1, HOMOGR[2])
    np.testing.assert_array_equal(m.x2, HOMOGR[3])
    H_ba = np.linalg.inv(H_AB)
    np.testing.assert_array_equal(model, H_ba / H_ba[2, 2])
    savemat(tmp_path / "x_vpts.mat", {"validation": {"pts": np.ones((5, 3))}})
    with pytest.raises(InputError, match="must be 6×N"):
        read_homogr_vpts(tmp_path / "x_vpts.mat")
    pts = np.ones((6, 2))
    pts[2, 1] = 0
    savemat(tmp_path / "x_vpts.mat", {"validation": {"pts": pts}})
    with pytest.raises(InputError, match="column 1: homogeneous coordinate is 0"):
        read_homogr_vpts(tmp_path / "x_vpts.mat")
    (tmp_path / "y_vpts.mat").write_bytes(b"not a mat file")
    with pytest.raises(InputError, match="not a valid MATLAB file"):
        read_homogr_vpts(tmp_path / "y_vpts.mat")


def test_homogr_every_layout_reads_the_ground_truth(tmp_path):
    ga, gb, xa, xb = HOMOGR
    # one folder per pair, every file (the shared copy); the authors' flat folder
    _write_pair(tmp_path / "per_pair" / "p", "p")
    flat = tmp_path / "cmp"
    _write_pair(flat, "withmodel", model=False, pts=False, ext_b=".jpg")
    _write_pair(flat, "nomodel", model=False, pts=False, vpts_model=False)
    _write_pair(flat / "vpts_old", "stale", model=False, pts=False)  # not looked into
    (flat / "vpts_old" / "staleA.png").unlink()
    _write_pair(tmp_path / "model_only" / "m", "m", pts=False, vpts=False)
    pairs = {p.name: p for root in ("per_pair", "cmp", "model_only")
             for p in ds_homogr.find_pairs(tmp_path / root)}
    assert sorted(pairs) == ["m", "nomodel", "p", "withmodel"]
    assert pairs["withmodel"].image_b.name == "withmodelB.jpg"
    assert pairs["withmodel"].model is None and pairs["withmodel"].vpts is not None
    for name in ("p", "withmodel", "nomodel"):
        t = ds_homogr.read_truth(pairs[name])
        assert t.validation == "annotated"
        np.testing.assert_array_equal(t.xa, xa)
        np.testing.assert_allclose(t.xb, xb, rtol=0, atol=1e-12)
        tol = 1e-7 if name == "nomodel" else 1e-12          # nomodel: DLT on 8 exact points
        np.testing.assert_allclose(t.H_ab, H_AB, rtol=tol, atol=tol)
    t = ds_homogr.read_truth(pairs["m"])
    assert t.validation == "grid" and 50 <= len(t.xa) <= 100
    np.testing.assert_allclose(apply_homography(H_AB, t.xa), t.xb, atol=1e-9)
    assert np.all((t.xb >= 0) & (t.xb <= [239, 179]))
    # the old layout's `_pts.txt` and `_vpts.mat` agree to the last digit
    np.testing.assert_array_equal(read_homogr_vpts(pairs["p"].vpts)[0].x1, xa)


def test_homogr_layout_errors(tmp_path):
    d = tmp_path / "flat"
    _write_pair(d, "q", model=False, pts=False)
    (d / "qB.png").unlink()
    with pytest.raises(InputError, match=r"pair 'q' lacks its image B \(looked for qA.\*, qB.\* "
                                         r"beside q_model.txt / q_vpts.mat\)"):
        ds_homogr.find_pairs(d)
    notes = []
    savemat(d / "r_vpts.mat", {"other": np.ones(2)})
    cv2.imwrite(str(d / "rA.png"), HOMOGR[0])
    cv2.imwrite(str(d / "rB.png"), HOMOGR[1])
    (r,) = ds_homogr.find_pairs(d, on_incomplete=notes.append)
    assert r.name == "r" and any("'q' lacks" in n for n in notes)
    with pytest.raises(InputError, match="no struct 'validation' with a field 'pts'"):
        ds_homogr.read_truth(r)
    savemat(d / "r_vpts.mat", {"validation": {"pts": np.ones((6, 3))}})
    with pytest.raises(InputError, match="no 'validation.model' and only 3 points"):
        ds_homogr.read_truth(ds_homogr.find_pairs(d, on_incomplete=notes.append)[0])


def _injected(pair):
    """Correspondences from the truth (no matcher), the same for every layout."""
    t = ds_homogr.read_truth(pair)
    rng = np.random.default_rng(5)
    xa = rng.uniform(20, [220, 160], (80, 2))
    xb = apply_homography(t.H_ab, xa) + rng.normal(0, 0.5, xa.shape)
    A = affine_from_homography(t.H_ab, xa)
    return PairMatches(xa, xb, A, A.copy(), xb.copy(), ((180, 240), (180, 240)))


def test_homogr_eval_same_numbers_in_both_layouts_and_grid_note(tmp_path):
    _write_pair(tmp_path / "per_pair" / "p", "p")
    _write_pair(tmp_path / "cmp", "p", model=False, pts=False)
    _write_pair(tmp_path / "model_only" / "p", "p", pts=False, vpts=False)
    docs, mds = [], []
    for root in ("per_pair", "cmp", "model_only"):
        paths = homogr.run(tmp_path / root, tmp_path / f"out-{root}",
                           methods=["opencv", "dlt", "ha@asift"],
                           config=homogr.HomogrConfig(seeds=2), correspondences=_injected)
        docs.append(json.loads(paths["json"].read_text()))
        mds.append(paths["md"].read_text())
    assert docs[0]["per_pair"] == docs[1]["per_pair"]
    assert docs[0]["pairs"]["p"]["validation"] == "annotated"
    assert docs[2]["pairs"]["p"]["validation"] == "grid"
    assert all(v < 1.0 for v in docs[2]["per_pair"]["p"].values())
    assert "grid" not in mds[0] and "no annotated points (only `_model.txt`)" in mds[2]


@pytest.mark.shared_data
def test_homogr_authors_layout_by_symlinks_evaluates_the_same(tmp_path):
    """The authors' flat folder (nameA.*, nameB.*, name_vpts.mat, no _model.txt or
    _pts.txt) made of symlinks = the shared copy, on every pair."""
    src = SHARED / "homogr"
    if not (src / "adam").is_dir():
        pytest.skip("needs ../shared/data/homogr")
    flat = tmp_path / "homogr"
    flat.mkdir()
    for d in sorted(p for p in src.iterdir() if p.is_dir()):
        for f in d.iterdir():
            if f.stem in (f"{d.name}A", f"{d.name}B") or f.name == f"{d.name}_vpts.mat":
                (flat / f.name).symlink_to(f)
    ref, got = ds_homogr.find_pairs(src), ds_homogr.find_pairs(flat)
    assert [p.name for p in ref] == [p.name for p in got] and len(ref) == 8
    assert all(p.model is None and p.points is None for p in got)
    for a, b in zip(ref, got):
        ta, tb = ds_homogr.read_truth(a), ds_homogr.read_truth(b)
        np.testing.assert_array_equal(ta.H_ab, tb.H_ab)
        np.testing.assert_array_equal(ta.xa, tb.xa)
        np.testing.assert_array_equal(ta.xb, tb.xb)

    def corr(pair):
        t = ds_homogr.read_truth(pair)
        rng = np.random.default_rng(len(pair.name))
        lo, hi = t.xa.min(axis=0), t.xa.max(axis=0)
        xa = rng.uniform(lo, hi, (60, 2))
        xb = apply_homography(t.H_ab, xa) + rng.normal(0, 0.5, xa.shape)
        A = affine_from_homography(t.H_ab, xa)
        return PairMatches(xa, xb, A, A.copy(), xb.copy())

    docs = [json.loads(homogr.run(root, tmp_path / f"o{k}", methods=["opencv", "dlt"],
                                  pairs=["adam", "boat"], correspondences=corr,
                                  config=homogr.HomogrConfig(seeds=1))["json"].read_text())
            for k, root in enumerate((src, flat))]
    assert docs[0]["per_pair"] == docs[1]["per_pair"]
    assert docs[0]["pairs"]["adam"]["truth_error_px"] == docs[1]["pairs"]["adam"]["truth_error_px"]
