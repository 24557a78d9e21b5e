"""Running stages: one helper does fingerprint, skip, timing and writing.

A stage's code is a function ``run(job: StageJob)`` in
``hafpipe/stages/<name>.py`` that reads what it needs through ``job.ws``
and returns its result as the container(s) of its output file(s)
(:mod:`hafpipe.io.runfiles`), one per :attr:`Stage.outputs
<hafpipe.pipeline.chain.Stage.outputs>`. :func:`run_stage` around it

1. checks that every file the stage reads is usable (:func:`hafpipe.
   pipeline.state.problem`: intact, from one chain of runs and made with
   this configuration) and refuses otherwise, naming the command to run;
2. computes the stage's fingerprint (:func:`fingerprint`) and skips the
   stage when it is up to date: the manifest records that fingerprint and
   every file it lists is there with its checksum (unless ``overwrite``);
3. times ``run`` and stamps each container with the fingerprint and the
   seconds;
4. writes the containers atomically (later outputs first, the one holding
   the fingerprint last), then records the stage in the manifest with the
   sha256 of every file it wrote (:mod:`hafpipe.pipeline.manifest`): an
   interrupted stage is never recorded, so it is redone.

:func:`run_pipeline` runs the stages of :data:`~hafpipe.pipeline.chain.
STAGES` in order, the summary and the report (``report.html``) last;
:func:`run_command` is one stage command.
Both validate the configuration and the inputs before writing anything, and
hold the run folder's lock (:mod:`hafpipe.pipeline.lock`) while they work.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..io import schema
from ..io.runfiles import CONFIG_KIND, Fundamental
from . import chain, lock, state
from .chain import Stage
from .checks import check_input_files, check_reads, optional_reads
from .inputs import collect_inputs, record_inputs, write_inputs
from .workspace import Workspace, remove_temp_files

log = logging.getLogger(__name__)

#: The configuration the run folder's files were made with.
CONFIG_FILE = "config.resolved.json"

Progress = Callable[[str], None]


@dataclass(frozen=True)
class StageJob:
    """What a stage's ``run`` gets.

    Attributes
    ----------
    cfg : dict
        The resolved configuration (the stage reads ``cfg[name]``).
    ws : Workspace
        The run folder: ``ws.require(stage)`` is an earlier stage's file.
    progress : callable or None
        ``progress(text)`` reports a step of a long stage (None: silent).
    wall : mapping
        Wall seconds of the stages run so far by this invocation (the
        summary reports them).
    optional : frozenset of str
        The stages of :attr:`~Stage.reads_if_present` whose files are there
        and usable: the ones the stage may read (:meth:`has`).
    """

    cfg: dict
    ws: Workspace
    progress: Progress | None = None
    wall: Mapping[str, float] = field(default_factory=dict)
    optional: frozenset = frozenset()

    def has(self, name: str) -> bool:
        """Whether the optional input ``name`` (a stage of
        :attr:`~Stage.reads_if_present`) is there to be read."""
        return name in self.optional



def _calibrated(ws: Workspace) -> bool:
    return Fundamental.load(ws.verified("fundamental")).calibrated


#: Conditions of :attr:`Stage.only_if`: predicate on the run folder, and
#: the note logged when a run skips the stage.
CONDITIONS: dict[str, tuple[Callable[[Workspace], bool], str]] = {
    "calibrated": (_calibrated, "uncalibrated: give --cameras, [cameras] K1, --focal-px or "
                                "--focal-35mm, or photos with an EXIF focal length"),
}


def fingerprint(stage: Stage, cfg: dict, ws: Workspace) -> str:
    """The fingerprint ``stage``'s output would store now.

    A hash of the stage's name, format version, hafpipe version, its config
    sections (its own and :attr:`~Stage.config_extra`), the parts of
    ``inputs.json`` it reads (:attr:`~Stage.inputs`, by content), and the
    recorded fingerprints of :attr:`~Stage.reads` plus those
    :attr:`~Stage.reads_if_present` whose files are usable
    (:func:`hafpipe.pipeline.state.expected`).
    """
    return state.fingerprint_of(state.expected(stage, cfg, ws, optional_reads(stage, cfg, ws)))


def _stamp(container, fp: str | None, seconds: float):
    """``container`` with its ``fingerprint``/``seconds`` fields (where it has them) set."""
    names = {f.name for f in dataclasses.fields(container)}
    values = {k: v for k, v in (("fingerprint", fp), ("seconds", seconds)) if k in names}
    return dataclasses.replace(container, **values)


def _written(stage: Stage, containers) -> list[str]:
    """Every file the stage wrote, relative to the run folder: its outputs and
    the files its first container lists (the render stage's pictures)."""
    files = list(stage.outputs)
    folder = Path(stage.output).parent
    for name in getattr(containers[0], "files", None) or ():
        files.append((folder / name).as_posix())
    return files


def _up_to_date(ws: Workspace, stage: Stage, fp: str) -> bool:
    """Whether the manifest records ``fp`` for ``stage`` with its files intact;
    logs why not when the stage had run before."""
    man = ws.manifest
    if man.entry(stage.name) is None:
        return False
    damage = man.damaged(stage.name)
    if damage:
        log.warning("%s: %s: redoing it", stage.name, damage)
        return False
    if man.fingerprint(stage.name) != fp:
        log.info("%s: its configuration, inputs or upstream files changed", stage.name)
        return False
    return True


def run_stage(stage: Stage | str, cfg: dict, ws: Workspace, overwrite: bool = False,
              progress: Progress | None = None, wall: Mapping[str, float] | None = None) -> Path:
    """Run one stage unless its output is up to date; return its output path.

    The caller holds the folder's lock (:func:`run_pipeline` and
    :func:`run_command` do).

    Parameters
    ----------
    stage : Stage or str
        The stage (or its name).
    cfg : dict
        Resolved configuration. For the summary (not fingerprinted) only a
        fallback: its ``config`` is what the folder's stages ran with
        (:func:`hafpipe.pipeline.state.recorded_config`).
    ws : Workspace
        Run folder; the earlier stages' files must be there and usable.
    overwrite : bool
        Redo the stage even when it is up to date.
    progress : callable, optional
        Passed to the stage (only to those with :attr:`~Stage.progress`).
    wall : mapping, optional
        Wall seconds of the earlier stages of this invocation.

    Returns
    -------
    Path
        The file that holds the fingerprint (:attr:`Stage.output`).

    Raises
    ------
    InputError
        A file the stage reads is missing, damaged, from another run or made
        with other options (:func:`check_reads`), or the stage's own errors.
    """
    if isinstance(stage, str):
        stage = chain.stage(stage)
    mod = stage.module
    out = ws.path(stage.name)
    want = cfg if stage.fingerprinted else None
    check_reads(stage, want, ws)
    check_input_files(stage, ws)
    optional = optional_reads(stage, want, ws)
    fp = record = None
    if stage.fingerprinted:
        record = state.expected(stage, cfg, ws, optional)
        fp = state.fingerprint_of(record)
        if not overwrite and _up_to_date(ws, stage, fp):
            log.info("%s: up to date (%s)", stage.name, out.name)
            os.utime(out)  # so that make (which compares times) also sees it current
            return out
    else:
        cfg = state.recorded_config(ws, saved_config(ws) or cfg)
    log.info("%s: running", stage.name)
    for name in stage.outputs:
        (ws.root / name).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    job = StageJob(cfg, ws, progress if stage.progress else None, dict(wall or {}),
                   frozenset(optional))
    result = mod.run(job)
    seconds = time.perf_counter() - t0
    files = result if isinstance(result, tuple) else (result,)
    if len(files) != len(stage.outputs):
        raise TypeError(f"stage {stage.name} returned {len(files)} results for "
                        f"{len(stage.outputs)} outputs")
    for container, name in reversed(list(zip(files, stage.outputs))):
        _stamp(container, fp, seconds).save(ws.root / name)
    if stage.fingerprinted:   # the record last: an interrupted stage is redone
        ws.manifest.record(stage.name, {**record, "fingerprint": fp}, _written(stage, files))
    log.info("%s: done in %.2f s", stage.name, seconds)
    return out


def validated(cfg) -> dict:
    """``cfg`` checked by :func:`hafpipe.config.validate_config` (InputError
    naming the key): a hand-built dict is refused before anything is written."""
    from ..config import validate_config

    return validate_config(cfg)


def run_pipeline(image1, image2, out_dir, cfg: dict, cameras=None, matches_file=None,
                 overwrite: bool = False, until: str | None = None,
                 progress: Progress | None = None, wait: float = 0.0, focal=None) -> Path:
    """Run every stage (through ``until``) on an image pair into ``out_dir``.

    Validates the configuration and the inputs first (nothing is written
    when they are bad); then, holding the folder's lock, removes the
    temporary files of an interrupted run, writes ``inputs.json`` (if it
    changed), runs the stages of :data:`~hafpipe.pipeline.chain.STAGES` in
    order, each skipped when up to date (unless ``overwrite``) or when its
    :attr:`~Stage.only_if` condition fails, writes ``config.resolved.json``
    (the configuration the folder's files were made with), the summary and
    the report page (``report.html``).

    Parameters
    ----------
    image1, image2 : path-like
        The image pair.
    out_dir : path-like
        Run folder (created if needed).
    cfg : dict
        Resolved configuration (:func:`hafpipe.config.load_config`, or a
        dict :func:`~hafpipe.config.validate_config` accepts).
    cameras : (path, path), optional
        ``.P`` files of the two views.
    matches_file : path-like, optional
        External correspondences instead of matching.
    overwrite : bool
        Redo every stage.
    until : str, optional
        Last stage to run (the summary follows).
    progress : callable, optional
        ``progress(text)``: each stage's name, and the steps of long stages.
    wait : float
        Seconds to wait when another hafpipe holds the folder (0: refuse).
    focal : (kind, values), optional
        ``--focal-px`` (``("px", (f,))`` or two values, one per image) or
        ``--focal-35mm`` (``("35mm", …)``), recorded in ``inputs.json``
        (:func:`~hafpipe.pipeline.inputs.focal_record`).

    Returns
    -------
    Path
        ``summary.json``.

    Raises
    ------
    InputError
        A bad configuration (naming the key) or input, before any write.
    RunFolderBusyError
        Another hafpipe is writing ``out_dir``.
    """
    cfg = validated(cfg)
    inputs = collect_inputs(image1, image2, cameras, matches_file, focal)
    ws = Workspace(Path(out_dir))
    ws.ensure()
    with lock.hold(ws.root, wait=wait):
        remove_temp_files(ws)
        write_inputs(ws, inputs)
        wall: dict[str, float] = {}
        try:
            for stage in chain.upto(until):
                if stage.name in chain.FINAL:
                    continue
                if stage.only_if is not None:
                    holds, note = CONDITIONS[stage.only_if]
                    if not holds(ws):
                        log.info("%s: skipped (%s)", stage.name, note)
                        continue
                if progress:
                    progress(stage.name)
                t0 = time.perf_counter()
                run_stage(stage, cfg, ws, overwrite=overwrite, progress=progress, wall=wall)
                wall[stage.name] = time.perf_counter() - t0
        finally:
            save_config(ws, state.recorded_config(ws, cfg))
        for name in chain.FINAL:   # the summary, then the page of the run
            if progress:
                progress(name)
            run_stage(name, cfg, ws, overwrite=overwrite, wall=wall)
    return ws.path("summary")


def run_command(name: str, cfg: dict, out_dir, overwrite: bool = False,
                progress: Progress | None = None, inputs: Mapping | None = None,
                wait: float = 0.0) -> Path:
    """What the command of stage ``name`` does (``hafpipe segment --out DIR`` …).

    Validates the configuration (and ``inputs``) first; then, holding the
    folder's lock, removes the temporary files of an interrupted run, runs
    the stage (:func:`run_stage`: it refuses when a file it reads is
    missing, damaged, from another run or made with other options, naming
    the command to run), rewrites ``config.resolved.json`` (the
    configuration the folder's files were made with) and, for stages with
    :attr:`~Stage.updates_summary`, ``summary.json`` (and ``report.html``)
    once the estimates are usable. Only the ``match`` command (given ``inputs``) creates a run
    folder; an unfingerprinted stage (the summary, the report) only reads the folder and
    never rewrites ``config.resolved.json``.

    Parameters
    ----------
    name : str
        Stage name.
    cfg : dict
        Resolved configuration.
    out_dir : path-like
        Run folder.
    overwrite : bool
        Redo the stage even when it is up to date.
    progress : callable, optional
    inputs : mapping, optional
        ``image1``, ``image2``, ``cameras``, ``matches_file`` (and ``focal``) for
        :func:`~hafpipe.pipeline.inputs.collect_inputs` (the ``match`` command).
    wait : float
        Seconds to wait when another hafpipe holds the folder (0: refuse).

    Returns
    -------
    Path
        The stage's output file.

    Raises
    ------
    InputError
        A bad configuration or input; a file the stage reads that cannot be
        used; a folder that is no run folder (no ``inputs.json``, and no
        ``inputs`` given): nothing is created then.
    RunFolderBusyError
        Another hafpipe is writing ``out_dir``.
    """
    stage = chain.stage(name)
    cfg = validated(cfg)
    ws = Workspace(Path(out_dir))
    if inputs is None and not ws.exists(chain.INPUTS):   # nothing created then
        raise InputError(f"{out_dir}: not a run folder (no {chain.INPUTS_FILE}; "
                         f"run {chain.INPUTS_PRODUCER} first)")
    if not stage.fingerprinted:
        with lock.hold(ws.root, wait=wait):
            remove_temp_files(ws)
            return run_stage(stage, cfg, ws, overwrite=overwrite, progress=progress)
    new_inputs = collect_inputs(**inputs) if inputs is not None else None
    ws.ensure()
    with lock.hold(ws.root, wait=wait):
        remove_temp_files(ws)
        if new_inputs is not None:
            write_inputs(ws, new_inputs)
        try:
            path = run_stage(stage, cfg, ws, overwrite=overwrite, progress=progress)
        finally:
            if ws.exists(chain.INPUTS):
                save_config(ws, state.recorded_config(ws, cfg))
        if stage.updates_summary and state.usable(ws, "estimate"):
            for final in chain.FINAL:
                run_stage(final, cfg, ws)
    return path


def saved_config(ws: Workspace) -> dict | None:
    """``config.resolved.json``'s configuration, or None when it is missing or unreadable."""
    path = ws.root / CONFIG_FILE
    if not path.is_file():
        return None
    try:
        cfg = schema.load_json(path, CONFIG_KIND, 1)["config"]
    except InputError:
        return None
    return cfg if isinstance(cfg, dict) else None


def save_config(ws: Workspace, cfg: dict) -> Path:
    """Write the configuration the run folder's files were made with
    (``config.resolved.json``), unless the file already holds it."""
    path = ws.root / CONFIG_FILE
    if saved_config(ws) == state.normalized(cfg):
        return path
    return schema.save_json(path, CONFIG_KIND, 1, {"config": cfg})


__all__ = ["StageJob", "CONDITIONS", "CONFIG_FILE", "fingerprint", "run_stage",
           "run_pipeline", "run_command", "record_inputs", "save_config", "saved_config",
           "validated"]
