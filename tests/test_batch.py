"""make batch: a makefile with one target per stage file of every consecutive pair."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
VGG = ROOT.parent / "shared" / "data" / "vgg" / "model_house"


def sequence(tmp_path, n=3, cameras=True):
    """An Oxford-style sequence: images/seq.00N.png and 3D/seq.00N.P (views 0, 1, 0, …)."""
    seq = tmp_path / "seq"
    (seq / "images").mkdir(parents=True)
    (seq / "3D").mkdir()
    for i in range(n):
        j = 1 + (i % 2)
        shutil.copy(SAMPLES / f"corner_{j}.png", seq / "images" / f"seq.{i:03d}.png")
        if cameras:
            shutil.copy(SAMPLES / f"corner_{j}.P", seq / "3D" / f"seq.{i:03d}.P")
    return seq


def test_makefile_lists_every_stage_of_every_pair(tmp_path):
    from hafpipe.pipeline.makefile import makefile_text

    text = makefile_text(sequence(tmp_path), tmp_path / "out", "hafpipe", None)
    for pair in ("000-001", "001-002"):
        for f in ("matches.npz", "fundamental.npz", "planes.npz", "affines.npz",
                  "estimates.json", "normals.json", "render/render.json", "summary.json",
                  "report.html"):
            assert f"{tmp_path / 'out' / pair}/{f}:" in text
    assert "--cameras" in text and "002-003" not in text



def test_preset_intrinsics_make_pairs_without_P_files_calibrated(tmp_path):
    """[cameras] K1 in the preset calibrates the run (as `hafpipe run` decides):
    the makefile must then produce normals.json too, without --cameras."""
    from hafpipe.pipeline.makefile import makefile_text

    seq = sequence(tmp_path, cameras=False)
    out = tmp_path / "out"
    uncal = makefile_text(seq, out, "hafpipe", None)
    assert "normals.json" not in uncal and "--cameras" not in uncal
    preset = tmp_path / "k.toml"
    preset.write_text("[cameras]\nK1 = [[660.0, 0.0, 319.5], [0.0, 660.0, 239.5], [0.0, 0.0, 1.0]]\n")
    text = makefile_text(seq, out, "hafpipe", str(preset))
    for pair in ("000-001", "001-002"):
        d = out / pair
        assert f"{d}/normals.json: {d}/estimates.json" in text
        assert f"{d}/render/render.json: {d}/normals.json" in text
    assert "--cameras" not in text

@pytest.mark.skipif(not VGG.is_dir(), reason="../shared/data/vgg is absent")
def test_model_house_layout_is_discovered():
    from hafpipe.datasets.vgg import read_sequence

    seq = read_sequence(VGG)
    pairs = [(a.id, b.id) for a, b in seq.pairs()]
    assert pairs == [("000", "001"), ("001", "002"), ("002", "003"), ("003", "004")]
    assert all(a.P is not None for a, _ in seq.pairs())


@pytest.mark.slow
def test_make_runs_pairs_and_only_redoes_what_changed(tmp_path):
    seq = sequence(tmp_path, n=3)
    out = tmp_path / "out"
    hafpipe = f"{sys.executable} -m hafpipe"
    r = subprocess.run([sys.executable, "-m", "hafpipe", "batch-makefile", seq, "--out", out,
                        "--config", "fast", "--hafpipe", hafpipe],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    mk = out / "batch.mk"
    r = subprocess.run(["make", "-j2", "-f", mk, "all"], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    for pair in ("000-001", "001-002"):
        s = json.loads((out / pair / "summary.json").read_text())
        assert s["n_planes"] >= 3 and s["calibrated"]
    # Nothing to do the second time.
    r = subprocess.run(["make", "-q", "-f", mk, "all"])
    assert r.returncode == 0



#: A stand-in for `hafpipe -q STAGE … --out DIR` in batch.mk: writes the
#: stage's output file; `match` fails as hafpipe does (exit 3, one line)
#: when an image is textureless.
FAKE_HAFPIPE = r'''
import sys
from pathlib import Path

import cv2

from hafpipe.pipeline.chain import stage

args = sys.argv[1:]
name = args[1]
if name == "batch-report":      # the report rule's page
    (Path(args[2]) / "report.html").write_text("batch report")
    sys.exit(0)
out = Path(args[args.index("--out") + 1])
if name == "match" and any(cv2.imread(a, cv2.IMREAD_GRAYSCALE).std() == 0 for a in args[2:4]):
    print("hafpipe: error: only 0 matches between the images: too few to find a plane",
          file=sys.stderr)
    sys.exit(3)
target = out / stage(name).output
target.parent.mkdir(parents=True, exist_ok=True)
target.write_text(name)
'''


def grey_sequence(tmp_path):
    """Four views (corner_1, 2, 1, 2 with their .P files) with view 001 replaced
    by a textureless grey image: pairs 000-001 and 001-002 have no common plane."""
    import cv2
    import numpy as np

    seq = sequence(tmp_path, n=4)
    cv2.imwrite(str(seq / "images" / "seq.001.png"), np.full((480, 640), 128, np.uint8))
    return seq


def make(mk, *args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(["make", "-f", mk, *args], capture_output=True, text=True,
                          timeout=300, env=env)


def test_batch_goes_on_past_failed_pairs_and_lists_them(tmp_path):
    """batch.mk's default goal: a failed pair does not stop the others, the
    report lists it with its one-line error and make fails; once the input is
    fixed, the next make redoes only the failed pairs and reports success."""
    from hafpipe.pipeline.makefile import write_makefile

    seq = grey_sequence(tmp_path)
    fake = tmp_path / "fake_hafpipe.py"
    fake.write_text(FAKE_HAFPIPE)
    out = tmp_path / "out"
    mk = write_makefile(seq, out, f"{sys.executable} {fake}")
    r = make(mk, "-j2")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert (out / "002-003" / "summary.json").is_file()
    for pair in ("000-001", "001-002"):
        assert not (out / pair / "matches.npz").exists()
        line = "hafpipe: error: only 0 matches between the images: too few to find a plane"
        assert f"failed: {out / pair}: {line}" in r.stderr
        assert (out / pair / "failed.txt").read_text() == line + "\n"
    assert "failed: " + str(out / "002-003") not in r.stderr
    assert "batch: 2 of 3 pairs failed" in r.stderr
    assert (out / "report.html").read_text() == "batch report"   # written before the list
    assert make(mk, "-q", "all").returncode != 0   # `all` still answers on the files alone
    # Fix the image: only the failed pairs are redone; the report is clean.
    before = (out / "002-003" / "summary.json").stat().st_mtime_ns
    shutil.copy(SAMPLES / "corner_2.png", seq / "images" / "seq.001.png")
    r = make(mk)
    assert r.returncode == 0, r.stderr
    assert "batch: all 3 pairs done" in r.stdout
    assert (out / "002-003" / "summary.json").stat().st_mtime_ns == before
    for pair in ("000-001", "001-002"):
        assert (out / pair / "summary.json").is_file()
        assert not (out / pair / "failed.txt").exists()
    assert make(mk, "-q", "all").returncode == 0


@pytest.mark.slow
def test_real_batch_with_a_pair_without_common_plane(tmp_path):
    """The real hafpipe on a grey view: its pairs fail with exit 3 (no plane) and
    are listed; the good pair is made."""
    seq = grey_sequence(tmp_path)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "hafpipe", "batch-makefile", seq, "--out", out,
                        "--config", "fast", "--hafpipe", f"{sys.executable} -m hafpipe"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = make(out / "batch.mk", "-j2")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "batch: 2 of 3 pairs failed" in r.stderr
    assert "Error 3" in r.stderr
    for pair in ("000-001", "001-002"):
        assert f"failed: {out / pair}: hafpipe: error: only 0 matches" in r.stderr
    s = json.loads((out / "002-003" / "summary.json").read_text())
    assert s["n_planes"] >= 3 and s["calibrated"]
