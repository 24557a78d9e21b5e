"""``hafpipe eval planes``: ground-truth planes of exact 3D points, normals
across a mirrored world frame, the found ↔ ground-truth matching on
hand-built run results, the whole evaluation on a rendered sequence written
in the VGG layout, and Model House where ../shared/data is present."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hafpipe.datasets import vgg_truth
from hafpipe.errors import InputError
from hafpipe.eval import planes, planes_match as pm
from hafpipe.geometry import apply_homography, homography_from_plane
from hafpipe.geometry.cameras import camera_from_P, relative_pose
from hafpipe.geometry.normals import normal_from_homography

from test_eval_vgg import write_sequence

HOUSE = Path(__file__).resolve().parents[1].parent / "shared/data/vgg/model_house"


def _deg(a, b):
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b))))


# --------------------------------------------------------------------------
# ground-truth planes
# --------------------------------------------------------------------------
def test_world_planes_of_exact_points_are_exact():
    """Three planes of exact 3D points, away from their intersections, and
    clutter: sequential RANSAC + refit recover each plane's points and its
    normal and offset to 1e-9; the scored ones are those with ≥ min_points."""
    rng = np.random.default_rng(5)
    normals = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    ds = [5.0, 2.0, 7.0]
    sizes = [150, 90, 40]
    X, lab = [], []
    for k, (n, d, m) in enumerate(zip(normals, ds, sizes)):
        basis = np.linalg.svd(n[None])[2][1:]
        pts = n * d + rng.uniform(-2, 2, (4 * m, 2)) @ basis
        far = np.all([np.abs(pts @ q - e) > 0.3 for j, (q, e) in enumerate(zip(normals, ds))
                      if j != k], axis=0)
        X.append(pts[far][:m])
        lab.append(np.full(m, k))
    X.append(rng.uniform(-6, 6, (10, 3)) + [0, 0, 20])   # clutter far from every plane
    lab.append(np.full(10, -1))
    X, lab = np.concatenate(X), np.concatenate(lab)
    found = vgg_truth.fit_world_planes(X, planes.PlanesConfig())
    assert len(found) == 3
    for k, p in enumerate(found):
        np.testing.assert_array_equal(np.sort(p.points), np.flatnonzero(lab == k))
        np.testing.assert_allclose(p.n, normals[k], atol=1e-9)
        assert p.d == pytest.approx(ds[k], abs=1e-9) and p.rms < 1e-9
    cfg = planes.PlanesConfig()
    assert [len(p.points) >= cfg.min_points for p in found] == [True, True, False]


# --------------------------------------------------------------------------
# normals across a mirrored world frame
# --------------------------------------------------------------------------
def _mirrored_pair():
    """Two cameras of a world frame mirrored against the camera frames
    (det P[:, :3] < 0, as in Model House), and a plane known in camera 1."""
    K1 = np.array([[700.0, 0, 320], [0, 710.0, 240], [0, 0, 1]])
    K2 = np.array([[690.0, 0, 318], [0, 700.0, 242], [0, 0, 1]])
    a = np.radians(12.0)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    t = np.array([-0.6, 0.05, 0.1])
    n1 = np.array([0.3, -0.2, 0.9])
    n1 /= np.linalg.norm(n1)
    d1 = 4.0
    # World: camera-1 frame, mirrored (x → −x), moved: X1 = R1 Xw + t1, det R1 = −1.
    b = np.radians(30.0)
    Rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    R1 = np.diag([-1.0, 1, 1]) @ Rz
    t1 = np.array([0.2, -0.4, 1.5])
    P1 = K1 @ np.hstack([R1, t1[:, None]])
    P2 = K2 @ np.hstack([R @ R1, (R @ t1 + t)[:, None]])
    # The world plane: n1ᵀ (R1 Xw + t1) = d1  ⇔  (R1ᵀ n1)ᵀ Xw = d1 − n1ᵀ t1.
    n_w, d_w = R1.T @ n1, d1 - n1 @ t1
    return (K1, K2, R, t), (P1, P2), (n1, d1), (n_w, d_w)


def test_normal_in_camera_1_across_the_mirrored_frame():
    (K1, K2, R, t), (P1, P2), (n1, d1), (n_w, d_w) = _mirrored_pair()
    assert np.linalg.det(P1[:, :3]) < 0 and np.linalg.det(P2[:, :3]) < 0
    c1, c2 = camera_from_P(P1), camera_from_P(P2)
    assert c1.mirrored and c2.mirrored
    n, d = vgg_truth.plane_in_camera(c1, n_w, d_w)
    np.testing.assert_allclose(n, n1, atol=1e-9)
    assert d == pytest.approx(d1, abs=1e-9)
    # The world normal with the sign flipped (d < 0) is oriented the same.
    n_, d_ = vgg_truth.plane_in_camera(c1, -n_w, -d_w)
    np.testing.assert_allclose(n_, n1, atol=1e-9)
    # The relative pose from the mirrored cameras is a rotation, and the
    # pipeline's normal from the exact H is the ground-truth normal.
    Rr, tr = relative_pose(c1, c2)
    assert np.linalg.det(Rr) == pytest.approx(1.0)
    H = vgg_truth.plane_homography(c1, c2, n_w, d_w)
    np.testing.assert_allclose(H / H[2, 2], (h := homography_from_plane(K1, K2, R, t, n1, d1))
                               / h[2, 2], atol=1e-9)
    n_pipe, _ = normal_from_homography(H, c1.K, c2.K, Rr, tr)
    assert pm.normal_error_deg(n_pipe, n) < 1e-6
    # Mapping the normal with a rotation instead (the reflection "fixed" by
    # negating it) would point it the other way.
    assert _deg(-c1.R @ n_w, n1) > 179.0


# --------------------------------------------------------------------------
# matching on hand-built run results
# --------------------------------------------------------------------------
def _square(lo, hi, step):
    g = np.arange(lo[0], hi[0] + 1e-9, step)
    h = np.arange(lo[1], hi[1] + 1e-9, step)
    return np.stack(np.meshgrid(g, h), -1).reshape(-1, 2)


def _gt(name, H, lo, hi, n, scored=True):
    corners = _square(lo, hi, 20.0)
    return pm.GroundTruthPlane(name=name, normal=np.asarray(n, float), d=1.0, H=H,
                               corners1=corners, region1=corners, n_world_points=100,
                               scored=scored)


def _found(pid, x1, H, normal=None, noise=0.0, rng=None, x2=None):
    from hafpipe.features.delaunay import delaunay_triangles

    x2 = apply_homography(H, x1) if x2 is None else x2
    if noise:
        x2 = x2 + rng.normal(0, noise, x2.shape)
    return pm.FoundPlane(id=pid, x1=x1, x2=x2,
                         normal=None if normal is None else np.asarray(normal, float),
                         triangles=delaunay_triangles(x1))


def test_matching_found_split_mixture_off_plane_and_unscored():
    rng = np.random.default_rng(0)
    # Left wall, right wall, a small scored-off plane at the bottom.
    HA = np.array([[1.0, 0, 30], [0, 1, 0], [0, 0, 1]])
    HB = np.array([[1.1, 0, -20], [0.05, 1, 5], [0, 0, 1]])
    HC = np.array([[1.0, 0.1, 0], [0, 0.9, 40], [0, 0, 1]])
    nA, nB = np.array([0.0, 0, 1]), np.array([0.6, 0, 0.8])
    gts = [_gt("P0", HA, (0, 0), (200, 200), nA), _gt("P1", HB, (300, 0), (500, 200), nB),
           _gt("P3", HC, (0, 300), (500, 400), [0, 1, 0], scored=False)]
    a = rng.uniform([10, 10], [190, 190], (200, 2))
    b = rng.uniform([310, 10], [490, 190], (150, 2))
    tilt = np.radians(1.5)                              # a found normal 1.5° off
    found = [
        # On P0, a grid over its left half [0, 100] × [0, 200], normal 1.5° off.
        _found(0, _square((0, 0), (100, 200), 10.0), HA, [np.sin(tilt), 0, np.cos(tilt)],
               0.5, rng),
        # A second plane on P0 (split): fewer inliers.
        _found(1, a[a[:, 0] >= 100][:40], HA, nA),
        # P1, exact; its normal.
        _found(2, b, HB, nB),
        # A mixture: 40 % P0, 35 % P1, 25 % nowhere.
        _found(3, np.concatenate([a[:40], b[:35], rng.uniform([0, 220], [500, 280], (25, 2))]),
               None, [0, 0, 1], x2=np.concatenate([
                   apply_homography(HA, a[:40]), apply_homography(HB, b[:35]),
                   rng.uniform([0, 220], [500, 280], (25, 2))])),
        # Off every plane: random x2.
        _found(4, rng.uniform([0, 0], [500, 200], (60, 2)), None, [1, 0, 0],
               x2=rng.uniform([0, 0], [500, 200], (60, 2)) + 100),
        # On the unscored plane P3.
        _found(5, rng.uniform([20, 310], [480, 390], (80, 2)), HC, [0, 1, 0]),
    ]
    out = pm.match_planes(found, gts)
    rows = {r["gt_plane"]: r for r in out.per_plane}
    assert list(rows) == ["P0", "P1"]                  # P3 is not scored
    assert rows["P0"]["found"] and rows["P0"]["plane"] == 0
    assert rows["P0"]["normal_error_deg"] == pytest.approx(1.5, abs=1e-9)
    assert rows["P0"]["purity"] == pytest.approx(1.0)
    # Coverage: the corners (an 11 × 11 grid) with x ≤ 100 are in the mesh.
    assert rows["P0"]["coverage"] == pytest.approx(6 * 11 / 121)
    assert rows["P1"]["found"] and rows["P1"]["plane"] == 2
    assert rows["P1"]["normal_error_deg"] == pytest.approx(0.0, abs=1e-9)
    assert rows["P1"]["n_points"] == len(gts[1].corners1)
    kinds = {s["plane"]: s["kind"] for s in out.spurious}
    assert kinds == {1: "split", 3: "mixture", 4: "off-plane"}
    mix = next(s for s in out.spurious if s["plane"] == 3)
    assert mix["shares"]["P0"] == pytest.approx(0.40) and mix["shares"]["P1"] == \
        pytest.approx(0.35) and mix["shares"]["none"] == pytest.approx(0.25)
    assert "split" in next(s for s in out.spurious if s["plane"] == 1)["reason"]
    assert out.unscored == [{"plane": 5, "n_inliers": 80, "gt_plane": "P3", "share": 1.0}]
    # The report's re-scoring at other support thresholds: at its own
    # threshold the same figures; at 0.01 px plane 0's noisy matches (σ 0.5 px)
    # support nothing: plane 0 is off-plane, and the exact plane 1 finds P0.
    from hafpipe.eval import planes_report

    res = planes.PlanesResult(sequence="s", command="", world_planes=[],
                              config=planes.PlanesConfig(), per_plane=[
                                  {"pair": "p", **r} for r in out.per_plane],
                              spurious=[{"pair": "p", **r} for r in out.spurious],
                              scored_inputs=[("p", found, gts)])
    sens = dict(planes_report.sensitivity(res, (0.01,)))
    assert sorted(sens) == [0.01, 3.0] and sens[3.0] == planes_report.summary(res)
    assert sens[3.0]["spurious_by_kind"] == {"split": 1, "mixture": 1, "off-plane": 1}
    assert sens[0.01]["n_found"] == 2
    assert sens[0.01]["spurious_by_kind"] == {"off-plane": 2, "mixture": 1}
    # Nothing found: every plane missed, the nearest normal reported.
    none = pm.match_planes([found[4]], gts)
    assert [r["found"] for r in none.per_plane] == [False, False]
    assert none.per_plane[1]["nearest_normal_deg"] == pytest.approx(_deg([1, 0, 0], nB))
    assert none.per_plane[0]["coverage"] == 0.0


def test_support_needs_the_region_not_only_the_homography():
    """Matches consistent with a plane's H far outside its region support nothing."""
    H = np.array([[1.0, 0, 10], [0, 1, 0], [0, 0, 1]])
    gt = [_gt("P0", H, (0, 0), (100, 100), [0, 0, 1])]
    x1 = np.array([[50.0, 50], [110, 50], [300, 300]])
    lab = pm.support_labels(x1, apply_homography(H, x1), gt)
    np.testing.assert_array_equal(lab, [0, 0, -1])     # 110: within the 20 px margin
    lab = pm.support_labels(x1, apply_homography(H, x1) + [0, 3.5], gt)
    np.testing.assert_array_equal(lab, [-1, -1, -1])   # beyond support_px


def test_points_in_triangles_and_hull():
    v = np.array([[0.0, 0], [10, 0], [0, 10], [10, 10]])
    tri = np.array([[0, 1, 2]])
    p = np.array([[1.0, 1], [5, 5], [9, 9], [-1, 0]])
    np.testing.assert_array_equal(pm.points_in_triangles(p, v, tri), [True, True, False, False])
    np.testing.assert_array_equal(pm.in_hull(p, v), [True, True, True, False])
    np.testing.assert_array_equal(pm.in_hull(p, v, margin=1.0), [True] * 4)
    assert not pm.in_hull(p, v[:2]).any()


def test_config_is_checked():
    with pytest.raises(InputError, match="min_points"):
        planes.PlanesConfig(min_points=1)
    with pytest.raises(InputError, match="majority"):
        planes.PlanesConfig(majority=1.0)


# --------------------------------------------------------------------------
# end to end on a rendered sequence in the VGG layout
# --------------------------------------------------------------------------
@pytest.mark.slow
def test_eval_planes_on_rendered_sequence(tmp_path):
    """The real pipeline (fast preset) on a rendered 3-view sequence with a
    mirrored world frame: every plane found, normals within 1°, nothing
    spurious; a rerun reuses the run folders and gives the same document."""
    from hafpipe.cli import main

    root = tmp_path / "synth"
    write_sequence(root, mirrored=True)
    out, js = tmp_path / "out", tmp_path / "planes.json"
    args = ["-q", "eval", "planes", str(root), "--out", str(out), "--json", str(js),
            "--config", "fast", "--min-points", "20"]
    main(args)
    doc = json.loads(js.read_text())
    assert {"per_plane", "spurious", "mean_normal_error_deg", "config"} <= set(doc)
    assert len(doc["per_plane"]) == 6                  # 3 planes × 2 pairs
    for r in doc["per_plane"]:
        assert set(r) >= {"pair", "gt_plane", "n_points", "found", "normal_error_deg",
                          "coverage"}
        assert r["found"] and r["normal_error_deg"] < 1.0 and r["coverage"] > 0.5
    assert doc["spurious"] == [] and doc["summary"]["target_met"]
    assert doc["mean_normal_error_deg"] < 1.0
    assert doc["config"]["evaluation"]["min_points"] == 20
    assert doc["config"]["pipeline"]["match"]["max_tilt"] == 2.0
    run = out / "cache" / "planes-synth" / "000-001"
    assert (run / "normals.json").is_file() and (out / "planes.md").is_file()
    # Every file is written atomically (a new inode): an up-to-date stage keeps its
    # own; the summary and the report page are rewritten by every run.
    rewritten = {"summary.json", "report.html"}
    inodes = {p.name: p.stat().st_ino for p in run.glob("*.*")}
    main(args)
    assert {p.name: p.stat().st_ino for p in run.glob("*.*")
            if p.name not in rewritten} == {k: v for k, v in inodes.items()
                                            if k not in rewritten}
    again = json.loads(js.read_text())
    assert again == doc


def test_cli_needs_a_calibrated_sequence(tmp_path, capsys):
    from hafpipe.cli import main

    with pytest.raises(SystemExit) as ex:
        main(["eval", "planes", str(tmp_path / "nope"), "--out", str(tmp_path)])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sequence directory not found" in err[0]
    root = tmp_path / "uncalibrated"
    write_sequence(root, images=False)
    (root / "images").mkdir()
    import cv2

    for v in range(3):
        cv2.imwrite(str(root / "images" / f"synth.{v:03d}.png"), np.zeros((32, 32), np.uint8))
    for P in (root / "3D").glob("*.P"):
        P.unlink()
    with pytest.raises(SystemExit) as ex:
        main(["eval", "planes", str(root), "--out", str(tmp_path / "o")])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "calibrated" in err[0]


def test_cli_help_has_an_example():
    from click.testing import CliRunner

    from hafpipe.cli import cli

    res = CliRunner().invoke(cli, ["eval", "planes", "--help"])
    assert res.exit_code == 0 and "hafpipe eval planes ../shared/data" in res.output
    assert "planes" in CliRunner().invoke(cli, ["eval", "--help"]).output


# --------------------------------------------------------------------------
# real data
# --------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.shared_data
def test_model_house_first_pair(tmp_path):
    if not HOUSE.exists():
        pytest.skip("needs ../shared/data/vgg/model_house")
    paths = planes.run(HOUSE, tmp_path, config=planes.PlanesConfig(pairs=1),
                       runs_dir=tmp_path / "runs")
    doc = json.loads(paths["json"].read_text())
    rows = {r["gt_plane"]: r for r in doc["per_plane"]}
    # Wall (P0), ground (P1), roof (P2): the planes of ≥ 60 3D points, all in view.
    assert sorted(rows) == ["P0", "P1", "P2"]
    assert [rows[k]["n_points"] for k in ("P0", "P1", "P2")] == [175, 33, 32]
    # The two large planes are found, their normals within 2°.
    for k in ("P0", "P1"):
        assert rows[k]["found"] and rows[k]["normal_error_deg"] < 2.0
        assert rows[k]["coverage"] > 0.5
    assert (tmp_path / "planes.md").read_text().startswith("# The main job end to end")


def test_a_failed_run_finds_nothing(tmp_path, monkeypatch):
    """A pair whose run ends in NoPlaneError (exit code 3 of ``hafpipe run``)
    is reported, with every ground-truth plane of it missed; the other pairs
    go on."""
    import cv2

    import hafpipe.pipeline as pipeline
    from hafpipe.errors import NoPlaneError

    root = tmp_path / "seq"
    write_sequence(root, images=False)
    (root / "images").mkdir()
    for v in range(3):
        cv2.imwrite(str(root / "images" / f"synth.{v:03d}.png"), np.zeros((32, 32), np.uint8))
    calls = []

    def failing(image1, image2, out_dir, cfg, **kw):
        calls.append(Path(out_dir).name)
        raise NoPlaneError("no plane with enough support")

    monkeypatch.setattr(pipeline, "run_pipeline", failing)
    result = planes.evaluate(root, config=planes.PlanesConfig(min_points=20),
                             runs_dir=tmp_path / "runs")
    assert calls == ["000-001", "001-002"]
    assert [(r.pair, r.ok) for r in result.runs] == [("000-001", False), ("001-002", False)]
    assert "no plane" in result.runs[0].error
    assert len(result.per_plane) == 6 and not any(r["found"] for r in result.per_plane)
    assert result.spurious == []
    from hafpipe.eval import planes_report

    s = planes_report.summary(result)
    assert s["n_pairs_failed"] == 2 and s["n_found"] == 0 and not s["target_met"]
    assert "failed: no plane" in planes_report.markdown(result)


def test_pipeline_config_of_the_runs():
    """The preset, then --methods as estimate.methods, then --set; bad ones refused."""
    cfg = planes.pipeline_config(planes.PlanesConfig(preset="fast",
                                                     overrides=("match.max_tilt=3.0",)),
                                 methods=["ha", "haf@delaunay"])
    assert cfg["estimate"]["methods"] == ["ha", "haf@delaunay"]
    assert cfg["match"]["max_tilt"] == 3.0 and cfg["render"]["render_3d"] is False
    with pytest.raises(InputError, match="estimate.methods"):
        planes.pipeline_config(planes.PlanesConfig(), methods=["nonsense"])
