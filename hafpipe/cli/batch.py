"""The click commands ``hafpipe batch`` (over :mod:`hafpipe.pipeline.batch`) and
``hafpipe batch-makefile`` (over :mod:`hafpipe.pipeline.makefile`)."""
from __future__ import annotations

from pathlib import Path

import click

from ..errors import HafpipeError


@click.command("batch-makefile")
@click.argument("sequence", type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder of the sequence; batch.mk is written there.")
@click.option("--config", "preset", default=None, help="Preset or TOML file for every stage.")
@click.option("--hafpipe", default="hafpipe", show_default=True, help="Command that runs hafpipe.")
def batch_makefile_cmd(sequence, out_dir, preset, hafpipe):
    """Write OUT/batch.mk: every consecutive pair of an Oxford-style SEQUENCE.

    One target per stage file of each pair, made by the stage's own command.
    Its default goal goes on past a failed pair (e.g. exit code 3: no common
    plane) and lists the failed pairs with their error at the end (exit 1).

    \b
    Example (what `make batch SEQ=…` does):
      hafpipe batch-makefile ../shared/data/vgg/model_house --out out/model_house
      make -j2 -f out/model_house/batch.mk
    """
    from ..pipeline.makefile import write_makefile

    click.echo(str(write_makefile(sequence, out_dir, hafpipe, preset)))


BATCH_HELP = """Run every pair of SOURCE, each as `hafpipe run` into OUT/<pair>/.

SOURCE is an Oxford-style sequence folder (every consecutive pair, named
<a>-<b> as make batch names them) or a pair-list file: one pair a line,
IMAGE1 IMAGE2 [P1 P2] [name=NAME], '#' comments, paths relative to the
list file (docs/batch.md). Every line is checked before any pair runs.

Writes OUT/batch.json (a row per pair, updated as pairs finish) and, at
the end, OUT/report.html (the batch report, as `hafpipe batch-report OUT`).
A rerun skips what is done (each stage that is up to date) and redoes
the rest; a pair whose worker died is run again. A pair that fails (bad
image, no common plane) is recorded in OUT/batch.json and
OUT/<pair>/failed.txt and the others go on; the batch then lists the
failed pairs and exits with 1 (2: bad SOURCE or options).

\b
Schedulers:
  serial            one pair after the other in this process (no dask)
  local             a dask cluster of --workers processes on this machine
  tcp://HOST:PORT   a running dask scheduler whose workers see the same
                    paths (`dask scheduler`, `dask worker`, dask-jobqueue)

\b
Examples:
  hafpipe batch ../shared/data/vgg/model_house --out out/model_house --config fast
  hafpipe batch pairs.txt --out out/photos --scheduler local --workers 4
  hafpipe batch pairs.txt --out /shared/out --scheduler tcp://node01:8786
"""


@click.command("batch", help=BATCH_HELP)
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: a run folder per pair and batch.json (created if needed).")
@click.option("--scheduler", default="serial", show_default=True,
              metavar="serial|local|tcp://HOST:PORT", help="Where the pairs run (see above).")
@click.option("--workers", type=int, default=None, metavar="N",
              help="Worker processes of --scheduler local (default: the machine's cores).")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True, metavar="N",
              help="OpenCV/BLAS threads of each dask worker process (serial: unchanged).")
@click.option("--config", "preset", default=None, metavar="NAME|FILE",
              help="Preset in configs/ (e.g. default, fast, accurate) or a TOML file, for every pair.")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override one config option of every pair (repeatable).")
@click.option("--wait", type=click.FloatRange(min=0), default=0.0, metavar="SECONDS",
              help="If another hafpipe is writing a pair's run folder, wait up to this many "
                   "seconds for it (default 0: that pair fails at once).")
def batch_cmd(source, out_dir, scheduler, workers, threads, preset, overrides, wait):
    # Help: BATCH_HELP.
    from ..config import load_config
    from ..pipeline.batch import batch_pairs, run_batch
    from .progress import reporter

    cfg = load_config(preset, list(overrides))
    pairs = batch_pairs(source)
    meta = {"source": str(Path(source).absolute()), "config": preset,
            "overrides": list(overrides)}
    result = run_batch(pairs, out_dir, cfg, scheduler=scheduler, workers=workers,
                       threads=threads, wait=wait, progress=reporter("batch"), meta=meta)
    written = [str(result.record)]
    try:   # the batch's page: one row per pair (hafpipe batch-report OUT writes it again)
        from ..eval.batch_report import write_batch_report

        written.append(str(write_batch_report(out_dir)))
    except HafpipeError as exc:
        click.echo(f"hafpipe: warning: no batch report: {exc}", err=True)
    failed = result.failed
    for row in failed:
        click.echo(f"failed: {row['name']}: {row['error']}", err=True)
    n = len(result.rows)
    if failed:
        click.echo(f"batch: {len(failed)} of {n} pairs failed ({', '.join(written)})", err=True)
        raise SystemExit(1)
    click.echo(f"batch: all {n} pairs done ({', '.join(written)})")
