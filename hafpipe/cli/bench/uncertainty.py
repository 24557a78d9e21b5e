"""``hafpipe bench uncertainty`` — options of :func:`hafpipe.bench.uncertainty.run`."""
from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ...bench.uncertainty import DEFAULT_SIGMAS, run
from ..params import NumberList
from ..progress import reporter


@click.command("uncertainty")
@click.option("--scenes", type=click.IntRange(min=1), default=20, show_default=True,
              help="Synthetic scenes per noise level.")
@click.option("--draws", type=click.IntRange(min=2), default=25, show_default=True,
              help="Noise draws per scene.")
@click.option("--sigmas", type=NumberList(lambda v: np.isfinite(v) and v > 0,
                                          "need one or more positive numbers"),
              default=",".join(f"{s:g}" for s in DEFAULT_SIGMAS),
              show_default=True, help="Point noise levels σ (px), comma-separated.")
@click.option("--points", type=click.IntRange(min=8), default=30, show_default=True,
              help="Fitted correspondences per scene.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every draw.")
@click.option("--no-real", is_flag=True, help="Skip the real planes (Model House).")
@click.option("--data", "data_root", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Shared data folder (default ../shared/data).")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("out/cache/bench-uncertainty"), show_default=True,
              help="Match cache folder of the real pairs.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True, help="Output folder.")
def uncertainty_command(scenes, draws, sigmas, points, seed, no_real, data_root, cache_dir,
                        out_dir):
    """Predicted covariance of H and of the normal against the actual spread.

    Synthetic scenes with known noise (coverage of 1σ / 2σ, HA, HAF, 3PT,
    DLT) and the Model House planes (predicted transfer σ against the error
    over the ground truth's floor). Writes uncertainty.md and uncertainty.csv
    into --out.

    \b
    Examples:
      hafpipe bench uncertainty --out docs/bench
      hafpipe bench uncertainty --scenes 5 --draws 10 --no-real --out /tmp/bench
    """
    args = ["hafpipe", "bench", "uncertainty", "--out", str(out_dir)]
    defaults = {"scenes": 20, "draws": 25, "points": 30, "seed": 0}
    for k, v in (("scenes", scenes), ("draws", draws), ("points", points), ("seed", seed)):
        if v != defaults[k]:
            args += [f"--{k}", str(v)]
    if tuple(sigmas) != tuple(DEFAULT_SIGMAS):
        args += ["--sigmas", ",".join(f"{s:g}" for s in sigmas)]
    if no_real:
        args.append("--no-real")
    md = run(out_dir, scenes=scenes, draws=draws, sigmas=sigmas, points=points, seed=seed,
             real=not no_real, data_root=data_root, cache_dir=cache_dir,
             command=" ".join(args), progress=reporter())
    click.echo(f"wrote {md}")
