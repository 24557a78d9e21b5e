"""The run's page (report.html) and the batch's page: parsed, and opened in a real browser.

The run folders use the exact matches of the bundled sample (as
tests/test_runner.py), so no ASIFT matching is needed; the overlays and the
3D picture are drawn (the render stage's files are what the page shows).
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

from hafpipe.errors import InputError
from hafpipe.pipeline import run_command, run_pipeline

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_runner import config, exact_matches  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
VGG = ROOT.parent / "shared" / "data" / "vgg" / "model_house"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


class Page(HTMLParser):
    """Every src/href, the ids of table rows with their text, the canvas attributes."""

    def __init__(self, text: str):
        super().__init__()
        self.refs, self.rows, self.attrs, self._row, self._depth = [], {}, [], None, 0
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.attrs += [v for v in a.values() if v]
        self.refs += [a[k] for k in ("src", "href") if a.get(k)]
        if tag == "tr" and self._row:           # a row of a table inside a cell (H)
            self._depth += 1
        elif tag == "tr" and a.get("id"):
            self._row, self._depth = a["id"], 0
            self.rows[self._row] = ""

    def handle_endtag(self, tag):
        if tag == "tr" and self._row:
            if self._depth:
                self._depth -= 1
            else:
                self._row = None

    def handle_data(self, data):
        if self._row:
            self.rows[self._row] += data + " "


def local_refs_exist(page: Path) -> list[str]:
    """The src/href of ``page`` that are not data: URIs, each checked to be a
    file relative to the page (the list of those missing is returned)."""
    parsed = Page(page.read_text())
    missing = []
    for ref in parsed.refs:
        if ref.startswith("data:"):
            continue
        assert not re.match(r"^[a-z]+:|^//|^/", ref), f"not a relative link: {ref}"
        if not (page.parent / unquote(ref)).is_file():
            missing.append(ref)
    return missing


def no_external_url(text: str) -> None:
    """No http:, https: or // anywhere on the page (data: URIs aside)."""
    bare = re.sub(r"data:[a-z/+]+;base64,[A-Za-z0-9+/=]+", "", text)
    for bad in ("http:", "https:", "//"):
        assert bad not in bare, (bad, bare[max(0, bare.find(bad) - 80):bare.find(bad) + 80])


@pytest.fixture(scope="module")
def matches_file(tmp_path_factory):
    return exact_matches(tmp_path_factory.mktemp("m") / "m.txt")


def run(out, matches_file, cfg=None, **kw):
    return run_pipeline(SAMPLES / "corner_1.png", SAMPLES / "corner_2.png", out,
                        cfg or config("render.overlays=true", "render.render_3d=true",
                                      "render.export_3d=true"),
                        matches_file=matches_file,
                        cameras=(SAMPLES / "corner_1.P", SAMPLES / "corner_2.P"), **kw)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, matches_file):
    out = tmp_path_factory.mktemp("run") / "r"
    run(out, matches_file)
    return out


@pytest.fixture(scope="module")
def bare_dir(tmp_path_factory, matches_file):
    """A run stopped after the matches: no plane, no picture, uncalibrated page."""
    out = tmp_path_factory.mktemp("bare") / "b"
    run_pipeline(SAMPLES / "corner_1.png", SAMPLES / "corner_2.png", out, config(),
                 matches_file=matches_file, until="match")
    return out


# -- the run's page --------------------------------------------------------------

def test_run_writes_a_page_with_every_plane_and_only_local_files(run_dir):
    page = run_dir / "report.html"
    text = page.read_text()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["n_planes"] == 3
    parsed = Page(text)
    for p in summary["planes"]:
        row = parsed.rows[f"plane-{p['id']}"]
        assert str(p["n_inliers"]) in row
        n = p["normal"]
        assert " ".join(f"{v:+.4f}" for v in n) in row
    # H by every method: one row per (plane, method), every method of the run.
    for p in summary["planes"]:
        for m, rms in p["rms_px"].items():
            assert f"{rms:.3g}" in parsed.rows[f"h-{p['id']}-{m}"], (p["id"], m)
    assert sum(r.startswith("h-") for r in parsed.rows) == \
        sum(len(p["H"]) for p in summary["planes"])
    assert local_refs_exist(page) == []
    no_external_url(text)
    links = [r for r in parsed.refs if not r.startswith("data:")]
    for name in ("planes.png", "normals.png", "matches.png", "uncertainty.png", "scene.png",
                 "scene.ply"):
        assert f"render/{name}" in links
    # Thumbnails embedded: the page alone still shows the pictures.
    assert sum(r.startswith("data:image/jpeg;base64,") for r in parsed.refs) == 5
    # The stage times and the config are on it; the scene data is there.
    for stage in summary["wall_seconds"]:
        assert f"<td>{stage}</td>" in text
    assert "<code>segment.threshold</code>" in text
    scene = json.loads(re.search(r'id="scene-data">(.*?)</script>', text).group(1))
    assert 100 < len(scene["xyz"]) <= 3000 and set(scene["labels"]) == {0, 1, 2}
    assert np.abs(np.array(scene["xyz"])).max() <= 1.0 + 1e-9


def test_uncertainty_shown_when_present_and_dash_otherwise(run_dir, tmp_path):
    out = tmp_path / "u"
    shutil.copytree(run_dir, out)
    s = json.loads((out / "summary.json").read_text())
    rows = Page((out / "report.html").read_text()).rows
    for p in s["planes"]:          # the run's own σ, as the summary has them
        u = p["uncertainty"]
        assert f"{u['normal_sigma_deg']:.3g} °" in rows[f"plane-{p['id']}"]
        assert f"{u['transfer_sigma_px']['median']:.3g} / " in rows[f"plane-{p['id']}"]
    s["planes"][0]["uncertainty"] = {"method": "haf", "normal_sigma_deg": 0.4321,
                                     "transfer_sigma_px": {"median": 0.1234, "max": 0.9876}}
    del s["planes"][1]["uncertainty"]
    s["planes"][2]["uncertainty"] = {"method": "haf", "normal_sigma_deg": None,
                                     "transfer_sigma_px": {"median": 0.5, "max": 0.75}}
    (out / "summary.json").write_text(json.dumps(s))
    run_command("report", config(), out)
    rows = Page((out / "report.html").read_text()).rows
    assert "0.432 °" in rows["plane-0"] and "0.123 / 0.988" in rows["plane-0"]
    assert rows["plane-1"].count("—") >= 3 and " °" not in rows["plane-1"]
    assert "0.5 / 0.75" in rows["plane-2"] and " °" not in rows["plane-2"]


def test_user_text_is_escaped(run_dir, tmp_path):
    out = tmp_path / "x"
    shutil.copytree(run_dir, out)
    s = json.loads((out / "summary.json").read_text())
    evil = '<script>alert("x")</script>&<img src=x onerror=1>'
    s["warnings"] = [evil]
    s["inputs"]["image1"]["path"] = f"/photos/{evil}.png"
    (out / "summary.json").write_text(json.dumps(s))
    run_command("report", config(), out)
    text = (out / "report.html").read_text()
    assert evil not in text and "<img src=x" not in text
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;&amp;" in text
    assert text.count("<script") == 2        # the scene data and the viewer, nothing else
    assert local_refs_exist(out / "report.html") == []


def test_page_of_a_run_without_planes_or_pictures(bare_dir):
    page = bare_dir / "report.html"
    text = page.read_text()
    assert "No plane found" in text and "No pictures" in text and "Uncalibrated" in text
    assert 'id="scene3d"' not in text and "<script>" not in text
    assert local_refs_exist(page) == []
    no_external_url(text)


def test_report_command_needs_the_summary(run_dir, tmp_path):
    out = tmp_path / "nosum"
    shutil.copytree(run_dir, out)
    (out / "summary.json").unlink()
    (out / "report.html").unlink()
    with pytest.raises(InputError, match=r"summary\.json is missing: run `hafpipe summary"):
        run_command("report", config(), out)
    assert not (out / "report.html").exists()


def test_stage_command_rewrites_summary_and_report(run_dir, tmp_path):
    out = tmp_path / "est"
    shutil.copytree(run_dir, out)
    (out / "report.html").write_text("old")
    run_command("estimate", config("render.overlays=true", "render.render_3d=true",
                                   "render.export_3d=true"), out)
    assert "plane-0" in Page((out / "report.html").read_text()).rows


# -- the batch's page ------------------------------------------------------------

def failed_pair(out: Path, name: str, message: str) -> None:
    (out / name).mkdir(parents=True)
    (out / name / "failed.txt").write_text(f"some log line\n{message}\n")


def test_batch_page_of_failed_and_no_plane_pairs(run_dir, bare_dir, tmp_path):
    from hafpipe.eval.batch_report import write_batch_report

    out = tmp_path / "batch"
    out.mkdir()
    shutil.copytree(run_dir, out / "000-001")
    shutil.copytree(bare_dir, out / "001-002")            # a summary without planes
    failed_pair(out, "002-003", "hafpipe: error: only 0 matches <between> the images")
    page = write_batch_report(out)
    assert page == out / "report.html"
    text = page.read_text()
    rows = Page(text).rows
    assert set(rows) == {"pair-000-001", "pair-001-002", "pair-002-003"}
    assert "done" in rows["pair-000-001"] and " 3 " in rows["pair-000-001"]
    assert "no_plane" in rows["pair-001-002"]
    assert "failed" in rows["pair-002-003"] and \
        "hafpipe: error: only 0 matches <between> the images" in rows["pair-002-003"]
    assert "&lt;between&gt;" in text and "some log line" not in text
    assert "000-001/report.html" in Page(text).refs and "002-003/report.html" not in text
    assert local_refs_exist(page) == []
    no_external_url(text)
    assert text.count("<svg") == 2      # planes and seconds per pair (no ground truth here)


def test_batch_page_reads_batch_json_when_present(tmp_path):
    from hafpipe.eval.batch_report import write_batch_report

    out = tmp_path / "b"
    failed_pair(out, "a-b", "hafpipe: error: from the folder")
    (out / "batch.json").write_text(json.dumps({"kind": "hafpipe-batch", "format_version": 1,
        "pairs": [{"name": "a-b", "folder": "a-b", "image1": "a.png", "image2": "b.png",
                   "status": "no_plane", "error": "no plane & none", "seconds": 2.5,
                   "n_planes": 0}]}))
    text = write_batch_report(out).read_text()
    row = Page(text).rows["pair-a-b"]
    assert "no_plane" in row and "no plane & none" in row and "2.5" in row
    assert "from batch.json" in text and "from the folder" not in text
    doc = json.loads((out / "batch.json").read_text())
    (out / "batch.json").write_text(json.dumps({**doc, "complete": False, "n_pairs": 4}))
    assert "batch.json, incomplete: 1 of 4 pairs finished" in write_batch_report(out).read_text()
    (out / "batch.json").write_text('{"kind": "other"}')
    with pytest.raises(InputError, match="not a hafpipe batch record"):
        write_batch_report(out)


def test_batch_report_command_refuses_an_empty_folder(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hafpipe", "batch-report", tmp_path],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no pair folder" in r.stderr and "Traceback" not in r.stderr


def test_makefile_report_rule_writes_the_batch_page(tmp_path):
    from hafpipe.pipeline.makefile import makefile_text

    seq = tmp_path / "seq"
    (seq / "images").mkdir(parents=True)
    for i in range(2):
        shutil.copy(SAMPLES / f"corner_{i + 1}.png", seq / "images" / f"s.{i:03d}.png")
    text = makefile_text(seq, tmp_path / "out", "hafpipe", None)
    rule = text[text.index("\nreport:"):]
    assert rule.splitlines()[2] == f"\t-@$(HAFPIPE) -q batch-report {tmp_path / 'out'}"
    assert f"{tmp_path / 'out' / '000-001'}/report.html: " in text


@pytest.mark.slow
@pytest.mark.skipif(not VGG.is_dir(), reason="../shared/data/vgg is absent")
def test_batch_page_scores_a_vgg_pair_against_its_ground_truth(tmp_path):
    """A Model House pair run as make batch does: the page shows the
    ground-truth planes found and normal errors of the eval-planes rules."""
    from hafpipe.config import load_config
    from hafpipe.eval.batch_report import write_batch_report

    out = tmp_path / "model_house"
    run_pipeline(VGG / "images" / "house.000.pgm", VGG / "images" / "house.001.pgm",
                 out / "000-001", load_config("fast", ["render.render_3d=false",
                                                       "render.export_3d=false"]),
                 cameras=(VGG / "3D" / "house.000.P", VGG / "3D" / "house.001.P"))
    text = write_batch_report(out).read_text()
    row = Page(text).rows["pair-000-001"]
    found, total = map(int, re.search(r"(\d+)/(\d+)", row).groups())
    assert total >= 3 and found >= 2
    errors = [float(e) for e in re.findall(r"P\d ([\d.]+) °", row)]
    assert len(errors) == found and min(errors) < 2.0
    assert "Mean normal error per pair" in text


# -- a real browser ----------------------------------------------------------------

def chromium(*args, timeout=60):
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                           "--window-size=1280,2000", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (apt-get install chromium)")
def test_page_opens_in_chromium_and_its_viewer_draws(run_dir, tmp_path):
    page = run_dir / "report.html"
    n = len(json.loads(re.search(r'id="scene-data">(.*?)</script>',
                                 page.read_text()).group(1))["xyz"])
    dom = chromium("--dump-dom", page.resolve().as_uri()).stdout
    assert f'data-drawn="{n}"' in dom          # the inline script ran and drew every point
    shot = tmp_path / "page.png"
    chromium(f"--screenshot={shot}", page.resolve().as_uri())
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.shape[1] == 1280
    assert img.std() > 20                       # the pictures are drawn, not a blank page


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (apt-get install chromium)")
def test_batch_page_opens_in_chromium(run_dir, tmp_path):
    from hafpipe.eval.batch_report import write_batch_report

    out = tmp_path / "batch"
    shutil.copytree(run_dir, out / "000-001")
    failed_pair(out, "001-002", "hafpipe: error: no plane")
    page = write_batch_report(out)
    dom = chromium("--dump-dom", page.resolve().as_uri()).stdout
    assert 'id="pair-001-002"' in dom and "<svg" in dom


def test_default_render_leaves_the_3d_picture_to_a_request(tmp_path, matches_file):
    """render.render_3d is off by default (docs/bench/speed.md: it costs 3–5 s): the
    page still gets its four pictures, the 3D files and the interactive view."""
    from hafpipe.config import DEFAULTS, load_config

    assert DEFAULTS["render"]["render_3d"] is False
    assert load_config(None, [])["render"]["render_3d"] is False  # configs/default.toml too
    out = tmp_path / "r"
    run(out, matches_file, cfg=load_config("fast", ['affine.sources=["delaunay", "asift"]',
                                                    "render.overlays=true",
                                                    "render.export_3d=true",
                                                    "render.render_3d=false"]))
    files = json.loads((out / "render" / "render.json").read_text())["files"]
    assert "scene.png" not in files and not (out / "render" / "scene.png").exists()
    for name in ("planes.png", "normals.png", "matches.png", "uncertainty.png", "scene.ply"):
        assert name in files
    parsed = Page((out / "report.html").read_text())
    assert sum(r.startswith("data:image/jpeg;base64,") for r in parsed.refs) == 4
    assert 'id="scene3d"' in (out / "report.html").read_text()
    assert local_refs_exist(out / "report.html") == []


def test_render_on_threads_writes_the_same_files_as_on_one(run_dir, tmp_path):
    """The render stage's pictures and scene run as tasks on a pool of
    ``-j`` threads: the files, their bytes and render.json's order are those
    of one thread."""
    from hafpipe import threads as threads_mod

    folders = {}
    try:
        for n in (1, 2):
            out = tmp_path / f"j{n}"
            shutil.copytree(run_dir, out)
            threads_mod.set_threads(n)
            run_command("render", config("render.overlays=true", "render.render_3d=true",
                                         "render.export_3d=true"), out, overwrite=True)
            folders[n] = out / "render"
    finally:
        threads_mod.set_threads(None)
    files = [json.loads((folders[n] / "render.json").read_text())["files"] for n in (1, 2)]
    assert files[0] == files[1]
    assert files[0] == ["matches.png", "planes.png", "uncertainty.png", "normals.png",
                        "scene.ply", "scene.glb", "scene.png"]
    for name in files[0]:
        if name != "scene.png":     # (VTK's picture is not bit-stable between runs)
            assert (folders[1] / name).read_bytes() == (folders[2] / name).read_bytes(), name
