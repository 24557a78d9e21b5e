"""The batch's pairs on dask.distributed: a local cluster or a running scheduler.

dask is imported here, and only when a batch uses it (``--scheduler local``
or ``tcp://HOST:PORT``); a serial batch never imports it.

* ``local``: a :class:`distributed.LocalCluster` of ``workers`` processes
  with one thread each (a pair is one task, so a worker runs one pair at a
  time), started for the batch and stopped after it. Each worker process
  runs OpenCV and the BLAS with ``threads`` threads (``cv2.setNumThreads``
  in the task; ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``,
  ``MKL_NUM_THREADS`` through dask's ``distributed.nanny.pre-spawn-environ``,
  set before the process starts): workers sharing a machine do not fight
  over its cores.
* ``tcp://HOST:PORT`` (or ``tls://``): a scheduler started elsewhere
  (``dask scheduler``, dask-jobqueue …) with workers that see the same
  paths (a shared file system) and run the same hafpipe version (checked on
  the workers present at the start). Their BLAS threads are their nanny's
  setting (dask's default: 1).

Pairs are submitted in input order, at most :data:`WINDOW` at a time (a
list of 100 000 pairs does not load the scheduler with 100 000 tasks at
once). A worker that dies while running a pair (killed, out of memory, its
machine lost) makes dask run the pair again on another worker, up to the
scheduler's ``distributed.scheduler.allowed-failures`` (3 by default); a
pair whose workers died that often is recorded as failed.
"""
from __future__ import annotations

import logging
import re

from ..errors import InputError

log = logging.getLogger(__name__)

__all__ = ["WINDOW", "check_scheduler", "run_on_dask"]

#: Pairs submitted to the scheduler at most at once (more as they finish).
WINDOW = 1000

_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):\d{1,5}$")

#: The BLAS/OpenMP thread variables set in a local cluster's worker processes.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def check_scheduler(scheduler: str, workers: int | None) -> None:
    """Refuse a scheduler that is none of ``serial``, ``local``, ``tcp://HOST:PORT``
    (or ``tls://``), and ``workers`` with any but ``local`` (without importing dask).

    Raises
    ------
    InputError
    """
    if scheduler not in ("serial", "local") and not _ADDRESS.match(scheduler):
        raise InputError(f"--scheduler must be serial, local or tcp://HOST:PORT, "
                         f"got {scheduler!r}")
    if workers is not None:
        if scheduler != "local":
            raise InputError("--workers is for --scheduler local (a cluster's workers are "
                             "started with `dask worker` or dask-jobqueue)")
        if workers < 1:
            raise InputError(f"--workers must be at least 1, got {workers}")


def _import_distributed():
    try:
        import dask
        import distributed
    except ImportError:   # pragma: no cover - dask is a dependency
        raise InputError("--scheduler local or tcp://… needs dask.distributed: "
                         "pip install 'dask[distributed]' (pinned in requirements.lock)") from None
    return dask, distributed


def _hafpipe_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("hafpipe")
    except PackageNotFoundError:   # pragma: no cover - run from a source tree
        return "unknown"


def _check_workers(client, scheduler: str) -> None:
    """The workers present run this hafpipe (InputError otherwise)."""
    mine = _hafpipe_version()
    try:
        theirs = client.run(_hafpipe_version)
    except Exception as exc:   # a worker cannot unpickle hafpipe's function
        raise InputError(f"the workers of {scheduler} cannot run hafpipe "
                         f"({type(exc).__name__}: {exc}): install it there") from None
    other = {w: v for w, v in theirs.items() if v != mine}
    if other:
        w, v = next(iter(other.items()))
        raise InputError(f"worker {w} of {scheduler} runs hafpipe {v}, this is {mine} "
                         f"({len(other)} of {len(theirs)} workers differ)")
    if not theirs:
        log.warning("no worker is connected to %s yet: the pairs wait for one", scheduler)


def _client(distributed, scheduler: str, workers: int):
    """``(client, cluster)`` for ``scheduler`` (cluster None for an address)."""
    if scheduler == "local":
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                           processes=True, dashboard_address=None,
                                           silence_logs=logging.ERROR)
        return distributed.Client(cluster), cluster
    try:
        # Connect timeout: dask's distributed.comm.timeouts.connect (30 s by default;
        # DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s sets it).
        client = distributed.Client(scheduler)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None
    _check_workers(client, scheduler)
    return client, None


def run_on_dask(pairs, task, args: tuple, scheduler: str, workers: int, threads: int,
                finished, failed) -> None:
    """Run ``task(pair, *args)`` for every pair on ``scheduler``, reporting as each ends.

    Parameters
    ----------
    pairs : list of PairEntry
    task : callable
        :func:`hafpipe.pipeline.batch.run_pair` (pickled by reference: the
        workers import hafpipe).
    args : tuple
        Its other arguments (the output folder absolute: the workers write there).
    scheduler : str
        ``local`` or an address (:func:`check_scheduler`).
    workers : int
        Processes of the local cluster.
    threads : int
        OpenCV/BLAS threads per worker process (the BLAS variables of a
        local cluster's workers; the task sets OpenCV's).
    finished : callable
        ``finished(index, result)``: the task's result, in this process, in
        completion order.
    failed : callable
        ``failed(index, exc)``: the task raised or its workers died
        (:class:`distributed.KilledWorker`) too often.
    """
    dask, distributed = _import_distributed()
    # dask's own INFO lines (scheduler, nanny start and stop) would bury the
    # batch's; its warnings (a worker that died, restarted) stay.
    logging.getLogger("distributed").setLevel(max(logging.WARNING,
                                                  logging.getLogger().getEffectiveLevel()))
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    environ.update({v: int(threads) for v in THREAD_VARS})
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        client, cluster = _client(distributed, scheduler, workers)
        try:
            index = {}
            queue = iter(enumerate(pairs))

            def submit(n: int) -> list:
                new = []
                for i, pair in queue:
                    fut = client.submit(task, pair, *args, key=f"hafpipe-pair-{i}-{pair.name}",
                                        pure=False)
                    index[fut.key] = i
                    new.append(fut)
                    if len(new) >= n:
                        break
                return new

            running = distributed.as_completed(submit(WINDOW))
            for fut in running:
                i = index.pop(fut.key)
                try:
                    result = fut.result()
                except Exception as exc:   # KilledWorker, or the task could not run
                    fut.release()
                    failed(i, exc)
                else:
                    fut.release()
                    finished(i, result)
                for new in submit(1):
                    running.add(new)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
