"""``hafpipe bench speed`` and ``hafpipe bench stage-scaling`` — options of
:func:`hafpipe.bench.speed_pipeline.run` and :func:`hafpipe.bench.stage_scaling.run`."""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

import click

from ..params import NumberList


def _command(name: str) -> str:
    argv = sys.argv[1:]
    rest = argv[argv.index(name) + 1:] if name in argv else []
    return " ".join([f"hafpipe bench {name}", *map(shlex.quote, rest)])


@click.command("speed")
@click.option("--old", "old_ref", required=True, metavar="REF|DIR",
              help="The older commit (a git ref, checked out in a temporary worktree) or "
                   "a source tree to compare with.")
@click.option("--runs", type=click.IntRange(min=1), default=3, show_default=True,
              help="`hafpipe run` of the demo per tree (interleaved).")
@click.option("--match-rounds", type=click.IntRange(min=0), default=3, show_default=True,
              help="Rounds of the matching-against-OpenCV timing per tree (0: none).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True,
              help="Folder of speed_pipeline.md, .csv and .json.")
@click.pass_context
def speed_command(ctx, old_ref, runs, match_rounds, out_dir):
    """`hafpipe run` on the demo: an older commit against this tree, interleaved.

    Min and median wall time of the whole run and of each stage, and the
    match stage against OpenCV's own ASIFT (AffineFeature + FLANN) in the
    same process. About 4 minutes with the defaults on 2 cores.

    \b
    Example:
      hafpipe bench speed --old 6b5b578 --out docs/bench
    """
    from ...bench.speed_pipeline import run

    quiet = (ctx.obj or {}).get("quiet", False)
    log = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    paths = run(out_dir, old_ref, runs=runs, match_rounds=match_rounds, progress=log,
                command=_command("speed"))
    click.echo(f"wrote {paths['md']}")


@click.command("stage-scaling")
@click.option("--sizes", type=NumberList(lambda v: v >= 100 and v == int(v),
                                         "need integers ≥ 100"),
              default="1000,3000,10000,30000,100000", show_default=True,
              help="Numbers of matches, comma-separated.")
@click.option("--work", type=click.Path(file_okay=False, path_type=Path),
              default=Path("out/bench-stage-scaling"), show_default=True,
              help="Folder of the run folders (kept).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True,
              help="Folder of stage_scaling.md, .csv, .json and .png.")
@click.pass_context
def stage_scaling_command(ctx, sizes, work, out_dir):
    """Time of the segment, affine, estimate and normals stages against the number of
    matches (synthetic sets on the bundled sample), with a log–log plot.

    \b
    Example:
      hafpipe bench stage-scaling --out docs/bench
    """
    from ...bench.stage_scaling import run

    quiet = (ctx.obj or {}).get("quiet", False)
    log = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    paths = run(out_dir, work, sizes=tuple(int(s) for s in sizes), progress=log,
                command=_command("stage-scaling"))
    click.echo(f"wrote {paths['md']}")
