"""Exit codes and one-line errors: pairs without a common plane (exit 3),
cameras checked before matching (exit 2). Real subprocesses."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"


def hafpipe(*args):
    return subprocess.run([sys.executable, "-m", "hafpipe", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


@pytest.fixture
def samples():
    return SAMPLES


def one_line_error(r, code, *words):
    """``r`` failed with exit ``code`` and exactly one stderr line naming ``words``."""
    assert r.returncode == code, r.stderr
    assert r.stderr.startswith("hafpipe: error: ") and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


def test_many_random_matches_have_no_plane_exit_code_3(samples, tmp_path):
    """100 000 random correspondences: segment used to crash (IndexError on an
    empty plane list); now a one-line "no plane found", exit code 3, no planes.npz."""
    rng = np.random.default_rng(0)
    txt = tmp_path / "random.txt"
    np.savetxt(txt, np.c_[rng.uniform(0, 640, (100_000, 1)), rng.uniform(0, 480, (100_000, 1)),
                          rng.uniform(0, 640, (100_000, 1)), rng.uniform(0, 480, (100_000, 1))],
               fmt="%.3f")
    out = tmp_path / "o"
    r = hafpipe("-q", "run", samples / "corner_1.png", samples / "corner_2.png",
                "--matches", txt, "--out", out)
    one_line_error(r, 3, "no plane found")
    assert not (out / "planes.npz").exists() and not (out / "summary.json").exists()
    assert not list(out.glob(".hafpipe-tmp-*"))


@pytest.mark.parametrize("case", ["coincident-x1", "coincident-both", "collinear"])
def test_degenerate_matches_have_no_plane_exit_code_3(samples, tmp_path, case):
    """Matches that coincide (normalization: zero spread) or lie on a line."""
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 400, 30)
    rows = {"coincident-x1": np.c_[np.full((30, 2), 5.0), rng.uniform(0, 400, (30, 2))],
            "coincident-both": np.c_[np.full((30, 2), 5.0), np.full((30, 2), 7.0)],
            "collinear": np.c_[t, t, 0.5 * t, 0.5 * t + 3]}[case]
    txt = tmp_path / "m.txt"
    np.savetxt(txt, rows, fmt="%.3f")
    r = hafpipe("-q", "run", samples / "corner_1.png", samples / "corner_2.png",
                "--matches", txt, "--out", tmp_path / "o")
    one_line_error(r, 3)
    assert "plane" in r.stderr or "fundamental" in r.stderr


def test_unrelated_images_have_no_plane_exit_code_3(samples, tmp_path):
    """A textureless image against the sample: no matches, exit code 3."""
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((480, 640), 128, np.uint8))
    out = tmp_path / "o"
    r = hafpipe("-q", "run", samples / "corner_2.png", grey, "--config", "fast", "--out", out)
    one_line_error(r, 3, "too few")
    assert not (out / "matches.npz").exists()


def test_same_camera_file_twice_is_refused_before_matching(samples, tmp_path):
    """Coincident centres: no epipolar geometry. Refused up front (exit 2, both
    files named), not after matching with an all-NaN F and a NumPy warning."""
    P = samples / "corner_1.P"
    out = tmp_path / "o"
    r = hafpipe("-q", "match", samples / "corner_1.png", samples / "corner_2.png",
                "--cameras", P, P, "--out", out)
    one_line_error(r, 2, "same camera centre", str(P))
    assert not (out / "inputs.json").exists() and not (out / "matches.npz").exists()
    Q = tmp_path / "copy.P"
    shutil.copy(P, Q)
    r = hafpipe("-q", "run", samples / "corner_1.png", samples / "corner_2.png",
                "--cameras", P, Q, "--out", out)
    one_line_error(r, 2, "same camera centre", str(P), str(Q))
    assert not (out / "inputs.json").exists() and not (out / "matches.npz").exists()


def test_singular_camera_is_refused_before_matching(samples, tmp_path):
    """A rank-3 P whose left 3×3 block is singular (camera at infinity)."""
    P = tmp_path / "inf.P"
    P.write_text("1 0 0 0\n0 1 0 0\n1 1 0 1\n")
    out = tmp_path / "o"
    r = hafpipe("-q", "match", samples / "corner_1.png", samples / "corner_2.png",
                "--cameras", P, samples / "corner_2.P", "--out", out)
    one_line_error(r, 2, "singular", str(P))
    assert not (out / "inputs.json").exists() and not (out / "matches.npz").exists()


def test_main_exit_codes():
    """hafpipe.cli.main: 3 for NoPlaneError, 2 for the other HafpipeErrors."""
    from unittest import mock

    from hafpipe.cli import app
    from hafpipe.errors import EstimationError, InputError, NoPlaneError

    for exc, code in ((NoPlaneError("no plane found"), 3), (EstimationError("x"), 2),
                      (InputError("y"), 2)):
        with mock.patch.object(app.cli, "main", side_effect=exc), \
                pytest.raises(SystemExit) as ex:
            app.main(["summary", "--out", "nowhere"])
        assert ex.value.code == code
    assert "Exit codes" in hafpipe("--help").stdout

