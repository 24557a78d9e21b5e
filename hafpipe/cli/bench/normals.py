"""``hafpipe bench normals`` — options of :func:`hafpipe.bench.normals.run`."""
from __future__ import annotations

from pathlib import Path

import click

from ...bench.normals import DEFAULT_DATA, MODEL_HOUSE_PAIRS, run
from ..progress import reporter


def _parse_pairs(ctx, param, value):
    if value is None:
        return MODEL_HOUSE_PAIRS
    pairs = []
    for item in value.split(","):
        a, sep, b = item.strip().partition("-")
        if not sep or not (a.isdigit() and b.isdigit()):
            raise click.BadParameter(f"{item!r}: expected views like 000-001")
        pairs.append((a, b))
    return tuple(pairs)


@click.command("normals")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True,
              help="Folder of normals.md and normals.csv.")
@click.option("--config", "preset", default="default", show_default=True,
              help="Preset (configs/NAME.toml) or TOML file of every pipeline run.")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Extra option for every run (repeatable; reported in normals.md).")
@click.option("--work", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Cached pipeline run folders [default: out/bench-normals].")
@click.option("--data", "data_root", type=click.Path(file_okay=False, path_type=Path),
              default=None, help=f"Shared data folder [default: {DEFAULT_DATA}].")
@click.option("--pairs", callback=_parse_pairs, default=None,
              help="Model House view pairs [default: 000-001,001-002,002-003,003-004].")
@click.option("--rhe-pairs", type=click.IntRange(min=0), default=10, show_default=True,
              help="Point pairs of the RHE timing (0 skips it).")
@click.option("--force", is_flag=True, help="Redo every pipeline stage.")
def normals_command(out_dir, preset, overrides, work, data_root, pairs, rhe_pairs, force):
    """Surface normals and RHE measured on data_samples and the VGG Model House.

    Writes normals.md (tables, command, date, machine) and normals.csv.

    \b
    Example:
      hafpipe bench normals --out docs/bench
    """
    md = run(out_dir, preset=preset, work=work, data_root=data_root, pairs=pairs,
             overrides=overrides, rhe_pairs=rhe_pairs, force=force, progress=reporter())
    click.echo(f"wrote {md}")
