"""Stage ``match``: putative correspondences, each with its ASIFT affine.

Writes ``inputs.json`` (what the run is about) and ``matches.npz``. With an
external matches file no matching is done: its correspondences (and labels)
are used, without affines.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import cameras as cam_io
from ..io import images as img_io
from ..io import matches as match_io
from ..io import schema
from ..pipeline import StageTimer, Workspace, file_digest, skip_or_log, stable_hash

log = logging.getLogger(__name__)
FORMAT_VERSION = 1
KIND = "hafpipe.matches"


def record_inputs(ws: Workspace, image1, image2, cameras=None, matches_file=None) -> dict:
    """Validate the run's inputs and write ``inputs.json`` (if it changed).

    Images are decoded once here so that a missing, empty or corrupt image is
    reported before any work; cameras are parsed and checked.
    """
    ws.ensure()
    rec = {"image1": None, "image2": None, "cameras": None, "matches_file": None}
    for key, path in (("image1", image1), ("image2", image2)):
        path = Path(path).resolve()
        grey, _ = img_io.read_image(path)
        rec[key] = {"path": str(path), "sha256": file_digest(path),
                    "width": int(grey.shape[1]), "height": int(grey.shape[0])}
    if cameras is not None:
        P = [cam_io.read_camera(Path(c)) for c in cameras]
        rec["cameras"] = {"files": [str(Path(c).resolve()) for c in cameras],
                          "P1": P[0].tolist(), "P2": P[1].tolist()}
    if matches_file is not None:
        mp = Path(matches_file).resolve()
        if not mp.is_file():
            raise InputError(f"matches file not found: {matches_file}")
        rec["matches_file"] = {"path": str(mp), "sha256": file_digest(mp)}
    old = None
    if ws.exists("inputs"):
        try:
            old = schema.load_json(ws.path("inputs"), "hafpipe.inputs", 1)
        except InputError:
            old = None
    fp = stable_hash(rec)
    if old is None or old.get("fingerprint") != fp:
        schema.save_json(ws.path("inputs"), "hafpipe.inputs", 1, dict(rec, fingerprint=fp))
    return rec


def load_inputs(ws: Workspace) -> dict:
    return schema.load_json(ws.require("inputs"), "hafpipe.inputs", 1)


def run(cfg: dict, ws: Workspace, overwrite: bool = False, progress=None) -> Path:
    """Match the two images of ``inputs.json`` (or read the external matches)."""
    inputs = load_inputs(ws)
    fp = ws.fingerprint("match", cfg, ("inputs",), FORMAT_VERSION)
    out = ws.path("match")
    if skip_or_log(ws, "match", fp, overwrite):
        return out
    with StageTimer() as timer:
        if inputs.get("matches_file"):
            m = match_io.read_matches(inputs["matches_file"]["path"])
            n = len(m.x1)
            data = dict(x1=m.x1, x2=m.x2, A=np.full((n, 2, 2), np.nan),
                        ratio=np.zeros(n), size1=np.full(n, np.nan),
                        labels=(m.labels if m.labels is not None
                                else np.full(n, -1)).astype(np.int64))
            source = "file"
        else:
            from ..features import asift

            g1, _ = img_io.read_image(inputs["image1"]["path"])
            g2, _ = img_io.read_image(inputs["image2"]["path"])
            m = asift.match(g1, g2, cfg["match"], progress=progress)
            n = len(m.x1)
            data = dict(x1=m.x1, x2=m.x2, A=m.A, ratio=m.ratio, size1=m.size1,
                        labels=np.full(n, -1, dtype=np.int64))
            source = cfg["match"]["method"]
    if n < 4:
        raise InputError(f"only {n} matches between the images: too few to find a plane")
    log.info("match: %d correspondences (%s) in %.2f s", n, source, timer.seconds)
    schema.save_npz(out, KIND, FORMAT_VERSION, fingerprint=fp, source=source,
                    seconds=timer.seconds, **data)
    return out


def load(ws: Workspace) -> dict:
    """matches.npz as a dict of arrays (x1, x2, A, ratio, size1, labels, source, seconds)."""
    return schema.load_npz(ws.require("match"), KIND, FORMAT_VERSION)
