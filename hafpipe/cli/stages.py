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
from .params import NumberList
from ..methods.registry import AC_SOURCES
from ..pipeline.chain import INPUTS, NAMES, STAGES, stage
from .progress import reporter

STAGE_NAMES = [s.name for s in STAGES]

IMAGE = click.Path(exists=False, dir_okay=False, path_type=Path)


WAIT_HELP = ("If another hafpipe is writing the run folder, wait up to this many seconds "
             "for it (default 0: refuse at once, exit code 4).")


def common(f, force: bool = True):
    """--out, --config, --set, --wait and --force: the options of the stage
    commands (``force`` False: no --force, and --out must be an existing run
    folder)."""
    f = click.option("--wait", "wait", type=click.FloatRange(min=0), default=0.0,
                     metavar="SECONDS", show_default=False, help=WAIT_HELP)(f)
    if force:
        f = click.option("--force", is_flag=True, help="Redo even if the output is up to date.")(f)
    f = click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
                     help="Override one config option (repeatable), e.g. --set segment.threshold=2.5")(f)
    f = click.option("--config", "preset", default=None, metavar="NAME|FILE",
                     help="Preset in configs/ (e.g. default, fast, accurate) or a TOML file.")(f)
    f = click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
                     help="Run folder (created if needed)." if force
                     else "Run folder of an earlier run.")(f)
    return f


FOCAL_HELP = ("{what} (one for both images, or F1,F2), for photos without .P files "
              "or EXIF focal length; the principal point is the image centre. --cameras "
              "and [cameras] K1 take precedence; it overrides the EXIF tags.")


def _positive(v):
    return v > 0 and v != float("inf")


def focal_option(focal_px, focal_35mm):
    """``(kind, values)`` for :func:`hafpipe.pipeline.inputs.collect_inputs`
    from ``--focal-px`` / ``--focal-35mm`` (at most one), or None."""
    if focal_px and focal_35mm:
        raise click.UsageError("give --focal-px or --focal-35mm, not both")
    if focal_px:
        return ("px", tuple(focal_px))
    if focal_35mm:
        return ("35mm", tuple(focal_35mm))
    return None


def pair_inputs(f):
    """IMAGE1 IMAGE2, --cameras, --matches, --focal-px, --focal-35mm: the inputs
    of ``match`` and ``run``."""
    f = click.option("--focal-35mm", "focal_35mm", default=None, metavar="F[,F2]",
                     type=NumberList(_positive, "need one or two positive numbers (mm)"),
                     help=FOCAL_HELP.format(what="35 mm equivalent focal length in mm, "
                                                 "width-based: f_px = F / 36 × long side"))(f)
    f = click.option("--focal-px", "focal_px", default=None, metavar="F[,F2]",
                     type=NumberList(_positive, "need one or two positive numbers (px)"),
                     help=FOCAL_HELP.format(what="Focal length in pixels"))(f)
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
    # "[label] line" on stderr, bars on a terminal, None with -q (hafpipe.cli.progress).
    return reporter(label)


EXAMPLES = {
    "match": "hafpipe match data_samples/corner_1.png data_samples/corner_2.png "
             "--out out/corner\n  hafpipe match A.jpg B.jpg --focal-px 1450,1480 --out out/ab"
             "   # a focal length per image",
    "fundamental": "hafpipe fundamental --out out/corner --set fundamental.method=ransac8",
    "segment": "hafpipe segment --out out/corner --set segment.threshold=2.5 --set segment.max_planes=4",
    "affine": "hafpipe affine --out out/corner --source delaunay --source refined",
    "estimate": "hafpipe estimate --out out/corner --set 'estimate.methods=[\"opencv\",\"ha@refined\",\"rhe-min\"]'",
    "normals": "hafpipe normals --out out/corner",
    "render": "hafpipe render --out out/corner --set render.render_3d=false",
    "summary": "hafpipe summary --out out/corner",
    "report": "hafpipe report --out out/corner      # → out/corner/report.html",
}
"""An example command line per stage, for ``--help`` (a stage without one shows none)."""


def _estimate_summary() -> str:
    from ..methods import describe

    return (stage("estimate").summary +
            "\n\n\b\nMethods (estimate.methods: NAME or NAME@SOURCE,\n"
            f"SOURCE = {' | '.join(AC_SOURCES)} for the AC methods):\n" + describe())


#: A stage's first help paragraph when it is not its summary line: a
#: function, called each time the help is shown (the method registry can
#: grow after import).
SUMMARIES = {"estimate": _estimate_summary}


class StageCommand(click.Command):
    """A stage command whose help text is built when it is shown
    (``help_text()``), so that it lists what is registered by then."""

    def __init__(self, *args, help_text=None, **kwargs):
        self._help_text = help_text
        super().__init__(*args, **kwargs)

    @property
    def help(self):
        return self._help_text() if self._help_text is not None else None

    @help.setter
    def help(self, value):   # click.Command.__init__ assigns it: the text is help_text()
        pass


CHECKS = ("Refuses, naming the command to run, when a file it reads is missing, was changed "
          "since it was written, comes from another run or was made with other options than "
          "this command's.")
SUMMARY_CHECKS = ("Reports files of one run only: refuses, naming the command to run, when the "
                  "inputs or matches are missing, changed since written or from another run, "
                  "and leaves out such F, planes, ACs, estimates or normals. Its config is the "
                  "one the files were made with (never written to config.resolved.json).")


def _help_text(name: str) -> str:
    st = stage(name)
    summary = SUMMARIES[name]() if name in SUMMARIES else st.summary
    text = summary
    if set(st.reads) - {INPUTS}:
        text += ("\n\nReads the earlier stages' files in the run folder DIR (--out) and writes "
                 "its own; " + ("skipped when up to date." if st.fingerprinted
                                else "rewritten every time.") +
                 " " + (CHECKS if st.fingerprinted else SUMMARY_CHECKS))
    if EXAMPLES.get(name):
        text += f"\n\n\b\nExample:\n  {EXAMPLES[name]}"
    return text


def _stage_command(name: str, extra_options=()):
    """The click command of stage ``name``: the common options (no --force for
    an unfingerprinted stage), ``extra_options``, progress reports for
    stages with :attr:`~hafpipe.pipeline.chain.Stage.progress` (not with -q)."""
    st = stage(name)

    @click.pass_context
    def cmd(ctx, out_dir, preset, overrides, wait, force=False, **extra):
        from ..pipeline.runner import run_command

        overrides = list(overrides)
        if extra.get("sources"):  # affine --source …: shorthand for affine.sources
            overrides.append("affine.sources=[" + ",".join(f'"{s}"' for s in extra["sources"]) + "]")
        inputs = None
        if "image1" in extra:     # match: the run's inputs
            inputs = {k: extra[k] for k in ("image1", "image2", "cameras", "matches_file")}
            inputs["focal"] = focal_option(extra["focal_px"], extra["focal_35mm"])
        cfg = load_config(preset, overrides)
        path = run_command(name, cfg, out_dir, overwrite=force,
                           progress=_progress(ctx, name) if st.progress else None, inputs=inputs,
                           wait=wait)
        click.echo(str(path))
    cmd = common(cmd, force=st.fingerprinted)
    for opt in extra_options:     # before the common options in --help
        cmd = opt(cmd)
    return click.command(name=name, cls=StageCommand, help_text=lambda: _help_text(name))(cmd)


RUN_HELP = f"""All stages: {' → '.join(STAGE_NAMES)}.

Stages whose outputs are up to date with their inputs and config (and
intact: every file there with its checksum) are skipped (--force redoes
them); the normals only for calibrated runs. Bad inputs or options are
refused before anything is written; one hafpipe at a time writes DIR
(--wait). Results: DIR/summary.json, pictures in DIR/render/, all of it
on one page that opens from disk: DIR/report.html.

\b
Examples:
  hafpipe run data_samples/corner_1.png data_samples/corner_2.png \\
      --cameras data_samples/corner_1.P data_samples/corner_2.P --out out/corner
  hafpipe run A.png B.png --matches A_B_pts.txt --out out/ab --set segment.threshold=4
  hafpipe run IMG_1.jpg IMG_2.jpg --out out/photos        # K from the EXIF focal length
  hafpipe run A.png B.png --focal-35mm 28 --out out/ab    # no EXIF: 28 mm equivalent

Calibration, the first known wins: --cameras, [cameras] K1 in the config,
--focal-px / --focal-35mm, the EXIF focal length of both images; else the
run is uncalibrated (no normals). summary.json says which ("calibration")
and warns when the focal length contradicts the matches.
"""


@click.command("run", help=RUN_HELP)
@pair_inputs
@click.option("--until", type=click.Choice(NAMES), default=None,
              help="Stop after this stage (the summary is still written).")
@common
@click.pass_context
def run_cmd(ctx, image1, image2, cameras, matches_file, focal_px, focal_35mm, until, out_dir,
            preset, overrides, wait, force):
    # Help: RUN_HELP (the stage order comes from the stage list).
    from ..pipeline.runner import run_pipeline

    focal = focal_option(focal_px, focal_35mm)
    cfg = load_config(preset, list(overrides))
    path = run_pipeline(image1, image2, out_dir, cfg, cameras=cameras, matches_file=matches_file,
                        focal=focal, overwrite=force, until=until,
                        progress=_progress(ctx, "run"), wait=wait)
    click.echo(str(path))


#: Options of a stage command besides the common ones.
EXTRA_OPTIONS = {
    "match": (pair_inputs,),
    "affine": (click.option("--source", "sources", multiple=True, type=click.Choice(AC_SOURCES),
                            help="AC source (repeatable); default: affine.sources."),),
}

#: One command per stage of the stage list, ``hafpipe.cli.stages.<name>_cmd``.
STAGE_COMMANDS = {s.name: _stage_command(s.name, EXTRA_OPTIONS.get(s.name, ())) for s in STAGES}
globals().update({f"{n}_cmd": c for n, c in STAGE_COMMANDS.items()})
