"""Running stages: one helper does fingerprint, skip, timing and writing.

A stage's code is a function ``run(job: StageJob)`` in
``hafpipe/stages/<name>.py`` that reads what it needs through ``job.ws``
and returns its result as the container(s) of its output file(s)
(:mod:`hafpipe.io.runfiles`), one per :attr:`Stage.outputs
<hafpipe.pipeline.chain.Stage.outputs>`. :func:`run_stage` around it

1. computes the stage's fingerprint (:func:`fingerprint`) and skips the
   stage when its file already stores it (unless ``overwrite``);
2. times ``run`` and stamps each container with the fingerprint and the
   seconds;
3. writes the containers atomically (later outputs first, the one holding
   the fingerprint last, so that an interrupted write is redone).

:func:`run_pipeline` runs the stages of :data:`~hafpipe.pipeline.chain.
STAGES` in order, the summary last; :func:`run_command` is one stage command.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..io import cameras as cam_io
from ..io import images as img_io
from ..io import schema
from ..io.runfiles import CONFIG_KIND, Fundamental, RunInputs
from . import chain
from .chain import Stage
from .workspace import Workspace, file_digest, skip_or_log, stable_hash

log = logging.getLogger(__name__)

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
    """

    cfg: dict
    ws: Workspace
    progress: Progress | None = None
    wall: Mapping[str, float] = field(default_factory=dict)


def _calibrated(ws: Workspace) -> bool:
    return Fundamental.load(ws.require("fundamental")).calibrated


#: Conditions of :attr:`Stage.only_if`: predicate on the run folder, and
#: the note logged when a run skips the stage.
CONDITIONS: dict[str, tuple[Callable[[Workspace], bool], str]] = {
    "calibrated": (_calibrated, "uncalibrated: give --cameras or [cameras] K1"),
}


def fingerprint(stage: Stage, cfg: dict, ws: Workspace) -> str:
    """The fingerprint ``stage``'s output would store now.

    A hash of the stage's name, format version, hafpipe version, its config
    section (and :attr:`~Stage.config_extra`), and the stored fingerprints
    of :attr:`~Stage.reads` plus those :attr:`~Stage.reads_if_present`
    whose file exists.
    """
    upstream = stage.reads + tuple(u for u in stage.reads_if_present if ws.exists(u))
    extra = {k: cfg[k] for k in stage.config_extra}
    return ws.fingerprint(stage.name, cfg, upstream, stage.format_version, extra=extra)


def _stamp(container, fp: str | None, seconds: float):
    """``container`` with its ``fingerprint``/``seconds`` fields (where it has them) set."""
    names = {f.name for f in dataclasses.fields(container)}
    values = {k: v for k, v in (("fingerprint", fp), ("seconds", seconds)) if k in names}
    return dataclasses.replace(container, **values)


def run_stage(stage: Stage | str, cfg: dict, ws: Workspace, overwrite: bool = False,
              progress: Progress | None = None, wall: Mapping[str, float] | None = None) -> Path:
    """Run one stage unless its output is up to date; return its output path.

    Parameters
    ----------
    stage : Stage or str
        The stage (or its name).
    cfg : dict
        Resolved configuration.
    ws : Workspace
        Run folder; the earlier stages' files must be there.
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
    """
    if isinstance(stage, str):
        stage = chain.stage(stage)
    mod = stage.module
    out = ws.path(stage.name)
    fp = None
    if stage.fingerprinted:
        fp = fingerprint(stage, cfg, ws)
        if skip_or_log(ws, stage.name, fp, overwrite):
            return out
    else:
        log.info("%s: running", stage.name)
    for name in stage.outputs:
        (ws.root / name).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result = mod.run(StageJob(cfg, ws, progress if stage.progress else None, dict(wall or {})))
    seconds = time.perf_counter() - t0
    files = result if isinstance(result, tuple) else (result,)
    if len(files) != len(stage.outputs):
        raise TypeError(f"stage {stage.name} returned {len(files)} results for "
                        f"{len(stage.outputs)} outputs")
    for container, name in reversed(list(zip(files, stage.outputs))):
        _stamp(container, fp, seconds).save(ws.root / name)
    log.info("%s: done in %.2f s", stage.name, seconds)
    return out


def run_pipeline(image1, image2, out_dir, cfg: dict, cameras=None, matches_file=None,
                 overwrite: bool = False, until: str | None = None,
                 progress: Progress | None = None) -> Path:
    """Run every stage (through ``until``) on an image pair into ``out_dir``.

    Writes ``inputs.json`` and ``config.resolved.json``, then runs the stages
    of :data:`~hafpipe.pipeline.chain.STAGES` in order, each skipped when up
    to date (unless ``overwrite``) or when its :attr:`~Stage.only_if`
    condition fails; the summary always comes last.

    Parameters
    ----------
    image1, image2 : path-like
        The image pair.
    out_dir : path-like
        Run folder (created if needed).
    cfg : dict
        Resolved configuration (:func:`hafpipe.config.load_config`).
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

    Returns
    -------
    Path
        ``summary.json``.
    """
    ws = Workspace(Path(out_dir))
    ws.ensure()
    record_inputs(ws, image1, image2, cameras, matches_file)
    save_config(ws, cfg)
    wall: dict[str, float] = {}
    for stage in chain.upto(until):
        if stage.only_if is not None:
            holds, note = CONDITIONS[stage.only_if]
            if not holds(ws):
                log.info("%s: skipped (%s)", stage.name, note)
                continue
        if progress:
            progress(stage.name)
        t0 = time.perf_counter()
        run_stage(stage, cfg, ws, overwrite=overwrite, progress=progress, wall=wall)
        if stage.name != "summary":
            wall[stage.name] = time.perf_counter() - t0
    return ws.path("summary")


def run_command(name: str, cfg: dict, out_dir, overwrite: bool = False,
                progress: Progress | None = None, inputs: Mapping | None = None) -> Path:
    """What the command of stage ``name`` does (``hafpipe segment --out DIR`` …).

    Saves the configuration, runs the stage (:func:`run_stage`) and, for
    stages with :attr:`~Stage.updates_summary`, rewrites ``summary.json``
    once the estimates exist. An unfingerprinted stage (the summary) only
    reads the folder: it neither creates it nor rewrites
    ``config.resolved.json`` (which must stay the config the run used).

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
        ``image1``, ``image2``, ``cameras``, ``matches_file`` for
        :func:`record_inputs` (the ``match`` command).

    Returns
    -------
    Path
        The stage's output file.

    Raises
    ------
    InputError
        An unfingerprinted stage on a folder that is no run folder (no
        ``inputs.json``).
    """
    stage = chain.stage(name)
    ws = Workspace(Path(out_dir))
    if not stage.fingerprinted:
        if not ws.exists(chain.INPUTS):
            raise InputError(f"{out_dir}: not a run folder (no {chain.INPUTS_FILE}; "
                             f"run {chain.INPUTS_PRODUCER} first)")
        return run_stage(stage, cfg, ws, overwrite=overwrite, progress=progress)
    ws.ensure()
    if inputs is not None:
        record_inputs(ws, **inputs)
    save_config(ws, cfg)
    path = run_stage(stage, cfg, ws, overwrite=overwrite, progress=progress)
    if stage.updates_summary and ws.exists("estimate"):
        run_stage("summary", cfg, ws)
    return path


def record_inputs(ws: Workspace, image1, image2, cameras=None, matches_file=None) -> RunInputs:
    """Validate the run's inputs and write ``inputs.json`` (if it changed).

    Images are decoded once here so that a missing, empty or corrupt image is
    reported before any work; cameras are parsed and checked, each and as a
    pair (:func:`~hafpipe.io.cameras.check_camera_pair`: finite cameras with
    distinct centres), before any matching.

    Parameters
    ----------
    ws : Workspace
    image1, image2 : path-like
    cameras : (path, path), optional
        ``.P`` files.
    matches_file : path-like, optional

    Returns
    -------
    RunInputs
        What ``inputs.json`` holds.

    Raises
    ------
    InputError
        A bad image, camera file or matches file; a singular camera or two
        cameras with the same centre (both files named).
    """
    ws.ensure()
    rec = {"image1": None, "image2": None, "cameras": None, "matches_file": None}
    for key, path in (("image1", image1), ("image2", image2)):
        path = Path(path).resolve()
        grey, _ = img_io.read_image(path)
        rec[key] = {"path": str(path), "sha256": file_digest(path),
                    "width": int(grey.shape[1]), "height": int(grey.shape[0])}
    if cameras is not None:
        P = cam_io.check_camera_pair(*(cam_io.read_camera(Path(c)) for c in cameras),
                                     names=tuple(str(c) for c in cameras))
        rec["cameras"] = {"files": [str(Path(c).resolve()) for c in cameras],
                          "P1": P[0].tolist(), "P2": P[1].tolist()}
    if matches_file is not None:
        mp = Path(matches_file).resolve()
        if not mp.is_file():
            raise InputError(f"matches file not found: {matches_file}")
        rec["matches_file"] = {"path": str(mp), "sha256": file_digest(mp)}
    new = RunInputs(**rec, fingerprint=stable_hash(rec))
    old = None
    if ws.exists("inputs"):
        try:
            old = RunInputs.load(ws.path("inputs"))
        except InputError:
            old = None
    if old is None or old.fingerprint != new.fingerprint:
        new.save(ws.path("inputs"))
    return new


def save_config(ws: Workspace, cfg: dict) -> Path:
    """Write the resolved configuration beside the outputs (``config.resolved.json``)."""
    return schema.save_json(ws.root / "config.resolved.json", CONFIG_KIND, 1, {"config": cfg})


__all__ = ["StageJob", "CONDITIONS", "fingerprint", "run_stage", "run_pipeline", "run_command",
           "record_inputs", "save_config"]
