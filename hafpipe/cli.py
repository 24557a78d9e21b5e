"""The ``hafpipe`` command line: a thin click layer over the stages.

Commands are registered here by name and imported only when used, so that
``hafpipe --help`` and the light commands stay fast (no VTK import). Each
command module only parses options and calls a library function.
"""
from __future__ import annotations

import importlib
import logging
import sys

import click

from .errors import HafpipeError

# name -> "module:attribute" of a click command (or group)
COMMANDS = {
    "match": "hafpipe.commands:match_cmd",
    "fundamental": "hafpipe.commands:fundamental_cmd",
    "segment": "hafpipe.commands:segment_cmd",
    "affine": "hafpipe.commands:affine_cmd",
    "estimate": "hafpipe.commands:estimate_cmd",
    "normals": "hafpipe.commands:normals_cmd",
    "render": "hafpipe.commands:render_cmd",
    "run": "hafpipe.commands:run_cmd",
    "summary": "hafpipe.commands:summary_cmd",
    "batch-makefile": "hafpipe.batch:batch_makefile_cmd",
    "bench": "hafpipe.bench.cli:bench",
    "eval": "hafpipe.eval.cli:eval_group",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args, lazy=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy or {})

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self.lazy))

    def get_command(self, ctx, name):
        if name in self.lazy:
            module, attr = self.lazy[name].split(":")
            return getattr(importlib.import_module(module), attr)
        return super().get_command(ctx, name)


class NameList(click.ParamType):
    """A comma-separated list of names, optionally from a fixed set of choices."""

    name = "names"

    def __init__(self, choices=None):
        self.choices = choices

    def convert(self, value, param, ctx):
        if isinstance(value, (list, tuple)):
            return list(value)
        items = [v.strip() for v in str(value).split(",") if v.strip()]
        if not items:
            self.fail("expected a comma-separated list", param, ctx)
        if self.choices is not None:
            bad = [v for v in items if v not in self.choices]
            if bad:
                self.fail(f"unknown {', '.join(bad)} (choose from {', '.join(self.choices)})",
                          param, ctx)
        return items


class NumberList(click.ParamType):
    """A comma-separated list of numbers → tuple of floats, each times ``scale``.

    ``valid(v)`` is checked on every scaled value (``requirement`` is the
    error when one fails); values given as a list or tuple (from Python)
    are taken as already scaled.
    """

    name = "list"

    def __init__(self, valid=None, requirement="need one or more numbers", scale=1.0):
        self.valid, self.requirement, self.scale = valid, requirement, scale

    def convert(self, value, param, ctx):
        if isinstance(value, (tuple, list)):
            return tuple(float(v) for v in value)
        try:
            vals = tuple(float(v) * self.scale for v in str(value).split(",") if v.strip())
        except ValueError:
            self.fail(f"{value!r} is not a comma-separated list of numbers", param, ctx)
        if not vals or (self.valid is not None and not all(self.valid(v) for v in vals)):
            self.fail(f"{value!r}: {self.requirement}", param, ctx)
        return vals


@click.group(cls=LazyGroup, lazy=COMMANDS,
             context_settings={"help_option_names": ["-h", "--help"]})
@click.option("-v", "--verbose", count=True, help="More log output (repeatable).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors.")
@click.version_option(package_name="hafpipe")
@click.pass_context
def cli(ctx, verbose, quiet):
    """hafpipe — planes of a scene from two images via local affine correspondences.

    \b
    Examples:
      hafpipe run data_samples/corner_1.png data_samples/corner_2.png --out out/corner
      hafpipe bench synthetic --planes 100 --out docs/bench
    """
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if verbose < 2:  # OpenCV's own log lines would break the one-line errors
        import cv2

        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    ctx.ensure_object(dict)
    ctx.obj["quiet"] = quiet


def main(argv=None):
    """Entry point: user errors become one line on stderr and exit code 2."""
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
        sys.exit(2)
    except OSError as exc:
        click.echo(f"hafpipe: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
                   err=True)
        sys.exit(2)


if __name__ == "__main__":  # pragma: no cover
    main()
