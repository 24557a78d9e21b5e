"""``hafpipe bench normals``: plane matching, angles, plane naming and transfer
errors on synthetic inputs, and one tiny end-to-end run on data_samples
(plain SIFT, few RHE edges, Model House skipped)."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner

from hafpipe.bench import normals as bench
from hafpipe.cli import cli
from hafpipe.metrics import mean_transfer_vs_truth
from hafpipe.report import markdown_table


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def rot(axis, angle):
    """Rodrigues rotation matrix."""
    k = unit(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


# -- plane matching ------------------------------------------------------------

def test_match_planes_majority_duplicates_and_background():
    # true labels: 1, 2, 3 planes, 255 sky
    true = np.array([1] * 50 + [2] * 40 + [3] * 30 + [255] * 10 + [1] * 5)
    found = np.full(len(true), -1)
    found[:48] = 0                 # 48 of plane 1
    found[48:50] = 1               # 2 points of plane 1 in found plane 1…
    found[50:90] = 1               # …with 40 points of plane 2: majority 2
    found[90:120] = 2              # plane 3
    found[120:130] = 3             # only sky: no true plane
    found[130:135] = 4             # 5 more points of plane 1: a duplicate
    matches, unmatched = bench.match_planes(found, true)
    assert set(matches) == {1, 2, 3}
    assert matches[1].found_id == 0 and matches[1].n_points == 48 and matches[1].purity == 1
    assert matches[2].found_id == 1 and matches[2].n_points == 42
    assert matches[2].n_on_true == 40 and matches[2].purity == pytest.approx(40 / 42)
    assert matches[3].found_id == 2
    assert sorted(unmatched) == [(3, None, 10), (4, 1, 5)]


def test_match_planes_ignores_background_in_the_majority():
    # mostly sky, but the plane points are all of true plane 2
    true = np.array([255] * 8 + [2] * 3)
    found = np.zeros(len(true), int)
    matches, unmatched = bench.match_planes(found, true, ignore=(255,))
    assert matches[2].found_id == 0 and matches[2].n_on_true == 3
    assert matches[2].purity == pytest.approx(3 / 11)
    assert unmatched == []


def test_match_planes_rejects_shape_mismatch():
    with pytest.raises(bench.InputError):
        bench.match_planes(np.zeros(3, int), np.zeros(4, int))


def test_labels_at_rounds_to_the_nearest_pixel_and_flags_outside():
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)      # value = 4 row + col
    x = np.array([[0.0, 0.0], [2.6, 1.4], [3.49, 2.49], [-0.6, 0.0], [4.0, 1.0], [1, 2.51]])
    np.testing.assert_array_equal(bench.labels_at(img, x), [0, 7, 11, -1, -1, -1])


# -- angles and transfer errors --------------------------------------------------

def test_angles_signed_axis_and_missing():
    a, b = [1, 0, 0], [0, 1, 0]
    assert bench.angle_deg(a, b) == pytest.approx(90)
    assert bench.angle_deg(a, [-1, 1e-9, 0]) == pytest.approx(180)
    assert bench.axis_angle_deg(a, [-1, 0, 0]) == pytest.approx(0)
    assert bench.axis_angle_deg([1, 0, 0], unit([-1, 1, 0])) == pytest.approx(45)
    n = unit([0.3, -0.2, 1.0])
    m = rot(np.cross(n, [1, 2, 3]), np.radians(37.0)) @ n     # axis ⟂ n
    assert bench.angle_deg(n, m) == pytest.approx(37.0, abs=1e-9)
    assert np.isnan(bench.angle_deg(None, b))
    assert np.isnan(bench.angle_deg([np.nan, 0, 1], b))
    assert np.isnan(bench.axis_angle_deg(None, b))


def test_transfer_errors_against_truth_and_matches():
    x1 = np.array([[0.0, 0.0], [10.0, 5.0], [3.0, -2.0]])
    H_true = np.eye(3)
    H = np.array([[1, 0, 3.0], [0, 1, 4.0], [0, 0, 1]])         # 5 px shift
    assert mean_transfer_vs_truth(H, H_true, x1) == pytest.approx(5.0)
    assert mean_transfer_vs_truth(H_true, H_true, x1) == 0.0
    assert np.isnan(mean_transfer_vs_truth(None, H_true, x1))
    # the same H at any scale gives the same errors
    assert mean_transfer_vs_truth(7 * H, H_true, x1) == pytest.approx(5.0)
    x2 = x1 + [3.0, 4.0]
    assert bench.rms_transfer(H, x1, x2) == pytest.approx(0.0, abs=1e-12)
    assert bench.rms_transfer(H_true, x1, x2) == pytest.approx(5.0)


# -- Model House: vertical and plane naming -----------------------------------------

def box_lines(R, rng, noise=0.01):
    """Edges of a 4×1×1.5 box (long axis x, vertical y) rotated by R, jittered."""
    corners = np.array([[x, y, z] for x in (0, 4) for y in (0, 1.5) for z in (0, 1)], float)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8)
             if np.count_nonzero(corners[i] != corners[j]) == 1]
    L = np.array([np.concatenate([corners[i], corners[j]]) for i, j in edges])
    L = L + rng.normal(0, noise, L.shape)
    return np.concatenate([L[:, :3] @ R.T, L[:, 3:] @ R.T], axis=1)


def test_vertical_and_long_edges_from_lines(rng):
    R = rot([0.3, 1.0, -0.2], 0.7)
    L = box_lines(R, rng)
    up_true, long_true = R @ [0, 1, 0], R @ [1, 0, 0]
    hint = rot([1, 0, 0], np.radians(20)) @ up_true        # 20° off, like a pitched camera
    v = bench.vertical_from_lines(L, hint)
    assert bench.angle_deg(v, up_true) < 1.0 and v @ hint > 0
    d = bench.long_horizontal_from_lines(L, v)
    assert bench.axis_angle_deg(d, long_true) < 1.0
    assert abs(d @ v) < 1e-12
    with pytest.raises(bench.InputError):
        bench.vertical_from_lines(L, rot([1, 0, 0], np.radians(60)) @ up_true,
                                  max_angle_deg=5.0)


def test_classify_planes_ground_walls_roof():
    R = rot([0.2, 0.5, 1.0], 0.4)
    v, long_dir = R @ [0, 1, 0], R @ [1, 0, 0]
    front, side = np.cross(v, long_dir), long_dir
    tilt = rot(long_dir, np.radians(5))                   # 5° estimation errors
    normals = {0: tilt @ -v, 1: tilt @ front, 2: rot(long_dir, np.radians(45)) @ v,
               3: tilt @ -side, 4: rot(front, np.radians(8)) @ -v, 5: None,
               6: rot(v, np.radians(45)) @ front}
    sizes = {0: 900, 1: 700, 2: 300, 3: 60, 4: 100, 5: 50, 6: 40}
    cls = bench.classify_planes(normals, sizes, v, long_dir)
    assert cls == {0: "ground", 1: "front wall", 2: "roof", 3: "side wall", 4: "horizontal",
                   5: "unknown", 6: "wall"}
    # without the long edges: the largest wall is the front, a perpendicular one the side
    cls = bench.classify_planes(normals, sizes, v)
    assert cls[1] == "front wall" and cls[3] == "side wall" and cls[6] == "wall"
    # a wall seen more than 25° off the long-edge frame is only "wall"
    cls = bench.classify_planes({1: rot(v, np.radians(40)) @ front}, {1: 10}, v, long_dir)
    assert cls == {1: "wall"}


# -- report helpers ---------------------------------------------------------------

def test_csv_and_markdown_helpers():
    text = bench.csv_text([("a", "r", "p", "q", "m", 1.5), ("a", "r", "p, x", "q", "m", np.nan),
                           ("a", "r", "p", "q", "m", None)])
    rows = list(csv.reader(text.splitlines()))
    assert rows[0] == list(bench.CSV_HEADER)
    assert rows[1][-1] == "1.5" and rows[2][-1] == "" and rows[2][2] == "p; x"
    assert rows[3][-1] == ""
    md = markdown_table(["a", "b"], [[1, "x"]])
    assert md.splitlines() == ["| a | b |", "|---|---:|", "| 1 | x |"]
    assert bench.fmt(np.nan) == "—" and bench.fmt(None) == "—" and bench.fmt(1.234, 1) == "1.2"


def test_overrides_are_valid_config():
    cfg = bench.bench_config("fast", ["match.method=sift"])
    assert cfg["affine"]["sources"] == list(bench.SOURCES)
    assert cfg["estimate"]["methods"] == list(bench.METHODS)
    assert cfg["match"]["method"] == "sift"
    cfg = bench.bench_config(None, bench.SIDE_WALL_VARIANT)
    assert cfg["segment"]["min_support_fraction"] == 0.01


# -- tiny end-to-end run ------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_normals")
    args = ["bench", "normals", "--out", str(out), "--config", "fast",
            "--set", "match.method=sift", "--set", "estimate.rhe_max_edges=24",
            "--set", "render.overlays=false",
            "--data", str(out / "no-shared-data"), "--rhe-pairs", "2"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    return out


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_tiny_run_writes_report_and_sane_numbers(tiny_run):
    md = (tiny_run / "normals.md").read_text()
    assert "hafpipe bench normals" in md and "--config fast" in md
    assert "Skipped" in md and "no-shared-data" in md       # Model House absent
    assert "RHE time per point pair" in md
    rows = read_rows(tiny_run / "normals.csv")
    assert list(rows[0]) == list(bench.CSV_HEADER)
    got = {(r["plane"], r["quantity"], r["method"]): r["value"] for r in rows}
    for plane in ("wall_left", "wall_right", "ground"):
        assert float(got[plane, "purity", ""]) > 0.9
        # the pipeline's best estimates are well within the 1° and 1 px targets
        assert float(got[plane, "normal_error_deg", "3pt"]) < 1.0
        assert float(got[plane, "mean_transfer_vs_truth_px", "opencv"]) < 1.0
        assert float(got[plane, "ratio_to_opencv", "opencv"]) == pytest.approx(1.0)
        assert float(got[plane, "mean_transfer_vs_truth_px", "rhe-min"]) < 2.0
        assert float(got[plane, "point_normals_median_error_deg", "refined"]) < 2.0
    speed = {r["quantity"]: float(r["value"]) for r in rows if r["dataset"] == "rhe_speed"}
    assert speed["brute_ms"] > speed["fast_ms"] > 0


def test_tiny_rerun_reuses_the_cached_runs(tiny_run):
    # Skipped stages are only touched (for make), so compare the contents.
    work = tiny_run / "normals-work" / "data_samples"
    before = {p.name: p.read_bytes() for p in work.glob("*.npz")}
    md = bench.run(tiny_run, preset="fast",
                   overrides=("match.method=sift", "estimate.rhe_max_edges=24",
                              "render.overlays=false"),
                   data_root=tiny_run / "no-shared-data", rhe_pairs=0)
    assert {p.name: p.read_bytes() for p in work.glob("*.npz")} == before
    assert "RHE time per point pair" not in md.read_text()
