"""``hafpipe bench sample-noise`` — the main job on the rendered sample at several image-noise levels.

The bundled calibrated sample (``data_samples/``, three planes with exact
homographies, normals and per-pixel plane labels) with zero-mean Gaussian
noise of standard deviation σ grey levels added to both 8-bit images (a
seeded draw per level, rounded and clipped to 0–255), run by
:func:`hafpipe.pipeline.run_pipeline` (the code of ``hafpipe run``, with the
cameras, through ``normals``) into ``<runs>/sigma-<σ>/``; a rerun skips what
is up to date.

Scored per true plane and level:

* **found** — the found plane whose inliers' true labels (the label image of
  view 1) are most often this plane, if that is the majority of its
  inliers; a found plane whose inliers are mostly another plane's or the
  background's is *spurious*;
* **H error** of every method of ``estimates.json`` on the found plane: the
  mean transfer distance ``‖H(x) − H_true(x)‖`` (px) over the pixel centres
  of view 1 that see the plane (every 8th pixel in both directions);
* **normal error** — the angle (°) between ``normals.json``'s normal and
  the truth's (camera-1 frame).

The table shows how the accuracy of the pipeline and of each method degrades
with image noise (σ = 0 is the sample as bundled, the demo's numbers).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HafpipeError, InputError
from ..progress import counted, steps_only
from ..report import fmt, markdown_table, run_header, write_report

__all__ = ["DEFAULT_LEVELS", "NoiseResult", "noisy_images", "evaluate", "run"]

#: Image-noise levels σ (grey levels of 8-bit images).
DEFAULT_LEVELS = (0.0, 2.0, 5.0, 10.0, 20.0)

#: Grid step (px) of the pixel centres an H error is averaged over.
GRID_STEP = 8


@dataclass
class NoiseResult:
    """Everything measured (see the module docstring)."""

    command: str
    levels: list
    methods: list = field(default_factory=list)
    rows: list = field(default_factory=list)       # one per level and true plane
    runs: list = field(default_factory=list)       # one per level
    seconds: float = 0.0


def noisy_images(sample, sigma: float, out_dir: Path, seed: int = 0) -> tuple[Path, Path]:
    """PNG copies of the sample's two images with Gaussian noise σ (grey levels).

    σ = 0 returns the sample's own files. The draw is seeded by ``(seed, σ,
    image)``, so every level and image has its own, reproducible noise; an
    existing file is kept (a rerun skips the stages that read it).
    """
    from ..io.images import read_image, write_image_atomic

    if sigma == 0:
        return sample.image1, sample.image2
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, src in enumerate((sample.image1, sample.image2), start=1):
        dst = out_dir / f"noisy_{k}.png"
        if not dst.is_file():
            rng = np.random.default_rng([int(seed), int(round(sigma * 1000)), k])
            colour = read_image(src)[1]
            noisy = np.clip(np.rint(colour + rng.normal(0.0, sigma, colour.shape)), 0, 255)
            write_image_atomic(dst, noisy.astype(np.uint8))
        paths.append(dst)
    return paths[0], paths[1]


def _plane_pixels(sample, k: int) -> np.ndarray:
    labels = sample.labels(1)
    rows, cols = np.mgrid[0:labels.shape[0]:GRID_STEP, 0:labels.shape[1]:GRID_STEP]
    keep = labels[rows, cols] == sample.truth.planes[k].id
    return np.column_stack([cols[keep], rows[keep]]).astype(np.float64)


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(1.0, c))))


def evaluate(levels=DEFAULT_LEVELS, *, runs_dir, samples=None, preset=None, overrides=(),
             seed: int = 0, force: bool = False, command: str = "",
             progress=None) -> NoiseResult:
    """Run the pipeline on the sample at every noise level and score it.

    Parameters
    ----------
    levels : image-noise σ values (grey levels, ≥ 0).
    runs_dir : folder of the run folders ``sigma-<σ>/`` (and their noisy images).
    samples : the sample folder (default the bundled ``data_samples/``).
    preset, overrides : the pipeline's config preset and ``section.key=value``
        overrides (:func:`hafpipe.config.load_config`).
    seed : seed of the noise.
    force : redo every stage.
    command : the command line for the report.
    progress : optional ``progress(message)``.

    Returns
    -------
    NoiseResult
        ``rows``: per level and true plane ``sigma``, ``plane``, ``found``,
        ``found_id``, ``n_inliers``, ``normal_error_deg`` and
        ``h_error_px`` (method → px); ``runs``: per level ``sigma``,
        ``n_matches``, ``n_planes``, ``spurious`` (found-plane ids), ``error``,
        ``seconds``.
    """
    from ..config import load_config
    from ..datasets.sample import read_sample
    from ..geometry import apply_homography, transfer_error
    from ..io.results import Estimates, Normals
    from ..pipeline import Workspace, run_pipeline
    from ..stages import match as match_stage
    from ..stages import summary as summary_stage

    levels = [float(s) for s in levels]
    if not levels or not all(math.isfinite(s) and s >= 0 for s in levels):
        raise InputError(f"noise levels must be numbers ≥ 0 (grey levels), got {levels}")
    sp = read_sample(samples)
    cfg = load_config(preset, list(overrides))
    methods = list(cfg["estimate"]["methods"])
    result = NoiseResult(command=command, levels=levels, methods=methods)
    grids = [_plane_pixels(sp, k) for k in range(len(sp.truth.planes))]
    t_all = time.perf_counter()
    for sigma in counted(levels, progress, "levels", "level"):
        run_dir = Path(runs_dir) / f"sigma-{sigma:g}"
        im1, im2 = noisy_images(sp, sigma, run_dir / "images", seed)
        t0 = time.perf_counter()
        run = {"sigma": sigma, "n_matches": None, "n_planes": 0, "spurious": [],
               "error": None}
        found = []
        try:
            run_pipeline(im1, im2, run_dir, cfg, cameras=(sp.camera1, sp.camera2),
                         overwrite=force, until="normals", progress=steps_only(progress))
            ws = Workspace(run_dir)
            m = match_stage.load(ws)
            s = summary_stage.load(ws)
            est = {p["id"]: p for p in Estimates.load(ws.verified("estimate")).planes}
            nrm = ({p["id"]: p for p in Normals.load(ws.verified("normals")).planes}
                   if ws.exists("normals") else {})
            run["n_matches"], run["n_planes"] = len(m.x1), len(s.planes)
            for p in s.planes:
                truth_k = sp.plane_of(m.x1[np.asarray(p["inliers"], np.int64)])
                votes = np.bincount(truth_k + 1, minlength=len(sp.truth.planes) + 1)
                k = int(np.argmax(votes)) - 1
                majority = votes.max() > 0.5 * votes.sum()
                if k < 0 or not majority:
                    run["spurious"].append(int(p["id"]))
                    continue
                found.append((k, p, est.get(p["id"], {}), nrm.get(p["id"], {})))
        except HafpipeError as exc:
            run["error"] = str(exc)
        run["seconds"] = time.perf_counter() - t0
        result.runs.append(run)
        for k, plane in enumerate(sp.truth.planes):
            mine = [f for f in found if f[0] == k]
            mine.sort(key=lambda f: -f[1]["n_inliers"])
            row = {"sigma": sigma, "plane": plane.name, "found": bool(mine), "found_id": None,
                   "n_inliers": None, "normal_error_deg": None,
                   "h_error_px": {m: None for m in methods}}
            if mine:
                _, p, e, n = mine[0]
                run["spurious"] += [int(f[1]["id"]) for f in mine[1:]]   # splits
                row.update(found_id=int(p["id"]), n_inliers=int(p["n_inliers"]))
                normal = n.get("normal", p.get("normal"))
                if normal is not None:
                    row["normal_error_deg"] = _angle(normal, plane.normal)
                truth_xb = apply_homography(np.asarray(plane.H, float), grids[k])
                for name, r in e.get("methods", {}).items():
                    if r.get("H") is not None:
                        err = transfer_error(np.asarray(r["H"], float), grids[k], truth_xb)
                        row["h_error_px"][name] = float(np.mean(err))
            result.rows.append(row)
        if progress is not None:
            progress(f"σ {sigma:g}: {run['n_planes']} planes, normal errors "
                     + ", ".join(fmt(r["normal_error_deg"], 2) for r in result.rows
                                 if r["sigma"] == sigma))
    result.seconds = time.perf_counter() - t_all
    return result


def summary(result: NoiseResult) -> dict:
    """Per level: planes found, spurious planes, mean normal error, mean H error per method."""
    out = {}
    for sigma in result.levels:
        rows = [r for r in result.rows if r["sigma"] == sigma]
        run = next(r for r in result.runs if r["sigma"] == sigma)
        normals = [r["normal_error_deg"] for r in rows if r["normal_error_deg"] is not None]
        h = {}
        for m in result.methods:
            errs = [r["h_error_px"][m] for r in rows if r["found"]]
            h[m] = (float(np.mean(errs)) if errs and all(e is not None for e in errs)
                    else None)
        out[f"{sigma:g}"] = {"found": sum(r["found"] for r in rows), "planes": len(rows),
                             "spurious": len(run["spurious"]),
                             "mean_normal_error_deg": float(np.mean(normals)) if normals
                             else None, "mean_h_error_px": h, "error": run["error"]}
    return out


def markdown(result: NoiseResult) -> str:
    """The report: the per-level summary, then every plane."""
    s = summary(result)
    lines = ["# The rendered sample at several image-noise levels\n",
             run_header(result.command),
             "`data_samples/` (three planes, exact truth) with Gaussian noise of σ grey levels "
             "added to both 8-bit images, `hafpipe run` with the cameras (the default "
             "configuration unless the command says otherwise). H error: mean transfer "
             "distance to the true H over view 1's pixels of the plane (every "
             f"{GRID_STEP}th); normal: angle to the true normal (camera 1). A found plane is "
             "matched to the true plane most of its inliers lie on. Protocol: the docstring "
             "of `hafpipe/bench/sample_noise.py`.\n"]
    lines.append(markdown_table(
        ["σ (grey levels)", "planes found", "spurious", "mean normal error (°)"]
        + [f"H error {m} (px)" for m in result.methods],
        [[f"{float(k):g}", f"{v['found']}/{v['planes']}", v["spurious"],
          fmt(v["mean_normal_error_deg"], 3)]
         + [fmt(v["mean_h_error_px"][m], 3) for m in result.methods] for k, v in s.items()]))
    lines.append("\n## Every plane\n")
    lines.append(markdown_table(
        ["σ", "plane", "found (id)", "inliers", "normal error (°)"]
        + [f"{m} (px)" for m in result.methods],
        [[f"{r['sigma']:g}", r["plane"], "—" if not r["found"] else str(r["found_id"]),
          "—" if r["n_inliers"] is None else r["n_inliers"], fmt(r["normal_error_deg"], 3)]
         + [fmt(r["h_error_px"][m], 3) for m in result.methods] for r in result.rows]))
    failed = [r for r in result.runs if r["error"]]
    if failed:
        lines.append("\nFailed runs: " + "; ".join(f"σ {r['sigma']:g}: {r['error']}"
                                                   for r in failed) + ".\n")
    return "\n".join(lines) + "\n"


def run(out_dir="docs/bench", levels=DEFAULT_LEVELS, *, runs_dir=None, samples=None,
        preset=None, overrides=(), seed: int = 0, force: bool = False,
        progress=None) -> dict:
    """Measure and write ``sample_noise.md``, ``.csv`` and ``.json`` into ``out_dir``.

    The run folders go to ``<out_dir>/cache/sample-noise/`` unless ``runs_dir``
    is given.
    """
    parts = ["hafpipe bench sample-noise", "--out", str(out_dir)]
    if tuple(levels) != DEFAULT_LEVELS:
        parts += ["--levels", ",".join(f"{float(v):g}" for v in levels)]
    if preset:
        parts += ["--config", str(preset)]
    for o in overrides:
        parts += ["--set", str(o)]
    runs = Path(runs_dir) if runs_dir is not None else Path(out_dir) / "cache" / "sample-noise"
    result = evaluate(levels, runs_dir=runs, samples=samples, preset=preset,
                      overrides=overrides, seed=seed, force=force, command=" ".join(parts),
                      progress=progress)
    rows = [{**{k: v for k, v in r.items() if k != "h_error_px"},
             **{f"h_error_px_{m}": e for m, e in r["h_error_px"].items()}}
            for r in result.rows]
    doc = {"command": result.command, "levels": result.levels, "methods": result.methods,
           "summary": summary(result), "rows": result.rows, "runs": result.runs,
           "seconds": result.seconds}
    return write_report(Path(out_dir), "sample_noise", markdown(result), rows,
                        json.loads(json.dumps(doc)))
