"""One writer per run folder: an exclusive lock on ``DIR/.hafpipe.lock``.

``hafpipe run`` and every stage command (the summary included, so each pair
of a batch too) hold the lock of their run folder while they read and write
it (:func:`hold`). The lock is :func:`fcntl.flock` on the file: the kernel
releases it when the holder exits, however it exits (a ``kill -9`` too), so a
lock file left behind by a killed run never blocks the next one. The file's
content only says who holds the lock — ``{pid, host, command, since}`` as
JSON — for the message a second writer gets:

    hafpipe: error: run folder out/corner is in use by pid 4242 on host1
    (`hafpipe run a.png b.png --out out/corner`, since 2026-12-18 10:31:02):
    wait for it to finish, or pass --wait SECONDS

(one line), a :class:`~hafpipe.errors.RunFolderBusyError`, exit code 4. With
``wait`` > 0 the second writer waits up to that many seconds for the lock
instead. The content is emptied when the holder releases the lock, so an idle
folder's lock file is empty (a non-empty one is a killed holder's, and
harmless).
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import shlex
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from ..errors import InputError, RunFolderBusyError

try:  # POSIX; elsewhere a run folder is not locked
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

log = logging.getLogger(__name__)

LOCK_FILE = ".hafpipe.lock"
"""The lock file in every run folder (its content is informative only)."""

#: Seconds between two attempts while waiting for the lock.
POLL_SECONDS = 0.2


def command_line(argv: list[str] | None = None) -> str:
    """This process's command line as a user typed it (``hafpipe run …``).

    ``python -m hafpipe …`` and the ``hafpipe`` script both show as
    ``hafpipe …``; any other program (a Python script calling the API) shows
    as itself.
    """
    argv = list(sys.argv if argv is None else argv) or ["python"]
    prog = Path(argv[0]).name
    if prog in ("hafpipe", "__main__.py") or argv[0].endswith("hafpipe/__main__.py"):
        argv[0] = "hafpipe"
    return shlex.join(argv)


def holder(path: Path) -> dict | None:
    """Who holds (or last held) the lock ``path``: its JSON content, or None."""
    try:
        info = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) else None


def describe(info: dict | None) -> str:
    """``pid 4242 on host1 (`hafpipe run …`, since 2026-12-18 10:31:02)``."""
    if not info:
        return "another hafpipe process"
    where = f" on {info['host']}" if info.get("host") else ""
    what = [f"`{info['command']}`"] if info.get("command") else []
    if info.get("since"):
        what.append(f"since {info['since']}")
    return f"pid {info.get('pid', '?')}{where}" + (f" ({', '.join(what)})" if what else "")


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False


@contextlib.contextmanager
def hold(root, command: str | None = None, wait: float = 0.0) -> Iterator[Path]:
    """Hold the run folder's lock for the ``with`` block.

    Parameters
    ----------
    root : path-like
        The run folder; it must exist.
    command : str, optional
        What this process is doing, for the message another writer gets
        (default: :func:`command_line`).
    wait : float
        Seconds to wait for a busy folder (0: refuse at once).

    Yields
    ------
    Path
        The lock file.

    Raises
    ------
    RunFolderBusyError
        Another process holds the lock (after ``wait`` seconds); the
        one-line message names it (pid, host, command, since when).
    InputError
        The lock file cannot be created (e.g. a read-only folder).
    """
    path = Path(root) / LOCK_FILE
    if fcntl is None:  # pragma: no cover
        yield path
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        raise InputError(f"cannot lock run folder {root}: {exc.strerror}") from None
    try:
        deadline = time.monotonic() + max(float(wait), 0.0)
        announced = False
        while not _try_lock(fd):
            info = holder(path)
            if time.monotonic() >= deadline:
                waited = f" (waited {wait:g} s)" if wait > 0 else ""
                raise RunFolderBusyError(
                    f"run folder {root} is in use by {describe(info)}{waited}: wait for it "
                    "to finish, or pass --wait SECONDS")
            if not announced:
                log.warning("run folder %s is in use by %s: waiting up to %g s",
                            root, describe(info), wait)
                announced = True
            time.sleep(POLL_SECONDS)
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "command": command or command_line(),
                "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        try:
            yield path
        finally:
            os.ftruncate(fd, 0)   # an idle folder's lock file is empty
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


__all__ = ["LOCK_FILE", "hold", "holder", "describe", "command_line"]
