"""Progress of long library calls: a small callback protocol, no terminal.

A long call (matching, a stage, an evaluation loop) takes an optional
``progress`` argument and reports two kinds of news through it:

* ``progress(text)`` — a line worth showing (``"detect1: 90709 keypoints
  (3.81 s)"``), as before: any one-argument callable works;
* ``progress.step(done, total, label, unit)`` — ``done`` of ``total``
  units of the task ``label`` are finished. A task starts with
  ``done = 0``, ``done`` never decreases, and the task ends when ``done ==
  total``. ``total`` may be None when it is not known in advance (the
  task's last call then gives ``done == total``). Only objects with a
  ``step`` method hear of steps (:func:`step`); a plain callable gets the
  lines alone.

The library never decides how progress looks: :mod:`hafpipe.cli.progress`
draws bars on a terminal and prints the lines elsewhere. Tests and other
callers may pass any object of the protocol (:class:`Progress`), e.g. one
that records the calls.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Protocol, TypeVar, runtime_checkable

__all__ = ["Progress", "step", "counted", "steps_only"]

T = TypeVar("T")


@runtime_checkable
class Progress(Protocol):
    """What a ``progress`` argument may be: lines, and optionally steps."""

    def __call__(self, text: str) -> None:
        """Report a line of text."""

    def step(self, done: int, total: int | None, label: str, unit: str = "") -> None:
        """Report that ``done`` of ``total`` ``unit``\\ s of task ``label`` are finished."""


def step(progress, done: int, total: int | None, label: str, unit: str = "") -> None:
    """Report a step to ``progress`` if it hears of steps (has a ``step`` method).

    Parameters
    ----------
    progress : Progress, callable or None
        The caller's reporter; None or a plain callable ignore steps.
    done : int
        Units finished so far (0 when the task starts).
    total : int or None
        Units of the whole task (None: not known yet).
    label : str
        The task (``"detect1"``, ``"segment"``, ``"pairs"``): one bar each.
    unit : str
        What a unit is (``"view"``, ``"plane"``, ``"pair"``), for the rate.
    """
    report = getattr(progress, "step", None)
    if report is not None:
        report(int(done), None if total is None else int(total), label, unit)


def counted(items: Iterable[T], progress, label: str, unit: str = "",
            total: int | None = None) -> Iterator[T]:
    """Yield ``items``, reporting a step of task ``label`` after each one.

    Reports ``step(0, total)`` before the first item and ``step(k, total)``
    after the k-th; ``total`` defaults to ``len(items)``. A loop left early
    (``break``, an exception) reports no more steps.

    Parameters
    ----------
    items : iterable
    progress : Progress, callable or None
    label, unit : str
        As in :func:`step`.
    total : int, optional
        Number of items, when ``items`` has no length.

    Yields
    ------
    The items of ``items``.
    """
    if total is None:
        try:
            total = len(items)   # type: ignore[arg-type]
        except TypeError:
            total = None
    if getattr(progress, "step", None) is None:
        yield from items
        return
    step(progress, 0, total, label, unit)
    done = 0
    for item in items:
        yield item
        done += 1
        step(progress, done, total, label, unit)
    if total is None:
        step(progress, done, done, label, unit)


class _StepsOnly:
    """``progress``'s steps without its lines (see :func:`steps_only`)."""

    def __init__(self, progress):
        self.progress = progress

    def __call__(self, text: str) -> None:
        """Lines are dropped."""

    def step(self, done: int, total: int | None, label: str, unit: str = "") -> None:
        """Passed on to the wrapped reporter."""
        step(self.progress, done, total, label, unit)


def steps_only(progress):
    """A reporter passing on ``progress``'s steps but none of the lines.

    For a loop that hands its reporter to an inner call (an evaluation
    running the matcher or the pipeline per pair) whose lines it does not
    want in its own output, but whose bars help.

    Parameters
    ----------
    progress : Progress, callable or None

    Returns
    -------
    Progress or None
        None when ``progress`` hears of no steps (nothing to pass on).
    """
    if getattr(progress, "step", None) is None:
        return None
    return _StepsOnly(progress)
