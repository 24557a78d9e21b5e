"""``hafpipe eval wadham``: the hand-made-matches reader on folders written
by the test (the authors' layout: views ``001.*``, ``corrPnts<k>.mat`` at half
resolution, integer), and the sanity check of F and planes on the bundled
rendered sample, whose exact plane homographies make the "hand-made"
matches; the real Wadham College where ``../shared/data`` has it (slow).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from hafpipe.cli import main as hafpipe_main
from hafpipe.datasets import wadham as ds_wadham
from hafpipe.datasets.sample import read_sample
from hafpipe.errors import InputError
from hafpipe.eval import wadham
from hafpipe.geometry import apply_homography

SHARED = Path(__file__).resolve().parents[1].parent / "shared/data"
FAST = ("match.max_tilt=2.0",)          # few simulated views: the test stays small


def _hand_layout(root: Path, rng, n=120) -> tuple[Path, np.ndarray, np.ndarray]:
    """001.png/002.png = the sample's pair; corrPnts2.mat = points on its planes,
    mapped by their true H, stored at half resolution as integers (as clicked)."""
    sp = read_sample()
    root.mkdir(parents=True)
    shutil.copy(sp.image1, root / "001.png")
    shutil.copy(sp.image2, root / "002.png")
    x1 = rng.uniform([20, 20], [620, 460], (4 * n, 2))
    k = sp.plane_of(x1)
    x1, k = x1[k >= 0][:n], k[k >= 0][:n]
    x2 = np.array([apply_homography(sp.truth.planes[j].H, p[None])[0] for p, j in zip(x1, k)])
    inside = np.all((x2 > 2) & (x2 < [637, 477]), axis=1)
    x1, x2 = x1[inside], x2[inside]
    half = (lambda x: np.rint((x - 0.5) / 2).astype(np.uint16))
    savemat(root / "corrPnts2.mat", {"im_pos1": half(x1), "im_pos2": half(x2)})
    return root, x1, x2


def test_reader_scale_and_errors(tmp_path):
    root, x1, x2 = _hand_layout(tmp_path / "seq", np.random.default_rng(2))
    (p,) = ds_wadham.find_pairs(root)
    assert p.name == "001-002" and p.image2.name == "002.png"
    # back in full-resolution pixels: within the half-pixel rounding (≤ 1 px per axis)
    assert np.max(np.abs(p.x1 - x1)) <= 1.0 + 1e-9 and np.max(np.abs(p.x2 - x2)) <= 1.0 + 1e-9
    assert abs(np.mean(p.x1 - x1)) < 0.3                    # and unbiased
    with pytest.raises(InputError, match="not found"):
        ds_wadham.find_pairs(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no hand-made matches pair"):
        ds_wadham.find_pairs(tmp_path / "empty")
    savemat(root / "corrPnts3.mat", {"im_pos1": np.zeros((9, 2))})
    with pytest.raises(InputError, match="no image of view 3"):
        ds_wadham.find_pairs(root)
    shutil.copy(root / "002.png", root / "003.png")
    with pytest.raises(InputError, match="no im_pos2"):
        ds_wadham.find_pairs(root)
    savemat(root / "corrPnts3.mat", {"im_pos1": np.full((9, 2), 400.0),
                                     "im_pos2": np.full((9, 2), 400.0)})
    with pytest.raises(InputError, match="expected at half resolution"):
        ds_wadham.find_pairs(root)


def test_sanity_check_on_the_sample(tmp_path, capsys):
    root, _, _ = _hand_layout(tmp_path / "seq", np.random.default_rng(4))
    out = tmp_path / "out"
    hafpipe_main(["eval", "wadham", str(root), "--out", str(out)]
                 + [a for o in FAST for a in ("--set", o)])
    doc = json.loads((out / "wadham.json").read_text())
    (p,) = doc["pairs"]
    assert p["ok"] and p["n_planes"] >= 3                   # the corner's three planes
    # the rounding to half-resolution pixels is the floor: the run's F is at it
    assert p["F"]["median_px"] < 1.0 and p["floor"]["median_px"] < 1.0
    assert p["F"]["close_share"] > 0.9
    assert p["hand_on_planes"] > 0.9
    assert 0.5 < doc["median_F_over_floor"] < 3.0
    md = (out / "wadham.md").read_text()
    assert "hand-made matches" in md and "001-002" in md
    assert (out / "cache" / "wadham-seq" / "001-002" / "planes.npz").is_file()
    # a rerun skips every stage
    wadham.run(root, out, overrides=FAST)
    assert json.loads((out / "wadham.json").read_text())["pairs"][0]["F"] == p["F"]


@pytest.mark.slow
def test_real_wadham(tmp_path):
    root = SHARED / "vgg" / "wadham_college"
    if not (root / "corrPnts2.mat").is_file():
        pytest.skip("needs ../shared/data/vgg/wadham_college")
    pairs = ds_wadham.find_pairs(root, ["001-002"])
    res = wadham.evaluate(pairs, runs_dir=tmp_path)
    (p,) = res.pairs
    assert p["ok"] and p["n_planes"] >= 2
    assert p["F"]["median_px"] < 1.5 * p["floor"]["median_px"]   # measured 1.06 vs 1.06 px
    assert p["hand_on_planes"] > 0.3                      # measured 0.48
