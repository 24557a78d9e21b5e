"""``hafpipe eval …`` — evaluations on real data (each defined in its own module)."""
from __future__ import annotations

from pathlib import Path

import click

from .params import LazyGroup

EVALS = {
    "vgg": "hafpipe.eval.vgg:vgg_command",
    "adelaide": "hafpipe.eval.adelaide:adelaide_command",
    "homogr": "hafpipe.eval.homogr:homogr_command",
}


def report_options(json_help: str):
    """DIRECTORY, --out, --json: the arguments every evaluation command takes."""
    def decorate(f):
        f = click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path),
                         default=None, help=json_help)(f)
        f = click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
                         default=Path("docs/results"), show_default=True,
                         help="Output folder.")(f)
        return click.argument("directory", type=click.Path(path_type=Path))(f)
    return decorate


#: --config of the evaluations that run the pipeline's stages.
config_option = click.option("--config", "config", default=None,
                             help="Config preset name (configs/NAME.toml) or TOML file.")


@click.group("eval", cls=LazyGroup, lazy=EVALS)
def eval_group():
    """Accuracy on real data sets with ground truth; markdown, CSV and JSON reports."""
