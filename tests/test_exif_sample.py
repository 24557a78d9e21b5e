"""The bundled sample as photos: JPEGs with an EXIF focal length, no .P files.

The true focal lengths (truth.json: 660 and 680 px on 640×480) written as
``FocalLengthIn35mmFilm`` (an integer: 37 and 38 mm for 37.125 and 38.25) →
K with the principal point at the image centre (the true ones are at the
centre for view 1 and 2.8, 2.2 px off for view 2) → R, t from the
essential matrix → every plane's normal within 2° of the truth. Wrong EXIF:
a focal length 0.4× puts half the points behind a camera (warned); 2× is
not visible in the matches of this pair — both cameras look at one point of
the corner edge, the critical configuration in which F fixes no focal length
(Sturm 2001) — and the summary says so (``focal_check.determined`` false).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import ExifTags, Image

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
pytestmark = pytest.mark.slow


def hafpipe(*args):
    return subprocess.run([sys.executable, "-m", "hafpipe", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


def truth():
    return json.loads((SAMPLES / "truth.json").read_text())


def as_jpeg(src, dst, f35):
    """``src`` as a JPEG (quality 95) with FocalLengthIn35mmFilm = f35 mm."""
    ex = Image.Exif()
    ex[ExifTags.Base.Make] = "hafpipe"
    ex.get_ifd(ExifTags.IFD.Exif)[ExifTags.Base.FocalLengthIn35mmFilm] = int(f35)
    Image.open(src).convert("RGB").save(dst, quality=95, exif=ex.tobytes())
    return dst


def f35_of(K, scale=1.0):
    """The 35 mm equivalent (integer mm) of a focal length: f_px × 36 / long side."""
    w, h = truth()["image_size"]
    return int(round(K[0][0] * scale * 36 / max(w, h)))


def normal_errors(summary):
    ns = [np.array(p["normal"]) for p in truth()["planes"]]
    return [min(np.degrees(np.arccos(np.clip(abs(np.array(p["normal"]) @ n), 0, 1))) for n in ns)
            for p in summary["planes"]]


@pytest.fixture(scope="module")
def exif_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("exif")
    t = truth()
    imgs = [as_jpeg(SAMPLES / f"corner_{i}.png", d / f"corner_{i}.jpg", f35_of(t[f"K{i}"]))
            for i in (1, 2)]
    out = d / "run"
    r = hafpipe("run", *imgs, "--out", out, "--config", "fast", "--until", "normals")
    assert r.returncode == 0, r.stderr
    return d, out


def test_normals_from_the_exif_focal_length_within_2_degrees(exif_run):
    _, out = exif_run
    s = json.loads((out / "summary.json").read_text())
    assert [im["exif"]["focal_35mm"] for im in (s["inputs"]["image1"], s["inputs"]["image2"])] \
        == [37.0, 38.0]
    assert s["calibrated"] and s["calibration"] == "exif"
    assert s["n_planes"] == 3 and s["warnings"] == []
    errs = normal_errors(s)
    assert len(errs) == 3 and max(errs) < 2.0, errs
    # the sample's set-up does not let F check the focal length
    assert s["focal_check"]["determined"] is False


def _matches_txt(out, d):
    m = np.load(out / "matches.npz")
    txt = d / "m.txt"
    if not txt.exists():
        np.savetxt(txt, np.hstack([m["x1"], m["x2"]]))
    return txt


@pytest.mark.parametrize("scale", [0.4, 2.0])
def test_a_wrong_exif_focal_length(exif_run, scale):
    d, out = exif_run
    t = truth()
    imgs = [as_jpeg(SAMPLES / f"corner_{i}.png", d / f"wrong{scale}_{i}.jpg",
                    f35_of(t[f"K{i}"], scale)) for i in (1, 2)]
    run = d / f"wrong{scale}"
    r = hafpipe("run", *imgs, "--matches", _matches_txt(out, d), "--out", run, "--config", "fast",
                "--until", "normals")
    assert r.returncode == 0, r.stderr
    s = json.loads((run / "summary.json").read_text())
    assert s["calibration"] == "exif"
    assert max(normal_errors(s)) > 5.0          # the normals are wrong ...
    if scale < 1:                                # ... and a short focal length is caught
        assert any("lie in front of both cameras" in w for w in s["warnings"]), s["warnings"]
        assert "contradicts the matches" in r.stderr
    else:                                        # ... a long one cannot be, here
        assert s["focal_check"]["determined"] is False
        assert not any("contradicts" in w for w in s["warnings"])


def test_focal_option_on_the_png_and_its_fingerprint(exif_run, tmp_path):
    """--focal-px on the PNGs (no EXIF) calibrates; changing it redoes the
    fundamental stage (and what follows), never the matching."""
    d, out = exif_run
    txt = _matches_txt(out, d)
    pngs = [tmp_path / f"corner_{i}.png" for i in (1, 2)]
    for i, p in enumerate(pngs, 1):
        shutil.copy(SAMPLES / p.name, p)
    run = tmp_path / "run"
    args = ("run", *pngs, "--matches", txt, "--out", run, "--config", "fast", "--until", "normals")
    r = hafpipe("-v", *args, "--focal-px", "660,680")
    assert r.returncode == 0, r.stderr
    s = json.loads((run / "summary.json").read_text())
    assert s["calibration"] == "focal option" and max(normal_errors(s)) < 2.0
    assert s["inputs"]["image1"]["exif"] is None
    r = hafpipe("-v", *args, "--focal-px", "665,685")
    assert "match: up to date" in r.stderr and "fundamental: running" in r.stderr
    r = hafpipe("-v", *args, "--focal-px", "665,685")
    assert "fundamental: up to date" in r.stderr and "normals: up to date" in r.stderr
    r = hafpipe("-v", *args)                     # no focal length: uncalibrated again
    s = json.loads((run / "summary.json").read_text())
    assert r.returncode == 0 and not s["calibrated"] and s["calibration"] is None
    assert "match: up to date" in r.stderr
