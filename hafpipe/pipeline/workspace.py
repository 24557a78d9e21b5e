"""The run folder: where each stage's file lives, and fingerprints.

:class:`Workspace` resolves stage names to files through the stage list
(:mod:`hafpipe.pipeline.chain`); a stage's *fingerprint* is a hash of its
name, format version, hafpipe version, its config section(s) and the stored
fingerprints of the files it reads (:meth:`Workspace.fingerprint`). A stage
whose output already stores the fingerprint it would write is up to date.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from . import chain

log = logging.getLogger(__name__)


def stable_hash(obj) -> str:
    """sha256 of the canonical JSON of ``obj``."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def file_digest(path: Path) -> str:
    """sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class Workspace:
    """A run folder and the paths of its stage files.

    Stage names (and ``"inputs"``) resolve to files through
    :mod:`hafpipe.pipeline.chain`.
    """

    root: Path

    def __post_init__(self):
        self.root = Path(self.root)

    def path(self, stage: str) -> Path:
        """The file of ``stage`` that holds its fingerprint (it may not exist)."""
        return self.root / chain.output_file(stage)

    def exists(self, stage: str) -> bool:
        """Whether ``stage``'s file is there."""
        return self.path(stage).is_file()

    def require(self, stage: str) -> Path:
        """``stage``'s file; InputError naming the command to run when it is missing."""
        p = self.path(stage)
        if not p.is_file():
            raise InputError(f"{p} is missing: run `{chain.producer(stage)}` first")
        return p

    def ensure(self):
        """Create the folder if needed; InputError when it cannot be written."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create output folder {self.root}: {exc.strerror}") from None
        probe = self.root / ".hafpipe-write-test"
        try:
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise InputError(f"output folder {self.root} is not writable: {exc.strerror}") from None

    # -- fingerprints ------------------------------------------------------
    def stored_fingerprint(self, stage: str) -> str | None:
        """The fingerprint stored in a stage's output, or None if absent/unreadable."""
        p = self.path(stage)
        if not p.is_file():
            return None
        try:
            if p.suffix == ".npz":
                with np.load(p, allow_pickle=False) as z:
                    return str(z["fingerprint"])
            return json.loads(p.read_text()).get("fingerprint")
        except Exception:  # a corrupt file is simply out of date
            return None

    def fingerprint(self, stage: str, cfg: dict | None, upstream: tuple[str, ...],
                    format_version: int, extra: dict | None = None) -> str:
        """Hash of what a stage's output depends on.

        Parameters
        ----------
        stage : str
            Stage name; ``cfg[stage]`` is the config part hashed.
        cfg : dict or None
            Resolved configuration.
        upstream : tuple of str
            Stages whose stored fingerprints are hashed too.
        format_version : int
        extra : dict, optional
            Further values (fundamental: the ``cameras`` section).
        """
        parts = {
            "stage": stage,
            "format_version": format_version,
            "hafpipe": __version__,
            "config": None if cfg is None else cfg.get(stage),
            "upstream": {u: self.stored_fingerprint(u) for u in upstream},
            "extra": extra or {},
        }
        return stable_hash(parts)

    def up_to_date(self, stage: str, fingerprint: str) -> bool:
        """Whether ``stage``'s file stores ``fingerprint``."""
        return self.stored_fingerprint(stage) == fingerprint


def skip_or_log(ws: Workspace, stage: str, fp: str, overwrite: bool) -> bool:
    """True when the stage can be skipped (output up to date, and not ``overwrite``).

    Logs the decision; an up-to-date output is touched, so that make (which
    compares times) also sees it current.
    """
    if not overwrite and ws.up_to_date(stage, fp):
        log.info("%s: up to date (%s)", stage, ws.path(stage).name)
        # Touch it, so that make (which compares times) also sees it current.
        os.utime(ws.path(stage))
        return True
    log.info("%s: running", stage)
    return False
