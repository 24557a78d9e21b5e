"""Hand-made matches of a VGG sequence: Wadham College (Werner & Zisserman, ECCV 2002).

The authors' folder holds the views ``001.jpg`` … ``005.jpg`` (1024×768; any
image format of :data:`hafpipe.io.images.IMAGE_EXTENSIONS`, with or without
a ``<name>.`` prefix as in :mod:`hafpipe.datasets.vgg`) and
``corrPnts<k>.mat`` (MATLAB v5, ``im_pos1`` and ``im_pos2``, N × 2): matches
between view 1 and view k made by hand, **at half resolution** (512×384
pixel units, integer). They are no ground truth — a clicked point is off by
a pixel or more — but a reference no matcher produced: the fundamental
matrix and the planes of a good run explain them.

:func:`find_pairs` returns, per ``corrPnts<k>.mat``, the pair 1 → k with the
matches in full-resolution pixels (× :data:`HALF`, with the half-pixel
shift of the pixel-centre convention: ``x_full = 2 x_half + 0.5``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import discover

__all__ = ["HandPair", "HALF", "find_pairs"]

#: The scale of the hand-made matches: half the images' resolution.
HALF = 2.0

_CORR = re.compile(r"^corrPnts(\d+)\.mat$")


@dataclass(frozen=True)
class HandPair:
    """Views 1 and k of a sequence and their hand-made matches.

    Attributes
    ----------
    name : ``<first>-<k>`` with the views' numbers as in the file names
        (``001-002``).
    image1, image2 : Path.
    x1, x2 : (N, 2) the hand-made matches in the images' full-resolution pixels.
    source : the ``corrPnts<k>.mat`` file.
    """

    name: str
    image1: Path
    image2: Path
    x1: np.ndarray
    x2: np.ndarray
    source: Path


def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from scipy.io import loadmat

    try:
        d = loadmat(str(path))
    except (OSError, ValueError, TypeError, NotImplementedError) as exc:
        raise InputError(f"{path}: not a readable MATLAB file ({exc})") from None
    missing = [k for k in ("im_pos1", "im_pos2") if k not in d]
    if missing:
        raise InputError(f"{path}: no {' or '.join(missing)} (expected im_pos1, im_pos2: N×2)")
    a, b = (np.asarray(d[k], dtype=np.float64) for k in ("im_pos1", "im_pos2"))
    if a.ndim != 2 or a.shape[1] != 2 or a.shape != b.shape or len(a) < 8:
        raise InputError(f"{path}: im_pos1 {a.shape} and im_pos2 {b.shape} must be the same "
                         f"N×2 with N ≥ 8")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError(f"{path}: non-finite coordinates")
    return a, b


def _pairs(folder: Path) -> list[HandPair]:
    from ..io.images import read_grey

    files = sorted((int(m.group(1)), p) for p in folder.iterdir()
                   if p.is_file() and (m := _CORR.match(p.name)))
    if not files:
        return []
    from .vgg import read_sequence       # the views' images, named as in every VGG set

    images = {int(v.id): v.image for v in read_sequence(folder).views if v.image is not None}
    first = images.get(1)
    if first is None:
        raise InputError(f"{folder}: corrPnts files but no image of view 1 (001.*)")
    h1, w1 = read_grey(first).shape
    out = []
    for k, path in files:
        second = images.get(k)
        if second is None:
            raise InputError(f"{folder}: {path.name} but no image of view {k} ({k:03d}.*)")
        h2, w2 = read_grey(second).shape
        a, b = _read(path)
        for x, (h, w), view in ((a, (h1, w1), 1), (b, (h2, w2), k)):
            if x.min() < -1 or x[:, 0].max() > w / HALF + 1 or x[:, 1].max() > h / HALF + 1:
                raise InputError(f"{path}: matches of view {view} outside the half-resolution "
                                 f"image ({w / HALF:g}×{h / HALF:g}); hand-made matches are "
                                 f"expected at half resolution")
        out.append(HandPair(f"{first.stem.split('.')[-1]}-{second.stem.split('.')[-1]}",
                            first, second, HALF * a + 0.5 * (HALF - 1),
                            HALF * b + 0.5 * (HALF - 1), path))
    return out


def find_pairs(directory, names=None) -> list[HandPair]:
    """The pairs 1 → k of a folder with ``corrPnts<k>.mat`` files (or of its sub-folders).

    Raises
    ------
    InputError
        Missing folder, no ``corrPnts`` file, a missing view image, an
        unreadable or malformed ``.mat``, matches outside the half-resolution
        images, an unknown name.
    """
    return discover(directory, _pairs, "hand-made matches", "pair",
                    "corrPnts<k>.mat beside the views' images 001.* … 00k.*", names)
