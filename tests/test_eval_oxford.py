"""``hafpipe eval oxford``: the Oxford affine reader (a sequence folder and a
folder of sequences, written by the test), the dense overlap grid of the
truth, the JSON and report of a tiny run, the CLI, and graf 1→2 where
``../shared/data`` has it (slow).

The synthetic sequence: a smoothed-noise texture (image 1) and its warps by
two known homographies (images 2 and 3, saved as PNG and PPM), with the
H1to<k>p files as the authors write them (3×3 text).
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe.cli import main as hafpipe_main
from hafpipe.datasets import oxford as ds_oxford
from hafpipe.errors import InputError
from hafpipe.eval import homogr, oxford
from hafpipe.geometry import apply_homography
from hafpipe.metrics import mean_transfer_error

SHARED = Path(__file__).resolve().parents[1].parent / "shared/data"
W, H_IMG = 320, 240
TRUE_H = {2: np.array([[1.03, 0.04, -8.0], [-0.03, 0.98, 5.0], [3e-5, -2e-5, 1.0]]),
          3: np.array([[0.9, -0.06, 20.0], [0.05, 1.08, -6.0], [-1.5e-4, 6e-5, 1.0]])}


def _texture(rng):
    img = cv2.GaussianBlur(rng.uniform(0, 255, (H_IMG, W)).astype(np.float32), (0, 0), 2.0)
    return ((img - img.min()) / (img.max() - img.min()) * 255).astype(np.uint8)


def _write_sequence(d: Path, rng):
    d.mkdir(parents=True)
    g1 = _texture(rng)
    cv2.imwrite(str(d / "img1.png"), g1)
    for k, H in TRUE_H.items():
        gk = cv2.warpPerspective(g1, H, (W, H_IMG), flags=cv2.INTER_LINEAR)
        if k == 2:
            cv2.imwrite(str(d / f"img{k}.png"), gk)
        else:                                # graf is PPM: colour
            cv2.imwrite(str(d / f"img{k}.ppm"), cv2.cvtColor(gk, cv2.COLOR_GRAY2BGR))
        np.savetxt(d / f"H1to{k}p", H * 1.7, fmt="%.12e")   # any scale, as the authors'


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    root = tmp_path_factory.mktemp("oxford")
    _write_sequence(root / "tex", np.random.default_rng(5))
    _write_sequence(root / "wall", np.random.default_rng(6))
    return root


def test_reader_layouts_and_grid_truth(sequences):
    one = ds_oxford.find_sequences(sequences / "tex")
    assert [p.label for p in one] == ["tex 1-2", "tex 1-3"]
    both = ds_oxford.find_sequences(sequences)
    assert [p.label for p in both] == ["tex 1-2", "tex 1-3", "wall 1-2", "wall 1-3"]
    assert [p.label for p in ds_oxford.find_sequences(sequences, ["wall 1-3"])] == ["wall 1-3"]
    assert one[1].image2.suffix == ".ppm"
    for p in one:
        t = ds_oxford.read_truth(p)
        H = TRUE_H[p.k] / TRUE_H[p.k][2, 2]
        np.testing.assert_allclose(t.H_ab, H, rtol=1e-9, atol=1e-12)
        assert t.validation == "grid" and t.grid == ds_oxford.GRID
        # the overlap: every grid point inside image k, and most of the grid
        cols, rows = ds_oxford.GRID
        assert 0.6 * cols * rows < len(t.xa) <= cols * rows
        assert np.all((t.xb >= 0) & (t.xb <= [W - 1, H_IMG - 1]))
        np.testing.assert_allclose(t.xb, apply_homography(H, t.xa), atol=1e-9)
        assert mean_transfer_error(H, t.xa, t.xb) < 1e-9


def test_reader_errors(tmp_path, sequences):
    with pytest.raises(InputError, match="not found"):
        ds_oxford.find_sequences(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no Oxford affine pair"):
        ds_oxford.find_sequences(tmp_path / "empty")
    with pytest.raises(InputError, match="no pair tex 1-9"):
        ds_oxford.find_sequences(sequences, ["tex 1-9"])
    # an H that maps image 1 away from image k: no overlap to score on
    d = tmp_path / "away"
    _write_sequence(d, np.random.default_rng(1))
    np.savetxt(d / "H1to2p", [[1, 0, 5000], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(InputError, match="grid points of image A into image B"):
        ds_oxford.read_truth(ds_oxford.find_sequences(d)[0])


def test_run_json_report_and_cache(sequences, tmp_path):
    out = tmp_path / "out"
    methods = ["opencv", "dlt", "ha@asift", "ha@refined", "3pt"]
    paths = oxford.run(sequences / "tex", out, methods=methods,
                       config=homogr.HomogrConfig(seeds=1))
    doc = json.loads(paths["json"].read_text())
    assert paths["json"].name == "oxford.json" and paths["md"].name == "oxford.md"
    assert set(doc["per_pair"]) == {"tex 1-2", "tex 1-3"}
    for pair, errs in doc["per_pair"].items():
        for m in ("opencv", "dlt", "ha@asift", "ha@refined"):
            assert errs[m] < 1.0, (pair, m)          # exact warps of a textured image
    assert doc["best_hafpipe"] in ("dlt", "ha@asift", "ha@refined")
    assert "3pt" in doc["flagged"] and "planar" in doc["flagged"]["3pt"]
    assert "Mikolajczyk" in doc["dataset"]
    p12 = doc["pairs"]["tex 1-2"]
    assert p12["validation"] == "grid" and p12["grid"] == list(ds_oxford.GRID)
    assert p12["n_validation"] > 1000
    assert (out / "cache" / "oxford" / "tex_1-2.matches.npz").is_file()
    md = paths["md"].read_text()
    assert md.startswith("# Oxford affine: single-homography accuracy")
    assert "Command: `hafpipe eval oxford" in md and "40×40 grid" in md
    assert "3pt †" in md


def test_cli(sequences, tmp_path, capsys):
    hafpipe_main(["eval", "oxford", str(sequences), "--out", str(tmp_path), "--methods",
                  "opencv,dlt", "--seeds", "1", "--pairs", "wall 1-3"])
    doc = json.loads((tmp_path / "oxford.json").read_text())
    assert set(doc["per_pair"]) == {"wall 1-3"}
    assert "--pairs 'wall 1-3'" in doc["command"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as ex:
        hafpipe_main(["eval", "oxford", str(tmp_path / "missing"), "--out", str(tmp_path)])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]


@pytest.mark.slow
def test_graf_1_2(tmp_path):
    root = SHARED / "oxford_affine" / "graf"
    if not (root / "H1to2p").is_file():
        pytest.skip("needs ../shared/data/oxford_affine/graf")
    paths = oxford.run(root, tmp_path, methods=["opencv", "ha@refined"], pairs=["graf 1-2"],
                       config=homogr.HomogrConfig(seeds=1))
    doc = json.loads(paths["json"].read_text())
    assert doc["per_pair"]["graf 1-2"]["opencv"] < 2.0         # measured 0.41 px
    assert doc["per_pair"]["graf 1-2"]["ha@refined"] < 2.0     # measured 0.33 px
