"""How progress shows on the command line: bars on a terminal, lines elsewhere.

The library reports progress through :mod:`hafpipe.progress` (lines of
text, and steps ``done``/``total`` of a task). This module decides what a
user sees, on stderr:

* ``bar`` (the default when stderr is a terminal): a tqdm bar per task with
  its count, rate and time left; the lines (and log records) are printed
  above the bars;
* ``plain`` (the default otherwise: logs, ``make``, pipes): the lines
  alone, exactly as they always were; steps are not shown;
* ``-q``: nothing.

``hafpipe --progress auto|bar|plain`` (or ``HAFPIPE_PROGRESS``) overrides
the choice.
"""
from __future__ import annotations

import sys

import click

__all__ = ["MODES", "PlainLines", "Bars", "reporter"]

#: Values of ``hafpipe --progress``.
MODES = ("auto", "bar", "plain")


class PlainLines:
    """The lines, one per ``progress(text)``, on stderr (``[prefix] text``);
    steps are not shown."""

    def __init__(self, prefix: str | None = None):
        self.prefix = prefix

    def line(self, text: str) -> str:
        """``text`` as printed (with the ``[prefix]``)."""
        return f"[{self.prefix}] {text}" if self.prefix else text

    def __call__(self, text: str) -> None:
        click.echo(self.line(text), err=True)

    def step(self, done: int, total: int | None, label: str, unit: str = "") -> None:
        """Steps are not shown as lines."""

    def close(self) -> None:
        """Nothing to close."""


class Bars(PlainLines):
    """A tqdm bar per task on ``stream`` (stderr by default), the lines above them.

    A task's bar appears at its first step and goes when the task ends
    (``done == total``) or at :meth:`close`.
    """

    def __init__(self, prefix: str | None = None, stream=None):
        super().__init__(prefix)
        self.stream = stream
        self.bars: dict = {}

    def _file(self):
        return self.stream if self.stream is not None else sys.stderr

    def __call__(self, text: str) -> None:
        from tqdm import tqdm

        tqdm.write(self.line(text), file=self._file())

    def step(self, done: int, total: int | None, label: str, unit: str = "") -> None:
        """Draw task ``label``'s bar at ``done`` of ``total``."""
        from tqdm import tqdm

        bar = self.bars.get(label)
        if bar is None:
            desc = f"[{self.prefix}] {label}" if self.prefix and label != self.prefix else label
            bar = self.bars[label] = tqdm(total=total, desc=desc, unit=unit or "it",
                                          file=self._file(), leave=False, dynamic_ncols=True,
                                          mininterval=0.2, smoothing=0.1)
        if total is not None and bar.total != total:
            bar.total = total
        if done > bar.n:
            bar.update(done - bar.n)
        else:
            bar.refresh()
        if total is not None and done >= total:
            bar.refresh()          # its last state, drawn however soon it came
            bar.close()
            del self.bars[label]

    def close(self) -> None:
        """Remove every bar still drawn (a task left early)."""
        for bar in self.bars.values():
            bar.close()
        self.bars.clear()


def reporter(prefix: str | None = None):
    """The progress reporter of the current command, or None with ``-q``.

    Reads ``-q`` and ``--progress`` from the root command's context; the
    reporter's bars are closed when the command ends (even on an error).

    Parameters
    ----------
    prefix : str, optional
        Printed as ``[prefix]`` before each line (the stage commands').

    Returns
    -------
    PlainLines or Bars or None
    """
    ctx = click.get_current_context(silent=True)
    obj = (ctx.find_root().obj if ctx is not None else None) or {}
    if obj.get("quiet"):
        return None
    mode = obj.get("progress") or "auto"
    if mode == "auto":
        isatty = getattr(sys.stderr, "isatty", None)
        mode = "bar" if isatty is not None and isatty() else "plain"
    if mode == "plain":
        return PlainLines(prefix)
    bars = Bars(prefix)
    if ctx is not None:
        # Log records (warnings, -v) printed above the bars rather than through them.
        from tqdm.contrib.logging import logging_redirect_tqdm

        ctx.with_resource(logging_redirect_tqdm())
        ctx.call_on_close(bars.close)
    return bars
