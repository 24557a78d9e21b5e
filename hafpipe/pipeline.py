"""The staged pipeline: where each stage's files live and when to redo it.

A run folder ``DIR`` holds one file (or a small set) per stage, named for how
far the data has come::

    inputs.json        what the run is about (images, cameras, matches file)
    config.resolved.json
    matches.npz        match         putative correspondences (+ ASIFT affines)
    fundamental.npz    fundamental   F and its inlier mask (+ calibration)
    planes.npz         segment       plane label of every match
    affines.npz        affine        affine correspondences per source
    estimates.json     estimate      H of every plane by every method
    normals.json       normals       plane normals (calibrated runs)
    render/            render        overlays, 3D export and rendering
    summary.json       run           everything a user looks at first

Every stage has one contract, ``run(cfg, ws, overwrite=False) -> Path``: it
reads its inputs through :class:`Workspace`, writes its output atomically,
and is skipped when the output's stored *fingerprint* — a hash of the
stage's config section, the format version and the fingerprints of the
files it read — is unchanged. Formats are in ``docs/formats.md``.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError

log = logging.getLogger(__name__)

STAGES = ("match", "fundamental", "segment", "affine", "estimate", "normals", "render")

#: stage → output file (relative to DIR)
OUTPUTS = {
    "inputs": "inputs.json",
    "match": "matches.npz",
    "fundamental": "fundamental.npz",
    "segment": "planes.npz",
    "affine": "affines.npz",
    "estimate": "estimates.json",
    "normals": "normals.json",
    "render": "render/render.json",
    "summary": "summary.json",
}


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
    """A run folder and the paths of its stage files."""

    root: Path

    def __post_init__(self):
        self.root = Path(self.root)

    def path(self, stage: str) -> Path:
        return self.root / OUTPUTS[stage]

    def exists(self, stage: str) -> bool:
        return self.path(stage).is_file()

    def require(self, stage: str) -> Path:
        p = self.path(stage)
        if not p.is_file():
            producer = "hafpipe match (or run)" if stage == "inputs" else f"hafpipe {stage}"
            raise InputError(f"{p} is missing: run `{producer}` first")
        return p

    def ensure(self):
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
        """Hash of what a stage's output depends on."""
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
        return self.stored_fingerprint(stage) == fingerprint


class StageTimer:
    """Measures a stage's wall time (seconds) for the stage file and summary."""

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0
        return False


def skip_or_log(ws: Workspace, stage: str, fp: str, overwrite: bool) -> bool:
    """True when the stage can be skipped (output up to date)."""
    if not overwrite and ws.up_to_date(stage, fp):
        log.info("%s: up to date (%s)", stage, ws.path(stage).name)
        # Touch it, so that make (which compares times) also sees it current.
        os.utime(ws.path(stage))
        return True
    log.info("%s: running", stage)
    return False
