"""``hafpipe bench robustness`` — RANSAC with each minimal solver vs OpenCV.

Protocol. One synthetic plane per trial (:func:`hafpipe.synthetic.random_plane_scene`:
cameras on a 30×30 square 60 units away, a random plane through the origin),
``--points`` correspondences (default 1000), of which a fraction ``ratio`` are
outliers (default 50, 70, 80, 90 %):

* inliers: points uniform on a 24×24 square of the plane, seen in both
  800×600 images; Gaussian noise ``σ`` (default 1 px) on the coordinates of
  both images; affines the true Jacobians times ``I + N(0, affine_noise)``
  (default 0.02), the paper's "noisy affine transformations";
* outliers: independent uniform points in both images with random affine
  frames ``R(θ) diag(s1, s2) R(φ)``, ``log s ~ U(−ln 2, ln 2)`` (orientation
  preserving, like a mismatched feature's frame).

Methods: hafpipe's LO-RANSAC (:func:`hafpipe.ransac_homography`, MAGSAC++
scoring) with the HA, HAF, 3PT and DLT minimal solvers (3PT and HAF get the
true F), HA with MSAC scoring (the ablation of the loss), and OpenCV's
``findHomography`` with ``RANSAC`` and ``USAC_MAGSAC``; all with the same
threshold (``--threshold``, px), confidence 0.999 and ``--max-iterations``.
Every row is an entry of the method registry (:data:`ROWS`,
:mod:`hafpipe.methods`) run through its ``estimate()``; ``--methods`` picks
rows or adds any registered method under its own name.

A run FAILS when it returns no H or when the mean transfer error of its H on
the true inliers' noise-free points exceeds ``--fail-px`` (default 5 px).
Iterations: hafpipe reports the minimal samples it evaluated; OpenCV does not
report them, so for ``cv2 RANSAC`` the table gives the count implied by its
own stopping rule (``RANSACUpdateNumIters``) and its returned inlier count —
the number its loop ran, unless the best model was found after that bound —
and none for MAGSAC.

Speed: on ``--speed-trials`` data sets of the 50 %-outlier kind, HA-RSC,
HAF-RSC and 3PT-RSC — each with the compiled kernels and with the numpy
reference path — and cv2 RANSAC and USAC_MAGSAC are timed call by call,
interleaved in one process; the table gives the median wall and CPU time and
the median ratios to both OpenCV calls. Small dense linear algebra is much slower with several
BLAS threads on a busy machine (idle OpenBLAS threads spin between calls and
slow every other thread, OpenCV's included), so by default the benchmark runs
OpenBLAS single-threaded (``--blas-threads``, 0 leaves it alone) and says so
in its output.

Outputs in ``--out``: ``robustness.csv`` (one row per ratio, seed and method),
``robustness.md`` (failure and iteration tables), and the speed table, appended
to ``robustness.md`` and kept as the estimator section of ``speed.md``
(between :data:`SPEED_BEGIN` and :data:`SPEED_END`; the file's other sections
are left alone).
"""
from __future__ import annotations

import ctypes
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import report
from ..errors import HafpipeError, InputError
from ..report import markdown_table
from ..geometry import affine_from_homography, transfer_error
from ..progress import step
from ..synthetic import project, random_plane_scene

log = logging.getLogger(__name__)

DEFAULT_RATIOS = (0.5, 0.7, 0.8, 0.9)
#: Row label → (registry method, scoring of hafpipe's RANSAC) of the tables, in order.
ROWS = {"HA-RSC": ("ha", "magsac"), "HA-RSC (MSAC)": ("ha", "msac"),
        "HAF-RSC": ("haf", "magsac"), "3PT-RSC": ("3pt", "magsac"),
        "DLT-RSC": ("dlt", "magsac"), "cv2 RANSAC": ("opencv", "magsac"),
        "cv2 MAGSAC": ("magsac", "magsac")}
#: The default rows.
METHODS = tuple(ROWS)
CSV_COLUMNS = ("outlier_ratio", "seed", "method", "found", "error_px", "failed", "iterations",
               "n_inliers", "ms")


@dataclass(frozen=True)
class Trial:
    """One data set: correspondences and the truth to score against."""

    x1: np.ndarray       # (N, 2) noisy inliers and outliers, shuffled
    x2: np.ndarray
    A: np.ndarray        # (N, 2, 2)
    F: np.ndarray        # true F
    H: np.ndarray        # true H
    clean1: np.ndarray   # (M, 2) noise-free inlier points of image 1 …
    clean2: np.ndarray   # … and image 2


def make_trial(seed: int, outlier_ratio: float, n: int = 1000, sigma: float = 1.0,
               affine_noise: float = 0.02, image_size=(800, 600)) -> Trial:
    """Draw one data set (see the module docstring). Deterministic in (seed, ratio)."""
    rng = np.random.default_rng([seed, int(round(outlier_ratio * 1e6))])
    n_out = int(round(outlier_ratio * n))
    n_in = n - n_out
    w, h = image_size
    scene = random_plane_scene(rng, n_points=10, image_size=image_size)
    # More points on the same plane: its in-plane basis from the scene's points.
    c = scene.X.mean(axis=0)
    basis = np.linalg.svd(scene.X - c)[2][:2]
    x1s, x2s = [], []
    while sum(len(a) for a in x1s) < n_in:
        uv = rng.uniform(-12.0, 12.0, (2 * n_in, 2))
        X = uv @ basis
        p1, p2 = project(scene.P1, X), project(scene.P2, X)
        ok = np.all((p1 >= 0) & (p1 < [w, h]) & (p2 >= 0) & (p2 < [w, h]), axis=1)
        x1s.append(p1[ok]), x2s.append(p2[ok])
    c1, c2 = np.vstack(x1s)[:n_in], np.vstack(x2s)[:n_in]
    A_in = affine_from_homography(scene.H, c1)
    A_in = A_in @ (np.eye(2) + rng.normal(0.0, affine_noise, (n_in, 2, 2)))
    x1_in = c1 + rng.normal(0.0, sigma, c1.shape)
    x2_in = c2 + rng.normal(0.0, sigma, c2.shape)
    o1 = rng.uniform([0, 0], [w, h], (n_out, 2))
    o2 = rng.uniform([0, 0], [w, h], (n_out, 2))
    th, ph = rng.uniform(0, 2 * np.pi, (2, n_out))
    s = np.exp(rng.uniform(-np.log(2), np.log(2), (n_out, 2)))
    A_out = _rot(th) @ (s[:, :, None] * np.eye(2)) @ _rot(ph)
    order = rng.permutation(n)
    x1 = np.vstack([x1_in, o1])[order]
    x2 = np.vstack([x2_in, o2])[order]
    A = np.concatenate([A_in, A_out])[order]
    return Trial(x1, x2, A, scene.F, scene.H, c1, c2)


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def cv2_implied_iterations(n_inliers: int, n: int, confidence: float, max_iters: int) -> int:
    """OpenCV's ``RANSACUpdateNumIters`` for 4-point samples at the final inlier ratio."""
    ep = (n - n_inliers) / n
    num = math.log(max(1.0 - confidence, 1e-300))
    denom = 1.0 - (1.0 - ep) ** 4
    if denom < 1e-300:
        return 0
    denom = math.log(denom)
    return max_iters if denom >= 0 or -num >= max_iters * (-denom) else round(num / denom)


def method_rows(names=None) -> dict:
    """Row label → (registry method, scoring) of the benchmark's methods.

    ``names``: labels of :data:`ROWS` or registered method names (a method
    of :mod:`hafpipe.methods` that is no row runs under its own name, with
    MAGSAC++ scoring where it uses hafpipe's RANSAC); None: :data:`METHODS`.

    Raises
    ------
    InputError
        A name that is neither a row nor a registered method, a spec with a
        source (the trials have one set of synthetic ACs), or a method that
        needs a calibration or images (the trials have neither); the message
        names ``--methods``.
    """
    from ..methods import parse_method

    out = {}
    for name in (METHODS if names is None else names):
        if name in ROWS:
            out[name] = ROWS[name]
            continue
        spec = parse_method(name, what="--methods")
        if spec.source is not None:
            raise InputError(f"--methods: {name!r}: the robustness trials have one set of "
                             f"synthetic ACs, no @SOURCE (use {spec.name!r})")
        m = spec.method
        if m.needs_calibration or m.needs_images:
            raise InputError(f"--methods: {name!r} needs a calibration and images, which the "
                             "synthetic robustness trials do not have")
        out[name] = (m.name, "magsac")
    return out


def run_method(name: str, trial: Trial, threshold: float, max_iterations: int,
               confidence: float, seed: int, rows=None):
    """One estimate: (H or None, iterations or None, n_inliers, wall seconds, CPU seconds).

    ``name`` is a row of ``rows`` (default :func:`method_rows`); the method
    runs through the registry (:meth:`hafpipe.methods.Method.run`) with the
    threshold, confidence, iteration cap and seed given, the row's scoring,
    LM refinement and normalization on (hafpipe's defaults). Iterations:
    hafpipe's RANSAC reports them (on failure: the cap); for ``opencv`` the
    count implied by OpenCV's stopping rule
    (:func:`cv2_implied_iterations`); None otherwise.
    """
    from ..config import DEFAULTS
    from ..methods import PlaneInput, get_method

    method_name, scoring = (rows or method_rows([name]))[name]
    method = get_method(method_name)
    section = dict(DEFAULTS["estimate"], threshold=threshold, confidence=confidence,
                   max_iterations=max_iterations, seed=seed, refine=True, normalize=True,
                   scoring=scoring)
    inp = PlaneInput(trial.x1, trial.x2, trial.A if method.needs_acs else None,
                     trial.F if method.needs_F else None)
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        r = method.run(inp, section)
        H, nin = r.H, int(np.count_nonzero(r.inliers))
        its = getattr(r.details, "iterations", None)
        if method.name == "opencv":
            its = cv2_implied_iterations(nin, len(trial.x1), confidence, max_iterations)
    except InputError:
        raise                  # a wrong call, not a failed estimate
    except HafpipeError:       # no model: EstimationError, OpenCV's "no homography", degenerate
        H, nin = None, 0
        its = max_iterations if method.solver is not None and method.robust else None
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    if H is not None and not np.all(np.isfinite(H)):
        H = None
    return H, its, nin, wall, cpu


def limit_blas_threads(n: int) -> list[str]:
    """Set the thread count of every OpenBLAS loaded in this process (Linux).

    What threadpoolctl does, without the dependency: find the loaded
    libraries in ``/proc/self/maps`` and call their ``*set_num_threads*``.
    Returns the names of the libraries changed (empty if none or unsupported).
    """
    try:
        maps = Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        return []
    libs = sorted({ln.split()[-1] for ln in maps if "openblas" in ln.lower() and "/" in ln})
    done = []
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in ("scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_",
                    "scipy_openblas_set_num_threads", "openblas_set_num_threads"):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn(ctypes.c_int(n))
                done.append(Path(path).name)
                break
    return done


@dataclass
class RobustnessResult:
    """What :func:`run_benchmark` measured.

    Attributes
    ----------
    records : one dict per (ratio, seed, method): ratio, seed, method, found,
        error (px, inf without H), failed, iterations, n_inliers, ms.
    methods : row label → (registry method, scoring), in table order.
    ratios : the outlier ratios.
    """

    records: list
    methods: dict
    ratios: tuple

    @property
    def summary(self) -> dict:
        """(method, ratio) → runs, failure %, mean iterations, median error and ms."""
        return _summary(self.records, self.ratios)


def run_benchmark(seeds=100, ratios=DEFAULT_RATIOS, points=1000, sigma=1.0,
                  affine_noise=0.02, threshold=3.0, max_iterations=1000,
                  confidence=0.999, fail_px=5.0, progress=None,
                  methods=None, steps=None) -> RobustnessResult:
    """All (ratio, seed, method) runs (see :func:`run` for the parameters).

    ``methods``: see :func:`method_rows` (default :data:`METHODS`);
    ``progress(ratio)`` is called after each ratio; ``steps``, a
    :class:`hafpipe.progress.Progress`, hears ``step(done, len(ratios) ·
    seeds, "data sets", "set")`` after each data set.
    """
    rows = method_rows(methods)
    records = []
    n_sets = len(ratios) * seeds
    step(steps, 0, n_sets, "data sets", "set")
    for q, ratio in enumerate(ratios):
        for seed in range(seeds):
            trial = make_trial(seed, ratio, points, sigma, affine_noise)
            for name in rows:
                H, its, nin, wall, _ = run_method(name, trial, threshold, max_iterations,
                                                  confidence, seed, rows)
                err = math.inf if H is None else float(
                    transfer_error(H, trial.clean1, trial.clean2).mean())
                records.append(dict(ratio=ratio, seed=seed, method=name, found=H is not None,
                                    error=err, failed=not err <= fail_px, iterations=its,
                                    n_inliers=nin, ms=wall * 1e3))
            step(steps, q * seeds + seed + 1, n_sets, "data sets", "set")
        if progress is not None:
            progress(ratio)
    return RobustnessResult(records, rows, tuple(ratios))


#: The rows of the speed table: (label, robustness row, compiled kernels on).
SPEED_ROWS = (("HA-RSC", "HA-RSC", True), ("HA-RSC (numpy reference)", "HA-RSC", False),
              ("HAF-RSC", "HAF-RSC", True), ("HAF-RSC (numpy reference)", "HAF-RSC", False),
              ("3PT-RSC", "3PT-RSC", True), ("3PT-RSC (numpy reference)", "3PT-RSC", False),
              ("cv2 RANSAC", "cv2 RANSAC", True), ("cv2 MAGSAC", "cv2 MAGSAC", True))


def speed_table(trials=30, points=1000, sigma=1.0, affine_noise=0.02, threshold=3.0,
                max_iterations=1000, confidence=0.999, ratio=0.5):
    """Median wall / CPU ms per call, interleaved on the same data sets.

    Each hafpipe method runs twice per data set, with the compiled kernels
    (:mod:`hafpipe.solvers.kernels`) and with the numpy reference (its
    "before"); the kernels are compiled or loaded first (:func:`warm_up`,
    its seconds returned), so no timing includes compilation. Returns
    (med, ratios, warm): ``med`` label → (wall, CPU) medians in ms,
    ``ratios`` label → medians over data sets of its wall time over cv2
    RANSAC's and over cv2 MAGSAC's, then the same of CPU times; ``warm``
    the warm-up's seconds.
    """
    from ..solvers import kernels

    data = [make_trial(10_000 + s, ratio, points, sigma, affine_noise) for s in range(trials)]
    rows = SPEED_ROWS if kernels.AVAILABLE else tuple(r for r in SPEED_ROWS if r[2])
    warm = kernels.warm_up()

    def call(row, trial, seed):
        _, name, compiled = row
        if compiled:
            return run_method(name, trial, threshold, max_iterations, confidence, seed)
        with kernels.disabled():
            return run_method(name, trial, threshold, max_iterations, confidence, seed)

    for row in rows:                                     # warm-up: imports, caches
        call(row, data[0], 0)
    wall = {r[0]: [] for r in rows}
    cpu = {r[0]: [] for r in rows}
    for i, trial in enumerate(data):
        order = rows if i % 2 == 0 else rows[::-1]      # neither always goes first
        for row in order:
            _, _, _, w, c = call(row, trial, i)
            wall[row[0]].append(w * 1e3)
            cpu[row[0]].append(c * 1e3)
    med = {k: (float(np.median(wall[k])), float(np.median(cpu[k]))) for k in wall}
    ratios = {}
    for k in wall:
        ratios[k] = tuple(float(np.median(np.array(t[k]) / np.array(t[ref])))
                          for t in (wall, cpu) for ref in ("cv2 RANSAC", "cv2 MAGSAC"))
    return med, ratios, warm


def method_order(records) -> list[str]:
    """The methods of ``records`` in their first-seen order."""
    return list(dict.fromkeys(r["method"] for r in records))


def _summary(records, ratios):
    out = {}
    for name in method_order(records):
        for ratio in ratios:
            rs = [r for r in records if r["method"] == name and r["ratio"] == ratio]
            its = [r["iterations"] for r in rs if r["iterations"] is not None]
            ok = [r["error"] for r in rs if not r["failed"]]
            out[name, ratio] = dict(
                runs=len(rs), failure=100.0 * np.mean([r["failed"] for r in rs]),
                iterations=float(np.mean(its)) if its else None,
                median_error=float(np.median(ok)) if ok else None,
                median_ms=float(np.median([r["ms"] for r in rs])))
    return out


def csv_text(records) -> str:
    """``robustness.csv``: one row per record (:class:`RobustnessResult`)."""
    rows = [(r["ratio"], r["seed"], r["method"], int(r["found"]), r["error"], int(r["failed"]),
             r["iterations"], r["n_inliers"], r["ms"]) for r in records]
    return report.csv_text(rows, CSV_COLUMNS, float_format="{}", nan=None, quote=False,
                           float_types=(float, np.floating),
                           formats={"outlier_ratio": "{:g}", "error_px": "{:.6g}",
                                    "ms": "{:.3f}"})


def markdown_text(summary, ratios, params) -> str:
    """robustness.md without the speed section: failure, iteration, error and time tables."""
    names = list(dict.fromkeys(name for name, _ in summary))
    header = ["method"] + [f"{100 * q:g} %" for q in ratios]

    def table(title, key, fmt):
        rows = [[name] + [fmt(summary[name, q][key], name) for q in ratios] for name in names]
        return f"\n### {title}\n\n" + markdown_table(header, rows)

    def its(v, name):
        if v is None:
            return "—"
        return f"≈{v:.0f}" if name == "cv2 RANSAC" else f"{v:.0f}"

    p = params
    text = [
        "# Robustness: RANSAC with each minimal solver vs OpenCV\n\n",
        f"{p['points']} correspondences on one synthetic plane per run, σ = {p['sigma']:g} px "
        f"on both images, affines × (I + N(0, {p['affine_noise']:g})), outliers uniform; "
        f"threshold {p['threshold']:g} px, confidence {p['confidence']:g}, at most "
        f"{p['max_iterations']} iterations, {p['seeds']} seeds per outlier ratio. A run fails "
        f"when it finds no H or its mean transfer error on the true inliers' noise-free "
        f"points exceeds {p['fail_px']:g} px. 3PT and HAF get the true F.\n",
        table("Failure rate (%)", "failure", lambda v, n: f"{v:.0f}"),
        table("Mean iterations (minimal samples evaluated)", "iterations", its),
        "\n≈: OpenCV does not report its iterations; the count its stopping rule implies "
        "from its final inlier ratio. —: not available.\n",
        table("Median transfer error of the successful runs (px)", "median_error",
              lambda v, n: "—" if v is None else f"{v:.3f}"),
        table("Median wall time per run (ms)", "median_ms", lambda v, n: f"{v:.1f}"),
        f"\nBLAS: {p['blas']}. OpenCV threads: {p['cv2_threads']}. "
        f"Benchmark wall time {p['seconds']:.0f} s.\n",
    ]
    return "".join(text)


#: The markers of the estimator section that ``bench robustness`` keeps in
#: ``speed.md`` (the rest of that file is left as it is).
SPEED_BEGIN = "<!-- begin: hafpipe bench robustness (estimators) -->"
SPEED_END = "<!-- end: hafpipe bench robustness (estimators) -->"


def speed_markdown(med, ratios, warm, params) -> str:
    """The speed section (also in ``speed.md``) from :func:`speed_table`'s figures."""
    lines = [
        "\n## Speed at 50 % outliers\n\n",
        f"{params['speed_trials']} data sets of {params['points']} correspondences, each "
        "method called once per data set, interleaved in one process; median per call, "
        "and the median over data sets of the ratio to OpenCV's call on the same data. "
        "hafpipe's methods run with the compiled kernels (numba, `hafpipe.solvers.kernels`) "
        "and with the numpy reference path (`HAFPIPE_KERNELS=numpy`: the estimators "
        "before the kernels).\n\n",
        "| method | wall (ms) | CPU (ms) | wall × cv2 RANSAC | wall × cv2 MAGSAC "
        "| CPU × cv2 RANSAC | CPU × cv2 MAGSAC |\n"
        "|---|---:|---:|---:|---:|---:|---:|\n",
    ]
    for name, (w, c) in med.items():
        r = " | ".join(f"{v:.2f}" for v in ratios[name])
        lines.append(f"| {name} | {w:.2f} | {c:.2f} | {r} |\n")
    lines.append(f"\n< 1: faster than OpenCV. Kernels compiled or loaded from their cache "
                 f"before timing ({warm:.2f} s here). BLAS: {params['blas']}.\n")
    return "".join(lines)


def update_speed_file(path, section: str) -> str:
    """``speed.md`` with its estimator section (between :data:`SPEED_BEGIN` and
    :data:`SPEED_END`) replaced by ``section``, other sections kept; the
    section is appended when absent."""
    body = f"{SPEED_BEGIN}\n{section.strip()}\n{SPEED_END}\n"
    old = Path(path).read_text() if Path(path).exists() else ""
    if SPEED_BEGIN in old and SPEED_END in old:
        head, rest = old.split(SPEED_BEGIN, 1)
        tail = rest.split(SPEED_END, 1)[1].lstrip("\n")
        return head + body + ("\n" + tail if tail else "")
    if not old.strip() or old.lstrip().startswith("# Speed at 50 % outliers"):
        return "# Speed\n\n" + body   # the file this benchmark used to write alone
    return old.rstrip("\n") + "\n\n" + body


def run(out_dir, seeds=100, ratios=DEFAULT_RATIOS, points=1000, sigma=1.0,
        affine_noise=0.02, threshold=3.0, max_iterations=1000, confidence=0.999,
        fail_px=5.0, speed_trials=30, blas_threads=1, methods=None, progress=None) -> Path:
    """Run the benchmark, write robustness.csv, robustness.md, speed.md; return the .md path.

    ``methods``: rows of the tables (see :func:`method_rows`; default
    :data:`METHODS`); the speed table always times the rows of
    :data:`SPEED_ROWS` (HA, HAF, 3PT compiled and numpy reference, cv2 RANSAC,
    cv2 MAGSAC). ``progress``: a :class:`hafpipe.progress.Progress` hearing
    the steps of :func:`run_benchmark` (``steps``).
    """
    import cv2

    from ..io.atomic import write_text_atomic

    if seeds < 1 or points < 10 or speed_trials < 1:
        raise InputError("seeds and speed trials must be ≥ 1 and points ≥ 10")
    ratios = tuple(float(q) for q in ratios)
    if not ratios or any(not 0 <= q < 1 for q in ratios):
        raise InputError(f"outlier ratios must be in [0, 1), got {ratios}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    blas = "left as is"
    if blas_threads > 0:
        libs = limit_blas_threads(blas_threads)
        blas = (f"{blas_threads} thread(s) set for {', '.join(libs)}" if libs
                else "thread count not settable (no OpenBLAS found)")
    t0 = time.perf_counter()
    rows = method_rows(methods)             # unknown names fail before any work
    result = run_benchmark(seeds, ratios, points, sigma, affine_noise, threshold,
                            max_iterations, confidence, fail_px,
                            progress=lambda q: log.info("outlier ratio %g done", q),
                            methods=list(rows), steps=progress)
    seconds = time.perf_counter() - t0
    params = dict(seeds=seeds, points=points, sigma=sigma, affine_noise=affine_noise,
                  threshold=threshold, max_iterations=max_iterations, confidence=confidence,
                  fail_px=fail_px, blas=blas, cv2_threads=cv2.getNumThreads(),
                  seconds=seconds, speed_trials=speed_trials)
    med, speed_ratios, warm = speed_table(speed_trials, points, sigma, affine_noise,
                                          threshold, max_iterations, confidence)
    speed = speed_markdown(med, speed_ratios, warm, params)
    write_text_atomic(out / "robustness.csv", csv_text(result.records))
    write_text_atomic(out / "speed.md", update_speed_file(out / "speed.md", speed))
    md = write_text_atomic(out / "robustness.md",
                           markdown_text(result.summary, ratios, params) + speed)
    return md
