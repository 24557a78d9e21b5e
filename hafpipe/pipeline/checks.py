"""The checks a stage passes before it runs: what it reads must be usable.

* :func:`check_reads` — every stage file of :attr:`~hafpipe.pipeline.chain.
  Stage.reads` is intact, from one chain of runs and (for a fingerprinted
  stage) made with this configuration (:func:`hafpipe.pipeline.state.
  problem`); otherwise a one-line :class:`~hafpipe.errors.InputError` names
  the file, what is wrong and the command to run (:func:`advice`);
* :func:`check_input_files` — the images (and matches file) of
  ``inputs.json`` it reads are still the recorded ones;
* :func:`optional_reads` — the stages of :attr:`~hafpipe.pipeline.chain.
  Stage.reads_if_present` it may read (there and usable).

A stage command does not rerun other stages: it refuses, naming them
(``hafpipe run`` redoes every stale stage in order).
"""
from __future__ import annotations

import logging
from pathlib import Path

from ..errors import InputError
from ..io.runfiles import RunInputs
from . import chain, state
from .chain import INPUTS, Stage
from .workspace import Workspace

log = logging.getLogger(__name__)


def optional_reads(stage: Stage, cfg: dict | None, ws: Workspace) -> tuple[str, ...]:
    """The stages of :attr:`~Stage.reads_if_present` whose files are usable
    (a present but unusable one is logged and left out)."""
    found = []
    for u in stage.reads_if_present:
        if not ws.exists(u):
            continue
        bad = state.problem(ws, u, cfg)
        if bad is None:
            found.append(u)
        else:
            log.warning("%s: %s not used: %s", stage.name, ws.path(u).name, bad[1])
    return tuple(found)


def advice(ws: Workspace, culprit: str, reason: str) -> str:
    """What to run about ``culprit``'s files (a stage or :data:`INPUTS`)."""
    if culprit == INPUTS:
        return f"run `{chain.redo_command(INPUTS, ws.root)}` (or `hafpipe run`) first"
    cmd = chain.redo_command(culprit, ws.root)
    if " was made with " in reason:
        return (f"give this command the options it was made with, or run `{cmd}` "
                "with these options first")
    return f"run `{cmd}` first (`hafpipe run` redoes every stale stage)"


def check_reads(stage: Stage, cfg: dict | None, ws: Workspace) -> None:
    """Refuse to run ``stage`` on files it cannot trust.

    Every file of :attr:`~Stage.reads` must be usable
    (:func:`hafpipe.pipeline.state.problem`): there, intact, from one chain
    of runs and, with ``cfg``, made with its sections.

    Raises
    ------
    InputError
        One line naming the file, what is wrong with it and the command to
        run: ``hafpipe estimate needs affines.npz, but affines.npz was made
        from another planes.npz: run `hafpipe affine --out D` first …``.
    """
    memo: dict = {}
    for u in stage.reads:
        bad = state.problem(ws, u, cfg, memo)
        if bad is not None:
            culprit, reason = bad
            raise InputError(f"{stage.command} needs {ws.path(u).name}, but {reason}: "
                             f"{advice(ws, culprit, reason)}")


def check_input_files(stage: Stage, ws: Workspace) -> None:
    """Refuse to run ``stage`` when a file of ``inputs.json`` it reads (the
    images; the matches file) is no longer the one recorded (a missing one
    is left to the stage, which may not need it).

    Raises
    ------
    InputError
        Naming the file and the command that records new inputs.
    """
    if not {"images", "matches_file"} & set(stage.inputs):
        return
    from .manifest import digest

    inputs = RunInputs.load(ws.verified(INPUTS))
    files = []
    if "images" in stage.inputs and not (stage.name == "match" and inputs.matches_file):
        files += [inputs.image1, inputs.image2]
    if "matches_file" in stage.inputs and inputs.matches_file:
        files.append(inputs.matches_file)
    for rec in files:
        got = digest(Path(rec["path"]))
        if got is not None and got != rec["sha256"]:   # a missing one: the stage says so
            what = f"was changed since {chain.INPUTS_FILE} recorded it (sha256 differs)"
            redo = chain.redo_command(INPUTS, ws.root)
            raise InputError(f"{stage.command} reads {rec['path']}, which {what}: give the "
                             f"run's inputs again (`{redo}`, or `hafpipe run`)")



__all__ = ["optional_reads", "advice", "check_reads", "check_input_files"]
