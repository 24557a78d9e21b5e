"""A run folder never holds a stale, mixed or corrupt result, and nothing is lost.

One writer per folder (the lock), stages that check what they read
(fingerprint chains, configurations, checksums), failed runs that change
nothing, left-over temporary files removed, missing outputs rebuilt, and
fingerprints by content (no needless work). The runs use the exact matches
of the bundled sample (``--matches``: no ASIFT) except where a real matching
run is the point (a run to kill, or to hold the lock with).
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hafpipe.errors import InputError
from hafpipe.io.results import Estimates, Summary
from hafpipe.io.runfiles import Planes
from hafpipe.pipeline import STAGES, Workspace, run_command, run_pipeline
from hafpipe.pipeline.chain import NAMES
from hafpipe.pipeline.lock import LOCK_FILE
from hafpipe.pipeline.state import problem

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compare_runs  # noqa: E402
from test_runner import config, exact_matches, stage_lines  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
CAMERAS = (SAMPLES / "corner_1.P", SAMPLES / "corner_2.P")


@pytest.fixture(scope="module")
def matches_file(tmp_path_factory):
    return exact_matches(tmp_path_factory.mktemp("m") / "m.txt")


def run(out, matches_file, cfg=None, images=None, cameras=CAMERAS, **kw):
    images = images or (SAMPLES / "corner_1.png", SAMPLES / "corner_2.png")
    return run_pipeline(*images, out, cfg or config(), matches_file=matches_file,
                        cameras=cameras, **kw)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, matches_file):
    out = tmp_path_factory.mktemp("run") / "r"
    run(out, matches_file)
    return out


@pytest.fixture
def copy(run_dir, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(run_dir, out)
    return out


def snapshot(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def hafpipe(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "hafpipe", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)}, **kw)


def wait_for_lock(folder: Path, proc, timeout=60.0) -> dict:
    """The holder info once ``proc`` holds ``folder``'s lock."""
    lock = folder / LOCK_FILE
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if lock.is_file() and lock.read_text().strip():
            return json.loads(lock.read_text())
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError("the first writer never took the lock")


def assert_consistent(folder: Path):
    """Every stage file usable (intact, one chain) and the summary's config
    the one config.resolved.json records."""
    ws = Workspace(folder)
    for s in STAGES:
        if s.fingerprinted and ws.exists(s.name):
            assert problem(ws, s.name) is None, s.name
    saved = json.loads((folder / "config.resolved.json").read_text())["config"]
    assert Summary.load(folder / "summary.json").config == saved
    return saved


# -- one writer per run folder ------------------------------------------------------

HOLD = """
import sys
from hafpipe.pipeline.lock import hold
with hold(sys.argv[1], command="hafpipe run a.png b.png --out D"):
    print("held", flush=True)
    sys.stdin.readline()
"""
"""A writer holding the folder until told to stop (a real process; the lock
as ``hafpipe run`` takes it), so that the refusal is tested without a race."""


def test_a_second_writer_is_refused_at_once_or_waits(run_dir, matches_file, tmp_path):
    out = tmp_path / "busy"
    shutil.copytree(run_dir, out)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "held"
        planted = out / ".hafpipe-tmp-planes.npz-live"   # the holder's temporary file
        planted.write_bytes(b"partial")
        before = snapshot(out)
        # Refused while the holder holds on (it would hang if it waited).
        p = hafpipe("segment", "--out", out, "--config", "fast", "--set",
                    "segment.threshold=2.5")
        _, err = p.communicate(timeout=60)
        assert p.returncode == 4, err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert f"is in use by pid {holder.pid}" in err
        assert "`hafpipe run a.png b.png --out D`" in err and "since " in err
        assert "--wait" in err
        p = hafpipe("summary", "--out", out)         # the summary takes the lock too
        _, err = p.communicate(timeout=60)
        assert p.returncode == 4 and f"is in use by pid {holder.pid}" in err, err
        assert snapshot(out) == before              # nothing touched, the live temp file kept
        planted.unlink()
        # --wait: the next writer waits for the holder, then runs.
        log = tmp_path / "waiting.txt"
        with open(log, "w") as errfile:
            p = subprocess.Popen(
                [sys.executable, "-m", "hafpipe", "run", str(SAMPLES / "corner_1.png"),
                 str(SAMPLES / "corner_2.png"), "--matches", str(matches_file), "--cameras",
                 *map(str, CAMERAS), "--out", str(out), "--config", "fast",
                 "--set", "render.render_3d=false", "--wait", "120"],
                stdout=subprocess.DEVNULL, stderr=errfile,
                env={**os.environ, "PYTHONPATH": str(ROOT)})
            t0 = time.monotonic()
            while "waiting up to 120 s" not in log.read_text():
                assert p.poll() is None and time.monotonic() - t0 < 60, log.read_text()
                time.sleep(0.05)
            assert f"is in use by pid {holder.pid}" in log.read_text()
            holder.communicate("\n", timeout=10)
            assert p.wait(timeout=120) == 0, log.read_text()
    finally:
        if holder.poll() is None:
            holder.kill()
    saved = assert_consistent(out)
    assert saved["match"]["max_tilt"] == 2.0 and not saved["render"]["render_3d"]
    assert (out / LOCK_FILE).read_text() == ""


@pytest.mark.slow
def test_two_real_runs_on_one_folder(samples_copy, tmp_path):
    """A matching run holds the folder; a run with another config is refused
    (exit 4) and the folder ends with the first run's results only."""
    out = tmp_path / "two"
    a = hafpipe("run", samples_copy / "corner_1.png", samples_copy / "corner_2.png",
                "--out", out, "--config", "fast", "--set", "render.render_3d=false",
                "--set", "render.export_3d=false")
    info = wait_for_lock(out, a)
    assert info["pid"] == a.pid and info["command"].startswith("hafpipe run ")
    b = hafpipe("run", samples_copy / "corner_1.png", samples_copy / "corner_2.png",
                "--out", out, "--config", "fast", "--set", "segment.threshold=2.5")
    _, err_b = b.communicate(timeout=60)
    _, err_a = a.communicate(timeout=300)
    assert a.returncode == 0, err_a
    assert b.returncode == 4 and f"in use by pid {a.pid}" in err_b, err_b
    saved = assert_consistent(out)
    assert saved["segment"]["threshold"] == 3.0


@pytest.fixture(scope="module")
def samples_copy(tmp_path_factory):
    d = tmp_path_factory.mktemp("samples")
    for name in ("corner_1.png", "corner_2.png", "corner_1.P", "corner_2.P"):
        shutil.copy(SAMPLES / name, d / name)
    return d


def test_killed_run_leaves_no_lock_and_its_temp_files_go(samples_copy, matches_file, tmp_path):
    out = tmp_path / "killed"
    a = hafpipe("run", samples_copy / "corner_1.png", samples_copy / "corner_2.png",
                "--out", out, "--config", "fast")
    wait_for_lock(out, a)
    time.sleep(0.5)
    a.send_signal(signal.SIGKILL)
    a.communicate(timeout=30)
    assert (out / LOCK_FILE).read_text().strip()   # the killed holder's record is left…
    # … with the temporary files of its interrupted writes.
    (out / "render").mkdir(exist_ok=True)
    tmp = [out / ".hafpipe-tmp-matches.npz-k1x2", out / "render" / ".hafpipe-tmp-planes.png-9z"]
    for t in tmp:
        t.write_bytes(os.urandom(1000))
    b = hafpipe("-v", "run", samples_copy / "corner_1.png", samples_copy / "corner_2.png",
                "--matches", matches_file, "--out", out, "--config", "fast",
                "--set", "render.render_3d=false")
    _, err = b.communicate(timeout=120)
    assert b.returncode == 0, err                  # the stale lock file did not block it
    assert "removed 2 temporary file(s)" in err
    assert not any(t.exists() for t in tmp)
    assert not list(out.rglob(".hafpipe-tmp-*"))
    assert_consistent(out)


# -- each stage checks what it reads ------------------------------------------------

def test_stage_command_refuses_an_upstream_file_of_another_chain(copy):
    cfg = config("segment.threshold=2.5")
    run_command("segment", cfg, copy)
    # Before: estimate read the affines.npz of the old planes without a word.
    with pytest.raises(InputError, match=r"hafpipe estimate needs affines\.npz, but affines\.npz "
                                         r"was made from another planes\.npz: run `hafpipe affine"):
        run_command("estimate", cfg, copy)
    # With the options segment ran with missing, the message names them.
    with pytest.raises(InputError, match=r"planes\.npz was made with segment\.threshold = 2\.5 "
                                         r"\(this command: 3\.0\)"):
        run_command("affine", config(), copy)
    run_command("affine", cfg, copy)
    run_command("estimate", cfg, copy)
    planes = Planes.load(copy / "planes.npz")
    est = Estimates.load(copy / "estimates.json")
    for rec in est.planes:
        assert set(rec["inliers"]) <= set(planes.members(rec["id"]).tolist())


def test_summary_never_mixes_runs_nor_rewrites_the_config(copy, caplog):
    run_command("segment", config("segment.threshold=2.5", "segment.max_planes=2"), copy)
    before = (copy / "config.resolved.json").read_bytes()
    with caplog.at_level(logging.WARNING, logger="hafpipe"):
        run_command("summary", config("segment.threshold=9"), copy)   # not the run's config
    assert (copy / "config.resolved.json").read_bytes() == before
    s = Summary.load(copy / "summary.json")
    # The old estimates were made from the old planes: not reported.
    assert s.planes == [] and "estimate" not in s.stage_seconds
    assert "estimates.json not used: estimates.json was made from another planes.npz" \
        in caplog.text
    assert s.config["segment"]["threshold"] == 2.5 and s.config["segment"]["max_planes"] == 2
    assert s.config == json.loads(before)["config"]


def test_summary_refuses_a_required_file_of_another_run(copy, matches_file, tmp_path, capsys,
                                                       caplog):
    from hafpipe.cli.app import main

    other = tmp_path / "other"
    shutil.copytree(copy, other)
    run_command("match", config(), other, overwrite=True, inputs={
        "image1": SAMPLES / "corner_1.png", "image2": SAMPLES / "corner_2.png",
        "cameras": CAMERAS, "matches_file": matches_file})
    run_command("fundamental", config("fundamental.threshold=0.5"), other)
    run_command("segment", config("fundamental.threshold=0.5", "segment.max_planes=2"), other)
    # F and planes of another run: left out, with a warning.
    for name in ("fundamental.npz", "planes.npz"):
        shutil.copy(other / name, copy / name)
    with caplog.at_level(logging.WARNING, logger="hafpipe"):
        run_command("summary", config(), copy)
    s = Summary.load(copy / "summary.json")
    assert s.planes == [] and s.fundamental is None
    assert "summary: fundamental.npz not used: fundamental.npz was changed since" in caplog.text
    assert "summary: planes.npz not used: planes.npz was changed since" in caplog.text
    # Matches of another run: refused, naming the command.
    shutil.copy(other / "matches.npz", copy / "matches.npz")
    before = snapshot(copy)
    with pytest.raises(SystemExit) as exc:
        main(["summary", "--out", str(copy)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "matches.npz was changed since it was written" in err
    assert "run `hafpipe match IMAGE1 IMAGE2 [--cameras P1 P2 | --focal-px F] [--matches FILE] --out" in err
    assert snapshot(copy) == before


def test_until_match_or_fundamental_still_writes_the_summary(matches_file, tmp_path):
    out = tmp_path / "early"
    # Before: "planes.npz is missing" (exit 2) after the stages had run.
    s = Summary.load(run(out, matches_file, until="match"))
    assert s.fundamental is None and not s.calibrated and s.n_matches == 750
    s = Summary.load(run(out, matches_file, until="fundamental"))
    assert s.n_planes == 0 and s.planes == [] and "segment" not in s.stage_seconds
    assert s.calibrated and s.fundamental["source"] == "cameras"


def test_stage_command_on_a_folder_that_is_no_run(tmp_path):
    missing = tmp_path / "nope"
    with pytest.raises(InputError, match="not a run folder"):
        run_command("segment", config(), missing)
    assert not missing.exists()


# -- content checksums --------------------------------------------------------------

def flip_byte(path: Path, at: int = -200):
    data = bytearray(path.read_bytes())
    data[at] ^= 0x01
    path.write_bytes(bytes(data))


def test_flipped_byte_is_redone_by_the_next_run(run_dir, copy, matches_file, caplog):
    flip_byte(copy / "planes.npz")
    # A stage reading it refuses, naming the command (before: a zip CRC traceback).
    with pytest.raises(InputError, match=r"planes\.npz was changed since it was written "
                                         r"\(sha256 differs\): run `hafpipe segment --out"):
        run_command("affine", config(), copy, overwrite=True)
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(copy, matches_file)
    assert "segment: planes.npz was changed since it was written (sha256 differs): redoing it" \
        in caplog.text
    assert stage_lines(caplog, "running") == ["segment", "summary", "report"]   # no more
    assert compare_runs.cmp(run_dir, copy, quiet=True) == []


def test_segment_command_redoes_its_own_corrupt_file(run_dir, copy):
    flip_byte(copy / "planes.npz")
    run_command("segment", config(), copy)
    assert (copy / "planes.npz").read_bytes() != b"" and \
        problem(Workspace(copy), "segment") is None
    assert np.array_equal(Planes.load(copy / "planes.npz").labels,
                          Planes.load(run_dir / "planes.npz").labels)


def test_edited_H_is_not_reported_and_is_redone(run_dir, copy, matches_file):
    est = json.loads((copy / "estimates.json").read_text())
    true_H = est["planes"][0]["methods"]["opencv"]["H"]
    est["planes"][0]["methods"]["opencv"]["H"] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    (copy / "estimates.json").write_text(json.dumps(est))
    run_command("summary", config(), copy)
    assert all(p["H"].get("opencv") != [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
               for p in Summary.load(copy / "summary.json").planes)
    run(copy, matches_file)
    assert Summary.load(copy / "summary.json").planes[0]["H"]["opencv"] == true_H


def test_missing_picture_is_redrawn(matches_file, tmp_path):
    out = tmp_path / "pics"
    cfg = config("render.overlays=true")
    run(out, matches_file, cfg)
    before = (out / "render" / "planes.png").read_bytes()
    (out / "render" / "planes.png").unlink()
    run(out, matches_file, cfg)
    assert (out / "render" / "planes.png").read_bytes() == before


# -- a failed run changes nothing ----------------------------------------------------

def test_failed_run_changes_nothing(copy, matches_file, tmp_path):
    import cv2

    from hafpipe.cli.app import main

    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((1, 1), np.uint8))
    before = snapshot(copy)
    bad_matches = tmp_path / "bad.txt"
    bad_matches.write_text("1 2 3 4\n5 6 seven 8\n")
    for args in ([str(tiny), str(SAMPLES / "corner_2.png")],
                 [str(SAMPLES / "corner_1.png"), str(SAMPLES / "corner_2.png"),
                  "--matches", str(bad_matches)],
                 [str(SAMPLES / "corner_1.png"), str(SAMPLES / "corner_2.png"),
                  "--set", "estimate.confidence=1.0"]):
        with pytest.raises(SystemExit) as exc:
            main(["run", *args, "--out", str(copy)])
        assert exc.value.code == 2
        assert snapshot(copy) == before
    run_command("summary", config(), copy)
    s = Summary.load(copy / "summary.json")
    assert s.n_planes == 3 and s.inputs["image1"]["path"].endswith("corner_1.png")


@pytest.mark.parametrize("api", ["run_pipeline", "run_command"])
def test_hand_built_config_is_validated_before_any_write(matches_file, tmp_path, api):
    cfg = config()
    cfg["estimate"]["confidence"] = 1.0
    out = tmp_path / "never"
    with pytest.raises(InputError, match=r"estimate\.confidence = 1\.0"):
        if api == "run_pipeline":
            run(out, matches_file, cfg)
        else:
            run_command("match", cfg, out, inputs={
                "image1": SAMPLES / "corner_1.png", "image2": SAMPLES / "corner_2.png",
                "cameras": None, "matches_file": matches_file})
    assert not out.exists()


# -- no needless work -------------------------------------------------------------------

def test_new_cameras_redo_fundamental_not_match(copy, matches_file, tmp_path, caplog):
    P2 = np.loadtxt(SAMPLES / "corner_2.P")
    np.savetxt(tmp_path / "scaled_2.P", 2.0 * P2)     # the same camera, another matrix
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(copy, matches_file, cameras=(CAMERAS[0], tmp_path / "scaled_2.P"))
    assert stage_lines(caplog, "up to date")[:1] == ["match"]
    assert "fundamental" in stage_lines(caplog, "running")


def test_moved_images_and_cameras_redo_nothing(copy, matches_file, tmp_path, caplog):
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    for name in ("corner_1.png", "corner_2.png", "corner_1.P", "corner_2.P"):
        shutil.copy(SAMPLES / name, moved / f"renamed_{name}")
    shutil.copy(matches_file, moved / "m.txt")
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(copy, moved / "m.txt",
            images=(moved / "renamed_corner_1.png", moved / "renamed_corner_2.png"),
            cameras=(moved / "renamed_corner_1.P", moved / "renamed_corner_2.P"))
    assert stage_lines(caplog, "up to date") == list(NAMES)
    assert stage_lines(caplog, "running") == ["summary", "report"]
    s = Summary.load(copy / "summary.json")
    assert s.inputs["image1"]["path"] == str((moved / "renamed_corner_1.png").resolve())


def test_stage_command_refuses_a_changed_image(matches_file, tmp_path):
    pics = tmp_path / "pics"
    pics.mkdir()
    for name in ("corner_1.png", "corner_2.png"):
        shutil.copy(SAMPLES / name, pics / name)
    out = tmp_path / "img"
    cfg = config("render.overlays=true")
    run(out, matches_file, cfg, images=(pics / "corner_1.png", pics / "corner_2.png"))
    shutil.copy(SAMPLES / "corner_2.png", pics / "corner_1.png")   # another picture, same name
    with pytest.raises(InputError, match=r"hafpipe render reads .*corner_1\.png, which was "
                                         r"changed since inputs\.json recorded it"):
        run_command("render", cfg, out, overwrite=True)


def test_uncalibrated_rerun_does_not_report_the_old_normals(copy, matches_file, caplog):
    """Cameras dropped: normals.json (of the calibrated run) stays on disk but
    is another chain's — neither drawn nor reported (before: both)."""
    with caplog.at_level(logging.WARNING, logger="hafpipe"):
        run(copy, matches_file, cameras=None)
    s = Summary.load(copy / "summary.json")
    assert not s.calibrated and s.n_planes == 3
    assert all("normal" not in p for p in s.planes) and "normals" not in s.stage_seconds
    assert "render: normals.json not used: normals.json was made from another " \
           "fundamental.npz" in caplog.text
    ws = Workspace(copy)
    assert problem(ws, "normals") is not None      # kept on disk, as another chain's
    assert all(problem(ws, n) is None for n in NAMES if n != "normals")


def test_corrupt_manifest_redoes_every_stage(copy, matches_file, caplog):
    (copy / ".hafpipe-manifest.json").write_text("{ not json")
    with caplog.at_level(logging.INFO, logger="hafpipe"):
        run(copy, matches_file)
    assert "every stage will be redone" in caplog.text
    assert stage_lines(caplog, "running") == [s.name for s in STAGES]
    assert_consistent(copy)


def test_lock_holder_description():
    from hafpipe.pipeline.lock import command_line, describe

    assert command_line(["/x/hafpipe/__main__.py", "run", "a b.png"]) == "hafpipe run 'a b.png'"
    assert command_line(["/usr/bin/hafpipe", "summary"]) == "hafpipe summary"
    assert describe({"pid": 7, "host": "h", "command": "hafpipe run", "since": "T"}) == \
        "pid 7 on h (`hafpipe run`, since T)"
    assert describe(None) == "another hafpipe process"
