"""``hafpipe batch-report``: the click command over :mod:`hafpipe.eval.batch_report`."""
from __future__ import annotations

from pathlib import Path

import click


@click.command("batch-report")
@click.argument("out_dir", metavar="OUT", type=click.Path(file_okay=False, path_type=Path))
def batch_report_cmd(out_dir):
    """Write OUT/report.html: one row per pair of the batch in OUT.

    Reads OUT/batch.json (written by `hafpipe batch`) when it is there, else
    scans the pair folders of OUT (`make batch`: summary.json, failed.txt).
    Per pair: status, planes, time, the one-line error of a failed pair,
    a link to the pair's own report.html, and, for views of a calibrated VGG
    sequence with 3D points, the ground-truth planes found and their normal
    errors (the rules of `hafpipe eval planes`); charts of planes, time and
    normal error per pair. The page opens from disk, with no network.

    \b
    Example (make batch's `report` rule runs it):
      hafpipe batch-report out/model_house     # → out/model_house/report.html
    """
    from ..eval.batch_report import write_batch_report

    click.echo(str(write_batch_report(out_dir)))
