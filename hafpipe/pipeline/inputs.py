"""The run's inputs, validated before anything is written: ``inputs.json``.

:func:`collect_inputs` reads and checks everything a run is given — each
image decodes and is at least :data:`MIN_IMAGE_SIDE` pixels on each side;
the two cameras are finite, non-singular and have distinct centres; the
matches file parses; a focal length given on the command line is positive —
and writes nothing. Each image's EXIF focal length is read and recorded
(:mod:`hafpipe.io.exif`); a garbage tag is ignored with a warning. :func:`record_inputs` then writes
``inputs.json`` (only when its content changed), under the run folder's
lock, so a run that fails on its inputs leaves the folder as it was.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path

from ..errors import InputError
from ..io import cameras as cam_io
from ..io import exif as exif_io
from ..io import images as img_io
from ..io import matches as match_io
from ..io.runfiles import RunInputs
from .workspace import Workspace, file_digest, stable_hash

#: The smallest image side (px) a run accepts: below it there is no room for
#: a feature's patch, let alone a plane.
MIN_IMAGE_SIDE = 16

#: The command-line options that give the focal length, by kind.
FOCAL_OPTIONS = {"px": "--focal-px", "35mm": "--focal-35mm"}

log = logging.getLogger(__name__)


def focal_record(focal, sizes) -> dict | None:
    """The ``focal`` entry of ``inputs.json`` for ``--focal-px`` / ``--focal-35mm``.

    Parameters
    ----------
    focal : (kind, values) or None
        ``kind`` ``"px"`` or ``"35mm"``; one value (both images) or two (image 1, image 2).
    sizes : ((w1, h1), (w2, h2))
        The stored image sizes (a 35 mm equivalent is converted with each
        image's long side, :func:`hafpipe.io.exif.focal_from_35mm`).

    Returns
    -------
    dict or None
        ``{option, values, px}``: the option as given and the focal length of
        each image in pixels.

    Raises
    ------
    InputError
        An unknown kind, not one or two values, or a value that is not a
        positive finite number.
    """
    if focal is None:
        return None
    kind, values = focal
    if kind not in FOCAL_OPTIONS:
        raise InputError(f"focal length kind must be one of {', '.join(FOCAL_OPTIONS)}, "
                         f"got {kind!r}")
    option = FOCAL_OPTIONS[kind]
    try:
        values = [float(v) for v in values]
    except (TypeError, ValueError):
        raise InputError(f"{option} needs one or two numbers (F or F1,F2), "
                         f"got {values!r}") from None
    if len(values) not in (1, 2) or not all(math.isfinite(v) and v > 0 for v in values):
        raise InputError(f"{option} needs one or two positive numbers (F or F1,F2), "
                         f"got {','.join(f'{v:g}' for v in values) or 'none'}")
    per_image = values * 2 if len(values) == 1 else values
    px = (per_image if kind == "px" else
          [exif_io.focal_from_35mm(v, *size) for v, size in zip(per_image, sizes)])
    return {"option": option, "values": values, "px": [float(f) for f in px]}


def collect_inputs(image1, image2, cameras=None, matches_file=None, focal=None) -> RunInputs:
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
    focal : (kind, values), optional
        ``--focal-px`` (``"px"``) or ``--focal-35mm`` (``"35mm"``) and one or
        two values (:func:`focal_record`).

    Returns
    -------
    RunInputs
        With its ``fingerprint`` (a hash of the other fields). Each image's
        record has its ``exif`` (:meth:`hafpipe.io.exif.ExifFocal.as_dict`,
        None without EXIF), with the warnings of its unusable tags (the
        summary reports them).

    Raises
    ------
    InputError
        A bad or too small image, camera file or matches file; a singular
        camera or two cameras with the same centre (both files named); a bad
        focal length option.
    """
    rec = {"image1": None, "image2": None, "cameras": None, "matches_file": None,
           "focal": None}
    for key, path in (("image1", image1), ("image2", image2)):
        path = Path(path).resolve()
        grey, _ = img_io.read_image(path)
        h, w = grey.shape[:2]
        if min(h, w) < MIN_IMAGE_SIDE:
            raise InputError(f"image {path} is {w}×{h} px: too small, each side must be at "
                             f"least {MIN_IMAGE_SIDE} px")
        exif = exif_io.read_exif_focal(path, w, h)
        for warning in (exif.warnings if exif else ()):   # the summary reports them
            log.debug("%s", warning)
        rec[key] = {"path": str(path), "sha256": file_digest(path),
                    "width": int(w), "height": int(h),
                    "exif": exif.as_dict() if exif else None}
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
    rec["focal"] = focal_record(focal, [(rec[k]["width"], rec[k]["height"])
                                        for k in ("image1", "image2")])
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


def record_inputs(ws: Workspace, image1, image2, cameras=None, matches_file=None,
                  focal=None) -> RunInputs:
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
    focal : (kind, values), optional
        See :func:`collect_inputs`.

    Returns
    -------
    RunInputs
        What ``inputs.json`` holds.

    Raises
    ------
    InputError
        As :func:`collect_inputs`; nothing is written then.
    """
    new = collect_inputs(image1, image2, cameras, matches_file, focal)
    ws.ensure()
    write_inputs(ws, new)
    return new


__all__ = ["MIN_IMAGE_SIDE", "FOCAL_OPTIONS", "focal_record", "collect_inputs", "write_inputs",
           "record_inputs"]
