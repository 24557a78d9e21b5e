"""``hafpipe bench synthetic`` — options of :func:`hafpipe.bench.synthetic.run`."""
from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ...bench.synthetic import DEFAULT_SIGMAS, K_NEIGHBOURS, run
from ..params import NumberList
from ..progress import reporter


@click.command("synthetic")
@click.option("--planes", type=click.IntRange(min=1), default=100, show_default=True,
              help="Planes per noise level.")
@click.option("--sigmas", type=NumberList(lambda v: np.isfinite(v) and v >= 0,
                                          "need one or more non-negative numbers"),
              default=",".join(f"{s:g}" for s in DEFAULT_SIGMAS),
              show_default=True, help="Point noise levels σ (px), comma-separated.")
@click.option("--points", type=click.IntRange(min=K_NEIGHBOURS + 1), default=50,
              show_default=True, help="Points per plane.")
@click.option("--affine-noise", type=click.FloatRange(min=0), default=0.02, show_default=True,
              help="Regime 2: affines multiplied by I + N(0, this).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every draw.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True, help="Output folder.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG figures.")
def synthetic_command(planes, sigmas, points, affine_noise, seed, out_dir, no_plots):
    """Accuracy on synthetic planes, as in the paper's Figs. 2–3.

    Writes synthetic.csv, synthetic.md and PNG plots into --out.

    \b
    Examples:
      hafpipe bench synthetic --out docs/bench
      hafpipe bench synthetic --planes 20 --sigmas 0.5,1 --no-plots --out /tmp/bench
    """
    md = run(out_dir, planes=planes, sigmas=sigmas, points=points, affine_noise=affine_noise,
             seed=seed, plots=not no_plots, progress=reporter())
    click.echo(f"wrote {md}")
