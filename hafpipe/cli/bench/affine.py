"""``hafpipe bench affine`` — options of :func:`hafpipe.bench.affine.run_bench`."""
from __future__ import annotations

import shlex
from pathlib import Path

import click

from ...bench.affine import (DATASETS, ECC_TIMING_ACS, METHODS, SOURCES, SPARSE_DRAWS,
                             SPARSE_POINTS, plane_methods, run_bench)
from ...errors import InputError
from ..params import NameList
from ..progress import reporter


@click.command("affine")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("docs/bench"), show_default=True, help="Output folder.")
@click.option("--datasets", type=NameList(DATASETS), default=",".join(DATASETS), show_default=True,
              help="Data sets to run (comma-separated).")
@click.option("--config", "preset", default=None, metavar="NAME|FILE",
              help="Preset name (configs/NAME.toml) or TOML file.")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override one config option (repeatable), e.g. --set match.method=sift")
@click.option("--data", "data_root", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Shared data folder (default ../shared/data).")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("out/cache/bench-affine"), show_default=True,
              help="Match cache folder.")
@click.option("--no-cache", is_flag=True, help="Match afresh and cache nothing.")
@click.option("--sparse", "sparse_points", type=click.IntRange(0), default=SPARSE_POINTS,
              show_default=True, help="Points per draw of the sparse setting (0 = skip).")
@click.option("--draws", "sparse_draws", type=click.IntRange(0), default=SPARSE_DRAWS,
              show_default=True, help="Draws per plane of the sparse setting.")
@click.option("--ecc-n", type=click.IntRange(0), default=ECC_TIMING_ACS, show_default=True,
              help="ACs per pair timed with ECC (0 = skip).")
@click.option("--methods", type=NameList(), default=",".join(METHODS), show_default=True,
              help="Registered methods of the homography part (AC methods run once per "
                   "AC source, methods needing F only where it is known, RHE never).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.pass_context
def affine_command(ctx, out_dir, datasets, preset, overrides, data_root, cache_dir, no_cache,
                   sparse_points, sparse_draws, ecc_n, methods, seed):
    """Accuracy of each AC source vs the true Jacobian, and HA/HAF homographies with each.

    Writes affine.md and affine.csv into --out.

    \b
    Examples:
      hafpipe bench affine --out docs/bench
      hafpipe bench affine --datasets data_samples,graf --out /tmp/bench
    """
    say = reporter() or (lambda m: None)    # lines (and a bar per pair); nothing with -q
    args = ["hafpipe", "bench", "affine", "--out", str(out_dir), "--datasets", ",".join(datasets)]
    if preset:
        args += ["--config", str(preset)]
    for o in overrides:
        args += ["--set", o]
    if data_root is not None:
        args += ["--data", str(data_root)]
    if sparse_points != SPARSE_POINTS:
        args += ["--sparse", str(sparse_points)]
    if sparse_draws != SPARSE_DRAWS:
        args += ["--draws", str(sparse_draws)]
    if ecc_n != ECC_TIMING_ACS:
        args += ["--ecc-n", str(ecc_n)]
    if tuple(methods) != METHODS:
        args += ["--methods", ",".join(methods)]
    if seed:
        args += ["--seed", str(seed)]
    try:
        plane_methods(True, SOURCES, methods)       # unknown names fail before any work
    except InputError as exc:
        raise click.BadParameter(str(exc), param_hint="--methods") from None
    # Any other input error (data, config) reaches hafpipe.cli.main: one line, exit 2.
    run_bench(datasets, out_dir, preset=preset, overrides=overrides,
              cache_dir=None if no_cache else cache_dir, data_root=data_root,
              sparse_points=sparse_points, sparse_draws=sparse_draws, seed=seed, ecc_n=ecc_n,
              command=shlex.join(args), log_fn=say, methods=tuple(methods))
    say(f"wrote {out_dir / 'affine.md'} and {out_dir / 'affine.csv'}")
