"""``hafpipe bench scale`` — options of :func:`hafpipe.bench.scale.run`."""
from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path

import click

from ...bench.scale import DEFAULT_SIZES, MODES, run
from ..params import NumberList


@click.command("scale")
@click.option("--sizes", type=NumberList(lambda v: math.isfinite(v) and 0.01 <= v <= 100,
                                         "need megapixels in [0.01, 100]"),
              default=",".join(f"{s:g}" for s in DEFAULT_SIZES), show_default=True,
              help="Image sizes in megapixels, comma-separated (0.3: the sample as it is).")
@click.option("--modes", default=",".join(MODES), show_default=True,
              help="uncalibrated, calibrated or both, comma-separated.")
@click.option("--config", "preset", default=None,
              help="Preset (configs/NAME.toml) or TOML file of every run [default: default].")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Extra option for every run (repeatable).")
@click.option("--by-stage", is_flag=True,
              help="Also redo each stage of the largest size alone, for its own peak memory.")
@click.option("--work", type=click.Path(file_okay=False, path_type=Path),
              default=Path("out/bench-scale"), show_default=True,
              help="Folder of the resized inputs and the runs (kept).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True,
              help="Folder of scale.md, scale.csv and scale.json.")
@click.pass_context
def scale_command(ctx, sizes, modes, preset, overrides, by_stage, work, out_dir):
    """Peak memory and wall time of `hafpipe run` against image size (0.3–24 MP).

    The bundled sample resized to each size, run uncalibrated and calibrated
    in child processes one after the other; H, normals and plane labels
    compared with the 1 MP run's. About 20 minutes on 2 cores with
    --by-stage (make bench-scale).

    \b
    Examples:
      hafpipe bench scale --out docs/bench
      hafpipe bench scale --sizes 0.3,1,3 --modes calibrated --out /tmp/scale
    """
    quiet = (ctx.obj or {}).get("quiet", False)
    log = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    mode_list = tuple(m.strip() for m in modes.split(",") if m.strip())
    argv = sys.argv[1:]
    rest = argv[argv.index("scale") + 1:] if "scale" in argv else []
    command = " ".join(["hafpipe bench scale", *map(shlex.quote, rest)])
    md = run(out_dir, work, sizes=sizes, modes=mode_list, preset=preset, overrides=overrides,
             by_stage=by_stage, command=command, log=log)
    click.echo(f"wrote {md}")


@click.command("working-size")
@click.option("--sides", type=NumberList(lambda v: v >= 16 and v == int(v),
                                         "need integers ≥ 16"),
              default="1000,1400,1800,2000", show_default=True,
              help="Working sizes (match.max_image_side) tried, comma-separated.")
@click.option("--data", "data_root", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Shared data folder with homogr/ [default: ../shared/data].")
@click.option("--work", type=click.Path(file_okay=False, path_type=Path),
              default=Path("out/bench-scale"), show_default=True,
              help="Folder of the resized sample (shared with bench scale).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True,
              help="Folder of working_size.md, .csv and .json.")
@click.pass_context
def working_size_command(ctx, sides, data_root, work, out_dir):
    """ASIFT matching time, memory and accuracy of large pairs against the working size.

    The sample resized to 24 MP and the 1712 px homogr pairs (when
    ../shared/data has them), each size in its own process.

    \b
    Example:
      hafpipe bench working-size --out docs/bench
    """
    from ...bench.common import DATA_ROOT
    from ...bench.working_size import run as run_working_size

    quiet = (ctx.obj or {}).get("quiet", False)
    log = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    argv = sys.argv[1:]
    rest = argv[argv.index("working-size") + 1:] if "working-size" in argv else []
    command = " ".join(["hafpipe bench working-size", *map(shlex.quote, rest)])
    md = run_working_size(out_dir, work, sides=tuple(int(s) for s in sides),
                          data_root=data_root or DATA_ROOT, command=command, log=log)
    click.echo(f"wrote {md}")
