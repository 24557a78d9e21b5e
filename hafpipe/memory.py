"""Memory guard: estimate what a stage will allocate, refuse before exhausting the machine.

Before a stage that allocates per pixel (image decoding, ASIFT's simulated
views, the full-resolution float images of the refinement, the overlays) or
per match, it calls :func:`check_memory` with an estimate in bytes from the
image sizes and match counts (the ``*_bytes`` functions below). When the
estimate exceeds the limit the stage raises a one-line
:class:`~hafpipe.errors.InputError` naming the options that change it,
instead of letting the operating system swap or kill the run.

The limit is ``memory.max_mb`` (MiB) when it is > 0, else the memory the
system reports available when the stage starts (``MemAvailable`` of
``/proc/meminfo``); where neither is known there is no limit. The option is
in no stage's fingerprint: it never changes a result, only whether a stage
dares to start.

The per-pixel constants were measured (peak resident memory of ASIFT and of
``hafpipe run`` on the sample resized up to 24 MP and on photos, see
``docs/bench/working_size.md`` and ``docs/bench/scale.md``) and rounded up:
the estimates are meant to be upper bounds within a factor of about 1.5.
"""
from __future__ import annotations

import math
from pathlib import Path

from .errors import InputError

__all__ = ["available_bytes", "memory_limit", "check_memory", "decode_bytes",
           "asift_bytes", "refine_bytes", "overlay_bytes", "MIB"]

MIB = 1 << 20

#: ASIFT (cv2.AffineFeature over SIFT, then FLANN matching) per pixel of the
#: larger matched image: the simulated views and their SIFT scale spaces
#: (float32, with the doubled first octave), two views at a time (OpenCV's
#: parallel loop), and the keypoints, descriptors and k-NN tables of both
#: images. Measured (docs/bench/working_size.md): 560–710 B/px on the sample
#: resized to 24 MP and on 1712 px photos of the homogr data set.
ASIFT_BYTES_PER_PIXEL = 750


def proc_kib_field(path, key: str) -> int | None:
    """A ``Key:  N kB`` line of a ``/proc`` file (``/proc/meminfo``,
    ``/proc/self/status``) in bytes; None where the file or the line is not there."""
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def available_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` in bytes, None where unknown."""
    return proc_kib_field("/proc/meminfo", "MemAvailable")


def memory_limit(cfg: dict | None) -> tuple[int | None, str]:
    """The limit in bytes and where it comes from, for a resolved configuration.

    Returns
    -------
    (bytes or None, description) — ``memory.max_mb`` when > 0, else the
    available memory, else (None, "no limit").
    """
    max_mb = int(((cfg or {}).get("memory") or {}).get("max_mb", 0) or 0)
    if max_mb > 0:
        return max_mb * MIB, f"memory.max_mb = {max_mb}"
    avail = available_bytes()
    if avail is not None:
        return avail, "the memory available (MemAvailable)"
    return None, "no limit"


def _size(n: float) -> str:
    """Bytes as GB (MB below 0.1 GB), with the MiB of ``memory.max_mb``."""
    text = f"{n / 1e9:.2f} GB" if n >= 1e8 else f"{n / 1e6:.0f} MB"
    return f"{text} = {math.ceil(n / MIB)} MiB"


def check_memory(stage: str, need: float, cfg: dict | None, what: str,
                 options: str) -> None:
    """Refuse a stage whose estimated memory exceeds the limit.

    Parameters
    ----------
    stage : the stage's name, first word of the message.
    need : estimated bytes the stage will allocate.
    cfg : the resolved configuration (its ``[memory]`` section).
    what : what needs the memory, e.g. ``"ASIFT on 2 images of 1600×1067"``.
    options : the options that lower the need, e.g. ``"match.max_image_side"``.

    Raises
    ------
    InputError
        ``need`` > the limit (:func:`memory_limit`); the one-line message
        names ``options`` and ``memory.max_mb``.
    """
    limit, source = memory_limit(cfg)
    if limit is None or need <= limit:
        return
    raise InputError(f"{stage}: {what} needs about {_size(need)} of memory, more than "
                     f"{_size(limit)} ({source}); lower {options}, or raise memory.max_mb "
                     f"if more is free")


def decode_bytes(shape, file_bytes: int = 0) -> int:
    """Reading one image: the file, the decoded colour (3 B/px) and grey (1 B/px) images."""
    h, w = shape[:2]
    return int(file_bytes) + 4 * h * w


def asift_bytes(working_shapes) -> int:
    """ASIFT detection and matching of images of these (height, width) working sizes.

    The images are detected one after the other: :data:`ASIFT_BYTES_PER_PIXEL`
    times the pixels of the larger one.
    """
    pixels = [int(h) * int(w) for h, w in working_shapes]
    return int(ASIFT_BYTES_PER_PIXEL * max(pixels)) if pixels else 0


def refine_bytes(shapes, n_acs: int, patch_side: int, block_size: int) -> int:
    """Photometric AC refinement: both images as float32 with their pyramids, and the patches.

    ``patch_side`` is the grid's 2R+1; a block of ``block_size`` ACs holds
    about 9 (2R+1)² float32 per AC (:class:`~hafpipe.features.RefineOptions`).
    """
    pixels = sum(int(h) * int(w) for h, w in shapes)
    per_ac = 9 * 4 * (patch_side + 2) ** 2
    return int(pixels * 4 * 4 / 3 + per_ac * min(int(n_acs), int(block_size)))


def overlay_bytes(display_shapes) -> int:
    """The overlay pictures drawn at these (height, width) display sizes.

    Side-by-side canvas (3 B/px), a copy for blending and its PNG encoding.
    """
    pixels = sum(int(h) * int(w) for h, w in display_shapes)
    return int(3 * 4 * pixels)
