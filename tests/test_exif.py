"""Photos without .P files: the EXIF focal length, --focal-px/--focal-35mm, and the
check that the focal length agrees with the matches (issue #15, item 3).

The JPEGs are written here with Pillow; the two-view scenes are drawn here with
known K, R, t, in a general configuration (the optical axes do not meet, so F
determines the focal length) and in a critical one (they meet: it does not).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import ExifTags, Image, TiffImagePlugin

from hafpipe.diagnostics import FOCAL_FACTOR, focal_check, focal_fit
from hafpipe.errors import InputError
from hafpipe.geometry import fundamental_from_pose
from hafpipe.geometry.cameras import centred_intrinsics
from hafpipe.io import Fundamental, RunInputs
from hafpipe.io.exif import SENSOR_WIDTH_MM, focal_from_35mm, normalised_model, read_exif_focal
from hafpipe.pipeline.inputs import collect_inputs, focal_record
from hafpipe.stages.fundamental import calibration

Base = ExifTags.Base
W, H = 800, 600


def write_jpeg(path, size=(W, H), exif=None, sub=None, pixels=None):
    """A JPEG with ``exif`` (IFD0 tags) and ``sub`` (Exif sub-IFD tags), by tag name."""
    img = Image.fromarray(pixels) if pixels is not None else Image.new("RGB", size, (120, 90, 60))
    ex = Image.Exif()
    for k, v in (exif or {}).items():
        ex[getattr(Base, k)] = v
    if sub:
        ex.get_ifd(ExifTags.IFD.Exif).update({getattr(Base, k): v for k, v in sub.items()})
    img.save(path, quality=95, **({"exif": ex.tobytes()} if (exif or sub) else {}))
    return Path(path)


# -- reading the tags ----------------------------------------------------------

def test_focal_35mm_is_width_based(tmp_path):
    p = write_jpeg(tmp_path / "a.jpg", sub={"FocalLengthIn35mmFilm": 36})
    e = read_exif_focal(p, W, H)
    assert e.focal_from == "FocalLengthIn35mmFilm" and e.warnings == []
    assert e.focal_px == pytest.approx(800.0)      # 36 mm on a 36 mm-wide frame: f = width
    # a portrait photo: the long side is its height
    assert focal_from_35mm(36, 600, 800) == pytest.approx(800.0)


def test_focal_length_with_the_sensor_table(tmp_path):
    p = write_jpeg(tmp_path / "a.jpg", exif={"Make": "Canon", "Model": "Canon EOS 80D"},
                   sub={"FocalLength": TiffImagePlugin.IFDRational(18, 1)})
    e = read_exif_focal(p, W, H)
    assert normalised_model("Canon", "Canon  EOS 80D") == "eos 80d"
    assert e.focal_from == "FocalLength + sensor table"
    assert e.focal_px == pytest.approx(18 / SENSOR_WIDTH_MM["eos 80d"] * W)
    assert (e.make, e.model, e.focal_mm) == ("Canon", "Canon EOS 80D", 18.0)


def test_focal_length_with_the_focal_plane_resolution(tmp_path):
    # 5 mm lens, 1000 px/cm on the sensor of 1600×1200 px, stored at half size
    sub = {"FocalLength": TiffImagePlugin.IFDRational(5, 1),
           "FocalPlaneXResolution": TiffImagePlugin.IFDRational(1000, 1),
           "FocalPlaneResolutionUnit": 3, "ExifImageWidth": 1600, "ExifImageHeight": 1200}
    e = read_exif_focal(write_jpeg(tmp_path / "a.jpg", sub=sub), W, H)
    assert e.focal_from == "FocalLength + FocalPlaneXResolution"
    assert e.focal_px == pytest.approx(5 * 100 * 0.5)
    # without the pixel dimensions: the file is taken at the sensor's resolution; unit
    # inch by default
    sub = {"FocalLength": TiffImagePlugin.IFDRational(5, 1),
           "FocalPlaneXResolution": TiffImagePlugin.IFDRational(2540, 1)}
    e = read_exif_focal(write_jpeg(tmp_path / "b.jpg", sub=sub), W, H)
    assert e.focal_px == pytest.approx(500.0)


def test_orientation_is_recorded_and_the_stored_pixels_are_used(tmp_path):
    """hafpipe decodes the stored pixels (IMREAD_UNCHANGED ignores Orientation):
    K must be that of the stored grid — the centre of the stored image."""
    from hafpipe.io import read_image

    p = write_jpeg(tmp_path / "a.jpg", exif={"Orientation": 6},
                   sub={"FocalLengthIn35mmFilm": 36})
    grey, _ = read_image(p)
    assert grey.shape == (H, W)                      # not rotated to 600×800
    inputs = collect_inputs(p, p)
    assert inputs.image1["exif"]["orientation"] == 6
    K1, _, _, _, how = calibration({"cameras": {"K1": []}}, inputs)
    assert how == "exif"
    np.testing.assert_allclose(K1, [[800, 0, 399.5], [0, 800, 299.5], [0, 0, 1]])


def test_no_exif_is_none_and_png_has_none(tmp_path):
    assert read_exif_focal(write_jpeg(tmp_path / "a.jpg"), W, H) is None
    Image.new("RGB", (W, H)).save(tmp_path / "a.png")
    assert read_exif_focal(tmp_path / "a.png", W, H) is None
    e = read_exif_focal(write_jpeg(tmp_path / "b.jpg", exif={"Make": "X"}), W, H)
    assert e is not None and e.focal_px is None and e.warnings == []


@pytest.mark.parametrize("sub", [
    {"FocalLengthIn35mmFilm": 60000},                                     # implausible
    {"FocalLength": TiffImagePlugin.IFDRational(-5, 1)},                  # negative
    {"FocalLength": "fifty"},                                             # text
    {"FocalLength": TiffImagePlugin.IFDRational(5, 0)},                   # 5/0
    {"FocalLength": TiffImagePlugin.IFDRational(5, 1),
     "FocalPlaneXResolution": TiffImagePlugin.IFDRational(0, 1)},
    {"FocalLength": TiffImagePlugin.IFDRational(5, 1),
     "FocalPlaneXResolution": TiffImagePlugin.IFDRational(1000, 1),
     "FocalPlaneResolutionUnit": 9},
])
def test_garbage_values_are_ignored_with_a_warning(tmp_path, sub):
    e = read_exif_focal(write_jpeg(tmp_path / "a.jpg", sub=sub), W, H)
    assert e.focal_px is None
    assert len(e.warnings) == 1 and "a.jpg" in e.warnings[0] and "ignored" in e.warnings[0]


def test_a_garbage_35mm_tag_falls_back_to_the_next_source(tmp_path):
    sub = {"FocalLengthIn35mmFilm": 60000, "FocalLength": TiffImagePlugin.IFDRational(5, 1),
           "FocalPlaneXResolution": TiffImagePlugin.IFDRational(2540, 1)}
    e = read_exif_focal(write_jpeg(tmp_path / "a.jpg", sub=sub), W, H)
    assert e.focal_px == pytest.approx(500.0) and len(e.warnings) == 1


def test_a_damaged_exif_block_is_no_traceback(tmp_path):
    p = write_jpeg(tmp_path / "a.jpg", sub={"FocalLengthIn35mmFilm": 36})
    raw = bytearray(p.read_bytes())
    i = raw.find(b"Exif\x00\x00")
    raw[i + 6:i + 40] = b"\xff" * 34                 # the TIFF header and IFD0 overwritten
    p.write_bytes(bytes(raw))
    e = read_exif_focal(p, W, H)
    assert e is None or e.focal_px is None


# -- the inputs, the priority of the sources -------------------------------------

def test_focal_options_are_recorded_per_image(tmp_path):
    a = write_jpeg(tmp_path / "a.jpg")
    b = write_jpeg(tmp_path / "b.jpg", size=(400, 300))
    rec = collect_inputs(a, b, focal=("35mm", (36.0,))).focal
    assert rec == {"option": "--focal-35mm", "values": [36.0], "px": [800.0, 400.0]}
    assert collect_inputs(a, b, focal=("px", (700, 710))).focal["px"] == [700.0, 710.0]
    for bad in (("px", (0.0,)), ("px", (1.0, 2.0, 3.0)), ("px", (float("nan"),)),
                ("mm", (5.0,))):
        with pytest.raises(InputError):
            focal_record(bad, [(W, H), (W, H)])


def _inputs(tmp_path, exif1=None, exif2=None, focal=None):
    a = write_jpeg(tmp_path / "a.jpg", sub=exif1)
    b = write_jpeg(tmp_path / "b.jpg", sub=exif2)
    return collect_inputs(a, b, focal=focal)


def test_priority_cameras_config_option_exif(tmp_path):
    K = [[500.0, 0, 400], [0, 500.0, 300], [0, 0, 1]]
    none = {"cameras": {"K1": [], "K2": [], "R": [], "t": []}}
    config = {"cameras": {"K1": K, "K2": [], "R": [], "t": []}}
    both = _inputs(tmp_path, {"FocalLengthIn35mmFilm": 36}, {"FocalLengthIn35mmFilm": 72},
                   focal=("px", (650.0,)))
    assert calibration(config, both)[4] == "config-essential"
    assert calibration(none, both)[4] == "focal option"
    assert calibration(none, both)[0][0, 0] == 650.0
    exif = RunInputs(**{**both.as_dict(), "focal": None})
    K1, K2, R, t, how = calibration(none, exif)
    assert how == "exif" and R is None and (K1[0, 0], K2[0, 0]) == (800.0, 1600.0)
    # one image without an EXIF focal length: uncalibrated (no guess for the other)
    half = _inputs(tmp_path, {"FocalLengthIn35mmFilm": 36}, None)
    assert calibration(none, half) is None


def test_fundamental_records_the_calibration_source_and_reads_older_files(tmp_path):
    eye = np.eye(3)
    kw = dict(F=eye, inliers=np.ones(3, bool), source="magsac", calibrated=True, K1=eye,
              K2=eye, R=eye, t=np.array([1.0, 0, 0]), fingerprint="x")
    f = Fundamental(**kw, calibration_source="exif")
    f.save(tmp_path / "f.npz")
    assert Fundamental.load(tmp_path / "f.npz").calibration_source == "exif"
    assert Fundamental(**kw).calibration_source == "config"          # file without the key
    assert Fundamental(**{**kw, "source": "cameras"}).calibration_source == "cameras"
    assert Fundamental(F=eye, inliers=np.ones(3, bool), source="magsac",
                       calibrated=False).calibration_source is None
    with pytest.raises(InputError):
        Fundamental(**kw, calibration_source="guess")


# -- does the focal length agree with the matches? -------------------------------

def rot(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])}[axis]


def two_view_scene(rng, general=True, f=(800.0, 844.4444), n=500, noise=0.5, outliers=0.1):
    """Three planes seen by two cameras (K with the principal point at the centre).
    ``general``: camera 2 raised and pitched, the optical axes do not meet; else both
    look at one point (a critical configuration for the focal length)."""
    K1, K2 = centred_intrinsics(f[0], W, H), centred_intrinsics(f[1], W, H)
    planes = [(np.array([0.6, -0.16, 0.78]), 9.0), (np.array([-0.8, -0.12, 0.59]), 7.0),
              (np.array([0.0, 0.98, 0.2]), 6.0)]
    planes = [(p / np.linalg.norm(p), d) for p, d in planes]
    if general:
        R, C2 = rot("x", 6) @ rot("y", -14), np.array([3.0, -1.2, 0.8])
    else:   # both axes through (0, 0, 10): camera 2 on a circle about it
        R, C2 = rot("y", 16), np.array([10 * np.sin(np.radians(16)), 0.0,
                                         10 - 10 * np.cos(np.radians(16))])
    t = -R @ C2
    x1s, x2s = [], []
    for nv, d in planes:
        x = rng.uniform([0, 0], [W - 1, H - 1], size=(20 * n, 2))
        ray = np.linalg.solve(K1, np.c_[x, np.ones(len(x))].T).T
        lam = d / (ray @ nv)
        ok = lam > 0      # (visibility is not modelled: points on three planes suffice)
        X2 = (ray * lam[:, None]) @ R.T + t
        p2 = X2 @ K2.T
        p2 = p2[:, :2] / p2[:, 2:]
        ok &= (X2[:, 2] > 0) & np.all((p2 >= 0) & (p2 <= [W - 1, H - 1]), axis=1)
        assert ok.sum() >= n
        x1s.append(x[ok][:n])
        x2s.append(p2[ok][:n])
    x1, x2 = np.vstack(x1s), np.vstack(x2s)
    x1 = x1 + rng.normal(0, noise, x1.shape)
    x2 = x2 + rng.normal(0, noise, x2.shape)
    m = int(outliers * len(x1))
    x1 = np.vstack([x1, rng.uniform([0, 0], [W - 1, H - 1], (m, 2))])
    x2 = np.vstack([x2, rng.uniform([0, 0], [W - 1, H - 1], (m, 2))])
    return dict(K1=K1, K2=K2, R=R, t=t, planes=planes, x1=x1, x2=x2)


def _calibrated(sc, F, scale, source="exif"):
    from hafpipe.geometry.cameras import pose_from_essential
    from hafpipe.stages.fundamental import sampson_distance

    K1, K2 = sc["K1"].copy(), sc["K2"].copy()
    for K in (K1, K2):
        K[0, 0] *= scale
        K[1, 1] *= scale
    pose = pose_from_essential(K1, K2, sc["x1"], sc["x2"])
    return Fundamental(F=F, inliers=sampson_distance(F, sc["x1"], sc["x2"]) < 1.0,
                       source="magsac", calibrated=True, K1=K1, K2=K2, R=pose.R, t=pose.t,
                       calibration_source=source)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_focal_fit_finds_the_focal_length_of_a_general_pair(seed):
    from hafpipe.stages.fundamental import robust_fundamental

    sc = two_view_scene(np.random.default_rng(seed))
    F = robust_fundamental(sc["x1"], sc["x2"], {"method": "magsac", "threshold": 1.0,
                                                "confidence": 0.999, "max_iterations": 10000})
    exact = focal_fit(fundamental_from_pose(sc["K1"], sc["K2"], sc["R"], sc["t"]),
                      sc["K1"], sc["K2"])
    assert exact.determined and exact.scale == pytest.approx(1.0, abs=1e-3)
    assert exact.ratio == pytest.approx(1.0, abs=1e-6)
    fit = focal_fit(F, sc["K1"], sc["K2"])
    assert fit.determined and 1 / 1.25 < fit.scale < 1.25
    assert focal_check(_calibrated(sc, F, 1.0), sc["x1"], sc["x2"]) == []
    for wrong in (2.0, 0.5):
        warnings = focal_check(_calibrated(sc, F, wrong), sc["x1"], sc["x2"])
        assert warnings and "contradicts the matches" in warnings[0] and "EXIF" in warnings[0]
        assert abs(np.log(focal_fit(F, sc["K1"] @ np.diag([wrong, wrong, 1]),
                                    sc["K2"] @ np.diag([wrong, wrong, 1])).scale * wrong)) \
            < np.log(FOCAL_FACTOR)


def test_focal_fit_says_when_the_matches_do_not_determine_it():
    """Optical axes that meet (the bundled sample's set-up): every focal length fits
    F (Sturm 2001); the check says it cannot tell instead of passing a wrong one."""
    sc = two_view_scene(np.random.default_rng(0), general=False)
    F = fundamental_from_pose(sc["K1"], sc["K2"], sc["R"], sc["t"])
    for wrong in (0.5, 1.0, 2.0):
        fit = focal_fit(F, sc["K1"] * [[wrong], [wrong], [1]], sc["K2"] * [[wrong], [wrong], [1]])
        assert not fit.determined


# -- the command line -----------------------------------------------------------

def hafpipe(*args):
    return subprocess.run([sys.executable, "-m", "hafpipe", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def general_pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("pair")
    sc = two_view_scene(np.random.default_rng(3))
    np.savetxt(d / "m.txt", np.hstack([sc["x1"], sc["x2"]]))
    return d, sc


def _run(d, name, f35, *extra):
    """The general pair as two JPEGs with FocalLengthIn35mmFilm = f35 (or none)."""
    imgs = [write_jpeg(d / f"{name}_{i}.jpg", sub={"FocalLengthIn35mmFilm": f} if f else None,
                       pixels=np.full((H, W, 3), 60 + 40 * i, np.uint8))
            for i, f in enumerate(f35)]
    out = d / name
    r = hafpipe("run", *imgs, "--matches", d / "m.txt", "--out", out, "--until", "fundamental",
                "--config", "fast", *extra)
    assert r.returncode == 0, r.stderr
    return json.loads((out / "summary.json").read_text()), r.stderr, out


def test_run_calibrated_from_exif_and_the_wrong_focal_warns(general_pair):
    d, sc = general_pair
    s, err, out = _run(d, "right", (36, 38))     # 800 and 844.4 px: the truth
    assert s["calibration"] == "exif" and s["calibrated"] and s["warnings"] == []
    assert s["focal_check"]["determined"] and 0.8 < s["focal_check"]["scale"] < 1.25
    f = Fundamental.load(out / "fundamental.npz")
    assert f.calibration_source == "exif"
    np.testing.assert_allclose(f.K1, centred_intrinsics(800.0, W, H))
    rot_err = np.degrees(np.arccos(np.clip((np.trace(f.R @ sc["R"].T) - 1) / 2, -1, 1)))
    assert rot_err < 0.5
    assert np.degrees(np.arccos(f.t @ sc["t"] / np.linalg.norm(sc["t"]))) < 2.0
    for name, f35 in (("long", (72, 76)), ("short", (18, 19))):
        s, err, _ = _run(d, name, f35)
        assert s["calibration"] == "exif"
        assert any("contradicts the matches" in w for w in s["warnings"]), s["warnings"]
        assert "contradicts the matches" in err          # and on stderr


def test_run_focal_option_beats_exif_and_no_focal_is_uncalibrated(general_pair):
    d, _ = general_pair
    s, _, _ = _run(d, "option", (72, 76), "--focal-px", "800,844.4444")
    assert s["calibration"] == "focal option" and s["warnings"] == []
    assert s["inputs"]["focal"] == {"option": "--focal-px", "values": [800.0, 844.4444],
                                    "px": [800.0, 844.4444]}
    s, _, _ = _run(d, "none", (None, None))
    assert not s["calibrated"] and s["calibration"] is None and s["focal_check"] is None
    assert s["inputs"]["image1"]["exif"] is None
    s, _, _ = _run(d, "mm", (None, None), "--focal-35mm", "36,38")
    assert s["calibration"] == "focal option" and s["warnings"] == []


def test_run_garbage_exif_is_a_warning_not_an_error(general_pair):
    d, _ = general_pair
    s, err, _ = _run(d, "garbage", (60000, 60000))
    assert not s["calibrated"] and s["calibration"] is None
    assert sum("FocalLengthIn35mmFilm" in w for w in s["warnings"]) == 2
    assert "Traceback" not in err and "FocalLengthIn35mmFilm" in err


def test_bad_focal_options_are_one_line_errors(general_pair):
    d, _ = general_pair
    img = write_jpeg(d / "x.jpg")
    for args in (("--focal-px", "0"), ("--focal-px", "1,2,3"), ("--focal-35mm", "abc"),
                 ("--focal-px", "800", "--focal-35mm", "36")):
        r = hafpipe("run", img, img, "--out", d / "bad", *args)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert not (d / "bad").exists()


def test_normals_of_an_uncalibrated_run_name_the_focal_options(general_pair):
    d, _ = general_pair
    _, _, out = _run(d, "uncal", (None, None), "--until", "estimate")   # (the last --until)
    r = hafpipe("normals", "--out", out, "--config", "fast")
    assert r.returncode == 2 and "--focal-px" in r.stderr and "EXIF" in r.stderr, r.stderr
