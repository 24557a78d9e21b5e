"""The real ``hafpipe`` commands on the bundled data_samples/, checked against its truth."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe.geometry import apply_homography

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
pytestmark = pytest.mark.slow


def hafpipe(*args, cwd=None):
    """Run ``python -m hafpipe ARGS``; returns CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "hafpipe", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    d = tmp_path_factory.mktemp("samples")
    for p in SAMPLES.iterdir():
        shutil.copy(p, d / p.name)
    return d


@pytest.fixture(scope="module")
def run_dir(samples):
    out = samples / "run"
    r = hafpipe("-q", "run", samples / "corner_1.png", samples / "corner_2.png",
                "--cameras", samples / "corner_1.P", samples / "corner_2.P",
                "--out", out, "--config", "fast")
    assert r.returncode == 0, r.stderr
    return out


def truth():
    return json.loads((SAMPLES / "truth.json").read_text())


def true_plane_of(points):
    """Majority true plane id of image-1 points, and the share that agrees."""
    lab = cv2.imread(str(SAMPLES / "labels_1.png"), cv2.IMREAD_UNCHANGED)
    ij = np.round(points).astype(int)
    ids = lab[np.clip(ij[:, 1], 0, lab.shape[0] - 1), np.clip(ij[:, 0], 0, lab.shape[1] - 1)]
    vals, counts = np.unique(ids, return_counts=True)
    return int(vals[counts.argmax()]), counts.max() / len(ids)


def test_every_true_plane_found_with_accurate_H_and_normals(run_dir):
    s = json.loads((run_dir / "summary.json").read_text())
    m = np.load(run_dir / "matches.npz")
    planes_truth = {p["id"]: p for p in truth()["planes"]}
    found = {}
    for p in s["planes"]:
        x1 = m["x1"][p["inliers"]]
        tid, purity = true_plane_of(x1)
        assert purity > 0.9
        found[tid] = p
        Ht = np.array(planes_truth[tid]["H"])
        best = min(np.mean(np.linalg.norm(apply_homography(np.array(H), x1)
                                          - apply_homography(Ht, x1), axis=1))
                   for H in p["H"].values() if H is not None)
        assert best < 0.5, (tid, p["rms_px"])
        n = np.array(p["normal"])
        err = np.degrees(np.arccos(np.clip(abs(n @ np.array(planes_truth[tid]["normal"])), 0, 1)))
        assert err < 2.0
    assert set(found) == set(planes_truth)


def test_outputs_written_and_documented_fields(run_dir):
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["kind"] == "hafpipe.summary" and s["format_version"] == 1
    for key in ("inputs", "planes", "stage_seconds", "n_planes", "calibrated"):
        assert key in s
    for p in s["planes"]:
        assert {"id", "n_inliers", "inliers", "H", "normal"} <= set(p)
    # Nothing suspicious (ASIFT's border keypoints a pixel outside are within the margin).
    assert s["warnings"] == []
    for name in ("matches.png", "planes.png", "normals.png", "scene.ply", "scene.glb"):
        assert (run_dir / "render" / name).stat().st_size > 0
    img = cv2.imread(str(run_dir / "render" / "planes.png"))
    assert img is not None and img.shape[:2] == (480, 640)
    cfg = json.loads((run_dir / "config.resolved.json").read_text())
    assert cfg["config"]["match"]["max_tilt"] == 2.0  # the fast preset was applied


def test_second_run_skips_up_to_date_stages(run_dir, samples):
    before = {p.name: p.read_bytes() for p in run_dir.glob("*.npz")}
    r = hafpipe("-v", "run", samples / "corner_1.png", samples / "corner_2.png",
                "--cameras", samples / "corner_1.P", samples / "corner_2.P",
                "--out", run_dir, "--config", "fast")
    assert r.returncode == 0, r.stderr
    for stage in ("match", "fundamental", "segment", "affine", "estimate"):
        assert f"{stage}: up to date" in r.stderr
    assert before == {p.name: p.read_bytes() for p in run_dir.glob("*.npz")}


def test_changed_option_redoes_only_downstream(run_dir, samples):
    out = samples / "rerun"
    shutil.copytree(run_dir, out)
    # The copied inputs.json points at the same images: matches stay valid.
    r = hafpipe("-v", "segment", "--out", out, "--config", "fast", "--set", "segment.threshold=2.5")
    assert r.returncode == 0, r.stderr
    assert "segment: running" in r.stderr
    r = hafpipe("-v", "fundamental", "--out", out, "--config", "fast")
    assert "fundamental: up to date" in r.stderr


def test_external_matches_file(run_dir, samples, tmp_path):
    m = np.load(run_dir / "matches.npz")
    txt = tmp_path / "m.txt"
    np.savetxt(txt, np.hstack([m["x1"], m["x2"]]), header="x1 y1 x2 y2")
    out = tmp_path / "ext"
    r = hafpipe("-q", "run", samples / "corner_1.png", samples / "corner_2.png",
                "--matches", txt, "--out", out, "--config", "fast",
                "--set", "render.render_3d=false", "--until", "estimate")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["match_source"] == "file" and s["n_planes"] >= 3


@pytest.mark.parametrize("case", ["missing", "empty", "corrupt"])
def test_bad_image_is_one_line_error(samples, tmp_path, case):
    bad = tmp_path / "bad.png"
    if case == "empty":
        bad.write_bytes(b"")
    elif case == "corrupt":
        bad.write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    r = hafpipe("run", bad, samples / "corner_2.png", "--out", tmp_path / "o")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "bad.png" in r.stderr


@pytest.mark.parametrize("content", ["1 2 3\n4 5 6\n", "1 2 3 4\n5 6 7 8\nnan 0 0 1\n"])
def test_bad_camera_file_is_one_line_error(samples, tmp_path, content):
    P = tmp_path / "bad.P"
    P.write_text(content)
    r = hafpipe("match", samples / "corner_1.png", samples / "corner_2.png",
                "--cameras", P, samples / "corner_2.P", "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1


def test_malformed_matches_and_too_few_matches(samples, tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3 4\n5 6 seven 8\n")
    r = hafpipe("run", samples / "corner_1.png", samples / "corner_2.png", "--matches", bad,
                "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    few = tmp_path / "few.txt"
    few.write_text("1 2 3 4\n5 6 7 8\n")
    r = hafpipe("run", samples / "corner_1.png", samples / "corner_2.png", "--matches", few,
                "--out", tmp_path / "o2")
    # Too few matches: the pair yields no plane (exit code 3, not 2).
    assert r.returncode == 3 and "too few" in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.splitlines()[-1].startswith("hafpipe: error: only 2 matches")


def test_no_plane_found(samples, tmp_path):
    rng = np.random.default_rng(0)
    txt = tmp_path / "random.txt"
    np.savetxt(txt, rng.uniform(0, 400, (300, 4)))
    r = hafpipe("run", samples / "corner_1.png", samples / "corner_2.png", "--matches", txt,
                "--out", tmp_path / "o")
    assert r.returncode == 3 and "Traceback" not in r.stderr
    assert "plane" in r.stderr or "fundamental" in r.stderr


def test_unwritable_output_and_earlier_outputs_kept(run_dir, samples, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        r = hafpipe("run", samples / "corner_1.png", samples / "corner_2.png", "--out", ro / "x")
        if r.returncode == 0:  # running as root: permissions are not enforced
            pytest.skip("permissions not enforced for this user")
        assert r.returncode == 2 and "Traceback" not in r.stderr
    finally:
        ro.chmod(0o700)
    # A failing stage leaves the earlier outputs in place.
    out = samples / "keep"
    shutil.copytree(run_dir, out)
    before = (out / "planes.npz").read_bytes()
    r = hafpipe("segment", "--out", out, "--set", "segment.method=nope", "--force")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert (out / "planes.npz").read_bytes() == before


def test_help_on_every_command():
    for cmd in ("run", "match", "fundamental", "segment", "affine", "estimate", "normals",
                "render", "summary", "batch-makefile", "bench"):
        r = hafpipe(cmd, "--help")
        assert r.returncode == 0 and "Usage" in r.stdout


@pytest.mark.parametrize("with_pose", [True, False])
def test_calibration_from_config_intrinsics(run_dir, samples, tmp_path, with_pose):
    """[cameras] K1, K2 (and R, t) in a TOML file instead of .P files."""
    t = truth()
    m = np.load(run_dir / "matches.npz")
    txt = tmp_path / "m.txt"
    np.savetxt(txt, np.hstack([m["x1"], m["x2"]]))
    lines = ["[cameras]", f"K1 = {t['K1']}", f"K2 = {t['K2']}"]
    if with_pose:
        lines += [f"R = {t['R']}", f"t = {t['t']}"]
    lines += ["[match]", "max_tilt = 2.0", "[render]", "render_3d = false"]
    cfg = tmp_path / "calib.toml"
    cfg.write_text("\n".join(lines) + "\n")
    out = tmp_path / "calib"
    r = hafpipe("-q", "run", samples / "corner_1.png", samples / "corner_2.png",
                "--matches", txt, "--out", out, "--config", cfg, "--until", "normals")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["calibrated"]
    truth_normals = [np.array(p["normal"]) for p in t["planes"]]
    for p in s["planes"]:
        err = min(np.degrees(np.arccos(np.clip(abs(np.array(p["normal"]) @ n), 0, 1)))
                  for n in truth_normals)
        assert err < 2.0


def test_bad_scoring_is_one_line_error_and_keeps_outputs(run_dir, samples):
    out = samples / "bad-scoring"
    shutil.copytree(run_dir, out)
    before = (out / "estimates.json").read_bytes()
    r = hafpipe("estimate", "--out", out, "--set", "estimate.scoring=lmeds", "--force")
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert 'estimate.scoring = "lmeds": must be one of' in r.stderr
    assert (out / "estimates.json").read_bytes() == before


def test_quality_weights_leave_unrated_asift_acs_at_full_weight(run_dir, samples):
    """ASIFT ACs carry no quality (NaN): with quality_weights they keep weight 1
    (they used to be averaged as 0, which switched every affine row off)."""
    out = samples / "quality"
    shutil.copytree(run_dir, out)
    r = hafpipe("estimate", "--out", out, "--config", "fast", "--force",
                "--set", "estimate.quality_weights=true",
                "--set", 'estimate.methods=["ha@asift", "ha@delaunay"]')
    assert r.returncode == 0, r.stderr
    est = json.loads((out / "estimates.json").read_text())
    for plane in est["planes"]:
        for spec in ("ha@asift", "ha@delaunay"):
            entry = plane["methods"][spec]
            assert entry["H"] is not None and entry["rms_px"] < 1.0, (spec, entry)


def test_normalize_option_reaches_hafpipe_solvers(run_dir, samples):
    """estimate.normalize=false runs the LIN forms: a different fit, still accurate."""
    out = samples / "lin"
    shutil.copytree(run_dir, out)
    r = hafpipe("estimate", "--out", out, "--config", "fast", "--force",
                "--set", "estimate.normalize=false", "--set", 'estimate.methods=["dlt", "ha"]')
    assert r.returncode == 0, r.stderr
    lin = json.loads((out / "estimates.json").read_text())["planes"]
    r = hafpipe("estimate", "--out", out, "--config", "fast", "--force",
                "--set", 'estimate.methods=["dlt", "ha"]')
    assert r.returncode == 0, r.stderr
    norm = json.loads((out / "estimates.json").read_text())["planes"]
    differs = False
    for a, b in zip(lin, norm):
        for spec in ("dlt", "ha"):
            assert a["methods"][spec]["rms_px"] < 1.0
            differs |= a["methods"][spec]["H"] != b["methods"][spec]["H"]
    assert differs
