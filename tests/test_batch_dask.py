"""hafpipe batch: pair lists, batch.json, serial vs a dask LocalCluster, a killed worker.

The pairs are the bundled corner sample (640×480, 1.P files) with a cheap
preset (ASIFT without tilts, two estimators, no pictures): about a second a
pair. A textureless grey view gives a pair without a common plane.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from compare_runs import cmp

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"

#: A cheap preset: one simulated view, two estimators, no pictures.
TINY = """\
[match]
max_tilt = 1.0
[estimate]
methods = ["opencv", "ha"]
[render]
overlays = false
export_3d = false
render_3d = false
"""

#: Every stage file of a calibrated run of the tiny preset.
STAGE_FILES = ("inputs.json", "matches.npz", "fundamental.npz", "planes.npz", "affines.npz",
               "estimates.json", "normals.json", "point_normals.npz", "render/render.json",
               "summary.json", "report.html", "config.resolved.json", ".hafpipe-manifest.json")


def hafpipe(*args, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "HAFPIPE_PROGRESS": "plain",
           "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    return subprocess.Popen([sys.executable, "-m", "hafpipe", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env, **kw)


def run_cli(*args, timeout=300):
    p = hafpipe(*args)
    out, err = p.communicate(timeout=timeout)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A folder with the corner views, a grey view, the tiny preset and a
    pair list: two good pairs and one without a common plane."""
    d = tmp_path_factory.mktemp("batchdata")
    for j in (1, 2):
        shutil.copy(SAMPLES / f"corner_{j}.png", d / f"corner_{j}.png")
        shutil.copy(SAMPLES / f"corner_{j}.P", d / f"corner_{j}.P")
    cv2.imwrite(str(d / "grey.png"), np.full((480, 640), 128, np.uint8))
    (d / "tiny.toml").write_text(TINY)
    (d / "pairs.txt").write_text(
        "# two views of the corner, both ways, and a pair without a common plane\n"
        "corner_1.png corner_2.png corner_1.P corner_2.P\n"
        "corner_2.png corner_1.png corner_2.P corner_1.P   # the other way\n"
        "\n"
        "grey.png corner_2.png name=grey\n")
    return d


def tiny_cfg(data):
    from hafpipe.config import load_config

    return load_config(str(data / "tiny.toml"))


@pytest.fixture(scope="module")
def serial(data, tmp_path_factory):
    """The serial batch of the pair list (in this process)."""
    from hafpipe.pipeline.batch import batch_pairs, run_batch

    out = tmp_path_factory.mktemp("serial")
    result = run_batch(batch_pairs(data / "pairs.txt"), out, tiny_cfg(data))
    return out, result


def same_outputs(a: Path, b: Path, pair: str):
    """The run folders ``a/pair`` and ``b/pair`` hold the same files, byte for
    byte apart from the stages' timing fields (compare_runs: ``seconds``,
    ``stage_seconds``, ``wall_seconds``, and the manifest's checksums that
    cover them): they measure the machine, not the result."""
    for f in STAGE_FILES:
        assert (a / pair / f).is_file(), f"{pair}/{f} missing"
    problems = cmp(a / pair, b / pair, quiet=True)
    assert problems == [], problems


def rows_without_time(path: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"}
            for r in json.loads(path.read_text())["pairs"]]


# --------------------------------------------------------------------------- the pair list

def write(tmp_path, text, name="pairs.txt"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture
def listdir(tmp_path):
    (tmp_path / "img").mkdir()
    for j in (1, 2):
        shutil.copy(SAMPLES / f"corner_{j}.png", tmp_path / "img" / f"IMG {j}.png")
        shutil.copy(SAMPLES / f"corner_{j}.P", tmp_path / "img" / f"c{j}.P")
    return tmp_path


def test_pair_list_paths_relative_to_the_list_quotes_comments_names(listdir, tmp_path):
    from hafpipe.io.pairlist import read_pair_list

    sub = listdir / "lists"
    sub.mkdir()
    p = write(sub, "# comment line\n\n"
                   "'../img/IMG 1.png' \"../img/IMG 2.png\"   # trailing comment\n"
                   f"{listdir}/img/IMG\\ 2.png ../img/IMG\\ 1.png ../img/c2.P ../img/c1.P name=back\n")
    a, b = read_pair_list(p)
    assert (a.name, a.line, a.cameras) == ("IMG_1-IMG_2", 3, None)
    assert a.image1 == (listdir / "img" / "IMG 1.png").resolve()
    assert (b.name, b.line) == ("back", 4)
    assert b.cameras == ((listdir / "img" / "c2.P").resolve(), (listdir / "img" / "c1.P").resolve())


@pytest.mark.parametrize("line, words", [
    ("img/IMG\\ 1.png", ["pairs.txt:2:", "expected IMAGE1 IMAGE2 [P1 P2] [name=NAME], got 1 path"]),
    ("img/IMG\\ 1.png img/IMG\\ 2.png img/c1.P", ["pairs.txt:2:", "got 3 paths"]),
    ("img/IMG\\ 1.png img/none.png", ["pairs.txt:2:", "no such image:", "none.png"]),
    ("img/IMG\\ 1.png img/IMG\\ 2.png img/c1.P img/c9.P", ["pairs.txt:2:", "no such camera file"]),
    ("img/IMG\\ 1.png img/IMG\\ 2.png img/c1.P img/bad.P", ["pairs.txt:2:", "bad.P"]),
    ("img/IMG\\ 1.png img/notes.txt", ["pairs.txt:2:", "unsupported extension '.txt'"]),
    ("img/IMG\\ 1.png img/IMG\\ 2.png name=../up", ["pairs.txt:2:", "bad pair name '../up'"]),
    ("img/IMG\\ 1.png img/IMG\\ 2.png name=batch.json", ["pairs.txt:2:", "kept for the batch"]),
    ("img/IMG\\ 1.png img/IMG\\ 2.png focal=28", ["pairs.txt:2:", "unknown field focal="]),
    ("'img/IMG 1.png img/IMG\\ 2.png", ["pairs.txt:2:", "no closing quotation"]),
    ("img/IMG\\ 2.png img/IMG\\ 1.png name=first", ["pairs.txt:2:", "'first' repeats line 1"]),
])
def test_pair_list_errors_name_the_line(listdir, line, words):
    from hafpipe.errors import InputError
    from hafpipe.io.pairlist import read_pair_list

    (listdir / "img" / "bad.P").write_text("1 2 3\n")
    (listdir / "img" / "notes.txt").write_text("x")
    p = write(listdir, f"img/IMG\\ 1.png img/IMG\\ 2.png name=first\n{line}\n")
    with pytest.raises(InputError) as e:
        read_pair_list(p)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_pair_list_counts_the_other_bad_lines_and_refuses_an_empty_list(listdir):
    from hafpipe.errors import InputError
    from hafpipe.io.pairlist import read_pair_list

    p = write(listdir, "a.png\nb.png c.png\nimg/IMG\\ 1.png img/IMG\\ 2.png\nd.png\n")
    with pytest.raises(InputError, match=r"pairs.txt:1: .* \(and 2 more bad lines\)$"):
        read_pair_list(p)
    with pytest.raises(InputError, match="lists no pair"):
        read_pair_list(write(listdir, "# nothing\n\n"))
    with pytest.raises(InputError, match="no such pair list"):
        read_pair_list(listdir / "absent.txt")


def test_derived_names_that_collide_are_refused(listdir):
    from hafpipe.errors import InputError
    from hafpipe.io.pairlist import read_pair_list

    (listdir / "other").mkdir()
    for j in (1, 2):
        shutil.copy(SAMPLES / f"corner_{j}.png", listdir / "other" / f"IMG {j}.png")
    p = write(listdir, "img/IMG\\ 1.png img/IMG\\ 2.png\n"
                       "other/IMG\\ 1.png other/IMG\\ 2.png\n")
    with pytest.raises(InputError, match=r"pairs.txt:2: pair name 'IMG_1-IMG_2' repeats line 1 "
                                         r"\(give one of them name=NAME\)"):
        read_pair_list(p)


def test_bad_list_is_exit_2_one_line_and_no_work(listdir):
    p = write(listdir, "img/IMG\\ 1.png img/IMG\\ 2.png\nimg/IMG\\ 1.png missing.png\n")
    out = listdir / "out"
    r = run_cli("batch", p, "--out", out)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("hafpipe: error: ")
    assert f"{p}:2: no such image:" in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("args, words", [
    (["--scheduler", "localhost:8786"], ["--scheduler must be serial, local or tcp://HOST:PORT"]),
    (["--workers", "2"], ["--workers is for --scheduler local"]),
    (["--scheduler", "local", "--workers", "0"], ["--workers must be at least 1"]),
])
def test_bad_scheduler_options_are_exit_2(listdir, args, words):
    p = write(listdir, "img/IMG\\ 1.png img/IMG\\ 2.png\n")
    r = run_cli("batch", p, "--out", listdir / "out", *args)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    for w in words:
        assert w in r.stderr
    assert not (listdir / "out").exists()


def test_unreachable_scheduler_is_exit_2(listdir):
    p = write(listdir, "img/IMG\\ 1.png img/IMG\\ 2.png\n")
    r = run_cli("batch", p, "--out", listdir / "out", "--scheduler", "tcp://127.0.0.1:9")
    assert r.returncode == 2, r.stderr
    assert r.stderr.splitlines()[-1].startswith(
        "hafpipe: error: cannot reach the dask scheduler at tcp://127.0.0.1:9")
    assert "Traceback" not in r.stderr


# --------------------------------------------------------------------------- batch.json

def test_batch_json_records_every_pair_and_the_failed_one(serial, data):
    """(d) the pair without a common plane is a row with its message; the
    others are done; failed.txt as make batch keeps it; the record loads."""
    from hafpipe.io.batchrecord import load_batch

    out, result = serial
    doc = load_batch(out / "batch.json")
    assert doc["complete"] is True and doc["n_pairs"] == 3 and doc["scheduler"] == "serial"
    rows = {r["name"]: r for r in doc["pairs"]}
    assert list(rows) == ["corner_1-corner_2", "corner_2-corner_1", "grey"]
    for name in ("corner_1-corner_2", "corner_2-corner_1"):
        r = rows[name]
        assert r["status"] == "done" and r["error"] is None and r["folder"] == name
        s = json.loads((out / name / "summary.json").read_text())
        assert r["n_planes"] == s["n_planes"] >= 3 and s["calibrated"]
        assert r["seconds"] > 0
        assert not (out / name / "failed.txt").exists()
    g = rows["grey"]
    assert g["status"] == "no_plane" and g["n_planes"] is None and g["cameras"] is None
    assert "too few" in g["error"] and "\n" not in g["error"]
    assert (out / "grey" / "failed.txt").read_text() == f"hafpipe: error: {g['error']}\n"
    assert [r["name"] for r in result.failed] == ["grey"]


def test_rerun_skips_what_is_done(serial, data, tmp_path, caplog):
    """A batch over a folder that holds a pair's finished run redoes none of its stages."""
    from hafpipe.pipeline.batch import batch_pairs, run_batch

    ref, _ = serial
    name = "corner_1-corner_2"
    shutil.copytree(ref / name, tmp_path / name)
    pair = tmp_path / name
    before = {f: (pair / f).read_bytes() for f in STAGE_FILES
              if f not in ("summary.json", "report.html")}   # rewritten by every run
    pairs = [p for p in batch_pairs(data / "pairs.txt") if p.name == name]
    with caplog.at_level("INFO", logger="hafpipe.pipeline.runner"):
        result = run_batch(pairs, tmp_path, tiny_cfg(data))
    assert result.rows[0]["status"] == "done"
    skipped = {r.getMessage().split(":")[0] for r in caplog.records if "up to date" in r.getMessage()}
    assert skipped == {"match", "fundamental", "segment", "affine", "estimate", "normals", "render"}
    assert not any(": running" in r.getMessage()   # the summary and the report: always
                   and not r.getMessage().startswith(("summary", "report"))
                   for r in caplog.records)
    assert {f: (pair / f).read_bytes() for f in before} == before


def test_failed_pairs_exit_1_and_serial_never_imports_dask(data, tmp_path):
    """The CLI: exit 1 listing the failed pair; a serial batch runs without dask."""
    p = write(tmp_path, f"{data}/grey.png {data}/corner_2.png\n")
    r = run_cli("batch", p, "--out", tmp_path / "out", "--config", data / "tiny.toml")
    assert r.returncode == 1, r.stderr
    assert "failed: grey-corner_2: only " in r.stderr
    assert "batch: 1 of 1 pairs failed" in r.stderr and "Traceback" not in r.stderr
    page = (tmp_path / "out" / "report.html").read_text()   # the batch report, after the pairs
    assert "grey-corner_2" in page and "only " in page
    code = ("import sys; from hafpipe.config import load_config; "
            "from hafpipe.pipeline.batch import batch_pairs, run_batch; "
            f"run_batch(batch_pairs({str(p)!r}), {str(tmp_path / 'o2')!r}, "
            f"load_config({str(data / 'tiny.toml')!r})); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


# --------------------------------------------------------------------------- dask

def test_local_cluster_gives_the_serial_outputs(serial, data, tmp_path):
    """(a) LocalCluster, 2 worker processes: every stage file of every pair as
    the serial run's (timing fields apart) and the same rows in batch.json."""
    from hafpipe.pipeline.batch import batch_pairs, run_batch

    ref, _ = serial
    out = tmp_path / "local"
    lines = []
    result = run_batch(batch_pairs(data / "pairs.txt"), out, tiny_cfg(data), scheduler="local",
                       workers=2, progress=lines.append)
    assert [r["status"] for r in result.rows] == ["done", "done", "no_plane"]
    for pair in ("corner_1-corner_2", "corner_2-corner_1"):
        same_outputs(ref, out, pair)
    assert rows_without_time(out / "batch.json") == rows_without_time(ref / "batch.json")
    assert sorted(lines) == sorted(
        [f"corner_1-corner_2: done in {result.rows[0]['seconds']:.1f} s, "
         f"{result.rows[0]['n_planes']} planes",
         f"corner_2-corner_1: done in {result.rows[1]['seconds']:.1f} s, "
         f"{result.rows[1]['n_planes']} planes",
         f"grey: no_plane: {result.rows[2]['error']}"])


@pytest.mark.slow
def test_killed_worker_pair_is_redone_and_equals_serial(serial, data, tmp_path):
    """(b) SIGKILL the worker process holding a pair's run folder after its
    match stage (mid-pair): dask runs the pair again, the batch completes
    (exit 0 once the grey pair is left out) and the outputs equal the serial run's."""
    ref, _ = serial
    good = data / "good.txt"   # beside the images: the same paths as the serial run's
    good.write_text("".join(ln + "\n" for ln in (data / "pairs.txt").read_text().splitlines()
                            if "grey" not in ln))
    out = tmp_path / "out"
    victim = out / "corner_1-corner_2"
    proc = hafpipe("batch", good, "--out", out, "--scheduler", "local", "--workers", "2",
                   "--config", data / "tiny.toml")
    killed = None
    deadline = time.monotonic() + 240
    try:
        while killed is None and proc.poll() is None and time.monotonic() < deadline:
            if (victim / "matches.npz").is_file() and not (victim / "summary.json").exists():
                try:
                    info = json.loads((victim / ".hafpipe.lock").read_text())
                except (OSError, ValueError):
                    info = None
                if info and info["pid"] != proc.pid:
                    os.kill(info["pid"], signal.SIGKILL)
                    killed = info["pid"]
            time.sleep(0.005)
        out_text, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed is not None, "the pair finished before it could be killed"
    assert proc.returncode == 0, err[-3000:]
    assert "batch: all 2 pairs done" in out_text
    assert (out / "report.html").is_file()
    rows = json.loads((out / "batch.json").read_text())["pairs"]
    assert [r["status"] for r in rows] == ["done", "done"]
    for pair in ("corner_1-corner_2", "corner_2-corner_1"):
        same_outputs(ref, out, pair)
    assert not list(victim.glob(".hafpipe-tmp-*"))


@pytest.mark.slow
def test_running_scheduler_by_address_gives_the_serial_outputs(serial, data, tmp_path):
    """`dask scheduler` and a `dask worker` started by hand, `--scheduler
    tcp://…`: the batch's folders as the serial run's; the scheduler and
    worker outlive the batch."""
    ref, _ = serial
    dask_cli = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([*dask_cli, "--port", "0", "--no-dashboard",
                               "--scheduler-file", sched_file],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
             "--nworkers", "2", "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        out = tmp_path / "out"
        r = run_cli("batch", data / "pairs.txt", "--out", out, "--scheduler", address,
                    "--config", data / "tiny.toml", timeout=240)
        assert r.returncode == 1, r.stderr      # the grey pair
        assert "batch: 1 of 3 pairs failed" in r.stderr and "Traceback" not in r.stderr
        for pair in ("corner_1-corner_2", "corner_2-corner_1"):
            same_outputs(ref, out, pair)
        doc = json.loads((out / "batch.json").read_text())
        assert doc["scheduler"] == address
        assert rows_without_time(out / "batch.json") == rows_without_time(ref / "batch.json")
        assert all(p.poll() is None for p in procs)
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs[::-1]:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_pair_whose_workers_all_died_is_a_failed_row(data, tmp_path, monkeypatch):
    """dask gives up on a pair after its workers died `allowed-failures` times
    (KilledWorker): that pair is a failed row with the reason, the others done."""
    from types import SimpleNamespace

    from distributed import KilledWorker

    from hafpipe.pipeline import batch

    def fake_dask(pairs, task, args, scheduler, workers, threads, finished, failed):
        worker = SimpleNamespace(address="tcp://127.0.0.1:1")
        failed(0, KilledWorker("hafpipe-pair-0-a", worker, allowed_failures=3))
        finished(1, batch.pair_row(pairs[1], "done", None, 1.0, 3))

    monkeypatch.setattr(batch, "run_on_dask", fake_dask)
    pairs = batch.batch_pairs(data / "pairs.txt")[:2]
    result = batch.run_batch(pairs, tmp_path / "out", tiny_cfg(data), scheduler="local")
    first, second = result.rows
    assert first["status"] == "failed" and second["status"] == "done"
    assert first["error"] == ("the 4 dask workers that ran it all died (killed or out of "
                              "memory?); the last was tcp://127.0.0.1:1")
    assert json.loads((tmp_path / "out" / "batch.json").read_text())["complete"] is True


def test_out_that_is_a_file_is_refused_before_any_work(data, tmp_path):
    from hafpipe.errors import InputError
    from hafpipe.pipeline.batch import batch_pairs, run_batch

    out = tmp_path / "out"
    out.write_text("x")
    with pytest.raises(InputError, match="is not a folder"):
        run_batch(batch_pairs(data / "pairs.txt"), out, tiny_cfg(data))
