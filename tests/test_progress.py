"""Progress: the library's callback protocol (hafpipe.progress) and how the
command line shows it (hafpipe.cli.progress: bars on a terminal, today's
plain lines elsewhere, nothing with -q)."""
from __future__ import annotations

import io
import json
import re

import cv2
import numpy as np
import pytest

from hafpipe.features import asift
from hafpipe.features.match_config import MatchConfig
from hafpipe.progress import counted, step, steps_only


class Recorder:
    """A progress reporter that records its lines and steps."""

    def __init__(self):
        self.lines, self.steps = [], []

    def __call__(self, text):
        self.lines.append(text)

    def step(self, done, total, label, unit=""):
        self.steps.append((label, done, total, unit))

    def of(self, label):
        return [(d, t) for lab, d, t, _ in self.steps if lab == label]


def assert_task(seq, total=None):
    """``seq`` of (done, total): starts at 0, never decreases, ends at its total."""
    assert seq, "no steps"
    dones = [d for d, _ in seq]
    assert dones[0] == 0 and dones == sorted(dones)
    assert seq[-1][0] == seq[-1][1]
    if total is not None:
        assert all(t == total for _, t in seq) and dones[-1] == total


def test_step_and_counted_reach_the_total():
    rec = Recorder()
    assert list(counted(["a", "b", "c"], rec, "items", "item")) == ["a", "b", "c"]
    assert rec.of("items") == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert rec.steps[0][3] == "item"
    inner = steps_only(rec)              # steps passed on, lines dropped
    inner("a line")
    inner.step(1, 3, "items", "item")
    assert rec.lines == [] and rec.steps[-1] == ("items", 1, 3, "item")
    assert steps_only(print) is None and steps_only(None) is None
    rec = Recorder()
    assert list(counted(iter(range(2)), rec, "gen")) == [0, 1]
    assert rec.of("gen") == [(0, None), (1, None), (2, None), (2, 2)]
    # plain callables and None hear of no steps
    lines = []
    step(lines.append, 1, 2, "x")
    step(None, 1, 2, "x")
    assert list(counted([1, 2], lines.append, "x")) == [1, 2] and lines == []


def _grey(path="data_samples/corner_1.png", side=320):
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    return cv2.resize(img, (side, side * img.shape[0] // img.shape[1]),
                      interpolation=cv2.INTER_AREA)


def _one_call(image, cfg):
    """Detection as before per-view progress: one AffineFeature call over every view."""
    tilts, rolls = asift.view_params(cfg.n_tilts, cfg.tilt_step, cfg.roll_step)
    sift = cv2.SIFT.create(nfeatures=int(cfg.n_features),
                           contrastThreshold=float(cfg.contrast_threshold))
    det = cv2.AffineFeature.create(sift, maxTilt=cfg.n_tilts, minTilt=0,
                                   tiltStep=float(cfg.tilt_step),
                                   rotateStepBase=float(cfg.roll_step))
    det.setViewParams(tilts.astype(np.float32).tolist(), rolls.astype(np.float32).tolist())
    return det.detectAndCompute(image, None)


@pytest.mark.parametrize("at_once", [1, 3])
def test_detection_view_by_view_is_bit_for_bit_one_call(monkeypatch, at_once):
    img = _grey()
    cfg = MatchConfig(max_tilt=2.0)
    kps, desc = _one_call(img, cfg)
    monkeypatch.setattr(asift, "_views_at_once", lambda: at_once)
    rec = Recorder()
    f = asift._detect(img, cfg, rec, "detect1")
    n_views = len(f.tilts)
    assert len(f) == len(kps) > 100
    assert np.array_equal(f.view, [k.class_id for k in kps])
    assert np.array_equal(f.size, [k.size for k in kps])
    assert np.array_equal(f.angle, [k.angle for k in kps])
    assert np.array_equal(f.response, [k.response for k in kps])
    xy = np.array([k.pt for k in kps]) - asift.view_offsets(f.tilts, f.rolls)[f.view]
    assert np.array_equal(f.xy, xy) and np.array_equal(f.descriptors, desc)
    assert_task(rec.of("detect1"), n_views)
    assert len(rec.of("detect1")) == 1 + n_views  # a step per view, in order
    assert {u for *_, u in rec.steps} == {"view"}


# --------------------------------------------------------------------------
# The stages and the evaluations report steps to a recording callback
# --------------------------------------------------------------------------
def test_pipeline_stages_report_steps(tmp_path):
    from test_runner import SAMPLES, config, exact_matches

    from hafpipe.pipeline.runner import run_pipeline

    rec = Recorder()
    cfg = config('affine.sources=["delaunay", "asift", "refined"]',
                 'estimate.methods=["dlt", "ha@delaunay", "ha@refined"]')
    run_pipeline(SAMPLES / "corner_1.png", SAMPLES / "corner_2.png", tmp_path / "r", cfg,
                 matches_file=exact_matches(tmp_path / "m.txt"), progress=rec,
                 cameras=(SAMPLES / "corner_1.P", SAMPLES / "corner_2.P"))
    planes = json.loads((tmp_path / "r" / "estimates.json").read_text())["planes"]
    assert len(planes) >= 2
    seg = rec.of("segment")
    assert_task(seg)                            # ends at the planes found (< max_planes)
    assert seg[0][1] == cfg["segment"]["max_planes"] > seg[-1][1] >= len(planes)
    assert_task(rec.of("estimate"), 3 * len(planes))
    n_on_plane = sum(p["n_inliers"] for p in planes)
    refine = rec.of("refine")
    assert_task(refine)
    assert 0 < refine[-1][1] <= n_on_plane
    assert "segment" in rec.lines and "estimate" in rec.lines     # the stage lines


def test_eval_loop_reports_each_sequence(tmp_path):
    from test_eval_adelaide_homogr import _write_adelaide

    from hafpipe.eval import adelaide

    for name, seed in (("one", 1), ("two", 2)):
        _write_adelaide(tmp_path, name, np.random.default_rng(seed), pts=False, png=False)
    rec = Recorder()
    adelaide.evaluate(tmp_path, ["dlt-plain"], adelaide.AdelaideConfig(seeds=1), progress=rec)
    assert_task(rec.of("sequences"), 2)
    assert [line.split(":")[0] for line in rec.lines] == ["one", "two"]


# --------------------------------------------------------------------------
# What the command line shows: bars (forced or on a terminal), lines, nothing
# --------------------------------------------------------------------------
def bar_lines(stderr: str, label: str) -> list[str]:
    """The states of task ``label``'s bar drawn on stderr (tqdm redraws with \\r)."""
    return [s.strip() for s in re.split(r"[\r\n]", stderr) if f"{label}:" in s and "|" in s]


BAR = re.compile(r"100%\|.*\| (\d+)/(\d+) \[\d\d:\d\d<00:00, +[\d.]+(\w+)/s\]")


def finished(stderr: str, label: str):
    """(done, total, unit) of the finished bar of task ``label``, or None."""
    for s in bar_lines(stderr, label):
        m = BAR.search(s)
        if m:
            return int(m.group(1)), int(m.group(2)), m.group(3)
    return None


@pytest.fixture(scope="module")
def small_pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("pair")
    for k in (1, 2):
        cv2.imwrite(str(d / f"{k}.png"), _grey(f"data_samples/corner_{k}.png", 320))
    return d / "1.png", d / "2.png"


def cli(args, env=None):
    from click.testing import CliRunner

    from hafpipe.cli.app import cli as group

    r = CliRunner().invoke(group, args, env=env)
    assert r.exit_code == 0, (r.output, r.exception)
    return r


def test_match_draws_a_bar_per_image_with_total_and_rate(small_pair, tmp_path):
    from hafpipe.config import load_config

    cfg = MatchConfig.from_dict(load_config("fast")["match"])
    n_views = len(asift.view_params(cfg.n_tilts, cfg.tilt_step, cfg.roll_step)[0])
    args = ["match", *map(str, small_pair), "--out", str(tmp_path / "r"), "--config", "fast"]
    r = cli(["--progress", "bar", *args])
    for label in ("detect1", "detect2"):
        assert finished(r.stderr, label) == (n_views, n_views, "view"), r.stderr
    assert "[match] detect1: " in r.stderr and "keypoints" in r.stderr   # the lines too
    # the same through the environment; plain lines when not a terminal (the default here)
    r = cli([*args, "--force"], env={"HAFPIPE_PROGRESS": "bar"})
    assert finished(r.stderr, "detect2") == (n_views, n_views, "view")
    r = cli([*args, "--force"])
    lines = r.stderr.splitlines()
    assert [s.split(":")[0] for s in lines] == ["[match] detect1", "[match] detect2",
                                                "[match] match"], r.stderr
    assert "%|" not in r.stderr and "\r" not in r.stderr
    # -q: nothing, whichever mode
    for mode in ("bar", "plain", "auto"):
        r = cli(["-q", "--progress", mode, *args, "--force"])
        assert r.stderr == "", r.stderr


def test_eval_draws_a_bar_over_the_sequences(tmp_path):
    from test_eval_adelaide_homogr import _write_adelaide

    data = tmp_path / "data"
    for name, seed in (("one", 1), ("two", 2), ("three", 3)):
        _write_adelaide(data, name, np.random.default_rng(seed), pts=False, png=False)
    args = ["eval", "adelaide", str(data), "--out", str(tmp_path / "out"), "--methods",
            "dlt-plain", "--seeds", "1"]
    r = cli(["--progress", "bar", *args])
    assert finished(r.stderr, "sequences") == (3, 3, "seq"), r.stderr
    plain = cli(args).stderr                       # not a terminal: today's lines
    assert sorted(s.split(":")[0] for s in plain.splitlines()) == ["one", "three", "two"]
    assert "%|" not in plain
    assert cli(["-q", "--progress", "bar", *args]).stderr == ""


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_auto_is_a_bar_on_a_terminal_and_lines_elsewhere(monkeypatch):
    from hafpipe.cli import progress as cli_progress

    term = FakeTerminal()
    monkeypatch.setattr(cli_progress.sys, "stderr", term)
    rep = cli_progress.reporter("run")
    assert isinstance(rep, cli_progress.Bars)
    rep("segment")
    for done in range(4):
        rep.step(done, 3, "segment", "plane")
    out = term.getvalue()
    assert "[run] segment\n" in out
    assert finished(out, "segment") == (3, 3, "plane"), out
    assert rep.bars == {}                          # the finished bar is gone
    rep.step(0, 5, "refine", "AC")
    rep.close()
    assert rep.bars == {}
    monkeypatch.setattr(cli_progress.sys, "stderr", io.StringIO())
    rep = cli_progress.reporter("run")
    assert type(rep) is cli_progress.PlainLines


def test_group_help_says_how_progress_shows():
    r = cli(["--help"])
    assert "--progress" in r.output and "HAFPIPE_PROGRESS" in r.output
    assert "terminal" in r.output and "-q" in r.output


def test_bench_draws_a_bar_over_the_draws(tmp_path):
    args = ["bench", "synthetic", "--planes", "3", "--sigmas", "1", "--no-plots",
            "--out", str(tmp_path)]
    r = cli(["--progress", "bar", *args])
    assert finished(r.stderr, "planes") == (3, 3, "plane"), r.stderr
    assert cli(args).stderr == ""                  # not a terminal: as quiet as before
    assert cli(["-q", "--progress", "bar", *args]).stderr == ""
    rec = Recorder()
    from hafpipe.bench import robustness

    robustness.run_benchmark(seeds=2, ratios=(0.5, 0.7), points=100, methods=["HA-RSC"],
                             steps=rec)
    assert_task(rec.of("data sets"), 4)
