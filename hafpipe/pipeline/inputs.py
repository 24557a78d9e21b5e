"""The run's inputs, validated before anything is written: ``inputs.json``.

:func:`collect_inputs` reads and checks everything a run is given — each
image decodes and is at least :data:`MIN_IMAGE_SIDE` pixels on each side;
the two cameras are finite, non-singular and have distinct centres; the
matches file parses — and writes nothing. :func:`record_inputs` then writes
``inputs.json`` (only when its content changed), under the run folder's
lock, so a run that fails on its inputs leaves the folder as it was.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..io import cameras as cam_io
from ..io import images as img_io
from ..io import matches as match_io
from ..io.runfiles import RunInputs
from .workspace import Workspace, file_digest, stable_hash

#: The smallest image side (px) a run accepts: below it there is no room for
#: a feature's patch, let alone a plane.
MIN_IMAGE_SIDE = 16


def collect_inputs(image1, image2, cameras=None, matches_file=None) -> RunInputs:
    """Validate a run's inputs and return what ``inputs.json`` would hold.

    Images are decoded once here so that a missing, empty, corrupt or tiny
    image is reported before any work; cameras are parsed and checked, each
    and as a pair (:func:`~hafpipe.io.cameras.check_camera_pair`: finite
    cameras with distinct centres), before any matching; an external matches
    file is parsed. Nothing is written.

    Parameters
    ----------
    image1, image2 : path-like
    cameras : (path, path), optional
        ``.P`` files.
    matches_file : path-like, optional

    Returns
    -------
    RunInputs
        With its ``fingerprint`` (a hash of the four fields).

    Raises
    ------
    InputError
        A bad or too small image, camera file or matches file; a singular
        camera or two cameras with the same centre (both files named).
    """
    rec = {"image1": None, "image2": None, "cameras": None, "matches_file": None}
    for key, path in (("image1", image1), ("image2", image2)):
        path = Path(path).resolve()
        grey, _ = img_io.read_image(path)
        h, w = grey.shape[:2]
        if min(h, w) < MIN_IMAGE_SIDE:
            raise InputError(f"image {path} is {w}×{h} px: too small, each side must be at "
                             f"least {MIN_IMAGE_SIDE} px")
        rec[key] = {"path": str(path), "sha256": file_digest(path),
                    "width": int(w), "height": int(h)}
    if cameras is not None:
        P = cam_io.check_camera_pair(*(cam_io.read_camera(Path(c)) for c in cameras),
                                     names=tuple(str(c) for c in cameras))
        rec["cameras"] = {"files": [str(Path(c).resolve()) for c in cameras],
                          "P1": P[0].tolist(), "P2": P[1].tolist()}
    if matches_file is not None:
        mp = Path(matches_file).resolve()
        if not mp.is_file():
            raise InputError(f"matches file not found: {matches_file}")
        match_io.read_matches(mp)      # InputError naming the file (and line)
        rec["matches_file"] = {"path": str(mp), "sha256": file_digest(mp)}
    return RunInputs(**rec, fingerprint=stable_hash(rec))


def write_inputs(ws: Workspace, new: RunInputs) -> bool:
    """Write ``inputs.json`` unless it already holds ``new``; True if written."""
    old = None
    if ws.exists("inputs"):
        try:
            old = RunInputs.load(ws.path("inputs"))
        except InputError:
            old = None
    if old is not None and old.fingerprint == new.fingerprint:
        return False
    new.save(ws.path("inputs"))
    return True


def record_inputs(ws: Workspace, image1, image2, cameras=None, matches_file=None) -> RunInputs:
    """Validate the run's inputs (:func:`collect_inputs`), then write
    ``inputs.json`` if it changed.

    The caller holds the folder's lock (:func:`hafpipe.pipeline.lock.hold`);
    :func:`~hafpipe.pipeline.runner.run_pipeline` and the ``match`` command do.

    Parameters
    ----------
    ws : Workspace
    image1, image2 : path-like
    cameras : (path, path), optional
    matches_file : path-like, optional

    Returns
    -------
    RunInputs
        What ``inputs.json`` holds.

    Raises
    ------
    InputError
        As :func:`collect_inputs`; nothing is written then.
    """
    new = collect_inputs(image1, image2, cameras, matches_file)
    ws.ensure()
    write_inputs(ws, new)
    return new


__all__ = ["MIN_IMAGE_SIDE", "collect_inputs", "write_inputs", "record_inputs"]
