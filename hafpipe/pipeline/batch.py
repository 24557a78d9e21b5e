"""``hafpipe batch``: many image pairs, each a ``hafpipe run`` into its own run folder.

The pairs come from an Oxford-style sequence (every consecutive pair, named
``<a>-<b>`` as ``make batch`` names them: :func:`sequence_pairs`) or from a
pair-list file (:mod:`hafpipe.io.pairlist`); :func:`batch_pairs` reads
either and checks everything before any pair runs.

Each pair is one task, :func:`run_pair`: :func:`~hafpipe.pipeline.runner.
run_pipeline` (the code of ``hafpipe run``) into ``OUT/<name>/``, so

* a rerun of the batch skips what is done (the runner skips every stage
  whose output is up to date) and redoes what is not;
* a pair whose process died midway (a killed worker, a lost machine) is
  simply run again: the run folder's lock is a :func:`fcntl.flock`, which
  the kernel releases with the dead process; files are written atomically,
  the temporary files of the dead run are removed and the stages it did
  not record are redone;
* a pair that fails (a bad image: :class:`~hafpipe.errors.InputError`; no
  common plane: :class:`~hafpipe.errors.NoPlaneError`) is recorded with its
  one-line message in the batch record and in ``OUT/<name>/failed.txt`` (as
  ``make batch`` keeps it), and the other pairs go on.

:func:`run_batch` runs the tasks ``serial`` (in this process; dask is not
imported) or on a dask.distributed cluster (``local``: a
:class:`~distributed.LocalCluster` of worker processes on this machine;
``tcp://HOST:PORT``: a running scheduler, see :mod:`hafpipe.pipeline.
batch_dask`) and keeps ``OUT/batch.json`` (:mod:`hafpipe.io.batchrecord`)
up to date as pairs finish. Progress: ``step(done, total, "pairs",
"pair")`` and one line per finished pair.
"""
from __future__ import annotations

import json
import logging
import os
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import HafpipeError, InputError, NoPlaneError
from ..io.atomic import write_text_atomic
from ..io.batchrecord import BATCH_FILE, save_batch
from ..io.pairlist import PairEntry, read_pair_list
from ..progress import step, steps_only
from .batch_dask import check_scheduler, run_on_dask
from .makefile import FAILED

log = logging.getLogger(__name__)

__all__ = ["SCHEDULERS", "BatchResult", "batch_pairs", "sequence_pairs", "run_pair",
           "run_batch", "error_line", "pair_row", "default_workers"]

#: The schedulers that need no address (``tcp://HOST:PORT`` is the third kind).
SCHEDULERS = ("serial", "local")

#: Seconds between two rewrites of batch.json at least (raised for a large
#: record: at most about 5 % of the time goes to writing it).
MIN_WRITE_INTERVAL = 1.0


def sequence_pairs(seq_dir) -> list[PairEntry]:
    """Every consecutive pair of an Oxford-style sequence, named ``<a>-<b>``.

    The pairs of :meth:`hafpipe.datasets.vgg.Sequence.pairs` (with both
    ``.P`` files where the sequence has them), as ``make batch`` runs them.

    Raises
    ------
    InputError
        Not a sequence, or one with fewer than two usable views.
    """
    from ..datasets.vgg import read_sequence

    seq = read_sequence(Path(seq_dir))
    pairs = []
    for a, b in seq.pairs():
        cams = (a.P.resolve(), b.P.resolve()) if a.P is not None and b.P is not None else None
        pairs.append(PairEntry(f"{a.id}-{b.id}", a.image.resolve(), b.image.resolve(), cams))
    if not pairs:
        raise InputError(f"{seq_dir}: no pair of consecutive views with images"
                         " (and .P files, where some view has one)")
    return pairs


def batch_pairs(source) -> list[PairEntry]:
    """The pairs of ``source``: a sequence folder or a pair-list file, all checked.

    Parameters
    ----------
    source : path-like
        A folder: an Oxford-style sequence (:func:`sequence_pairs`); a file:
        a pair list (:func:`hafpipe.io.pairlist.read_pair_list`).

    Returns
    -------
    list of PairEntry

    Raises
    ------
    InputError
        ``source`` is missing, or a line of the list (named) or the sequence is bad.
    """
    source = Path(source)
    if source.is_dir():
        return sequence_pairs(source)
    if source.exists():
        return read_pair_list(source)
    raise InputError(f"no such sequence folder or pair list: {source}")


def error_line(exc: BaseException) -> str:
    """The one-line message of ``exc`` as ``hafpipe`` would print it (without
    ``hafpipe: error:``); unexpected errors get their type."""
    if isinstance(exc, HafpipeError):
        return str(exc)
    if isinstance(exc, OSError):
        return f"{exc.strerror or exc}: {exc.filename or ''}".rstrip(": ")
    return f"internal error: {type(exc).__name__}: {exc}"


def pair_row(pair: PairEntry, status: str, error: str | None, seconds: float | None = None,
             n_planes: int | None = None) -> dict:
    """The row of ``batch.json`` of ``pair`` (:data:`hafpipe.io.batchrecord.ROW_KEYS`,
    and ``cameras``)."""
    return {"name": pair.name, "folder": pair.name, "image1": str(pair.image1),
            "image2": str(pair.image2),
            "cameras": [str(p) for p in pair.cameras] if pair.cameras else None,
            "status": status, "error": error,
            "seconds": None if seconds is None else round(seconds, 3), "n_planes": n_planes}


def _set_threads(threads: int) -> None:
    import cv2

    from ..threads import set_threads

    set_threads(int(threads))
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


def run_pair(pair: PairEntry, out_dir, cfg: dict, wait: float = 0.0,
             threads: int | None = None, progress=None) -> dict:
    """Run one pair of a batch into ``out_dir/<name>/``: the task of every scheduler.

    Never raises for a pair that fails: its error becomes the row's
    ``status``/``error`` and ``out_dir/<name>/failed.txt`` (``hafpipe:
    error: MESSAGE``, after the traceback for an unexpected error); a pair
    that succeeds removes that file.

    Parameters
    ----------
    pair : PairEntry
    out_dir : path-like
        The batch's output folder (absolute on a cluster: workers see the
        same paths).
    cfg : dict
        The resolved configuration.
    wait : float
        Seconds to wait for a run folder another hafpipe holds.
    threads : int, optional
        Threads of this process (:func:`hafpipe.threads.set_threads`: OpenCV,
        the BLAS, numba, hafpipe's pools), set when
        several pairs share a machine; None leaves them.
    progress : Progress, optional
        Passed to the pipeline (its steps; serial batches).

    Returns
    -------
    dict
        The pair's row of ``batch.json`` (:mod:`hafpipe.io.batchrecord`).
    """
    from .runner import run_pipeline

    if threads is not None:
        _set_threads(threads)
    folder = Path(out_dir) / pair.name
    t0 = time.perf_counter()
    detail = None
    try:
        summary = run_pipeline(pair.image1, pair.image2, folder, cfg, cameras=pair.cameras,
                               progress=progress, wait=wait)
        n_planes = json.loads(Path(summary).read_text()).get("n_planes")
        (folder / FAILED).unlink(missing_ok=True)
        return pair_row(pair, "done", None, time.perf_counter() - t0, n_planes)
    except Exception as exc:   # recorded, never fatal: the other pairs go on
        status = "no_plane" if isinstance(exc, NoPlaneError) else "failed"
        message = error_line(exc)
        if not isinstance(exc, (HafpipeError, OSError)):
            detail = traceback.format_exc()
            log.error("pair %s: %s\n%s", pair.name, message, detail)
    seconds = time.perf_counter() - t0
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(folder / FAILED, (detail or "") + f"hafpipe: error: {message}\n")
    except (OSError, HafpipeError) as exc:
        log.warning("pair %s: cannot write %s: %s", pair.name, FAILED, exc)
    return pair_row(pair, status, message, seconds, None)


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class _Record:
    """The rows finished so far and ``batch.json``, rewritten at most every
    :data:`MIN_WRITE_INTERVAL` seconds (or 20 × the last write's time)."""

    def __init__(self, path: Path, n_pairs: int, meta: dict):
        self.path = path
        self.rows: dict[int, dict] = {}
        self.meta = {**meta, "n_pairs": n_pairs, "complete": False, "started": _now()}
        self.next_write = 0.0
        self.write(force=True)

    def add(self, index: int, row: dict) -> None:
        self.rows[index] = row
        self.write()

    def write(self, force: bool = False, complete: bool = False) -> None:
        now = time.monotonic()
        if not force and now < self.next_write:
            return
        self.meta.update(complete=complete, updated=_now())
        save_batch(self.path, [self.rows[i] for i in sorted(self.rows)], **self.meta)
        took = time.monotonic() - now
        self.next_write = time.monotonic() + max(MIN_WRITE_INTERVAL, 20 * took)


@dataclass
class BatchResult:
    """What :func:`run_batch` did.

    Attributes
    ----------
    rows : list of dict
        Every pair's row, in input order (:mod:`hafpipe.io.batchrecord`).
    record : Path
        ``OUT/batch.json``.
    """

    rows: list[dict] = field(default_factory=list)
    record: Path | None = None

    @property
    def failed(self) -> list[dict]:
        """The rows of the pairs that did not finish with ``done``."""
        return [r for r in self.rows if r["status"] != "done"]


def _announce(progress, row: dict, done: int, total: int) -> None:
    if row["status"] == "done":
        text = f"{row['name']}: done in {row['seconds']:.1f} s, {row['n_planes']} planes"
    else:
        text = f"{row['name']}: {row['status']}: {row['error']}"
    if progress is not None:
        progress(text)
    step(progress, done, total, "pairs", "pair")


def run_batch(pairs: Sequence[PairEntry], out_dir, cfg: dict, scheduler: str = "serial",
              workers: int | None = None, threads: int = 1, wait: float = 0.0,
              progress=None, meta: dict | None = None) -> BatchResult:
    """Run every pair (:func:`run_pair`) into ``out_dir`` and keep ``batch.json``.

    Parameters
    ----------
    pairs : sequence of PairEntry
        From :func:`batch_pairs`; names unique.
    out_dir : path-like
        The batch's output folder (created): ``<name>/`` per pair and ``batch.json``.
    cfg : dict
        The resolved configuration of every pair.
    scheduler : str
        ``serial`` (in this process, one pair after the other), ``local``
        (a dask LocalCluster of ``workers`` processes) or the address of a
        running dask scheduler (``tcp://HOST:PORT``).
    workers : int, optional
        Worker processes of ``local`` (default: the machine's cores).
    threads : int
        OpenCV and BLAS threads of each dask worker process (serial: the
        process's own setting is kept).
    wait : float
        Seconds a pair waits for a run folder another hafpipe holds.
    progress : Progress, optional
        A line per finished pair and ``step(done, total, "pairs", "pair")``;
        serial batches also pass on the steps of each pair's stages.
    meta : dict, optional
        Extra top-level fields of ``batch.json`` (``source``, ``config``).

    Returns
    -------
    BatchResult
        The rows in input order; a failed pair is a row, not an exception.

    Notes
    -----
    ``local`` starts its worker processes with multiprocessing's *spawn*,
    which imports the calling script again: a script that calls this with
    ``scheduler="local"`` needs the usual ``if __name__ == "__main__":``
    guard.

    Raises
    ------
    InputError
        Duplicate pair names, an output folder that cannot be made, an
        unknown scheduler or one that cannot be reached.
    """
    pairs = list(pairs)
    names = [p.name for p in pairs]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(f"two pairs are named {dup!r}: each needs its own run folder")
    check_scheduler(scheduler, workers)
    out_dir = Path(out_dir).absolute()
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir} is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create {out_dir}: {exc.strerror}") from None
    record = _Record(out_dir / BATCH_FILE, len(pairs),
                     {**(meta or {}), "scheduler": scheduler})
    total = len(pairs)
    step(progress, 0, total, "pairs", "pair")
    done = 0

    def finished(index: int, row: dict) -> None:
        nonlocal done
        done += 1
        record.add(index, row)
        _announce(progress, row, done, total)

    complete = False
    try:
        if scheduler == "serial":
            inner = steps_only(progress)
            for i, pair in enumerate(pairs):
                finished(i, run_pair(pair, out_dir, cfg, wait=wait, progress=inner))
        else:
            def failed(index: int, exc: Exception) -> None:
                message = error_line(exc)
                if type(exc).__name__ == "KilledWorker":   # dask gave up on the pair
                    tries = getattr(exc, "allowed_failures", None)
                    last = getattr(getattr(exc, "last_worker", None), "address", None)
                    message = (f"the {'' if tries is None else f'{tries + 1} '}dask workers "
                               "that ran it all died (killed or out of memory?)"
                               + (f"; the last was {last}" if last else ""))
                finished(index, pair_row(pairs[index], "failed", message))

            run_on_dask(pairs, run_pair, (str(out_dir), cfg, wait, threads), scheduler,
                        workers or default_workers(), threads, finished, failed)
        complete = True
    finally:
        record.write(force=True, complete=complete and len(record.rows) == total)
    rows = [record.rows[i] for i in sorted(record.rows)]
    return BatchResult(rows, record.path)


def default_workers() -> int:
    """Worker processes of a local cluster by default: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):   # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)
