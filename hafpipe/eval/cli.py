"""``hafpipe eval …`` — evaluations on real data (each defined in its own module)."""
from __future__ import annotations

import importlib

import click

from ..cli import LazyGroup

EVALS = {
    "vgg": "hafpipe.eval.vgg:vgg_command",
    "adelaide": "hafpipe.eval.adelaide:adelaide_command",
    "homogr": "hafpipe.eval.homogr:homogr_command",
}


class _EvalGroup(LazyGroup):
    """A :class:`LazyGroup` that leaves out commands whose module is not installed.

    ``hafpipe eval --help`` then lists what is there instead of failing with
    a traceback; running a missing command gives click's "No such command".
    Any other import error (a bug inside a present module) still propagates.
    """

    def get_command(self, ctx, name):
        if name in self.lazy:
            module = self.lazy[name].split(":")[0]
            try:
                importlib.import_module(module)
            except ModuleNotFoundError as exc:
                if exc.name == module:
                    return None
                raise
        return super().get_command(ctx, name)

    def list_commands(self, ctx):
        return [n for n in super().list_commands(ctx) if self.get_command(ctx, n) is not None]


@click.group("eval", cls=_EvalGroup, lazy=EVALS)
def eval_group():
    """Accuracy on real data sets with ground truth; markdown, CSV and JSON reports."""
