"""``hafpipe bench speed`` — ``hafpipe run`` on the demo pair, an older commit against this
one, in one script, interleaved; and the match stage against OpenCV's ASIFT floor.

End to end: each run is a child process ``python -m hafpipe run`` of the demo
(``data_samples/corner_1.png``, ``corner_2.png`` with their cameras, the
default configuration, a fresh run folder), with ``PYTHONPATH`` set to the
source tree measured: this one, and a git worktree of the older commit
(``--old REF``, made with ``git worktree add --detach`` and removed after).
One untimed run of each tree first compiles or loads its numba kernels'
cache (a once-per-installation cost, reported in docs/bench/speed.md). Runs
then alternate old, new, old, new, … so that both see the same machine load;
the wall time of each child and each stage's ``wall_seconds`` from its
``summary.json`` are recorded; min and median are reported, with their
ratios.

Matching floor (issue 14): in one child per tree and round, the tree's
``features.asift.match`` of the demo pair, and — in the same process, the
same round — what OpenCV's own ASIFT takes for it:
``cv2.AffineFeature.create(cv2.SIFT.create())`` ``detectAndCompute`` of both
images (OpenCV's defaults: tilts up to 4√2, 41 views) and FLANN matching
(``cv2.FlannBasedMatcher`` KD-tree, 5 trees, 50 checks, k = 2) with Lowe's
ratio 0.8; and the same with hafpipe's views (tilts up to 4, 28 views).
"""
from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..report import fmt, markdown_table, run_header, write_report
from .common import PROJECT_ROOT

DEMO = ("data_samples/corner_1.png", "data_samples/corner_2.png")
CAMERAS = ("data_samples/corner_1.P", "data_samples/corner_2.P")
STAGES = ("match", "fundamental", "segment", "affine", "estimate", "normals", "render")

_MATCH_CHILD = r'''
import json, sys, time
import cv2, numpy as np
from hafpipe.features import asift
g1 = cv2.imread(sys.argv[1], cv2.IMREAD_GRAYSCALE); g2 = cv2.imread(sys.argv[2], cv2.IMREAD_GRAYSCALE)
out = {}
t = time.perf_counter(); m = asift.match(g1, g2); out["hafpipe"] = time.perf_counter() - t
out["hafpipe_matches"] = len(m)
def floor(det):
    t = time.perf_counter()
    k1, d1 = det.detectAndCompute(g1, None); k2, d2 = det.detectAndCompute(g2, None)
    t_det = time.perf_counter() - t
    flann = cv2.FlannBasedMatcher(dict(algorithm=1, trees=5), dict(checks=50))
    knn = flann.knnMatch(d1, d2, k=2)
    good = [a for a, b in knn if a.distance < 0.8 * b.distance]
    return time.perf_counter() - t, t_det, len(k1), len(k2), len(good)
for name, det in (("opencv_default", cv2.AffineFeature.create(cv2.SIFT.create())),
                  ("opencv_hafpipe_views", cv2.AffineFeature.create(
                      cv2.SIFT.create(), maxTilt=4, minTilt=0, tiltStep=2 ** 0.5,
                      rotateStepBase=72.0))):
    total, det_s, n1, n2, good = floor(det)
    out[name] = total; out[name + "_detect"] = det_s
    out[name + "_keypoints"] = [n1, n2]; out[name + "_matches"] = good
print(json.dumps(out))
'''


@dataclass
class SpeedResult:
    """Every child's times: ``runs[tree]`` a list of {wall, stages{…}},
    ``match[tree]`` a list of the match child's dicts."""

    old_ref: str
    runs: dict = field(default_factory=dict)
    match: dict = field(default_factory=dict)


def _env(root: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAFPIPE_")}
    env["PYTHONPATH"] = str(root)
    env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    return env


def _run_once(root: Path, out: Path) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    args = [sys.executable, "-m", "hafpipe", "-q", "run", *DEMO, "--cameras", *CAMERAS,
            "--out", str(out)]
    t = time.perf_counter()
    p = subprocess.run(args, cwd=root, env=_env(root), capture_output=True, text=True)
    wall = time.perf_counter() - t
    if p.returncode != 0:
        raise InputError(f"hafpipe run in {root} failed: {p.stderr.strip()[-300:]}")
    summary = json.loads((out / "summary.json").read_text())
    return dict(wall=wall, stages=summary.get("wall_seconds", {}))


def _match_once(root: Path) -> dict:
    p = subprocess.run([sys.executable, "-c", _MATCH_CHILD, *DEMO], cwd=root, env=_env(root),
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise InputError(f"the match timing in {root} failed: {p.stderr.strip()[-300:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def old_tree(ref: str, project_root=PROJECT_ROOT) -> Path:
    """A detached git worktree of ``ref`` in a temporary folder (or ``ref`` itself
    when it is a folder with a ``hafpipe`` package)."""
    if (Path(ref) / "hafpipe" / "__init__.py").is_file():
        return Path(ref).resolve()
    where = Path(tempfile.mkdtemp(prefix="hafpipe-speed-old-")) / "tree"
    p = subprocess.run(["git", "-C", str(project_root), "worktree", "add", "--detach",
                        str(where), ref], capture_output=True, text=True)
    if p.returncode != 0:
        raise InputError(f"cannot check out {ref!r}: {p.stderr.strip()}")
    return where


def measure(old_ref: str, runs: int = 3, match_rounds: int = 3, work_dir=None,
            progress=None, project_root=PROJECT_ROOT) -> SpeedResult:
    """Interleaved runs of the older tree and this one (see the module docstring)."""
    if runs < 1 or match_rounds < 0:
        raise InputError("runs must be ≥ 1 and match rounds ≥ 0")
    new = Path(project_root).resolve()
    old = old_tree(old_ref, project_root)
    made = old != Path(old_ref).resolve()
    work = Path(work_dir or tempfile.mkdtemp(prefix="hafpipe-speed-"))
    res = SpeedResult(old_ref=old_ref, runs={"old": [], "new": []},
                      match={"old": [], "new": []})
    try:
        # One untimed run per tree first: it compiles (or loads) the numba
        # kernels' cache, a once-per-installation cost no user sees twice.
        for name, root in (("old", old), ("new", new)):
            _run_once(root, work / f"{name}-warm-up")
        for i in range(runs):
            for name, root in (("old", old), ("new", new)):
                r = _run_once(root, work / f"{name}-{i}")
                res.runs[name].append(r)
                if progress is not None:
                    progress(f"run {i + 1}/{runs} {name}: {r['wall']:.2f} s")
        for i in range(match_rounds):
            for name, root in (("old", old), ("new", new)):
                r = _match_once(root)
                res.match[name].append(r)
                if progress is not None:
                    progress(f"match {i + 1}/{match_rounds} {name}: hafpipe {r['hafpipe']:.2f} s, "
                             f"OpenCV {r['opencv_default']:.2f} s")
    finally:
        if made:
            subprocess.run(["git", "-C", str(project_root), "worktree", "remove", "--force",
                            str(old)], capture_output=True)
    return res


def _mm(values) -> tuple[float, float]:
    return min(values), statistics.median(values)


def report(res: SpeedResult, command: str) -> tuple[str, list[dict], dict]:
    lines = ["# Speed of `hafpipe run` on the demo: an older commit against this one", "",
             run_header(command), "",
             f"Old: `{res.old_ref}`; new: this tree. {len(res.runs['new'])} runs each, "
             "interleaved (old, new, old, …), child processes, fresh run folders; wall "
             "seconds. Ratio = new / old.", ""]
    rows, csv_rows = [], []
    keys = ["wall (process)"] + list(STAGES)
    for key in keys:
        vals = {}
        for tree in ("old", "new"):
            vals[tree] = [r["wall"] if key == "wall (process)" else r["stages"].get(key, 0.0)
                          for r in res.runs[tree]]
        (omin, omed), (nmin, nmed) = _mm(vals["old"]), _mm(vals["new"])
        rows.append([key, fmt(omin, 3), fmt(omed, 3), fmt(nmin, 3), fmt(nmed, 3),
                     fmt(nmin / omin if omin else float("nan"), 2),
                     fmt(nmed / omed if omed else float("nan"), 2)])
        for tree in ("old", "new"):
            csv_rows += [dict(table="run", tree=tree, quantity=key, run=i, seconds=v)
                         for i, v in enumerate(vals[tree])]
    lines += [markdown_table(["quantity", "old min", "old median", "new min", "new median",
                              "min ratio", "median ratio"], rows), ""]
    if res.match.get("new"):
        lines += ["## Matching against OpenCV's ASIFT (same process, same round)", "",
                  "hafpipe: `features.asift.match` of the demo pair (detection of both "
                  "images, FLANN, ratio test, de-duplication); OpenCV default: "
                  "`AffineFeature.create(SIFT.create())` detectAndCompute of both + "
                  "FlannBasedMatcher (5 trees, 50 checks) k = 2 + ratio 0.8; OpenCV with "
                  "hafpipe's views: the same with maxTilt 4 (tilts up to 4, 28 views).", ""]
        mrows = []
        for tree in ("old", "new"):
            ms = res.match[tree]
            h = _mm([m["hafpipe"] for m in ms])
            o = _mm([m["opencv_default"] for m in ms])
            v = _mm([m["opencv_hafpipe_views"] for m in ms])
            mrows.append([tree, fmt(h[0], 3), fmt(h[1], 3), fmt(o[0], 3), fmt(v[0], 3),
                          fmt(h[0] / o[0], 2), fmt(h[0] / v[0], 2),
                          str(ms[0]["hafpipe_matches"])])
            csv_rows += [dict(table="match", tree=tree, quantity=q, run=i, seconds=m[q])
                         for i, m in enumerate(ms)
                         for q in ("hafpipe", "opencv_default", "opencv_hafpipe_views")]
        m0 = res.match["new"][0]
        lines += [markdown_table(["tree", "hafpipe min", "hafpipe median", "OpenCV default min",
                                  "OpenCV (hafpipe views) min", "hafpipe / OpenCV default",
                                  "hafpipe / OpenCV same views", "hafpipe matches"], mrows), "",
                  f"Keypoints per image: OpenCV default {m0['opencv_default_keypoints']}, "
                  f"with hafpipe's views {m0['opencv_hafpipe_views_keypoints']}; ratio-test "
                  f"matches {m0['opencv_default_matches']} and "
                  f"{m0['opencv_hafpipe_views_matches']} (not de-duplicated).", ""]
    return "\n".join(lines), csv_rows, dict(old_ref=res.old_ref, runs=res.runs,
                                            match=res.match)


def run(out_dir, old_ref: str, runs: int = 3, match_rounds: int = 3, progress=None,
        command: str = "hafpipe bench speed") -> dict:
    """Measure and write ``speed_pipeline.md/.csv/.json`` into ``out_dir``."""
    res = measure(old_ref, runs, match_rounds, progress=progress)
    md, csv_rows, js = report(res, command)
    return write_report(out_dir, "speed_pipeline", md, csv_rows, js)
