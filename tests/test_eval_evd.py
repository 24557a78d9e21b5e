"""``hafpipe eval evd``: the EVD reader on tiny folders in the EVD layout,
and the evaluation end to end on a synthetic pair written in that layout
(image B = image A warped by a known H; the verified rows are exact
correspondences of H), with the OpenCV baseline in the same run; one
real-data run (slow; skipped where ``../shared/data`` is absent)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe.cli import main as hafpipe_main
from hafpipe.datasets import evd as ds_evd
from hafpipe.errors import InputError
from hafpipe.eval import evd
from hafpipe.geometry import apply_homography
from hafpipe.io.evd import read_evd_pts

SHARED = Path(__file__).resolve().parents[1].parent / "shared/data"
W, H_IMG = 300, 225
H_AB = np.array([[0.85, 0.12, 18.0], [-0.08, 0.95, 12.0], [3e-4, -2e-4, 1.0]])


def _texture(rng, w=W, h=H_IMG):
    img = rng.uniform(0, 255, (h, w)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 5.0)   # few keypoints: a quick ASIFT
    img = (img - img.min()) / (img.max() - img.min()) * 255
    return img.astype(np.uint8)


def write_evd_pair(folder: Path, name: str, rng, H=H_AB, n_verified=20, n_wrong=10):
    """An EVD pair <name>A.png, <name>B.png, <name>_pts.txt in ``folder``:
    B = A warped by H; label-1 rows exact under H, label-0 rows random."""
    folder.mkdir(parents=True, exist_ok=True)
    a = _texture(rng)
    b = cv2.warpPerspective(a, H, (W, H_IMG), flags=cv2.INTER_LINEAR)
    cv2.imwrite(str(folder / f"{name}A.png"), a)
    cv2.imwrite(str(folder / f"{name}B.png"), b)
    xa = rng.uniform([40, 40], [W - 60, H_IMG - 60], (n_verified, 2))
    xb = apply_homography(H, xa)
    wa = rng.uniform(0, [W, H_IMG], (n_wrong, 2))
    wb = rng.uniform(0, [W, H_IMG], (n_wrong, 2))
    rows = [f"{p[0]:.4f} {p[1]:.4f} {q[0]:.4f} {q[1]:.4f} 0.2 0.2 HessianAffine RootSIFT 1"
            for p, q in zip(xa, xb)]
    rows += [f"{p[0]:.4f} {p[1]:.4f} {q[0]:.4f} {q[1]:.4f} 0.3 0.3 MSER RootSIFT 0"
             for p, q in zip(wa, wb)]
    order = rng.permutation(len(rows))
    (folder / f"{name}_pts.txt").write_text("\n".join(rows[i] for i in order) + "\n")
    return xa, xb


def test_read_evd_pts(tmp_path):
    rng = np.random.default_rng(0)
    xa, xb = write_evd_pair(tmp_path, "p", rng, n_verified=12, n_wrong=5)
    pts = read_evd_pts(tmp_path / "p_pts.txt")
    assert len(pts.matches) == 17 and pts.verified.sum() == 12
    got = pts.matches.x1[pts.verified]
    np.testing.assert_allclose(np.sort(got[:, 0]), np.sort(xa[:, 0]), atol=1e-4)
    assert set(pts.detectors) == {"HessianAffine", "MSER"}
    bad = tmp_path / "bad_pts.txt"
    bad.write_text("1 2 3 4 0.2 0.2 MSER RootSIFT\n")
    with pytest.raises(InputError, match="line 1: expected 9 columns"):
        read_evd_pts(bad)
    bad.write_text("1 2 3 x 0.2 0.2 MSER RootSIFT 1\n")
    with pytest.raises(InputError, match="line 1"):
        read_evd_pts(bad)
    bad.write_text("1 2 3 4 0.2 0.2 MSER RootSIFT 2\n")
    with pytest.raises(InputError, match="label"):
        read_evd_pts(bad)


def test_find_pairs_layouts_and_errors(tmp_path):
    rng = np.random.default_rng(1)
    for n in ("b", "a"):
        write_evd_pair(tmp_path / "nested" / n, n, rng, n_verified=6, n_wrong=2)
        write_evd_pair(tmp_path / "flat", n, rng, n_verified=6, n_wrong=2)
    assert [p.name for p in ds_evd.find_pairs(tmp_path / "nested")] == ["a", "b"]
    assert [p.name for p in ds_evd.find_pairs(tmp_path / "flat")] == ["a", "b"]
    assert [p.name for p in ds_evd.find_pairs(tmp_path / "flat", ["b"])] == ["b"]
    t = ds_evd.read_truth(ds_evd.find_pairs(tmp_path / "flat", ["a"])[0])
    assert t.xa.shape == (6, 2) and t.n_tentative == 8
    with pytest.raises(InputError, match="no pair zz"):
        ds_evd.find_pairs(tmp_path / "flat", ["zz"])
    (tmp_path / "flat" / "aB.png").unlink()
    with pytest.raises(InputError, match="lacks its image B"):
        ds_evd.find_pairs(tmp_path / "flat")
    with pytest.raises(InputError, match="not found"):
        ds_evd.find_pairs(tmp_path / "nope")


def test_eval_evd_solves_a_synthetic_pair(tmp_path):
    """The pipeline and the OpenCV baseline both recover the known H: the
    mean error on the verified rows is small and the pair counts as solved;
    the report files hold it."""
    rng = np.random.default_rng(2)
    write_evd_pair(tmp_path / "data" / "syn", "syn", rng)
    out = tmp_path / "out"
    hafpipe_main(["-q", "eval", "evd", str(tmp_path / "data"), "--out", str(out),
                  "--runs", str(tmp_path / "runs"), "--config", "fast"])
    doc = json.loads((out / "evd.json").read_text())
    assert doc["kind"] == "hafpipe-eval-evd"
    (p,) = doc["pairs"]
    assert p["pair"] == "syn" and p["status"] == "done" and p["plane"] == 0
    assert p["error_px"] < 1.0 and p["solved"]
    assert p["oracle_px"] <= p["error_px"] + 1e-9
    assert p["baseline_error_px"] < 1.0 and p["baseline_solved"]
    assert doc["summary"]["solved"] == 1 and doc["summary"]["baseline_solved"] == 1
    md = (out / "evd.md").read_text()
    assert "| syn |" in md and "solved" in md and "largest plane" in md
    assert (out / "evd.csv").read_text().count("\n") == 3   # header + 2 systems


def test_eval_evd_counts_a_run_without_plane_as_unsolved(tmp_path):
    """Unrelated images: the run ends without a plane (no traceback) and the
    pair is unsolved with the message recorded."""
    rng = np.random.default_rng(4)
    d = tmp_path / "data" / "noise"
    write_evd_pair(d, "noise", rng)
    cv2.imwrite(str(d / "noiseB.png"), _texture(np.random.default_rng(99)))
    res = evd.evaluate(tmp_path / "data", evd.EVDConfig(preset="fast", baseline=False))
    (p,) = res.pairs
    assert not p.solved(5.0)
    assert p.status in ("no_plane", "done")
    if p.status == "no_plane":
        assert p.error and np.isnan(p.error_px)
    assert p.baseline_error_px is None


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED / "evd" / "adam").is_dir(), reason="../shared/data/evd absent")
def test_eval_evd_real_adam(tmp_path):
    res = evd.evaluate(SHARED / "evd", evd.EVDConfig(pairs=("adam",)))
    (p,) = res.pairs
    assert p.solved(5.0) and p.baseline_solved(5.0)


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED / "evd" / "cafe").is_dir(), reason="../shared/data/evd absent")
def test_eval_evd_real_cafe_and_fox_escalate_to_the_right_plane(tmp_path):
    """cafe (a wrong 50-match plane beat the right one before matching on
    demand verified and kept its homography's matches) and fox (judged a
    general scene): both escalate, keep the verified H's matches, are
    planar and solved."""
    res = evd.evaluate(SHARED / "evd", evd.EVDConfig(pairs=("cafe", "fox"), baseline=False))
    for p in res.pairs:
        assert p.fundamental_model == "planar", p.pair
        assert p.solved(5.0), (p.pair, p.error_px, p.error)
