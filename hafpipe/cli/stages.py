"""Click commands of the pipeline stages: they parse options and call the runner.

One command per stage of :data:`hafpipe.pipeline.chain.STAGES` (help text
from the list); each reads and writes the run folder given by ``--out``
(:func:`hafpipe.pipeline.runner.run_command`). The first one, ``match``,
also takes the images; ``run`` chains them all
(:func:`hafpipe.pipeline.runner.run_pipeline`).
"""
from __future__ import annotations

from pathlib import Path

import click

from ..config import load_config
from ..pipeline.chain import NAMES, STAGES, stage

STAGE_NAMES = [s.name for s in STAGES]

IMAGE = click.Path(exists=False, dir_okay=False, path_type=Path)


def common(f):
    """--out, --config, --set, --force: shared by every stage command."""
    f = click.option("--force", is_flag=True, help="Redo even if the output is up to date.")(f)
    f = click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
                     help="Override one config option (repeatable), e.g. --set segment.threshold=2.5")(f)
    f = click.option("--config", "preset", default=None, metavar="NAME|FILE",
                     help="Preset in configs/ (e.g. default, fast, accurate) or a TOML file.")(f)
    f = click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
                     help="Run folder (created if needed).")(f)
    return f


def pair_inputs(f):
    """IMAGE1 IMAGE2, --cameras, --matches: the inputs of ``match`` and ``run``."""
    f = click.option("--matches", "matches_file", type=click.Path(dir_okay=False, path_type=Path),
                     default=None,
                     help="External correspondences instead of matching (text "
                          "'x1 y1 x2 y2 [label]', AdelaideRMF .mat or _pts.txt).")(f)
    f = click.option("--cameras", nargs=2, type=click.Path(dir_okay=False, path_type=Path),
                     default=None, metavar="P1 P2",
                     help="Oxford-style 3×4 projection matrices of the two views.")(f)
    f = click.argument("image2", type=IMAGE)(f)
    return click.argument("image1", type=IMAGE)(f)


def _progress(ctx, label):
    quiet = (ctx.obj or {}).get("quiet", False)
    if quiet:
        return None

    def report(step):
        click.echo(f"[{label}] {step}", err=True)
    return report


EXAMPLES = {
    "fundamental": "hafpipe fundamental --out out/corner --set fundamental.method=ransac8",
    "segment": "hafpipe segment --out out/corner --set segment.threshold=2.5 --set segment.max_planes=4",
    "affine": "hafpipe affine --out out/corner --source delaunay --source refined",
    "estimate": "hafpipe estimate --out out/corner --set 'estimate.methods=[\"opencv\",\"ha@refined\",\"rhe-min\"]'",
    "normals": "hafpipe normals --out out/corner",
    "render": "hafpipe render --out out/corner --set render.render_3d=false",
}


def _stage_command(name: str, summary: str | None = None, extra_options=()):
    help_text = (f"{summary or stage(name).summary}\n\nReads the earlier stages' files in the run "
                 f"folder DIR (--out) and writes its own; skipped when up to date.\n\n\b\nExample:\n  "
                 f"{EXAMPLES[name]}")

    @click.command(name=name, help=help_text)
    @common
    @click.pass_context
    def cmd(ctx, out_dir, preset, overrides, force, **extra):
        from ..pipeline.runner import run_command

        overrides = list(overrides)
        if extra.get("sources"):  # affine --source …: shorthand for affine.sources
            overrides.append("affine.sources=[" + ",".join(f'"{s}"' for s in extra["sources"]) + "]")
        cfg = load_config(preset, overrides)
        path = run_command(name, cfg, out_dir, overwrite=force)
        click.echo(str(path))
    for opt in extra_options:
        cmd = opt(cmd)
    return cmd


@click.command("match")
@pair_inputs
@common
@click.pass_context
def match_cmd(ctx, image1, image2, cameras, matches_file, out_dir, preset, overrides, force):
    """ASIFT matching: matches.npz, each match with its local affine frame.

    \b
    Example:
      hafpipe match data_samples/corner_1.png data_samples/corner_2.png --out out/corner
    """
    from ..pipeline.runner import run_command

    cfg = load_config(preset, list(overrides))
    inputs = dict(image1=image1, image2=image2, cameras=cameras, matches_file=matches_file)
    click.echo(str(run_command("match", cfg, out_dir, overwrite=force,
                               progress=_progress(ctx, "match"), inputs=inputs)))


RUN_HELP = f"""All stages: {' → '.join(STAGE_NAMES)}.

Stages whose outputs are up to date with their inputs and config are
skipped (--force redoes them); the normals only for calibrated runs.
Results: DIR/summary.json, pictures in DIR/render/.

\b
Examples:
  hafpipe run data_samples/corner_1.png data_samples/corner_2.png \\
      --cameras data_samples/corner_1.P data_samples/corner_2.P --out out/corner
  hafpipe run A.png B.png --matches A_B_pts.txt --out out/ab --set segment.threshold=4
"""


@click.command("run", help=RUN_HELP)
@pair_inputs
@click.option("--until", type=click.Choice(NAMES), default=None,
              help="Stop after this stage (the summary is still written).")
@common
@click.pass_context
def run_cmd(ctx, image1, image2, cameras, matches_file, until, out_dir, preset, overrides, force):
    # Help: RUN_HELP (the stage order comes from the stage list).
    from ..pipeline.runner import run_pipeline

    cfg = load_config(preset, list(overrides))
    path = run_pipeline(image1, image2, out_dir, cfg, cameras=cameras, matches_file=matches_file,
                        overwrite=force, until=until, progress=_progress(ctx, "run"))
    click.echo(str(path))


fundamental_cmd = _stage_command("fundamental")
segment_cmd = _stage_command("segment")
affine_cmd = _stage_command(
    "affine", extra_options=(click.option("--source", "sources", multiple=True,
                                          type=click.Choice(["delaunay", "asift", "refined"]),
                                          help="AC source (repeatable); default: affine.sources."),))


def _estimate_summary() -> str:
    from ..methods import AC_SOURCES, describe

    return (stage("estimate").summary +
            "\n\n\b\nMethods (estimate.methods: NAME or NAME@SOURCE,\n"
            f"SOURCE = {' | '.join(AC_SOURCES)} for the AC methods):\n" + describe())


estimate_cmd = _stage_command("estimate", _estimate_summary())
normals_cmd = _stage_command("normals")
render_cmd = _stage_command("render")


@click.command("summary")
@common
def summary_cmd(out_dir, preset, overrides, force):
    """Collect the run folder's results into DIR/summary.json."""
    from ..pipeline.runner import run_command

    cfg = load_config(preset, list(overrides))
    click.echo(str(run_command("summary", cfg, out_dir, overwrite=force)))
