"""``hafpipe batch-makefile``: the click command over :mod:`hafpipe.pipeline.makefile`."""
from __future__ import annotations

from pathlib import Path

import click


@click.command("batch-makefile")
@click.argument("sequence", type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder of the sequence; batch.mk is written there.")
@click.option("--config", "preset", default=None, help="Preset or TOML file for every stage.")
@click.option("--hafpipe", default="hafpipe", show_default=True, help="Command that runs hafpipe.")
def batch_makefile_cmd(sequence, out_dir, preset, hafpipe):
    """Write OUT/batch.mk: every consecutive pair of an Oxford-style SEQUENCE.

    One target per stage file of each pair, made by the stage's own command.
    Its default goal goes on past a failed pair (e.g. exit code 3: no common
    plane) and lists the failed pairs with their error at the end (exit 1).

    \b
    Example (what `make batch SEQ=…` does):
      hafpipe batch-makefile ../shared/data/vgg/model_house --out out/model_house
      make -j2 -f out/model_house/batch.mk
    """
    from ..pipeline.makefile import write_makefile

    click.echo(str(write_makefile(sequence, out_dir, hafpipe, preset)))
