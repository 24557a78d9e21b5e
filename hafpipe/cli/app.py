"""The ``hafpipe`` command line: a thin click layer over the stages.

Commands are registered here by name and imported only when used, so that
``hafpipe --help`` and the light commands stay fast (no VTK import). Each
command module only parses options and calls a library function.
"""
from __future__ import annotations

import logging
import sys

import click

from ..errors import (EXIT_BUSY, EXIT_NO_PLANE, EXIT_USER_ERROR, HafpipeError, NoPlaneError,
                      RunFolderBusyError)
from ..pipeline.chain import STAGES
from .params import LazyGroup
from .progress import MODES as PROGRESS_MODES

# name -> "module:attribute" of a click command (or group); one command per
# stage of the stage list (hafpipe.pipeline.chain, cheap to import).
COMMANDS = {
    **{s.name: f"hafpipe.cli.stages:{s.name}_cmd" for s in STAGES},
    "run": "hafpipe.cli.stages:run_cmd",
    "batch": "hafpipe.cli.batch:batch_cmd",
    "batch-makefile": "hafpipe.cli.batch:batch_makefile_cmd",
    "batch-report": "hafpipe.cli.report:batch_report_cmd",
    "bench": "hafpipe.cli.bench:bench",
    "eval": "hafpipe.cli.eval:eval_group",
}


@click.group(cls=LazyGroup, lazy=COMMANDS,
             context_settings={"help_option_names": ["-h", "--help"]})
@click.option("-v", "--verbose", count=True, help="More log output (repeatable).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors (no progress either).")
@click.option("--progress", "progress", type=click.Choice(PROGRESS_MODES), default="auto",
              show_default=True, envvar="HAFPIPE_PROGRESS", show_envvar=True,
              help="How long steps show on stderr: bar = a bar with rate and time left, "
                   "plain = one line per step, auto = bar on a terminal, plain otherwise.")
@click.option("-j", "--threads", type=click.IntRange(min=1), default=None, metavar="N",
              envvar="HAFPIPE_THREADS", show_envvar=True,
              help="Threads of OpenCV, the BLAS, numba and hafpipe's own pools "
                   "(ASIFT views, FLANN queries) [default: every core]. Results do not "
                   "depend on it.")
@click.version_option(package_name="hafpipe")
@click.pass_context
def cli(ctx, verbose, quiet, progress, threads):
    """hafpipe — planes of a scene from two images via local affine correspondences.

    \b
    Examples:
      hafpipe run data_samples/corner_1.png data_samples/corner_2.png --out out/corner
      hafpipe bench synthetic --planes 100 --out docs/bench

    \b
    Exit codes: 0 done; 2 a user error (bad option, file or camera);
    3 no common plane in the pair (too few matches, no plane found);
    4 the run folder is in use by another hafpipe (see --wait);
    1 some pairs of a `hafpipe batch` failed (listed).
    Errors are one line on stderr: "hafpipe: error: <message>".

    Progress goes to stderr. On a terminal, matching (per simulated view),
    the segment, affine and estimate stages, batch (per pair), every eval
    (per pair or sequence) and bench synthetic, robustness, affine and
    normals show a bar with count, rate and time left; otherwise (a log, make, a pipe) one
    plain line per step ("[run] match", …). --progress chooses; -q shows
    neither.
    """
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if verbose < 2:  # OpenCV's own log lines would break the one-line errors
        import cv2

        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    from ..threads import set_threads

    ctx.ensure_object(dict)
    ctx.obj["threads"] = set_threads(threads)
    ctx.obj["quiet"] = quiet
    ctx.obj["progress"] = progress


def main(argv=None):
    """Entry point: user errors become one line on stderr and an exit code.

    Exit codes: 0 success; 2 (:data:`~hafpipe.errors.EXIT_USER_ERROR`) a
    :class:`~hafpipe.errors.HafpipeError`, an unreadable or unwritable file, or
    a click usage error; 3 (:data:`~hafpipe.errors.EXIT_NO_PLANE`) a
    :class:`~hafpipe.errors.NoPlaneError` (the pair has no common plane);
    4 (:data:`~hafpipe.errors.EXIT_BUSY`) a
    :class:`~hafpipe.errors.RunFolderBusyError` (another hafpipe holds the
    run folder's lock); 130 interrupted.
    """
    try:
        cli.main(args=argv, prog_name="hafpipe", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("hafpipe: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except HafpipeError as exc:
        click.echo(f"hafpipe: error: {exc}", err=True)
        sys.exit(EXIT_NO_PLANE if isinstance(exc, NoPlaneError)
                 else EXIT_BUSY if isinstance(exc, RunFolderBusyError) else EXIT_USER_ERROR)
    except OSError as exc:
        click.echo(f"hafpipe: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
                   err=True)
        sys.exit(EXIT_USER_ERROR)


if __name__ == "__main__":  # pragma: no cover
    main()
