"""Run a module as ``python -m MODULE ARGS`` in this process and record its peak memory.

``python -m hafpipe.bench.peak FILE MODULE [ARGS…]`` runs ``MODULE`` as
``__main__`` and, at exit, writes the process's peak resident memory in
bytes into ``FILE``: ``VmHWM`` of ``/proc/self/status``, the high-water mark
of this process's own memory since its ``exec``. (``ru_maxrss`` of a child,
from ``wait4`` or ``getrusage``, is not that on Linux: it is at least the
parent's resident size when the child was spawned, since it includes the
memory the child had before ``exec`` — all of the parent's with ``vfork``.)
"""
from __future__ import annotations

import atexit
import runpy
import sys
from pathlib import Path

from ..memory import proc_kib_field

__all__ = ["peak_rss_bytes"]


def peak_rss_bytes() -> int | None:
    """``VmHWM`` of this process in bytes, None where /proc is not there."""
    return proc_kib_field("/proc/self/status", "VmHWM")


def _main() -> None:
    out, module, args = sys.argv[1], sys.argv[2], sys.argv[3:]

    def record():
        peak = peak_rss_bytes()
        if peak is not None:
            Path(out).write_text(str(peak))

    atexit.register(record)
    sys.argv = [module, *args]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    _main()
