"""make batch: a makefile with one target per stage file of every consecutive pair."""
from __future__ import annotations

import json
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
                  "estimates.json", "normals.json", "render/render.json", "summary.json"):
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
