"""``hafpipe bench stage-scaling`` — time of the segment, affine, estimate and normals
stages against the number of matches (1 000 to 100 000).

The match sets are synthesized on the bundled calibrated sample
(``data_samples/``, its exact truth): ``(1 − outliers)·N`` points drawn at
random pixels of the true planes in image 1 (each plane by its share of the
pixels), ``x2 = H x1`` plus N(0, ``noise_px``²) per coordinate, the affine
the Jacobian of H at x1 times (1 + N(0, ``affine_rel``²)) per entry; the
rest are outliers (uniform x1, x2 in the images, affines near the identity).
Each set goes through the real pipeline (``run_pipeline`` up to the normals,
the sample's cameras, the default configuration) with the match stage
replaced by the synthetic set, and each stage's ``run`` is timed (wall and
CPU seconds) in this process. Linear growth shows as a slope of 1 in the
log–log plot (``stage_scaling.png``); the table also gives each stage's
time per 1 000 matches.
"""
from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..report import fmt, markdown_table, run_header, write_report

DEFAULT_SIZES = (1000, 3000, 10000, 30000, 100000)
STAGES = ("fundamental", "segment", "affine", "estimate", "normals")
#: The stages whose time should grow linearly (issue 14).
LINEAR = ("segment", "affine", "normals")


@dataclass
class ScalingRow:
    """One match set: its size and each stage's wall and CPU seconds."""

    n_matches: int
    seconds: dict = field(default_factory=dict)
    cpu: dict = field(default_factory=dict)
    n_planes: int = 0


def synthetic_matches(n: int, seed: int = 0, outliers: float = 0.2, noise_px: float = 0.5,
                      affine_rel: float = 0.05, sample=None):
    """A :class:`~hafpipe.io.runfiles.MatchSet` of ``n`` matches on the sample's planes."""
    from ..datasets.sample import read_sample
    from ..geometry import affine_from_homography, apply_homography
    from ..io.runfiles import MatchSet

    sample = sample or read_sample()
    rng = np.random.default_rng(seed)
    lab = sample.labels(1)
    h, w = lab.shape
    planes = [p for p in sample.truth.planes if np.any(lab == p.id)]
    n_in = int(round((1.0 - outliers) * n))
    pix = [np.flatnonzero(lab.ravel() == p.id) for p in planes]
    share = np.array([len(p) for p in pix], float)
    which = rng.choice(len(planes), n_in, p=share / share.sum())
    x1 = np.zeros((n, 2))
    x2 = np.zeros((n, 2))
    A = np.zeros((n, 2, 2))
    lab2 = sample.labels(2)
    for k, p in enumerate(planes):
        sel = np.flatnonzero(which == k)
        got = np.zeros((0, 2))
        while len(got) < len(sel):  # points that both images see on this plane
            flat = rng.choice(pix[k], 2 * len(sel) + 16)
            c = np.c_[flat % w, flat // w] + rng.uniform(-0.5, 0.5, (len(flat), 2))
            y = np.round(apply_homography(p.H, c)).astype(np.int64)
            ok = (y[:, 0] >= 0) & (y[:, 0] < w) & (y[:, 1] >= 0) & (y[:, 1] < h)
            ok[ok] = lab2[y[ok, 1], y[ok, 0]] == p.id
            got = np.vstack([got, c[ok]])
        x1[sel] = got[:len(sel)]
        x2[sel] = apply_homography(p.H, x1[sel]) + rng.normal(0, noise_px, (len(sel), 2))
        J = affine_from_homography(p.H, x1[sel])
        A[sel] = J * (1.0 + rng.normal(0, affine_rel, J.shape))
    out = np.arange(n_in, n)
    x1[out] = rng.uniform([0, 0], [w - 1, h - 1], (len(out), 2))
    x2[out] = rng.uniform([0, 0], [w - 1, h - 1], (len(out), 2))
    A[out] = np.eye(2) + rng.normal(0, 0.3, (len(out), 2, 2))
    order = rng.permutation(n)
    return MatchSet(x1=x1[order], x2=x2[order], A=A[order],
                    ratio=rng.uniform(0.3, 0.8, n), size1=rng.uniform(4, 20, n),
                    labels=np.full(n, -1, dtype=np.int64), source="asift")


def measure(work_dir, sizes=DEFAULT_SIZES, seed: int = 0, progress=None) -> list[ScalingRow]:
    """Run the pipeline on each synthetic set; every stage of :data:`STAGES` timed."""
    import importlib

    from ..config import load_config
    from ..datasets.sample import read_sample
    from ..pipeline.runner import run_pipeline
    from ..stages import match as match_stage

    sample = read_sample()
    cfg = load_config(None, ["render.overlays=false", "render.export_3d=false",
                             "render.render_3d=false"])
    rows = []
    work = Path(work_dir)
    mods = {s: importlib.import_module(f"hafpipe.stages.{s}") for s in STAGES}
    originals = {s: m.run for s, m in mods.items()}
    original_match = match_stage.run
    try:
        for n in sizes:
            row = ScalingRow(int(n))
            ms = synthetic_matches(int(n), seed=seed, sample=sample)
            match_stage.run = lambda job, ms=ms: ms

            def timed(name):
                def run(job):
                    t, c = time.perf_counter(), time.process_time()
                    result = originals[name](job)
                    row.seconds[name] = time.perf_counter() - t
                    row.cpu[name] = time.process_time() - c
                    return result
                return run

            for s, m in mods.items():
                m.run = timed(s)
            folder = work / f"n{n}"
            shutil.rmtree(folder, ignore_errors=True)
            run_pipeline(sample.image1, sample.image2, folder, cfg,
                         cameras=(sample.camera1, sample.camera2), until="normals")
            from ..stages import segment as segment_stage
            from ..pipeline.workspace import Workspace

            labels = segment_stage.load(Workspace(folder)).labels
            row.n_planes = int(len(np.unique(labels[labels >= 0])))
            rows.append(row)
            if progress is not None:
                progress(f"{n} matches: " + ", ".join(f"{s} {row.seconds.get(s, math.nan):.2f} s"
                                                      for s in STAGES))
    finally:
        match_stage.run = original_match
        for s, m in mods.items():
            m.run = originals[s]
    return rows


def slopes(rows: list[ScalingRow], cpu: bool = False) -> dict:
    """Least-squares slope of log(time) against log(matches) per stage (1 = linear);
    of the CPU seconds with ``cpu``."""
    out = {}
    for s in STAGES:
        pts = [(r.n_matches, (r.cpu if cpu else r.seconds)[s]) for r in rows
               if (r.cpu if cpu else r.seconds).get(s, 0) > 0]
        if len(pts) >= 2:
            n, t = np.log(np.array(pts)).T
            out[s] = float(np.polyfit(n, t, 1)[0])
    return out


def plot(rows: list[ScalingRow], path) -> Path:
    """Log–log time against matches, one line per stage, with a slope-1 guide."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    n = np.array([r.n_matches for r in rows], float)
    for s in STAGES:
        t = np.array([r.seconds.get(s, np.nan) for r in rows])
        ax.plot(n, t, "o-", label=s, lw=2 if s in LINEAR else 1)
    ref = np.nanmax([rows[0].seconds.get(s, np.nan) for s in LINEAR])
    ax.plot(n, ref * n / n[0], "k--", lw=0.8, label="linear (slope 1)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("matches")
    ax.set_ylabel("stage wall time (s)")
    ax.set_title("Stage time against matches (synthetic sets, calibrated sample)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def report(rows: list[ScalingRow], command: str) -> tuple[str, list[dict], dict]:
    sl = slopes(rows)
    header = ["matches", "planes", *[f"{s} (s)" for s in STAGES]]
    body = [[str(r.n_matches), str(r.n_planes), *[fmt(r.seconds.get(s), 3) for s in STAGES]]
            for r in rows]
    per_k = [["per 1 000 matches", "", *[fmt(1000 * r.seconds.get(s, math.nan) / r.n_matches, 3)
                                        for s in STAGES]] for r in rows[-1:]]
    md = "\n".join([
        "# Stage time against the number of matches", "", run_header(command), "",
        "Synthetic match sets on the bundled calibrated sample (20 % outliers, 0.5 px "
        "noise, 5 % affine noise; `hafpipe.bench.stage_scaling`), each through the real "
        "pipeline up to the normals with the default configuration; wall seconds of "
        "each stage's `run` in one process. ![scaling](stage_scaling.png)", "",
        markdown_table(header, body + per_k), "",
        "Log–log slope of the wall time (1 = linear): "
        + ", ".join(f"{s} {v:.2f}" for s, v in sl.items()) + "; of the CPU time: "
        + ", ".join(f"{s} {v:.2f}" for s, v in slopes(rows, cpu=True).items()) + ".",
        ""])
    csv_rows = [dict(n_matches=r.n_matches, stage=s, seconds=r.seconds.get(s),
                     cpu_seconds=r.cpu.get(s), n_planes=r.n_planes)
                for r in rows for s in STAGES]
    return md, csv_rows, dict(rows=csv_rows, slopes=sl, cpu_slopes=slopes(rows, cpu=True))


def run(out_dir, work_dir, sizes=DEFAULT_SIZES, seed: int = 0, progress=None,
        command: str = "hafpipe bench stage-scaling") -> dict:
    """Measure, plot and write ``stage_scaling.md/.csv/.json/.png`` into ``out_dir``."""
    rows = measure(work_dir, sizes, seed, progress)
    md, csv_rows, js = report(rows, command)
    paths = write_report(out_dir, "stage_scaling", md, csv_rows, js)
    paths["png"] = plot(rows, Path(out_dir) / "stage_scaling.png")
    return paths
