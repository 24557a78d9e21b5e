"""``hafpipe bench robustness`` — options of :func:`hafpipe.bench.robustness.run`."""
from __future__ import annotations

from pathlib import Path

import click

from ...bench.robustness import METHODS, method_rows, run
from ..params import NameList, NumberList
from ..progress import reporter


@click.command("robustness")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True, help="Output folder.")
@click.option("--seeds", type=click.IntRange(min=1), default=100, show_default=True,
              help="Data sets per outlier ratio.")
@click.option("--max-iterations", type=click.IntRange(min=1), default=1000, show_default=True,
              help="Iteration cap of every RANSAC (hafpipe and OpenCV).")
@click.option("--outliers", "ratios",
              type=NumberList(lambda v: 0 <= v < 1, "outlier percentages must be in [0, 100)",
                              scale=0.01), default="50,70,80,90",
              show_default=True, help="Outlier percentages.")
@click.option("--points", type=click.IntRange(min=10), default=1000, show_default=True,
              help="Correspondences per data set.")
@click.option("--sigma", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Point noise (px) on both images.")
@click.option("--affine-noise", type=click.FloatRange(min=0), default=0.02, show_default=True,
              help="Affines multiplied by I + N(0, this).")
@click.option("--threshold", type=click.FloatRange(min=0, min_open=True), default=3.0,
              show_default=True, help="Inlier threshold on the transfer error (px).")
@click.option("--fail-px", type=click.FloatRange(min=0, min_open=True), default=5.0,
              show_default=True, help="Failure: mean error on the true points above this (px).")
@click.option("--speed-trials", type=click.IntRange(min=1), default=30, show_default=True,
              help="Data sets of the speed table.")
@click.option("--methods", type=NameList(), default=None,
              help="Rows, comma-separated: labels of the default table "
                   f"({', '.join(METHODS)}) or registered method names "
                   "(hafpipe estimate --help) [default: the table].")
@click.option("--blas-threads", type=click.IntRange(min=0), default=1, show_default=True,
              help="OpenBLAS threads during the benchmark (0: leave as is).")
def robustness_command(out_dir, seeds, max_iterations, ratios, points, sigma, affine_noise,
                       threshold, fail_px, speed_trials, methods, blas_threads):
    """Failure rate and iterations vs outlier ratio; speed vs OpenCV.

    Writes robustness.csv and robustness.md into --out, and the speed table
    (HA, HAF, 3PT with the compiled kernels and the numpy reference, against
    OpenCV RANSAC and USAC_MAGSAC) as the estimator section of speed.md there
    (its other sections are kept).

    \b
    Examples:
      hafpipe bench robustness --out docs/bench
      hafpipe bench robustness --seeds 10 --outliers 50,90 --methods HA-RSC,'cv2 RANSAC' --out /tmp/bench
    """
    if methods is not None:
        method_rows(methods)    # InputError naming --methods, before any work
    md = run(out_dir, seeds=seeds, ratios=ratios, points=points, sigma=sigma,
             affine_noise=affine_noise, threshold=threshold, max_iterations=max_iterations,
             fail_px=fail_px, speed_trials=speed_trials, blas_threads=blas_threads,
             methods=methods, progress=reporter())
    click.echo(Path(md).read_text(encoding="utf-8"))
    click.echo(f"wrote {md}")
