"""Whether a stage's files can be used: fingerprints, chains, checksums.

A stage's *fingerprint* is a hash of what its output depends on, and of
nothing else (:func:`expected`):

* its name, format version and the hafpipe version;
* its config sections (:attr:`~hafpipe.pipeline.chain.Stage.sections`);
* the parts of ``inputs.json`` it reads, by content
  (:attr:`~hafpipe.pipeline.chain.Stage.inputs`: the images' sha256, the
  camera matrices — or, without them, the focal lengths of ``--focal-px`` /
  ``--focal-35mm`` and of the EXIF tags —, the matches file's sha256 — never
  a path);
* the fingerprints of the stage files it reads.

The manifest (:mod:`hafpipe.pipeline.manifest`) records each of these parts
for every stage that ran, with the sha256 of every file it wrote. A stage's
files are *usable* (:func:`problem` returns None) when every file is there
with its checksum, the fingerprints it read are those of the files now in
the folder (recursively: one chain, one run), the inputs it read are those
of ``inputs.json`` — and, given a configuration, when its sections equal
that configuration's. A stage is *up to date* when its recorded fingerprint
is the one it would get now and its files are intact.
"""
from __future__ import annotations

import json

from .. import __version__
from ..errors import InputError
from ..io.runfiles import RunInputs
from . import chain
from .chain import INPUTS, Stage
from .workspace import Workspace, stable_hash

#: How each part of ``inputs.json`` is named in messages.
PART_WORDS = {"images": "images", "cameras": "cameras (or focal lengths)",
              "matches_file": "matches file"}


def normalized(value):
    """``value`` as JSON reads it back (tuples → lists), for comparisons."""
    return json.loads(json.dumps(value, default=str))


def camera_part(inputs: RunInputs) -> str | None:
    """The ``cameras`` part of ``inputs.json``: what the inputs say of the
    cameras. The two ``.P`` matrices when given; else the focal lengths of
    ``--focal-px`` / ``--focal-35mm`` and those of the EXIF tags, when any is
    known; else None (the hash of a run with ``.P`` files, or with neither
    option nor EXIF focal, is the one earlier hafpipes recorded)."""
    cams = inputs.cameras
    if cams:
        return stable_hash([cams["P1"], cams["P2"]])
    focal = (inputs.focal or {}).get("px")
    exif = inputs.exif_focals()
    if focal is None and all(f is None for f in exif):
        return None
    return stable_hash({"focal_px": focal, "exif_focal_px": exif})


def input_parts(ws: Workspace) -> dict:
    """The content of each part of ``inputs.json`` (:data:`~hafpipe.pipeline.
    chain.INPUT_PARTS`): what enters the fingerprints; no paths."""
    inputs = RunInputs.load(ws.require(INPUTS))
    mf = inputs.matches_file
    return {"images": [inputs.image1["sha256"], inputs.image2["sha256"]],
            "cameras": camera_part(inputs),
            "matches_file": None if not mf else mf["sha256"]}


def expected(stage: Stage, cfg: dict, ws: Workspace, optional: tuple[str, ...] = ()) -> dict:
    """The record a run of ``stage`` with ``cfg`` would write now (no
    ``fingerprint``/``files``): see the module docstring.

    Parameters
    ----------
    stage : Stage
    cfg : dict
        Resolved configuration.
    ws : Workspace
    optional : tuple of str
        The stages of :attr:`~Stage.reads_if_present` it will read.
    """
    parts = input_parts(ws) if stage.inputs else {}
    upstream = [u for u in stage.reads if u != INPUTS] + list(optional)
    return {"stage": stage.name, "format_version": stage.format_version, "hafpipe": __version__,
            "config": {s: normalized(cfg[s]) for s in stage.sections},
            "inputs": {p: parts[p] for p in stage.inputs},
            "upstream": {u: ws.manifest.fingerprint(u) for u in upstream}}


def fingerprint_of(record: dict) -> str:
    """The fingerprint of a record of :func:`expected`."""
    keys = ("stage", "format_version", "hafpipe", "config", "inputs", "upstream")
    return stable_hash({k: record.get(k) for k in keys})


def _config_difference(recorded: dict, cfg: dict, sections) -> str | None:
    """``segment.threshold = 2.5 (this command: 3.0)`` for the first option that differs."""
    for sec in sections:
        old, new = recorded.get(sec), normalized(cfg[sec])
        if old == new:
            continue
        if isinstance(old, dict):
            for key in sorted(set(old) | set(new)):
                if old.get(key) != new.get(key):
                    return (f"{sec}.{key} = {json.dumps(old.get(key))} "
                            f"(this command: {json.dumps(new.get(key))})")
        return f"other [{sec}] options"
    return None


def problem(ws: Workspace, name: str, cfg: dict | None = None,
            _memo: dict | None = None) -> tuple[str, str] | None:
    """Why the files of stage ``name`` cannot be read now, or None.

    Parameters
    ----------
    ws : Workspace
    name : str
        A stage, or :data:`~hafpipe.pipeline.chain.INPUTS`.
    cfg : dict, optional
        Also require the stage (and every stage it read) to have run with
        this configuration's sections.

    Returns
    -------
    (culprit, reason) or None
        ``culprit`` is the stage to redo (``name`` itself or one it read),
        ``reason`` one line: ``"planes.npz was changed since it was written
        (sha256 differs)"``, ``"affines.npz was made from another
        planes.npz"``, ``"planes.npz was made with segment.threshold = 2.5
        (this command: 3.0)"``.
    """
    memo = {} if _memo is None else _memo
    if name in memo:
        return memo[name]
    memo[name] = result = _problem(ws, name, cfg, memo)
    return result


def _problem(ws, name, cfg, memo):
    path = ws.path(name)
    if name == INPUTS:
        if not path.is_file():
            return name, f"{path.name} is missing"
        try:
            RunInputs.load(path)
        except InputError as exc:
            return name, str(exc)
        return None
    st = chain.stage(name)
    man = ws.manifest
    entry = man.entry(name)
    if not path.is_file():
        return name, f"{path.name} is missing"
    if entry is None:
        return name, (f"{path.name} is not in the run folder's record (its stage was "
                      "interrupted, or an older hafpipe wrote it)")
    damage = man.damaged(name)
    if damage:
        return name, damage
    if entry.get("hafpipe") != __version__ or entry.get("format_version") != st.format_version:
        return name, (f"{path.name} was written by hafpipe {entry.get('hafpipe')} "
                      f"(format {entry.get('format_version')})")
    if st.inputs:
        try:
            parts = input_parts(ws)
        except InputError as exc:
            return INPUTS, str(exc)
        for p in st.inputs:
            if (entry.get("inputs") or {}).get(p, "?") != parts[p]:
                return name, f"{path.name} was made from other {PART_WORDS[p]}"
    upstream = entry.get("upstream") or {}
    for u in [r for r in st.reads if r != INPUTS] + [r for r in upstream if r not in st.reads]:
        if u not in upstream or upstream[u] != man.fingerprint(u) or upstream[u] is None:
            return name, f"{path.name} was made from another {ws.path(u).name}"
        deeper = problem(ws, u, cfg, memo)
        if deeper:
            return deeper
    if cfg is not None:
        diff = _config_difference(entry.get("config") or {}, cfg, st.sections)
        if diff:
            return name, f"{path.name} was made with {diff}"
    if fingerprint_of(entry) != entry.get("fingerprint"):
        return name, f"{path.name}: its record in the run folder was edited"
    return None


def usable(ws: Workspace, name: str, cfg: dict | None = None) -> bool:
    """Whether stage ``name``'s files are there and usable (:func:`problem` is None)."""
    return problem(ws, name, cfg) is None


def recorded_config(ws: Workspace, fallback: dict) -> dict:
    """The configuration the folder's usable stage files were made with.

    Each stage's sections as its manifest record holds them, for the stages
    whose files are usable; ``fallback``'s for the others (stages not run).
    """
    cfg = {k: normalized(v) for k, v in fallback.items()}
    for st in chain.STAGES:
        if not st.fingerprinted or problem(ws, st.name) is not None:
            continue
        for sec, value in (ws.manifest.entry(st.name).get("config") or {}).items():
            cfg[sec] = value
    return cfg


__all__ = ["camera_part", "input_parts", "expected", "fingerprint_of", "problem", "usable",
           "recorded_config", "normalized"]
