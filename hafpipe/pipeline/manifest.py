"""The run folder's record of what each stage wrote: ``DIR/.hafpipe-manifest.json``.

One entry per stage that has run, written (atomically) after the stage's
files, so that an interrupted stage is never recorded::

    {"kind": "hafpipe.manifest", "format_version": 1,
     "stages": {"segment": {
         "fingerprint": "…",                      # as stored in planes.npz
         "format_version": 1, "hafpipe": "0.3.0",
         "config": {"segment": {…}},              # the sections it ran with
         "inputs": {},                             # parts of inputs.json it read
         "upstream": {"match": "…", "fundamental": "…"},  # fingerprints it read
         "files": {"planes.npz": "<sha256>"}}}}   # every file it wrote

The checksums cover every file a stage lists (the render stage's pictures
too), so a flipped byte, a hand-edited H or a deleted picture is noticed
(:meth:`Manifest.damaged`), and the fingerprints a stage read let anyone check
that a folder's files come from one chain (:mod:`hafpipe.pipeline.state`).
"""
from __future__ import annotations

import copy
import logging
import os
from pathlib import Path

from ..errors import InputError
from ..io.schema import load_json, save_json
from .workspace import MANIFEST, file_digest

log = logging.getLogger(__name__)


KIND = "hafpipe.manifest"
FORMAT_VERSION = 1

# (path, size, mtime_ns, inode) → sha256: each file is hashed once per process.
_DIGESTS: dict[tuple, str] = {}


def digest(path: Path) -> str | None:
    """sha256 of a file's bytes (cached per size/mtime/inode), None if absent."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _DIGESTS:
        if len(_DIGESTS) > 4096:
            _DIGESTS.clear()
        _DIGESTS[key] = file_digest(path)
    return _DIGESTS[key]


class Manifest:
    """The manifest of a run folder, read once and saved after each stage.

    Only the holder of the folder's lock (:mod:`hafpipe.pipeline.lock`)
    writes it. A missing, corrupt or foreign manifest reads as empty: every
    stage is then out of date and is redone.
    """

    def __init__(self, root: Path):
        self.root = Path(root)
        self.path = self.root / MANIFEST
        self.stages: dict[str, dict] = {}
        self.reload()

    def reload(self) -> None:
        """Read the file again (empty when it is missing or unreadable)."""
        self.stages = {}
        if not self.path.is_file():
            return
        try:
            doc = load_json(self.path, KIND, FORMAT_VERSION)
            stages = doc["stages"]
            if not isinstance(stages, dict) or not all(isinstance(v, dict)
                                                        for v in stages.values()):
                raise InputError(f"{self.path}: 'stages' is not an object of objects")
        except InputError as exc:
            log.warning("%s; every stage will be redone", exc)
            return
        self.stages = stages

    def entry(self, stage: str) -> dict | None:
        """The record of ``stage`` (a copy), or None if it never completed."""
        e = self.stages.get(stage)
        return copy.deepcopy(e) if e is not None else None

    def fingerprint(self, stage: str) -> str | None:
        """The fingerprint ``stage`` was recorded with, or None."""
        e = self.stages.get(stage)
        return e.get("fingerprint") if e else None

    def damaged(self, stage: str) -> str | None:
        """Why ``stage``'s files cannot be trusted, or None when each is there
        with the recorded checksum: ``"render/planes.png is missing"``,
        ``"planes.npz was changed since it was written (sha256 differs)"``."""
        e = self.stages.get(stage)
        if e is None:
            return "not recorded"
        files = e.get("files")
        if not isinstance(files, dict) or not files:
            return "no files recorded"
        for rel, sha in files.items():
            got = digest(self.root / rel)
            if got is None:
                return f"{rel} is missing"
            if got != sha:
                return f"{rel} was changed since it was written (sha256 differs)"
        return None

    def checksum(self, rel: str) -> str | None:
        """The recorded sha256 of ``rel`` (a path relative to the folder), or None."""
        for e in self.stages.values():
            files = e.get("files") or {}
            if rel in files:
                return files[rel]
        return None

    def record(self, stage: str, entry: dict, files: list[str]) -> None:
        """Record ``stage`` as done: ``entry`` plus the checksums of ``files``
        (relative paths, just written), and save the manifest atomically."""
        rec = dict(entry)
        rec["files"] = {rel: file_digest(self.root / rel) for rel in files}
        self.stages[stage] = rec
        self.save()

    def forget(self, stage: str) -> None:
        """Drop ``stage``'s record (its files are being rewritten) and save."""
        if self.stages.pop(stage, None) is not None:
            self.save()

    def save(self) -> Path:
        """Write the manifest (atomically)."""
        return save_json(self.path, KIND, FORMAT_VERSION, {"stages": self.stages})


__all__ = ["MANIFEST", "Manifest", "digest"]
