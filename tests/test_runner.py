"""The stage list and the runner: files, skipping, redoing, the summary as a stage.

The runs use exact matches of the bundled sample (points of each true plane
mapped by its true H), so no ASIFT matching is needed and each run takes a
few seconds.
"""
from __future__ import annotations

import json
import logging
import re
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from hafpipe.config import load_config
from hafpipe.errors import InputError
from hafpipe.geometry import apply_homography
from hafpipe.io.results import Estimates, Normals, PointNormals, RenderFiles, ReportPage, Summary
from hafpipe.io.runfiles import AffineSet, Fundamental, MatchSet, Planes, RunInputs
from hafpipe.pipeline import STAGES, Workspace, run_command, run_pipeline, run_stage, stage
from hafpipe.pipeline.chain import FINAL, INPUTS, NAMES, upto

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compare_runs  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
CONTAINERS = {"match": MatchSet, "fundamental": Fundamental, "segment": Planes,
              "affine": AffineSet, "estimate": Estimates, "normals": Normals,
              "render": RenderFiles, "summary": Summary, "report": ReportPage}


# -- the list ------------------------------------------------------------------

def test_stage_list_is_consistent():
    names = [s.name for s in STAGES]
    assert names == ["match", "fundamental", "segment", "affine", "estimate", "normals",
                     "render", "summary", "report"]
    assert NAMES == tuple(names[:-2]) and FINAL == ("summary", "report")
    outputs = [o for s in STAGES for o in s.outputs]
    assert len(outputs) == len(set(outputs))
    for i, s in enumerate(STAGES):
        # A stage reads only what comes before it.
        for r in s.reads + s.reads_if_present:
            assert r == INPUTS or names.index(r) < i, (s.name, r)
        mod = s.module
        assert callable(mod.run) and callable(mod.load)
        assert s.summary
    assert [s.name for s in upto("segment")][-3:] == ["segment", "summary", "report"]
    assert len(upto("segment")) == 5 and upto("summary") == upto("render")[:-2] + upto(None)[-2:]


def test_every_public_function_of_a_stage_has_a_docstring():
    import inspect

    missing = []
    for s in STAGES:
        mod = s.module
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                if not inspect.getdoc(obj):
                    missing.append(f"{mod.__name__}.{name}")
    assert missing == []


def test_every_output_is_documented_in_formats_md():
    formats = (ROOT / "docs" / "formats.md").read_text()
    for s in STAGES:
        for o in s.outputs:
            assert f"| `{o}` |" in formats, o


def test_every_stage_has_a_command_with_its_summary():
    from click.testing import CliRunner

    from hafpipe.cli.app import cli

    for s in STAGES:
        r = CliRunner().invoke(cli, [s.name, "--help"])
        assert r.exit_code == 0, r.output
        assert " ".join(s.summary.split()[:4]) in " ".join(r.output.split()), s.name


def test_workspace_paths_come_from_the_list(tmp_path):
    ws = Workspace(tmp_path)
    assert ws.path("segment") == tmp_path / "planes.npz"
    assert ws.path("inputs") == tmp_path / "inputs.json"
    with pytest.raises(InputError, match="hafpipe segment"):
        ws.require("segment")


# -- runs ------------------------------------------------------------------------

def exact_matches(path: Path, per_plane: int = 250, seed: int = 0) -> Path:
    """x1 y1 x2 y2 rows: random pixels of each true plane and their true images."""
    truth = json.loads((SAMPLES / "truth.json").read_text())
    lab = cv2.imread(str(SAMPLES / "labels_1.png"), cv2.IMREAD_UNCHANGED)
    rng = np.random.default_rng(seed)
    rows = []
    for p in truth["planes"]:
        r, c = np.nonzero(lab == p["id"])
        pick = rng.choice(len(r), per_plane, replace=False)
        x1 = np.stack([c[pick], r[pick]], axis=1).astype(float)
        rows.append(np.hstack([x1, apply_homography(np.array(p["H"]), x1)]))
    np.savetxt(path, np.vstack(rows))
    return path


def config(*overrides):
    return load_config("fast", ["render.render_3d=false", "render.export_3d=false",
                                "render.overlays=false", 'affine.sources=["delaunay", "asift"]',
                                *overrides])


@pytest.fixture(scope="module")
def matches_file(tmp_path_factory):
    return exact_matches(tmp_path_factory.mktemp("m") / "m.txt")


def run(out, matches_file, cfg=None, **kw):
    return run_pipeline(SAMPLES / "corner_1.png", SAMPLES / "corner_2.png", out,
                        cfg or config(), matches_file=matches_file,
                        cameras=(SAMPLES / "corner_1.P", SAMPLES / "corner_2.P"), **kw)


def stage_lines(caplog, word):
    """Stages the runner logged as ``<stage>: <word>``."""
    pat = re.compile(rf"^(\w+): {word}")
    return [m.group(1) for r in caplog.records if (m := pat.match(r.getMessage()))]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, matches_file):
    out = tmp_path_factory.mktemp("run") / "r"
    run(out, matches_file)
    return out


def test_run_writes_every_stage_file_and_summary_and_report_last(run_dir):
    ws = Workspace(run_dir)
    for s in STAGES:
        for o in s.outputs:
            assert (run_dir / o).is_file(), o
        c = CONTAINERS[s.name].load(ws.path(s.name))
        if s.fingerprinted:
            assert isinstance(c.fingerprint, str) and len(c.fingerprint) == 64
    assert PointNormals.load(run_dir / "point_normals.npz").fingerprint == \
        Normals.load(ws.path("normals")).fingerprint
    summary = Summary.load(ws.path("summary"))
    assert summary.n_planes == 3 and summary.calibrated
    assert list(summary.wall_seconds) == list(NAMES)
    assert summary.inputs == RunInputs.load(ws.path("inputs")).as_dict()
    # The summary was written after every stage file.
    last = max((run_dir / o).stat().st_mtime_ns for s in STAGES if s.name not in FINAL
               for o in s.outputs)
    assert ws.path("report").stat().st_mtime_ns >= ws.path("summary").stat().st_mtime_ns >= last


def test_second_run_skips_every_stage_and_force_redoes(run_dir, matches_file, tmp_path, caplog):
    out = tmp_path / "again"
    shutil.copytree(run_dir, out)
    before = {p.name: p.read_bytes() for p in out.glob("*.npz")}
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(out, matches_file)
    assert stage_lines(caplog, "up to date") == list(NAMES)
    assert stage_lines(caplog, "running") == ["summary", "report"]
    assert before == {p.name: p.read_bytes() for p in out.glob("*.npz")}
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(out, matches_file, overwrite=True)
    assert stage_lines(caplog, "running") == [s.name for s in STAGES]
    assert stage_lines(caplog, "up to date") == []
    # Same inputs, same files (timings aside).
    assert compare_runs.cmp(run_dir, out, quiet=True) == []


def test_changed_segment_option_redoes_segment_and_after_only(run_dir, matches_file, tmp_path,
                                                              caplog):
    out = tmp_path / "seg"
    shutil.copytree(run_dir, out)
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(out, matches_file, config("segment.threshold=2.5"))
    assert stage_lines(caplog, "up to date") == ["match", "fundamental"]
    assert stage_lines(caplog, "running") == ["segment", "affine", "estimate", "normals",
                                              "render", "summary", "report"]
    assert Planes.load(out / "planes.npz").fingerprint != \
        Planes.load(run_dir / "planes.npz").fingerprint


def test_stage_command_redoes_one_stage_and_a_later_run_what_follows(run_dir, matches_file,
                                                                     tmp_path, caplog):
    out = tmp_path / "cmd"
    shutil.copytree(run_dir, out)
    cfg = config("segment.max_planes=2")
    run_command("segment", cfg, out)
    assert len(Planes.load(out / "planes.npz")) == 2
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(out, matches_file, cfg)
    assert stage_lines(caplog, "up to date") == ["match", "fundamental", "segment"]
    assert Summary.load(out / "summary.json").n_planes == 2


def test_until_stops_early_but_writes_the_summary(matches_file, tmp_path):
    out = tmp_path / "until"
    path = run(out, matches_file, until="segment")
    s = Summary.load(path)
    assert s.planes == [] and list(s.wall_seconds) == ["match", "fundamental", "segment"]
    assert not (out / "affines.npz").exists()


def test_normals_only_for_calibrated_runs(matches_file, tmp_path, caplog):
    out = tmp_path / "uncal"
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run_pipeline(SAMPLES / "corner_1.png", SAMPLES / "corner_2.png", out, config(),
                     matches_file=matches_file)
    assert not (out / "normals.json").exists()
    assert any("normals: skipped (uncalibrated" in r.getMessage() for r in caplog.records)
    assert not Summary.load(out / "summary.json").calibrated
    with pytest.raises(InputError, match="calibrated cameras"):
        run_stage("normals", config(), Workspace(out))


def test_failing_stage_keeps_its_previous_file(run_dir, tmp_path):
    out = tmp_path / "fail"
    shutil.copytree(run_dir, out)
    before = (out / "planes.npz").read_bytes()
    cfg = config()
    cfg["segment"]["method"] = "nope"    # past load_config's checks: the stage's own error
    with pytest.raises(InputError, match="unknown method 'nope'"):
        run_stage(stage("segment"), cfg, Workspace(out), overwrite=True)
    assert (out / "planes.npz").read_bytes() == before


# -- the commands ------------------------------------------------------------------

def test_stage_commands_come_from_the_list():
    from hafpipe.cli import stages as cli_stages

    assert list(cli_stages.STAGE_COMMANDS) == [s.name for s in STAGES]
    for s in STAGES:
        assert getattr(cli_stages, f"{s.name}_cmd") is cli_stages.STAGE_COMMANDS[s.name]


def test_a_stage_without_an_example_still_has_a_help(monkeypatch):
    from click.testing import CliRunner

    from hafpipe.cli import stages as cli_stages
    from hafpipe.cli.app import cli

    monkeypatch.delitem(cli_stages.EXAMPLES, "render")
    r = CliRunner().invoke(cli, ["render", "--help"])
    assert r.exit_code == 0, r.output
    assert "Example" not in r.output and "Overlay PNGs" in r.output


def test_summary_command_help_and_options():
    from click.testing import CliRunner

    from hafpipe.cli.app import cli

    r = CliRunner().invoke(cli, ["summary", "--help"])
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "--force" not in text
    assert "Reads the earlier stages' files in the run folder DIR" in text
    assert "hafpipe summary --out out/corner" in text


def test_summary_command_keeps_the_run_config(run_dir, tmp_path):
    out = tmp_path / "sum"
    shutil.copytree(run_dir, out)
    before = (out / "config.resolved.json").read_bytes()
    run_command("summary", load_config(None), out)     # not the run's config
    assert (out / "config.resolved.json").read_bytes() == before
    assert Summary.load(out / "summary.json").n_planes == 3


def test_summary_command_on_a_folder_that_is_no_run(tmp_path):
    from hafpipe.cli.app import main

    missing = tmp_path / "nope"
    with pytest.raises(InputError, match="not a run folder"):
        run_command("summary", config(), missing)
    assert not missing.exists()
    with pytest.raises(SystemExit) as exc:
        main(["summary", "--out", str(missing)])
    assert exc.value.code == 2 and not missing.exists()


def test_progress_of_long_stages_unless_quiet(run_dir, tmp_path):
    from click.testing import CliRunner

    from hafpipe.cli.app import cli

    out = tmp_path / "prog"
    shutil.copytree(run_dir, out)
    args = ["segment", "--out", str(out), "--config", "fast", "--force"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert "[segment] " in r.stderr
    r = CliRunner().invoke(cli, ["-q", *args])
    assert r.exit_code == 0 and "[segment]" not in r.stderr


def test_format_version_comes_from_the_containers():
    import hafpipe.io

    for s in STAGES:
        assert len(s.containers) == len(s.outputs), s.name
        assert s.format_version == max(getattr(hafpipe.io, c).FORMAT_VERSION
                                       for c in s.containers)
        for c, o in zip(s.containers, s.outputs):
            kind = getattr(hafpipe.io, c).KIND
            assert kind.startswith("hafpipe."), (s.name, c)


# -- the estimate stage: one PlaneInput with everything a method needs -------------

@pytest.fixture
def probe():
    """A registered method that records what its PlaneInput held."""
    from hafpipe.methods import Method, PlaneResult, register, unregister

    seen = []

    def estimate(inp, section):
        seen.append(inp)
        return PlaneResult(np.eye(3), np.ones(inp.n, bool))

    def add(name, needs):
        register(Method(name, "a probe", estimate, needs=frozenset(needs)))
        names.append(name)

    names = []
    yield add, seen
    for n in names:
        unregister(n)


def test_estimate_gives_acs_and_calibration_and_images(run_dir, tmp_path, probe):
    add, seen = probe
    add("probe-all", {"points", "acs", "calibration", "images"})
    out = tmp_path / "est"
    shutil.copytree(run_dir, out)
    run_stage("estimate", config('estimate.methods=["probe-all@delaunay"]'), Workspace(out))
    assert seen and all(i.A is not None and i.calibration is not None and i.images is not None
                        for i in seen)
    est = Estimates.load(out / "estimates.json")
    assert all(p["methods"]["probe-all@delaunay"]["affine_source"] == "delaunay" for p in est.planes)


def test_estimate_images_only_method_on_an_uncalibrated_run(matches_file, tmp_path, probe):
    add, seen = probe
    add("probe-img", {"points", "images"})
    out = tmp_path / "uncal"
    run_pipeline(SAMPLES / "corner_1.png", SAMPLES / "corner_2.png", out, config(),
                 matches_file=matches_file, until="affine")
    run_stage("estimate", config('estimate.methods=["probe-img"]'), Workspace(out))
    assert seen and all(i.images is not None and i.calibration is None and i.A is None
                        for i in seen)
    grey = cv2.imread(str(SAMPLES / "corner_1.png"), cv2.IMREAD_GRAYSCALE)
    assert seen[0].images[0].shape == grey.shape


def test_estimate_keys_by_canonical_spec_and_rejects_repeats(run_dir, tmp_path):
    out = tmp_path / "keys"
    shutil.copytree(run_dir, out)
    run_stage("estimate", config('estimate.methods=[" dlt", "ha @ delaunay"]'), Workspace(out))
    est = Estimates.load(out / "estimates.json")
    assert all(list(p["methods"]) == ["dlt", "ha@delaunay"] for p in est.planes)
    with pytest.raises(InputError, match=r"estimate\.methods: 'rhe-ncc' repeats 'rhe'"):
        run_stage("estimate", config('estimate.methods=["rhe", "rhe-ncc"]'), Workspace(out),
                  overwrite=True)
