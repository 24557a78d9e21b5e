"""``hafpipe bench affine``: the AC error metric and ground-truth helpers on
exact data, then a tiny real run on ``data_samples/`` with plain SIFT (fast)
whose report is reopened and checked against what refinement must achieve."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner

from hafpipe import affine_from_homography
from hafpipe.bench import affine as bench
from hafpipe.cli import cli
from hafpipe.config import load_config
from hafpipe.features.delaunay import mean_per_point
from hafpipe.geometry import apply_homography
from hafpipe.metrics import relative_affine_error

H_TEST = np.array([[0.9, 0.15, 30.0], [-0.1, 1.05, 10.0], [2e-4, -1e-4, 1.0]])


# --------------------------------------------------------------------------- exact data

def test_error_metric_is_zero_for_the_true_jacobian(rng):
    x1 = rng.uniform(0, 800, (50, 2))
    J = affine_from_homography(H_TEST, x1)
    assert np.all(relative_affine_error(J, J) == 0.0)
    # A known perturbation: 1.1 J is 10 % off, J + E is ‖E‖/‖J‖ off.
    np.testing.assert_allclose(relative_affine_error(1.1 * J, J), 0.1, rtol=1e-12)
    E = np.zeros_like(J)
    E[:, 0, 1] = 0.01
    np.testing.assert_allclose(relative_affine_error(J + E, J),
                               0.01 / np.linalg.norm(J, axis=(1, 2)), rtol=1e-12)


def test_triangle_affines_are_exact_for_an_affine_map(rng):
    M = np.array([[1.2, -0.3], [0.25, 0.8]])
    x1 = rng.uniform(0, 500, (60, 2))
    x2 = x1 @ M.T + [7.0, -3.0]
    point, A, tri = bench.triangle_affines(x1, x2)
    assert len(point) == len(A) == len(tri) > 0 and len(point) % 3 == 0
    np.testing.assert_allclose(A, np.broadcast_to(M, A.shape), atol=1e-9)
    assert set(np.unique(point)) <= set(range(60))


def test_triangle_affines_approach_the_jacobian_on_a_dense_homography(rng):
    x1 = rng.uniform(100, 700, (3000, 2))
    point, A, _ = bench.triangle_affines(x1, apply_homography(H_TEST, x1))
    mean, count = mean_per_point(len(x1), point, A)
    ok = count > 0
    e = relative_affine_error(mean[ok], affine_from_homography(H_TEST, x1[ok]))
    assert np.median(e) < 1e-3      # second-order term over triangles of ~10 px


def test_dataset_option_rejects_unknown_names():
    r = CliRunner().invoke(cli, ["bench", "affine", "--datasets", "graf,nope"])
    assert r.exit_code == 2 and "nope" in r.output


# --------------------------------------------------------------------------- tiny real run

TINY = ["--datasets", "data_samples", "--set", "match.method=sift", "--draws", "2",
        "--sparse", "12", "--ecc-n", "20"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_affine")
    cache = out / "cache"
    r = CliRunner().invoke(cli, ["bench", "affine", *TINY, "--out", str(out),
                                 "--cache", str(cache)])
    assert r.exit_code == 0, r.output
    return out, cache


def rows(path, section):
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if r["section"] == section]


def test_writes_report_and_csv(tiny_run):
    out, _ = tiny_run
    md = (out / "affine.md").read_text()
    assert "Command: `hafpipe bench affine --out" in md and "--set match.method=sift" in md
    for heading in ("## 1. AC accuracy", "## 2. Effect on the homographies",
                    "### Setting `all`", "### Setting `sparse`", "## 3. Refinement speed"):
        assert heading in md
    assert "| data set | pair | source | matches | correct | ACs | accepted | median | p90 |" in md
    with open(out / "affine.csv", newline="") as f:
        assert tuple(csv.DictReader(f).fieldnames) == bench.CSV_FIELDS
    assert not list(out.glob(".hafpipe-tmp-*"))


def test_refined_beats_raw_and_meets_the_target(tiny_run):
    out, _ = tiny_run
    acc = {r["source"]: r for r in rows(out / "affine.csv", "accuracy")}
    assert list(acc) == ["asift", "delaunay/3pt", "delaunay/3pt 32 px grid", "refined",
                         "refined+epi"]
    raw, ref = float(acc["asift"]["err_median"]), float(acc["refined"]["err_median"])
    assert ref < raw and ref <= 0.03          # measured: SIFT frames 0.20, refined 0.002
    assert float(acc["refined+epi"]["err_median"]) <= ref * 1.2
    n_correct = int(acc["refined"]["n_correct"])
    assert n_correct > 500 and n_correct <= int(acc["asift"]["n_matches"])
    share = float(acc["refined"]["accepted_share"])
    assert 0.5 < share <= 1 and int(acc["refined"]["n_acs"]) == round(share * n_correct)


def test_homography_rows_cover_every_plane_and_method(tiny_run):
    out, _ = tiny_run
    hom = rows(out / "affine.csv", "homography")
    planes = {r["plane"] for r in hom}
    assert planes == {"wall_left", "wall_right", "ground"}
    methods = {r["method"] for r in hom if r["setting"] == "all"}
    expected = {"opencv", "magsac", "3pt"} | {f"{m}@{s}" for m in ("ha", "haf")
                                              for s in bench.SOURCES}
    assert methods == expected
    for r in hom:
        if r["setting"] == "all" and r["method"] in ("opencv", "3pt", "haf@refined"):
            assert float(r["error_px"]) < 0.5, r     # measured 0.01–0.3 px
        if r["setting"] == "sparse":
            assert r["n_points"] == "12" and r["n_draws"] == "2"


def test_report_follows_the_run_methods(tiny_run):
    """--methods gives the homography columns' order and the methods the prose names."""
    _, cache = tiny_run
    _, md, _ = bench.run_bench(["data_samples"], None, overrides=["match.method=sift"],
                               cache_dir=cache, sparse_points=0, ecc_n=0,
                               methods=("ha", "opencv"))
    header = next(ln for ln in md.splitlines() if ln.startswith("| data set | pair | plane |"))
    cols = [c.strip() for c in header.strip("|").split("|")][4:]
    assert cols == [f"ha@{s}" for s in bench.SOURCES] + ["opencv"]   # no "true H" here
    assert "(HA with refined ACs use the refined x2" in md
    assert "; OpenCV the matches as detected)" in md and "MAGSAC" not in md


def test_rerun_uses_the_match_cache(tiny_run):
    _, cache = tiny_run
    files = list(cache.glob("*.npz"))
    assert [f.name for f in files] == ["data_samples_corner.npz"]
    pair = bench.load_pairs(["data_samples"])[0]
    cfg = load_config(None, ["match.method=sift"])
    m, _, cached = bench.cached_matches(pair, cfg["match"], cache)
    assert cached and len(m) > 500
    # A different match configuration is not served from the cache.
    other = dict(cfg["match"], ratio=0.7)
    m2, _, cached2 = bench.cached_matches(pair, other, None)
    assert not cached2 and len(m2) < len(m)


# --------------------------------------------------------------------------- shared data

@pytest.mark.shared_data
@pytest.mark.skipif(not (bench.default_data_root() / "oxford_affine" / "graf" / "H1to2p").is_file(),
                    reason="needs ../shared/data/oxford_affine/graf")
def test_graf_pairs_use_the_f_free_delaunay_variant():
    notes = []
    pairs = bench.load_pairs(["graf"], notes=notes)
    assert [p.name for p in pairs] == ["1-2", "1-3"] and not notes
    assert all(p.F is None for p in pairs)
    x1 = np.array([[100.0, 100.0], [400.0, 300.0]])
    np.testing.assert_array_equal(pairs[0].assign(x1, x1), [0, 0])


@pytest.mark.shared_data
@pytest.mark.skipif(not (bench.default_data_root() / "homogr").is_dir(),
                    reason="needs ../shared/data/homogr")
def test_homogr_truth_maps_a_to_b():
    pairs = bench.load_pairs(["homogr"])
    assert len(pairs) >= 1
    for p in pairs:
        xa, xb = p.planes[0].check
        assert len(xa) >= 4
        assert np.mean(np.linalg.norm(apply_homography(p.planes[0].H, xa) - xb, axis=1)) < 0.5


@pytest.mark.shared_data
@pytest.mark.skipif(not (bench.default_data_root() / "vgg" / "model_house" / "3D").is_dir(),
                    reason="needs ../shared/data/vgg/model_house")
def test_model_house_planes_come_from_the_eval_ground_truth():
    pairs = bench.load_pairs(["model_house"])
    assert [p.name for p in pairs] == ["000-001", "001-002", "002-003", "003-004"]
    for p in pairs:
        assert p.F is not None and len(p.planes) >= 2
        for k, tp in enumerate(p.planes):
            c1, c2 = tp.check
            # The corners lie on their own plane (inside its hull, within a few px of its H).
            inside = p.assign(c1, c2)
            assert np.mean(inside == k) > 0.8
            rms = np.sqrt(np.mean(np.sum((apply_homography(tp.H, c1) - c2) ** 2, axis=1)))
            assert rms < 2.0


def test_absent_data_is_skipped_with_a_note(tmp_path):
    notes = []
    assert bench.load_pairs(["graf", "homogr", "model_house"], data_root=tmp_path,
                            notes=notes) == []
    assert len(notes) == 3 and all("skipped" in s for s in notes)


def _write_homogr_pair(root, name, complete=True):
    """A homogr pair folder (model, images A/B, points with labels); without
    images and points when not ``complete``."""
    import cv2

    d = root / name
    d.mkdir(parents=True)
    H_ba = np.array([[1.0, 0.01, 3.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
    np.savetxt(d / f"{name}_model.txt", H_ba)
    if not complete:
        return
    for s in "AB":
        cv2.imwrite(str(d / f"{name}{s}.png"), np.zeros((8, 8), np.uint8))
    xa = np.array([[10.0, 10.0], [50.0, 20.0], [30.0, 60.0]])
    xb = apply_homography(np.linalg.inv(H_ba), xa)
    ones = np.ones((3, 1))
    np.savetxt(d / f"{name}_pts.txt", np.hstack([xa, ones, xb, ones, ones]))


def test_an_incomplete_homogr_pair_skips_that_pair_only(tmp_path):
    root = tmp_path / "homogr"
    _write_homogr_pair(root, "good")
    _write_homogr_pair(root, "half", complete=False)
    notes = []
    pairs = bench.load_pairs(["homogr"], data_root=tmp_path, notes=notes)
    assert [p.name for p in pairs] == ["good"]
    assert len(notes) == 1 and "half" in notes[0] and "lacks" in notes[0]
    tp = pairs[0].planes[0]
    np.testing.assert_allclose(apply_homography(tp.H, tp.check[0]), tp.check[1], atol=1e-9)


def test_an_unreadable_model_house_pair_skips_that_pair_only(tmp_path):
    import cv2

    from test_eval_vgg import write_sequence

    root = tmp_path / "vgg" / "model_house"
    write_sequence(root, images=False)
    (root / "images").mkdir()
    for v in range(3):
        cv2.imwrite(str(root / "images" / f"synth.{v:03d}.png"), np.zeros((8, 8), np.uint8))
    (root / "2D" / "synth.002.corners").write_text("not a table\n")
    notes = []
    pairs = bench.load_pairs(["model_house"], data_root=tmp_path, notes=notes)
    assert [p.name for p in pairs] == ["000-001"]
    assert len(notes) == 1 and notes[0].startswith("model_house/001-002: skipped")


def test_cli_errors_are_one_line_exit_2(tmp_path, capsys):
    """An unknown --methods name is a usage error; an input error of the run
    (here a missing preset) reaches hafpipe's one-line error, exit 2."""
    from hafpipe.cli import main

    args = ["bench", "affine", "--out", str(tmp_path), "--datasets", "data_samples",
            "--no-cache", "--ecc-n", "0"]
    with pytest.raises(SystemExit) as ex:
        main(args + ["--methods", "nope"])
    assert ex.value.code == 2 and "--methods" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ex:
        main(args + ["--config", str(tmp_path / "missing.toml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert ex.value.code == 2 and len(err) == 1 and err[0].startswith("hafpipe: error:")
    assert not (tmp_path / "affine.md").exists()
