"""``hafpipe bench rhe`` and ``hafpipe bench affine-speed`` — the speed benchmarks.

Options of :func:`hafpipe.bench.rhe_speed.run` and
:func:`hafpipe.bench.affine_speed.run`.
"""
from __future__ import annotations

from pathlib import Path

import click


@click.command("rhe")
@click.option("--pairs", "n_pairs", type=click.IntRange(min=1), default=10,
              show_default=True, help="Point pairs timed.")
@click.option("--patch-size", type=click.IntRange(min=3), default=61, show_default=True,
              help="Patch side in pixels.")
@click.option("--coarse", type=click.IntRange(min=3), default=36, show_default=True,
              help="Coarse angles of the fast search.")
@click.option("--brute-step", "brute_step_deg", type=click.FloatRange(min=0.01, max=45),
              default=0.25, show_default=True, help="Brute-force step, degrees.")
@click.option("--repeats", type=click.IntRange(min=1), default=3, show_default=True,
              help="Runs of the fast estimators (median reported).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--texture", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Grey image used as the plane's texture (default: procedural).")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Also write rhe_speed.md into this directory.")
def rhe_speed_command(n_pairs, patch_size, coarse, brute_step_deg, repeats, seed, texture,
                      out):
    """Time batched RHE against the paper's brute-force loop (ms per point pair).

    \b
    Example:
      hafpipe bench rhe --out docs/bench
    """
    from ...bench.rhe_speed import run

    _, text = run(out, n_pairs=n_pairs, patch_size=patch_size, coarse=coarse,
                  brute_step_deg=brute_step_deg, seed=seed, texture=texture, repeats=repeats)
    click.echo(text)


@click.command("affine-speed")
@click.option("--n", "n", type=click.IntRange(1), default=2000, show_default=True,
              help="ACs of the synthetic scenario.")
@click.option("--radius", type=click.FloatRange(2.0), default=15.0, show_default=True,
              help="Patch half-width in image-1 pixels.")
@click.option("--ecc-n", type=click.IntRange(1), default=200, show_default=True,
              help="ACs refined with ECC per scenario (random subset).")
@click.option("--repeats", type=click.IntRange(1), default=3, show_default=True,
              help="Timing repeats (best kept).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--graf", "graf_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="graf folder (default: ../shared/data/oxford_affine/graf).")
@click.option("--no-graf", is_flag=True, help="Skip the graf scenarios.")
@click.option("--planes", type=click.IntRange(1), default=20, show_default=True,
              help="Synthetic scenes for the epipolar-correction figures.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write affine_speed.{csv,md} and epipolar_gain.csv here.")
@click.pass_context
def affine_speed_command(ctx, n, radius, ecc_n, repeats, seed, graf_dir, no_graf, planes, out):
    """Refinement speed per AC (batched LK vs ECC) and accuracy vs the true Jacobian.

    \b
    Example:
      hafpipe bench affine-speed --out docs/bench
    """
    from ...bench.affine_speed import run

    quiet = (ctx.obj or {}).get("quiet", False)
    log = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    text = run(out, n=n, radius=radius, ecc_n=ecc_n, repeats=repeats, seed=seed,
               graf_dir=False if no_graf else graf_dir, planes=planes, log=log)
    click.echo(text)
