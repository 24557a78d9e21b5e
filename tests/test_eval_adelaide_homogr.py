"""``hafpipe eval adelaide`` and ``hafpipe eval homogr``: the data-set
readers on tiny synthetic folders in the original layouts, the segmentation
steps on planted ground truth, the JSON keys of tiny runs, the CLI, and one
real-data run each (slow; skipped where ``../shared/data`` is absent).

The synthetic AdelaideRMF sequence: a smoothed-noise texture seen through
two homographies (left and right half of image 1 on two planes), points
sampled on each half and mapped exactly (plus 0.2 px noise), and gross
outliers; the synthetic homogr pair: image B = image A warped by H_ab, and a
model file that maps B to A as the original does.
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
from hafpipe.geometry import affine_from_homography, apply_homography
from hafpipe.metrics import mean_transfer_error

SHARED = Path(__file__).resolve().parents[1].parent / "shared/data"
W, H_IMG = 320, 240
H1 = np.array([[1.02, 0.03, 6.0], [-0.02, 0.99, 4.0], [2e-5, 1e-5, 1.0]])
H2 = np.array([[0.93, -0.05, 22.0], [0.04, 1.05, -3.0], [-1e-4, 5e-5, 1.0]])


def _texture(rng, w=W, h=H_IMG):
    img = rng.uniform(0, 255, (h, w)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 2.0)
    img = (img - img.min()) / (img.max() - img.min()) * 255
    return img.astype(np.uint8)


def _two_plane_sequence(rng, n_per_plane=45, n_out=40):
    """Images, x1, x2, labels of a two-plane scene (see the module docstring)."""
    g1 = _texture(rng)
    left = np.zeros_like(g1)
    left[:, : W // 2] = 255
    w1 = cv2.warpPerspective(g1, H1, (W, H_IMG), flags=cv2.INTER_LINEAR)
    w2 = cv2.warpPerspective(g1, H2, (W, H_IMG), flags=cv2.INTER_LINEAR)
    on_left = cv2.warpPerspective(left, H1, (W, H_IMG), flags=cv2.INTER_NEAREST) > 0
    g2 = np.where(on_left, w1, w2)
    pts, x2s, labels = [], [], []
    for k, (Hk, lo, hi) in enumerate(((H1, 22, W // 2 - 22), (H2, W // 2 + 22, W - 40)), 1):
        x = np.column_stack([rng.uniform(lo, hi, n_per_plane), rng.uniform(22, H_IMG - 30,
                                                                            n_per_plane)])
        pts.append(x)
        x2s.append(apply_homography(Hk, x) + rng.normal(0, 0.2, x.shape))
        labels.append(np.full(n_per_plane, k))
    xo1 = rng.uniform(20, [W - 20, H_IMG - 20], (n_out, 2))
    xo2 = rng.uniform(20, [W - 20, H_IMG - 20], (n_out, 2))
    x1 = np.vstack(pts + [xo1])
    x2 = np.vstack(x2s + [xo2])
    lab = np.concatenate(labels + [np.zeros(n_out, int)])
    order = rng.permutation(len(x1))
    return g1, g2, x1[order], x2[order], lab[order]


def _write_adelaide(root: Path, name: str, rng, mat=True, pts=True, png=True):
    g1, g2, x1, x2, lab = _two_plane_sequence(rng)
    d = root / name
    d.mkdir(parents=True)
    ones = np.ones((len(x1), 1))
    table = np.hstack([x1, ones, x2, ones])
    if mat:
        rgb = [np.repeat(g[:, :, None], 3, axis=2) for g in (g1, g2)]
        savemat(d / f"{name}.mat", {"data": table.T, "label": lab[None, :].astype(float),
                                    "img1": rgb[0], "img2": rgb[1]})
    if pts:
        np.savetxt(d / f"{name}_pts.txt", np.hstack([table, lab[:, None]]), fmt="%.6f")
    if png:
        cv2.imwrite(str(d / f"{name}A.png"), g1)
        cv2.imwrite(str(d / f"{name}B.png"), g2)
    return g1, g2, x1, x2, lab


@pytest.fixture(scope="module")
def adelaide_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("adelaide")
    rng = np.random.default_rng(7)
    _write_adelaide(root, "twoplanes", rng)                    # .mat + pts + PNG
    _write_adelaide(root, "matonly", rng, pts=False, png=False)  # images from the .mat
    return root


# --------------------------------------------------------------------------
# AdelaideRMF reader
# --------------------------------------------------------------------------
def test_adelaide_reader_layouts(adelaide_dir):
    seqs = ds_adelaide.find_sequences(adelaide_dir)
    assert [s.name for s in seqs] == ["matonly", "twoplanes"]
    mo, tp = seqs
    assert mo.matches.name == "matonly.mat" and mo.image1 is None
    assert tp.matches.name == "twoplanes.mat" and tp.image1.name == "twoplanesA.png"
    for s in seqs:
        m, g1, g2 = ds_adelaide.read_sequence(s)
        assert g1.shape == g2.shape == (H_IMG, W) and g1.dtype == np.uint8
        assert sorted(np.unique(m.labels)) == [0, 1, 2]
        assert len(m) == 130
    # A sequence folder on its own is a data set of one.
    assert [s.name for s in ds_adelaide.find_sequences(adelaide_dir / "twoplanes")] == \
        ["twoplanes"]
    # The text file gives the same matches (to its 6 decimals).
    m_mat = ds_adelaide.read_sequence(tp)[0]
    from hafpipe.io.matches import read_matches
    m_txt = read_matches(adelaide_dir / "twoplanes" / "twoplanes_pts.txt")
    np.testing.assert_allclose(m_txt.x1, m_mat.x1, atol=1e-6)
    np.testing.assert_array_equal(m_txt.labels, m_mat.labels)


def test_adelaide_reader_errors(tmp_path, adelaide_dir):
    with pytest.raises(InputError, match="not found"):
        ds_adelaide.find_sequences(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no AdelaideRMF sequence"):
        ds_adelaide.find_sequences(tmp_path / "empty")
    with pytest.raises(InputError, match="no sequence bogus"):
        ds_adelaide.find_sequences(adelaide_dir, ["bogus"])
    rng = np.random.default_rng(1)
    _write_adelaide(tmp_path / "noimg", "s", rng, mat=False, png=False)
    # Points only: found, without images (the image-free methods still run).
    (s,) = ds_adelaide.find_sequences(tmp_path / "noimg")
    assert not s.has_images and ds_adelaide.read_sequence(s)[1] is None
    d = tmp_path / "nolabel" / "s"
    d.mkdir(parents=True)
    np.savetxt(d / "s_pts.txt", np.ones((5, 6)))
    cv2.imwrite(str(d / "sA.png"), np.zeros((20, 20), np.uint8))
    cv2.imwrite(str(d / "sB.png"), np.zeros((20, 20), np.uint8))
    with pytest.raises(InputError, match="no labels"):
        ds_adelaide.read_sequence(ds_adelaide.find_sequences(d.parent)[0])


# --------------------------------------------------------------------------
# segmentation steps on planted ground truth
# --------------------------------------------------------------------------
def test_sequence_affines_are_accurate_on_inliers(adelaide_dir):
    seq = ds_adelaide.find_sequences(adelaide_dir, ["twoplanes"])[0]
    m, g1, g2 = ds_adelaide.read_sequence(seq)
    acs = adelaide.sequence_affines(g1, g2, m.x1, m.x2)
    assert acs.refined and acs.A.shape == (len(m), 2, 2)
    for k, Hk in ((1, H1), (2, H2)):
        idx = np.flatnonzero((m.labels == k) & acs.valid)
        assert len(idx) >= 0.6 * np.sum(m.labels == k)
        J = affine_from_homography(Hk, m.x1[idx])
        rel = np.linalg.norm(acs.A[idx] - J, axis=(1, 2)) / np.linalg.norm(J, axis=(1, 2))
        assert np.median(rel) < 0.03
    assert np.mean(acs.valid[m.labels == 0]) < 0.3     # outliers rarely pass
    A, w = acs.for_source("neighbour")
    assert A.shape == acs.A.shape and w.shape == (len(m),)


def test_mixing_index_separates_regions_from_interleaving(rng):
    x = rng.uniform(0, 100, (200, 2))
    apart = (x[:, 0] > 50).astype(int)
    shuffled = rng.integers(0, 2, 200)
    assert adelaide.mixing_index(x, apart) < 0.3
    assert 0.7 < adelaide.mixing_index(x, shuffled) < 1.3
    assert adelaide.mixing_index(x[:1], apart[:1]) == 0.0


def test_reassign_and_merge_on_planted_planes(rng):
    n = 60
    xa = rng.uniform([0, 0], [300, 400], (n, 2))
    xb = rng.uniform([400, 0], [700, 400], (n, 2))
    xo = rng.uniform(0, 700, (30, 2))
    x1 = np.vstack([xa, xb, xo])
    x2 = np.vstack([apply_homography(H1, xa), apply_homography(H2, xb),
                    rng.uniform(0, 700, (30, 2))]) + np.r_[rng.normal(0, 0.3, (2 * n, 2)),
                                                           np.zeros((30, 2))]
    truth = np.r_[np.zeros(n, int), np.ones(n, int), -np.ones(30, int)]
    # Start from a slightly wrong model (1.5 px shift): reassignment and
    # refit recover the truth.
    H1_off = H1.copy()
    H1_off[:2, 2] += [1.5, -1.0]
    Hs, lab = adelaide.reassign_and_refit(x1, x2, [H1_off, H2], threshold=3.0, min_support=10)
    assert len(Hs) == 2
    np.testing.assert_array_equal(lab, truth)
    assert mean_transfer_error(Hs[0], xa, apply_homography(H1, xa)) < 0.2
    # Plane 0 split into two interleaved halves (same H) merges back; the two
    # distinct planes do not.
    half = rng.integers(0, 2, n).astype(bool)
    lab3 = np.r_[np.where(half, 0, 2), np.ones(n, int), -np.ones(30, int)]
    Hs2, lab2 = adelaide.merge_interleaved(x1, x2, [H1, H2, H1 * 1.0001], lab3,
                                           threshold=3.0, min_support=10)
    assert len(Hs2) == 2
    assert adelaide.mixing_index(x1[:2 * n], lab2[:2 * n]) < 0.3
    from hafpipe.metrics import misclassification
    assert misclassification(truth + 1, lab2) == 0.0


def test_options_are_validated():
    with pytest.raises(InputError):
        adelaide.AdelaideOptions(find_threshold=0)
    with pytest.raises(InputError):
        adelaide.AdelaideOptions(min_support=2)
    with pytest.raises(InputError):
        adelaide.segment(np.zeros((5, 2)), np.zeros((5, 2)), None, "nope")


# --------------------------------------------------------------------------
# the adelaide evaluation: JSON keys, numbers, CLI
# --------------------------------------------------------------------------
def test_adelaide_run_json(adelaide_dir, tmp_path):
    out = tmp_path / "out"
    paths = adelaide.run(adelaide_dir, out, methods=["ha", "dlt-plain"],
                         config=adelaide.AdelaideConfig(seeds=2), sequences=["twoplanes"])
    assert {p.name for p in paths.values()} == {"adelaide.md", "adelaide.csv",
                                                "adelaide.json"}
    doc = json.loads(paths["json"].read_text())
    assert doc["method"] == "ha"
    assert set(doc["methods"]) == {"ha", "dlt-plain"}
    for summ in (doc, doc["methods"]["ha"], doc["methods"]["dlt-plain"]):
        seq = summ["per_sequence"]["twoplanes"]
        assert {"misclassification", "n_planes_true", "n_planes_found",
                "seconds"} <= set(seq)
        assert 0.0 <= seq["misclassification"] <= 1.0
        assert seq["n_planes_true"] == 2
        assert 0.0 <= summ["mean_misclassification"] <= 1.0
    ha = doc["per_sequence"]["twoplanes"]
    assert ha["n_planes_found"] == 2 and ha["misclassification"] < 0.05
    assert len(ha["misclassification_per_seed"]) == 2
    assert doc["baselines"] == ["dlt-plain"]
    md = paths["md"].read_text()
    assert "Command: `hafpipe eval adelaide" in md and "Progressive-X" in md
    assert "Wong" in md
    rows = paths["csv"].read_text().splitlines()
    assert rows[0].startswith("sequence,method,seed,misclassification")
    assert len(rows) == 1 + 2 * 2


def _fails(argv, capsys, one_line=True) -> str:
    """Run the CLI expecting a user error: exit code 2 and (for hafpipe's own
    errors, not click's usage errors) one stderr line."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as ex:
        hafpipe_main(argv)
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    if one_line:
        assert len(err) == 1, err
    return "\n".join(err)


def test_adelaide_cli(adelaide_dir, tmp_path, capsys):
    out = tmp_path / "cli"
    hafpipe_main(["eval", "adelaide", str(adelaide_dir), "--out", str(out), "--methods",
                  "dlt-plain", "--seeds", "1", "--sequences", "matonly", "--json",
                  str(tmp_path / "x.json")])
    assert (out / "adelaide.md").is_file() and (out / "adelaide.csv").is_file()
    doc = json.loads((tmp_path / "x.json").read_text())
    assert list(doc["per_sequence"]) == ["matonly"]
    assert "not found" in _fails(["eval", "adelaide", str(tmp_path / "missing"), "--out",
                                  str(out)], capsys)
    assert "unknown xx" in _fails(["eval", "adelaide", str(adelaide_dir), "--methods", "xx"],
                                  capsys, one_line=False)


# --------------------------------------------------------------------------
# homogr reader and evaluation
# --------------------------------------------------------------------------
H_AB = np.array([[0.95, 0.06, 9.0], [-0.04, 1.02, 5.0], [1e-4, -5e-5, 1.0]])


def _write_homogr(root: Path, name: str, rng):
    d = root / name
    d.mkdir(parents=True)
    ga = _texture(rng)
    gb = cv2.warpPerspective(ga, H_AB, (W, H_IMG), flags=cv2.INTER_LINEAR)
    cv2.imwrite(str(d / f"{name}A.png"), ga)
    cv2.imwrite(str(d / f"{name}B.jpg"), gb, [cv2.IMWRITE_JPEG_QUALITY, 98])
    H_ba = np.linalg.inv(H_AB)
    np.savetxt(d / f"{name}_model.txt", H_ba / H_ba[2, 2])      # maps B to A, as the original
    xa = rng.uniform(40, [W - 40, H_IMG - 40], (8, 2))
    xt = rng.uniform(40, [W - 40, H_IMG - 40], (5, 2))
    ones = np.ones((13, 1))
    rows = np.hstack([np.vstack([xa, xt]), ones,
                      np.vstack([apply_homography(H_AB, xa), xt + 3]), ones,
                      np.r_[np.ones(8), np.zeros(5)][:, None]])
    np.savetxt(d / f"{name}_pts.txt", rows, fmt="%.9f")
    return ga, gb


@pytest.fixture(scope="module")
def homogr_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("homogr")
    _write_homogr(root, "tex", np.random.default_rng(3))
    return root


def test_homogr_reader_direction(homogr_dir):
    pairs = ds_homogr.find_pairs(homogr_dir)
    assert [p.name for p in pairs] == ["tex"]
    p = pairs[0]
    assert p.image_a.name == "texA.png" and p.image_b.name == "texB.jpg"
    t = ds_homogr.read_truth(p)
    assert len(t.xa) == 8
    np.testing.assert_allclose(t.H_ab, H_AB / H_AB[2, 2], rtol=1e-9, atol=1e-12)
    assert mean_transfer_error(t.H_ab, t.xa, t.xb) < 1e-6
    # The file's matrix itself maps B to A: scoring it A → B is far off.
    assert mean_transfer_error(np.loadtxt(p.model), t.xa, t.xb) > 5


def test_homogr_reader_errors(tmp_path, homogr_dir):
    with pytest.raises(InputError, match="not found"):
        ds_homogr.find_pairs(tmp_path / "nope")
    (tmp_path / "e").mkdir()
    with pytest.raises(InputError, match="no homogr pair"):
        ds_homogr.find_pairs(tmp_path / "e")
    d = tmp_path / "inc" / "p"
    d.mkdir(parents=True)
    np.savetxt(d / "p_model.txt", np.eye(3))
    with pytest.raises(InputError, match=r"lacks its image A, image B \(looked for pA\.\*, "
                                         r"pB\.\* beside p_model.txt"):
        ds_homogr.find_pairs(tmp_path / "inc")
    with pytest.raises(InputError, match="no pair zz"):
        ds_homogr.find_pairs(homogr_dir, ["zz"])


def test_homogr_run_json_and_cache(homogr_dir, tmp_path):
    out = tmp_path / "out"
    methods = ["opencv", "magsac", "dlt", "ha@asift", "ha@refined", "opencv@refined",
               "poselib"]
    paths = homogr.run(homogr_dir, out, methods=methods,
                       config=homogr.HomogrConfig(seeds=1, sweep=(3.0,)))
    doc = json.loads(paths["json"].read_text())
    run_methods = [m for m in methods if m != "poselib" or "poselib" not in doc["skipped"]]
    assert set(doc["per_pair"]) == {"tex"}
    assert set(doc["per_pair"]["tex"]) == set(run_methods)
    assert set(doc["mean_error_px"]) == set(run_methods)
    for m in run_methods:     # exact warp, textured image: every method is sub-pixel
        assert doc["per_pair"]["tex"][m] < 1.0, m
    assert doc["best_hafpipe"] in ("dlt", "ha@asift", "ha@refined")
    assert doc["best_peer"] in ("opencv", "magsac", "poselib")     # not opencv@refined
    assert set(doc["sweep"]) == {"2", "3"}
    assert doc["sweep"]["2"]["mean_error_px"] == doc["mean_error_px"]
    assert set(doc["sweep"]["3"]["mean_error_px"]) == set(run_methods)
    assert doc["pairs"]["tex"]["truth_error_px"] < 1e-6
    assert doc["pairs"]["tex"]["n_matches"] > 50
    assert (out / "cache" / "homogr" / "tex.matches.npz").is_file()
    assert (out / "cache" / "homogr" / "tex.refined.npz").is_file()
    md = paths["md"].read_text()
    assert "Lebeda" in md and "Command: `hafpipe eval homogr" in md
    assert "Threshold sensitivity" in md and "opencv@refined ‡" in md
    # Second run: matches and refined ACs from the cache.
    doc2 = json.loads(homogr.run(homogr_dir, out, methods=["dlt", "ha@refined"])
                      ["json"].read_text())
    assert doc2["pairs"]["tex"]["match_seconds"] == 0.0
    assert doc2["pairs"]["tex"]["refine_seconds"] == 0.0
    for m in ("dlt", "ha@refined"):
        assert doc2["per_pair"]["tex"][m] == pytest.approx(doc["per_pair"]["tex"][m])


def test_homogr_flagged_methods_and_cli(homogr_dir, tmp_path, capsys):
    hafpipe_main(["eval", "homogr", str(homogr_dir), "--out", str(tmp_path), "--methods",
                  "opencv,3pt", "--seeds", "1"])
    doc = json.loads((tmp_path / "homogr.json").read_text())
    assert "3pt" in doc["flagged"] and "planar" in doc["flagged"]["3pt"]
    assert doc["best_hafpipe"] is None and doc["best_peer"] == "opencv"
    assert "3pt †" in (tmp_path / "homogr.md").read_text()
    assert "not found" in _fails(["eval", "homogr", str(tmp_path / "missing"), "--out",
                                  str(tmp_path)], capsys)


def _lmeds(inp, section):
    """A toy method: OpenCV's LMedS homography (the "one solver file")."""
    from hafpipe.errors import HafpipeError
    from hafpipe.geometry import normalize_homography, transfer_error
    from hafpipe.methods import PlaneResult

    H, _ = cv2.findHomography(inp.x1, inp.x2, cv2.LMEDS)
    if H is None:
        raise HafpipeError("toy-lmeds found no homography")
    H = normalize_homography(H)
    return PlaneResult(H, transfer_error(H, inp.x1, inp.x2) < section["threshold"])


@pytest.fixture
def toy_method():
    """``toy-lmeds`` in the method registry for one test."""
    from hafpipe.methods import REGISTRY, Method, register, unregister

    m = register(Method("toy-lmeds", "OpenCV LMedS (a test's toy)", _lmeds,
                        frozenset({"points"}), sample_size=4))
    yield m
    unregister("toy-lmeds")
    assert "toy-lmeds" not in REGISTRY


def test_registered_toy_method_runs_through_eval_homogr(toy_method, homogr_dir, tmp_path):
    """One registry entry is all a method needs to be evaluated: the CLI
    accepts it, runs it (on all matches and @refined) and reports it as hafpipe's."""
    js = tmp_path / "h.json"
    hafpipe_main(["-q", "eval", "homogr", str(homogr_dir), "--out", str(tmp_path / "out"),
                  "--methods", "opencv,toy-lmeds,toy-lmeds@refined", "--seeds", "1",
                  "--json", str(js)])
    doc = json.loads(js.read_text())
    assert doc["hafpipe"] == ["toy-lmeds", "toy-lmeds@refined"] and doc["peers"] == ["opencv"]
    for m in ("toy-lmeds", "toy-lmeds@refined"):
        assert doc["per_pair"]["tex"][m] < 1.0, m      # exact warp: sub-pixel
    assert doc["best_hafpipe"] in ("toy-lmeds", "toy-lmeds@refined")
    assert "toy-lmeds" in homogr.method_names()


def test_unregistered_toy_method_is_unknown(homogr_dir, tmp_path, capsys):
    assert "toy-lmeds" not in homogr.method_names()
    assert "unknown toy-lmeds" in _fails(["eval", "homogr", str(homogr_dir), "--out",
                                          str(tmp_path), "--methods", "toy-lmeds"],
                                         capsys, one_line=False)


# --------------------------------------------------------------------------
# real data (slow)
# --------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.shared_data
def test_adelaide_real_sequence(tmp_path):
    root = SHARED / "adelaidermf_h"
    if not (root / "sene").is_dir():
        pytest.skip("needs ../shared/data/adelaidermf_h")
    paths = adelaide.run(root, tmp_path, methods=["ha", "dlt-plain"],
                         config=adelaide.AdelaideConfig(seeds=1), sequences=["sene"])
    doc = json.loads(paths["json"].read_text())
    sene = doc["per_sequence"]["sene"]
    assert sene["n_planes_true"] == 2 and sene["n_planes_found"] == 2
    assert sene["misclassification"] < 0.03       # measured 0.4 %
    assert doc["methods"]["dlt-plain"]["per_sequence"]["sene"]["misclassification"] < 0.05


@pytest.mark.slow
@pytest.mark.shared_data
def test_homogr_real_pair(tmp_path):
    root = SHARED / "homogr"
    if not (root / "adam").is_dir():
        pytest.skip("needs ../shared/data/homogr")
    paths = homogr.run(root, tmp_path, methods=["opencv", "ha@refined"], pairs=["adam"])
    doc = json.loads(paths["json"].read_text())
    assert doc["per_pair"]["adam"]["opencv"] < 3.0          # measured 0.75 px
    assert doc["per_pair"]["adam"]["ha@refined"] < 3.0      # measured 0.7 px


# --------------------------------------------------------------------------
# the built-in method lists (derived from registry order) and registered AC methods
# --------------------------------------------------------------------------
def test_builtin_method_lists_are_the_tables():
    """The lists the registry order yields are the evaluations' tables (the
    pre-redesign METHODS tuples): a reordered registry would reorder the reports."""
    from hafpipe.eval.adelaide_segment import methods

    assert homogr.roles() == {
        "peers": ["opencv", "magsac", "poselib", "gcransac"],
        "hafpipe": ["dlt", "dlt@refined", "ha@asift", "ha@refined"],
        "ablation": ["opencv@refined", "magsac@refined"],
        "flagged": ["3pt", "haf@asift", "haf@refined"]}
    assert homogr.method_names() == [
        "opencv", "magsac", "poselib", "gcransac", "dlt", "dlt@refined", "ha@asift",
        "ha@refined", "opencv@refined", "magsac@refined", "3pt", "haf@asift", "haf@refined"]
    table = methods()
    assert list(table) == ["ha", "dlt", "dlt-plain", "ha-plain", "ha-neighbour"]
    assert [(m.solver, m.acs, m.post) for m in table.values()] == [
        ("ha", "refined", True), ("dlt", None, True), ("dlt", None, False),
        ("ha", "refined", False), ("ha", "neighbour", True)]


@pytest.fixture
def toy_ac_method():
    """``toy-ha``: an AC method registered without ``sources=`` (HA under another name)."""
    from hafpipe.methods import REGISTRY, Method, register, unregister

    register(Method("toy-ha", "HA-RANSAC in disguise (test)",
                    lambda inp, section: REGISTRY["ha"].estimate(inp, section),
                    frozenset({"points", "acs"}), sample_size=2))
    yield
    unregister("toy-ha")


def test_registered_ac_method_without_sources_runs_in_homogr(toy_ac_method):
    """roles() offers NAME@asift and NAME@refined for an AC method; both must
    run (the evaluation builds those sources itself), not fail as unknown sources."""
    from hafpipe.config import load_config
    from hafpipe.eval.pairs import PairMatches

    assert homogr.roles()["hafpipe"][-2:] == ["toy-ha@asift", "toy-ha@refined"]
    assert homogr.available_methods(["toy-ha@asift", "toy-ha@refined"])[0] == [
        "toy-ha@asift", "toy-ha@refined"]
    rng = np.random.default_rng(0)
    x1 = rng.uniform(50, 500, (60, 2))
    x2 = apply_homography(H_AB, x1)
    A = affine_from_homography(H_AB, x1)
    data = PairMatches(x1, x2, A, A_refined=A.copy(), x2_refined=x2.copy())
    section = dict(load_config(None)["estimate"])
    for m in ("toy-ha@asift", "toy-ha@refined"):
        H = homogr.estimate(m, data, section, seed=0)
        assert mean_transfer_error(H, x1, x2) < 1e-6, m
    with pytest.raises(InputError, match="source 'delaunay'"):
        homogr.spec_of("dlt@delaunay")
