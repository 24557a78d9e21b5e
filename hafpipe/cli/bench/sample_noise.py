"""``hafpipe bench sample-noise`` — options of :func:`hafpipe.bench.sample_noise.run`."""
from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ...bench.sample_noise import DEFAULT_LEVELS, run
from ..params import NumberList
from ..progress import reporter


@click.command("sample-noise")
@click.option("--levels", type=NumberList(lambda v: np.isfinite(v) and v >= 0,
                                          "need numbers ≥ 0 (grey levels)"),
              default=",".join(f"{s:g}" for s in DEFAULT_LEVELS), show_default=True,
              help="Image-noise σ in grey levels, comma-separated (0: the sample as bundled).")
@click.option("--config", "preset", default=None, help="Config preset name or TOML file.")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override one pipeline option (repeatable).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the noise.")
@click.option("--runs", "runs_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Folder of the run folders [default: OUT/cache/sample-noise].")
@click.option("--force", is_flag=True, help="Redo every stage (after editing hafpipe's code).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True, help="Output folder.")
def sample_noise_command(levels, preset, overrides, seed, runs_dir, force, out_dir):
    """The main job on the rendered sample with image noise added.

    hafpipe run (with the cameras) on data_samples/ with Gaussian noise of
    each σ grey levels; per level the planes found and spurious, the normal
    errors and every method's H error against the exact truth. Writes
    sample_noise.md, .csv and .json into --out.

    \b
    Examples:
      hafpipe bench sample-noise --out docs/bench
      hafpipe bench sample-noise --levels 0,10 --set match.max_tilt=2 --out /tmp/bench
    """
    paths = run(out_dir, tuple(levels), runs_dir=runs_dir, preset=preset,
                overrides=overrides, seed=seed, force=force, progress=reporter())
    click.echo(f"wrote {paths['md']}")
