"""Stage ``match``: putative correspondences, each with its ASIFT affine.

Reads ``inputs.json`` (what the run is about, written by
:func:`hafpipe.pipeline.inputs.record_inputs`) and returns the matches for
``matches.npz``. With an external matches file no matching is done: its
correspondences (and labels) are used, without affines. ASIFT matching is
done on demand (:func:`hafpipe.features.on_demand.match_on_demand`: more
simulated tilts when the first matches verify no reliable homography; the
record in ``MatchSet.on_demand``).
"""
from __future__ import annotations

import logging
import os

import numpy as np

from ..errors import NoPlaneError
from ..io import images as img_io
from ..io import matches as match_io
from ..io.runfiles import MatchSet, RunInputs

log = logging.getLogger(__name__)


def load_inputs(ws) -> RunInputs:
    """``inputs.json`` of the run folder ``ws`` (written by ``hafpipe match``/``run``)."""
    return RunInputs.load(ws.verified("inputs"))


def run(job) -> MatchSet:
    """Match the two images of ``inputs.json`` (or read the external matches).

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        ``cfg["match"]``, the run folder and a progress callback.

    Returns
    -------
    MatchSet
        For ``matches.npz``.

    Raises
    ------
    NoPlaneError
        Fewer than 4 matches (CLI exit code 3).
    """
    inputs = load_inputs(job.ws)
    if inputs.matches_file:
        m = match_io.read_matches(inputs.matches_file["path"])
        n = len(m.x1)
        result = MatchSet(x1=m.x1, x2=m.x2, A=np.full((n, 2, 2), np.nan), ratio=np.zeros(n),
                          size1=np.full(n, np.nan),
                          labels=(m.labels if m.labels is not None else np.full(n, -1)),
                          source="file")
    else:
        from ..features.on_demand import match_on_demand

        check_match_memory(inputs, job.cfg)
        g1 = img_io.read_grey(inputs.image_path(1))
        g2 = img_io.read_grey(inputs.image_path(2))
        m, record = match_on_demand(g1, g2, job.cfg["match"], progress=job.progress)
        del g1, g2
        n = len(m.x1)
        if record["escalated"]:
            log.info("match: escalated (%s)", ", ".join(
                f"max_tilt {lv['max_tilt']:g}: {lv['matches']} matches, {lv['inliers']} "
                "inliers" for lv in record["levels"]))
        result = MatchSet(x1=m.x1, x2=m.x2, A=m.A, ratio=m.ratio, size1=m.size1,
                          labels=np.full(n, -1, dtype=np.int64), source=job.cfg["match"]["method"],
                          pixel_scale=pixel_scale(inputs, job.cfg["match"]["max_image_side"]),
                          on_demand=record)
    if n < 4:
        raise NoPlaneError(f"only {n} matches between the images: too few to find a plane")
    log.info("match: %d correspondences (%s)", n, result.source)
    return result


def pixel_scale(inputs: RunInputs, max_side: int) -> float:
    """Original pixels per pixel of the images as matched (``MatchSet.pixel_scale``).

    The larger of the two images' downscaling factors at the working size
    ``max_side`` (:func:`hafpipe.features.asift.working_scale`); 1 when both
    are matched at full size. Matches found at the working size are located
    to about a working pixel, so the later stages' pixel thresholds are
    multiplied by it.
    """
    from ..features.asift import working_scale

    factors = [working_scale(shape, max_side)[1:] for shape in image_shapes(inputs)]
    return max(1.0, *(1.0 / min(sx, sy) for sx, sy in factors))


def image_shapes(inputs: RunInputs) -> list[tuple[int, int]]:
    """(height, width) of the run's two images, as ``inputs.json`` records them."""
    return [(int(im["height"]), int(im["width"])) for im in (inputs.image1, inputs.image2)]


def decode_need(inputs: RunInputs) -> int:
    """Bytes to read the run's images one after the other, keeping both grey images.

    The larger image's file and decoded colour, plus the other's grey.
    """
    from ..memory import decode_bytes

    shapes = image_shapes(inputs)
    sizes = []
    for im in (inputs.image1, inputs.image2):
        try:
            sizes.append(os.path.getsize(im["path"]))
        except OSError:
            sizes.append(0)
    return max(decode_bytes(s, b) for s, b in zip(shapes, sizes)) + min(h * w for h, w in shapes)


def check_match_memory(inputs: RunInputs, cfg: dict) -> None:
    """Refuse matching when reading the images and ASIFT at the working size would
    need more memory than the limit (:func:`hafpipe.memory.check_memory`).

    Raises
    ------
    InputError
        The one-line message names ``match.max_image_side`` and ``memory.max_mb``.
    """
    from ..features.asift import working_scale
    from ..memory import asift_bytes, check_memory

    side = cfg["match"]["max_image_side"]
    work = [working_scale(s, side)[0][::-1] for s in image_shapes(inputs)]
    need = decode_need(inputs) + asift_bytes(work)
    sizes = " and ".join(f"{w}×{h}" for h, w in work)
    check_memory("match", need, cfg, f"ASIFT on images of {sizes} px",
                 "match.max_image_side" + (" (now 0: full resolution)" if side == 0 else ""))


def load(ws) -> MatchSet:
    """``matches.npz`` of the run folder ``ws``."""
    return MatchSet.load(ws.verified("match"))
