"""The Oxford affine sequences (Mikolajczyk et al., IJCV 2005), e.g. graf.

A sequence folder holds six images ``img1.ppm`` … ``img6.ppm`` (any
extension of :data:`hafpipe.io.images.IMAGE_EXTENSIONS`) and the
ground-truth homographies ``H1to2p`` … ``H1to6p``: 3×3 text matrices that map
image 1 to image k, ``x_k ≃ H x_1``. Every pair is of one plane (or a scene
far enough to be one), so no fundamental matrix is defined.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.matrices import read_homography
from . import find_image

__all__ = ["OxfordPair", "find_pairs"]

#: Image numbers of a sequence (image 1 is the reference of every pair).
VIEWS = (2, 3, 4, 5, 6)


@dataclass(frozen=True)
class OxfordPair:
    """Pair 1 → k of a sequence.

    Attributes
    ----------
    sequence : str, the folder's name (e.g. ``"graf"``).
    k : int, the second image's number.
    image1, image2 : Path.
    H : (3, 3) ``x2 ≃ H x1``, as stored in ``H1to<k>p`` (not rescaled).
    """

    sequence: str
    k: int
    image1: Path
    image2: Path
    H: np.ndarray

    @property
    def name(self) -> str:
        """``1-<k>``."""
        return f"1-{self.k}"


def find_pairs(folder, views=VIEWS) -> list[OxfordPair]:
    """The pairs 1 → k of a sequence folder whose image and homography are present.

    Parameters
    ----------
    folder : the sequence folder (``img1.ppm``, ``img<k>.ppm``, ``H1to<k>p``).
    views : the numbers k wanted, in this order; absent ones are left out.

    Returns
    -------
    list of OxfordPair (empty without ``img1``).

    Raises
    ------
    InputError
        No such folder, or an unreadable or singular homography file.
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"Oxford affine folder not found: {root}")
    image1 = find_image(root, "img1")
    if image1 is None:
        return []
    pairs = []
    for k in views:
        image2, Hf = find_image(root, f"img{k}"), root / f"H1to{k}p"
        if image2 is None or not Hf.is_file():
            continue
        pairs.append(OxfordPair(root.name, int(k), image1, image2, read_homography(Hf)))
    return pairs
