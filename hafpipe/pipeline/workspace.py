"""The run folder: where each stage's file lives.

:class:`Workspace` resolves stage names to files through the stage list
(:mod:`hafpipe.pipeline.chain`) and holds the folder's manifest (the record
of what each stage wrote, :mod:`hafpipe.pipeline.manifest`); whether a
stage's files are up to date is :mod:`hafpipe.pipeline.state`'s.
"""
from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..io.atomic import TMP_PREFIX
from . import chain

log = logging.getLogger(__name__)

#: The record of what each stage wrote (:mod:`hafpipe.pipeline.manifest`).
MANIFEST = ".hafpipe-manifest.json"
#: The file :meth:`Workspace.ensure` writes and removes to test the folder.
PROBE = ".hafpipe-write-test"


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
    _manifest: object = field(default=None, init=False, repr=False, compare=False)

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
        probe = self.root / PROBE
        try:
            probe.write_bytes(b"")
            probe.unlink(missing_ok=True)
        except OSError as exc:
            raise InputError(f"output folder {self.root} is not writable: {exc.strerror}") from None

    # -- the record of the folder ------------------------------------------
    @property
    def manifest(self):
        """The folder's :class:`~hafpipe.pipeline.manifest.Manifest` (read on first use)."""
        if self._manifest is None:
            from .manifest import Manifest

            self._manifest = Manifest(self.root)
        return self._manifest

    def verified(self, stage: str) -> Path:
        """``stage``'s file (:meth:`require`), checked against its checksum
        (:meth:`check`)."""
        p = self.require(stage)
        return p if stage == chain.INPUTS else self.check(p, stage)

    def check(self, path: Path, stage: str | None = None) -> Path:
        """``path``, after checking it against the sha256 the manifest holds
        for it (none: unchecked); InputError naming the command that redoes
        it (``stage``'s; ``hafpipe run`` for None), when the file was changed
        since it was written."""
        path = Path(path)
        if self._manifest is None and not (self.root / MANIFEST).is_file():
            return path
        from .manifest import digest

        try:
            rel = path.relative_to(self.root).as_posix()
        except ValueError:
            return path
        want = self.manifest.checksum(rel)
        if want is not None and digest(path) != want:
            redo = chain.redo_command(stage, self.root) if stage else "hafpipe run …"
            raise InputError(f"{path} was changed since it was written (sha256 differs): "
                             f"run `{redo}` to redo it")
        return path

    def stored_fingerprint(self, stage: str) -> str | None:
        """The fingerprint the manifest records for ``stage`` (None if it has none)."""
        return self.manifest.fingerprint(stage)


def remove_temp_files(ws: Workspace) -> list[Path]:
    """Delete the temporary files an interrupted run left in the folder.

    Only the holder of the folder's lock may call it (another live writer's
    temporary files would go too): :func:`~hafpipe.pipeline.runner.run_pipeline`
    and every stage command do, before their first write.

    Returns
    -------
    list of Path
        The files removed (``.hafpipe-tmp-*`` of :mod:`hafpipe.io.atomic`,
        in the folder and in ``render/``, and a left-over write probe).
    """
    found = [p for d in (ws.root, ws.root / "render") if d.is_dir()
             for p in d.glob(TMP_PREFIX + "*")]
    probe = ws.root / PROBE
    found += [probe] if probe.exists() else []
    removed = []
    for p in found:
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    if removed:
        log.warning("removed %d temporary file(s) an interrupted run left in %s",
                    len(removed), ws.root)
    return removed
