"""``hafpipe bench scale`` — peak memory and wall time of ``hafpipe run`` against image size.

The same scene at every size: the bundled calibrated sample (640×480, the
0.3 MP row, used as it is) resized to 1, 3, 12 and 24 MP by
:func:`~hafpipe.bench.scale_inputs.write_scaled_sample` (bicubic; cameras
``P' = T P``). Each run is a child process ``python -m hafpipe run`` whose
peak resident memory is its own ``VmHWM`` (:mod:`.peak`), run uncalibrated and calibrated (``--cameras``), one after
the other. Optionally (``by_stage``) every stage is then redone alone
(``hafpipe <stage> --force``), each in its own child, for the peak memory
and time of each stage.

Agreement with the reference size (1 MP): for each plane of the large run,
its H is brought to the reference pixels, ``S⁻¹ H S`` with ``S = T_big T_ref⁻¹``
the map between the two sizes' pixels, and compared with the reference run's
H of the same plane (the one with most of its points; planes paired by their
points) by the mean transfer distance over the reference plane's inliers, in
reference pixels. Labels: the share of the reference run's matches whose
nearest large-run match (within 1 reference pixel, in both images) carries
the paired plane.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..report import fmt, host_summary, load_summary, markdown_table, run_header, write_report
from .common import PROJECT_ROOT
from .scale_inputs import SAMPLE_DIR, ScaledPair, write_scaled_sample

DEFAULT_SIZES = (0.3, 1.0, 3.0, 12.0, 24.0)
"""Image sizes in megapixels (0.3: the sample itself)."""

MODES = ("uncalibrated", "calibrated")

#: Targets of issue 11 at 24 MP.
TARGET_RSS_GB = 2.5
TARGET_TIME_RATIO = 2.0

STAGES = ("match", "fundamental", "segment", "affine", "estimate", "normals", "render", "summary")


@dataclass
class ChildRun:
    """One child process: exit code, wall seconds, peak RSS (bytes), stderr tail, stdout."""

    returncode: int
    seconds: float
    peak_rss: int
    stderr: str
    stdout: str = ""


def run_child(args, env=None, cwd=None, capture: bool = False) -> ChildRun:
    """Run ``args`` and measure it: wall time and the child's own peak RSS.

    A ``[python, "-m", MODULE, …]`` command runs under
    :mod:`hafpipe.bench.peak`, which records the child's ``VmHWM`` (its own
    memory only); other commands, or where /proc is missing, get
    ``ru_maxrss`` from ``os.wait4`` (on Linux at least the parent's resident
    size at the spawn, see :mod:`.peak`). The child's stderr is collected
    (its tail kept); its stdout too with ``capture``, else discarded.
    """
    import tempfile

    args = [str(a) for a in args]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        hwm = Path(tmp) / "peak"
        if len(args) > 2 and args[1] == "-m" and Path("/proc/self/status").exists():
            args = [args[0], "-m", "hafpipe.bench.peak", str(hwm), *args[2:]]
        with open(Path(tmp) / "out", "w+b") as out, open(Path(tmp) / "err", "w+b") as err:
            p = subprocess.Popen(args, stdout=out if capture else subprocess.DEVNULL,
                                 stderr=err, env=env, cwd=cwd)
            _, status, usage = os.wait4(p.pid, 0)
            p.returncode = os.waitstatus_to_exitcode(status)
            seconds = time.perf_counter() - t0
            out.seek(0)
            err.seek(0)
            text_out = out.read().decode("utf-8", "replace")
            text_err = err.read().decode("utf-8", "replace")
        # ru_maxrss is in KiB on Linux (bytes on macOS)
        peak = int(usage.ru_maxrss) * (1 if sys.platform == "darwin" else 1024)
        if hwm.is_file():
            peak = int(hwm.read_text())
    return ChildRun(p.returncode, seconds, peak, text_err[-2000:], text_out)


def _hafpipe(*args) -> list[str]:
    return [sys.executable, "-m", "hafpipe", "-q", *map(str, args)]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(PROJECT_ROOT), env.get("PYTHONPATH"))
                                        if p)
    env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    return env


@dataclass
class ScaleRow:
    """One size × mode: the run's figures and, when measured, each stage's."""

    megapixels: float
    width: int
    height: int
    mode: str
    seconds: float
    peak_rss: int
    returncode: int
    n_matches: int | None = None
    n_planes: int | None = None
    stage_seconds: dict = field(default_factory=dict)
    stage_peak_rss: dict = field(default_factory=dict)
    stage_alone_seconds: dict = field(default_factory=dict)
    h_transfer_px: list | None = None     # per paired plane, reference pixels
    normal_angle_deg: list | None = None  # per paired plane, calibrated runs
    label_agreement: float | None = None  # same plane, where both runs have a plane point
    outlier_share: float | None = None    # reference plane points that are outliers here
    error: str = ""


def _pair_args(pair: ScaledPair, mode: str) -> list[str]:
    args = [pair.image1, pair.image2]
    if mode == "calibrated":
        args += ["--cameras", pair.camera1, pair.camera2]
    return args


def measure(work_dir, sizes=DEFAULT_SIZES, modes=MODES, preset: str | None = None,
            overrides=(), by_stage: bool = False, log=None) -> list[ScaleRow]:
    """Run ``hafpipe run`` at every size and mode; the runs stay in ``work_dir``.

    Returns
    -------
    list of ScaleRow, sizes × modes in that order.
    """
    log = log or (lambda m: None)
    work = Path(work_dir)
    cfg_args = (["--config", preset] if preset else []) + [
        a for o in overrides for a in ("--set", o)]
    rows = []
    for mp in sizes:
        pair = write_scaled_sample(work / f"inputs_{mp:g}mp", mp)
        for mode in modes:
            out = work / f"run_{mp:g}mp_{mode}"
            if out.exists():
                import shutil

                shutil.rmtree(out)
            run = run_child(_hafpipe("run", *_pair_args(pair, mode), "--out", out, *cfg_args),
                            env=_env())
            row = ScaleRow(round(pair.megapixels, 2), pair.size[0], pair.size[1], mode,
                           run.seconds, run.peak_rss, run.returncode)
            if run.returncode != 0:
                row.error = run.stderr.strip().splitlines()[-1] if run.stderr.strip() else "?"
            else:
                s = json.loads((out / "summary.json").read_text())
                row.n_matches, row.n_planes = s["n_matches"], s["n_planes"]
                row.stage_seconds = dict(s.get("stage_seconds") or {})
            log(f"scale: {mp:g} MP {mode}: {run.seconds:.1f} s, "
                f"{run.peak_rss / 1e9:.2f} GB peak{' — ' + row.error if row.error else ''}")
            if by_stage and run.returncode == 0 and mp == max(sizes):
                for stage in STAGES:
                    if stage == "normals" and mode != "calibrated":
                        continue
                    extra = _pair_args(pair, mode) if stage == "match" else []
                    force = [] if stage == "summary" else ["--force"]
                    r = run_child(_hafpipe(stage, *extra, "--out", out, *force, *cfg_args),
                                  env=_env())
                    row.stage_peak_rss[stage] = r.peak_rss if r.returncode == 0 else None
                    row.stage_alone_seconds[stage] = r.seconds
            row_pair = (pair, out)
            rows.append((row, row_pair))
    _agreement(rows)
    return [r for r, _ in rows]


def _load_run(out: Path):
    s = json.loads((out / "summary.json").read_text())
    m = np.load(out / "matches.npz")
    labels = np.load(out / "planes.npz")["labels"]
    return s, m["x1"], m["x2"], labels


def _best_h(plane: dict) -> np.ndarray | None:
    """The plane's H of the first method present in a fixed order of preference."""
    H = plane.get("H") or {}
    for name in ("haf", "ha", "3pt", "magsac", "opencv", *H):
        if H.get(name) is not None:
            return np.asarray(H[name], np.float64)
    return None


def _agreement(rows) -> None:
    """Fill h_transfer_px and label_agreement against the 1 MP run of the same mode."""
    from scipy.spatial import cKDTree

    from ..geometry import apply_homography

    ref = {r.mode: (r, p) for r, p in rows if abs(r.megapixels - 1.0) < 0.05 and not r.error}
    for row, (pair, out) in rows:
        if row.error or row.mode not in ref or row is ref[row.mode][0]:
            continue
        rref, (pref, out_ref) = ref[row.mode]
        s0, a1, a2, lab0 = _load_run(out_ref)
        s1, b1, b2, lab1 = _load_run(out)
        S = pair.T @ np.linalg.inv(pref.T)           # reference px → this run's px
        Si = np.linalg.inv(S)
        # this run's matches in reference pixels
        c1, c2 = apply_homography(Si, b1), apply_homography(Si, b2)
        tree = cKDTree(np.hstack([c1, c2]))
        d, j = tree.query(np.hstack([a1, a2]), distance_upper_bound=math.sqrt(2.0))
        near = np.isfinite(d)
        # pair planes by the labels of the shared matches
        errors, mapping, normal_angles = [], {}, []
        for p in s0["planes"]:
            k = p["id"]
            on = near & (lab0 == k)
            if not on.any():
                continue
            vals, counts = np.unique(lab1[j[on]], return_counts=True)
            vals, counts = vals[vals >= 0], counts[vals >= 0]
            if not len(vals):
                continue
            mapping[k] = int(vals[counts.argmax()])
            H0 = _best_h(p)
            q = next((q for q in s1["planes"] if q["id"] == mapping[k]), {})
            H1 = _best_h(q) if q else None
            if p.get("normal") is not None and q.get("normal") is not None:
                c = abs(float(np.dot(p["normal"], q["normal"])))
                normal_angles.append(math.degrees(math.acos(min(1.0, c))))
            if H0 is None or H1 is None:
                continue
            x = a1[lab0 == k]
            H1_ref = Si @ H1 @ S
            errors.append(float(np.mean(np.linalg.norm(
                apply_homography(H1_ref, x) - apply_homography(H0, x), axis=1))))
        row.h_transfer_px = errors
        row.normal_angle_deg = normal_angles
        if near.any():
            ref_lab, lab = lab0[near], lab1[j[near]]
            want = np.array([mapping.get(int(v), -2) for v in ref_lab])
            both = (ref_lab >= 0) & (lab >= 0)
            row.label_agreement = float(np.mean(lab[both] == want[both])) if both.any() \
                else None
            on_ref = ref_lab >= 0
            row.outlier_share = float(np.mean(lab[on_ref] < 0)) if on_ref.any() else None


def _gb(b) -> str:
    return "—" if b is None else f"{b / 1e9:.2f}"


def report(rows: list[ScaleRow], command: str, work_dir) -> tuple[str, list[dict], dict]:
    """Markdown, CSV rows and JSON of the measurements."""
    by = {(r.mode, round(r.megapixels)): r for r in rows}
    header = ["size", "pixels", "mode", "wall (s)", "× 1 MP", "peak RSS (GB)", "matches",
              "planes", "H vs 1 MP (px, per plane)", "normals vs 1 MP (°)", "labels agree",
              "1 MP plane points: outliers here"]
    table = []
    csv_rows = []
    for r in rows:
        ref = next((q for q in rows if q.mode == r.mode and abs(q.megapixels - 1) < 0.05), None)
        ratio = r.seconds / ref.seconds if ref and not ref.error and not r.error else math.nan
        h = ", ".join(f"{e:.3f}" for e in r.h_transfer_px) if r.h_transfer_px else "—"
        na = ", ".join(f"{e:.3f}" for e in r.normal_angle_deg) if r.normal_angle_deg else "—"
        table.append([f"{r.megapixels:g} MP", f"{r.width}×{r.height}", r.mode,
                      fmt(r.seconds, 1), fmt(ratio, 2), _gb(r.peak_rss),
                      r.n_matches if r.n_matches is not None else "—",
                      r.n_planes if r.n_planes is not None else (r.error or "—"), h, na,
                      fmt(r.label_agreement, 4), fmt(r.outlier_share, 3)])
        csv_rows.append({"megapixels": r.megapixels, "width": r.width, "height": r.height,
                         "mode": r.mode, "wall_seconds": round(r.seconds, 2),
                         "time_ratio_1mp": ratio, "peak_rss_bytes": r.peak_rss,
                         "n_matches": r.n_matches, "n_planes": r.n_planes,
                         "h_transfer_px_max": max(r.h_transfer_px) if r.h_transfer_px else None,
                         "normal_angle_deg_max": max(r.normal_angle_deg)
                         if r.normal_angle_deg else None,
                         "label_agreement": r.label_agreement,
                         "outlier_share": r.outlier_share, "error": r.error})
    lines = ["# Scale: peak memory and time of `hafpipe run` against image size", "",
             run_header(command), f"Machine: {host_summary()}; {load_summary()}.", "",
             "The same scene at every size: the bundled calibrated sample (640×480 = 0.3 MP, "
             "as it is) resized bicubically (cameras P' = T P). Each run is one child "
             "process `hafpipe run`; peak RSS is the child's own high-water mark (`VmHWM`, "
             "recorded at its exit by `hafpipe.bench.peak`). "
             "Images above the working size (`match.max_image_side`) are matched "
             "downscaled; every later stage works in the original pixels. "
             "H vs 1 MP: each plane's H brought to the 1 MP pixels (S⁻¹ H S) against the "
             "1 MP run's H of the same plane, mean transfer distance over that plane's "
             "1 MP inliers, in 1 MP pixels; normals: angle to the 1 MP run's normal of the "
             "same plane. Corresponding matches: a 1 MP match and this run's match nearest "
             "to it within 1.4 px in both images (in 1 MP pixels). Labels agree: share of "
             "them on the same plane where both are plane points; outliers here: share of "
             "the 1 MP plane points whose counterpart is an outlier in this run (the "
             "pixel thresholds are multiplied by the working factor, matches.npz's "
             "pixel_scale, for images matched downscaled).", "", markdown_table(header, table)]
    checks = []
    for mode in MODES:
        big, ref = by.get((mode, 24)), by.get((mode, 1))
        if big and ref and not big.error and not ref.error:
            checks.append([mode, _gb(big.peak_rss),
                           "yes" if big.peak_rss <= TARGET_RSS_GB * 1e9 else "**no**",
                           fmt(big.seconds / ref.seconds, 2),
                           "yes" if big.seconds <= TARGET_TIME_RATIO * ref.seconds
                           else "**no**"])
    if checks:
        lines += ["", f"Targets at 24 MP (issue 11): peak RSS ≤ {TARGET_RSS_GB} GB, "
                      f"time ≤ {TARGET_TIME_RATIO:g}× the 1 MP run's.", "",
                  markdown_table(["mode", "peak RSS (GB)", "≤ 2.5 GB", "time / 1 MP",
                                  "≤ 2×"], checks)]
    staged = [r for r in rows if r.stage_peak_rss]
    if staged:
        names = [s for s in STAGES if any(s in r.stage_peak_rss for r in staged)]
        lines += ["", "Each stage redone alone (`hafpipe <stage> --force`, its own process): "
                      "peak RSS in GB / wall seconds (the process start, ~1 s, included).", "",
                  markdown_table(["size", "mode", *names],
                                 [[f"{r.megapixels:g} MP", r.mode,
                                   *[(f"{_gb(r.stage_peak_rss.get(s))} / "
                                      f"{r.stage_alone_seconds.get(s, math.nan):.1f}")
                                     if s in r.stage_peak_rss else "—" for s in names]]
                                  for r in staged])]
        for r in staged:
            for s, b in r.stage_peak_rss.items():
                csv_rows.append({"megapixels": r.megapixels, "width": r.width,
                                 "height": r.height, "mode": r.mode, "stage": s,
                                 "wall_seconds": round(r.stage_alone_seconds[s], 2),
                                 "peak_rss_bytes": b})
    lines += ["", f"Runs kept in `{work_dir}`."]
    doc = {"command": command, "machine": host_summary(), "load": load_summary(),
           "rows": [r.__dict__ for r in rows]}
    return "\n".join(lines) + "\n", csv_rows, doc


def run(out_dir, work_dir, sizes=DEFAULT_SIZES, modes=MODES, preset=None, overrides=(),
        by_stage: bool = False, command: str = "hafpipe bench scale", log=None) -> Path:
    """Measure and write ``scale.md``, ``scale.csv`` and ``scale.json`` into ``out_dir``.

    Parameters
    ----------
    out_dir : folder of the report.
    work_dir : folder of the resized inputs and the runs (kept).
    sizes : megapixels (a size within 2 % of the sample's is the sample itself).
    modes : subset of :data:`MODES`.
    preset, overrides : configuration of every run (``--config``, ``--set``).
    by_stage : also redo each stage of the largest size alone, for its own peak memory.
    command : the command line, for the report.
    log : optional ``log(message)`` after each run.

    Returns
    -------
    Path of ``scale.md``.
    """
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise InputError(f"unknown mode(s) {', '.join(bad) or '(none)'} "
                         f"(known: {', '.join(MODES)})")
    if not SAMPLE_DIR.is_dir():
        raise InputError(f"the sample folder {SAMPLE_DIR} is missing")
    rows = measure(work_dir, sizes, modes, preset, overrides, by_stage, log)
    md, csv_rows, doc = report(rows, command, work_dir)
    return write_report(out_dir, "scale", md, csv_rows, doc)["md"]
