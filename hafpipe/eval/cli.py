"""``hafpipe eval …`` — evaluations on real data (each defined in its own module)."""
from __future__ import annotations

import click

from ..cli import LazyGroup

EVALS = {
    "vgg": "hafpipe.eval.vgg:vgg_command",
    "adelaide": "hafpipe.eval.adelaide:adelaide_command",
    "homogr": "hafpipe.eval.homogr:homogr_command",
}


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


@click.group("eval", cls=LazyGroup, lazy=EVALS)
def eval_group():
    """Accuracy on real data sets with ground truth; markdown, CSV and JSON reports."""
