"""The Oxford affine sequences (Mikolajczyk et al., IJCV 2005), e.g. graf.

A sequence folder holds six images ``img1.ppm`` … ``img6.ppm`` (any
extension of :data:`hafpipe.io.images.IMAGE_EXTENSIONS`) and the
ground-truth homographies ``H1to2p`` … ``H1to6p``: 3×3 text matrices that map
image 1 to image k, ``x_k ≃ H x_1``. Every pair is of one plane (or a scene
far enough to be one), so no fundamental matrix is defined.

The truth of a pair for a single-plane evaluation (:func:`read_truth`) is
the file's H and the points of a dense :data:`GRID` over image 1 that it
maps inside image k: an estimate's error is then its mean transfer error
over the whole overlap of the two images, not on a few chosen points.
:func:`find_sequences` finds the pairs of one sequence folder or of a
folder of them (graf, wall, boat, … side by side, as the authors publish
them).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.matrices import read_homography
from . import find_image

__all__ = ["OxfordPair", "GRID", "find_pairs", "find_sequences", "read_truth"]

#: Image numbers of a sequence (image 1 is the reference of every pair).
VIEWS = (2, 3, 4, 5, 6)

#: Grid (columns, rows) over image 1 whose points inside image k are the
#: validation points of pair 1 → k (:func:`read_truth`).
GRID = (40, 40)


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

    @property
    def label(self) -> str:
        """``<sequence> 1-<k>``: unique over sequences."""
        return f"{self.sequence} {self.name}"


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


def find_sequences(directory, names=None) -> list[OxfordPair]:
    """The pairs 1 → k of a sequence folder, or of every sequence in a folder.

    Parameters
    ----------
    directory : a sequence folder (``img1.*``, ``img<k>.*``, ``H1to<k>p``)
        or a folder of them (in name order).
    names : optional subset of pair labels (``"graf 1-2"``, see
        :attr:`OxfordPair.label`); all must exist.

    Raises
    ------
    InputError
        Missing folder, no pair in it, an unknown label, an unreadable or
        singular homography file.
    """
    from . import discover

    pairs = discover(directory, lambda d: find_pairs(d), "Oxford affine", "pair",
                     "img1.*, img<k>.* and H1to<k>p in a sequence folder or in folders "
                     "of them", sort_key=lambda d: d.name.lower())
    if names is None:
        return pairs
    known = {p.label: p for p in pairs}
    missing = [n for n in names if n not in known]
    if missing:
        raise InputError(f"{directory}: no pair {', '.join(missing)} "
                         f"(found: {', '.join(known)})")
    return [known[n] for n in names]


def read_truth(pair: OxfordPair):
    """The truth of pair 1 → k: its H and the :data:`GRID` points of the overlap.

    Returns
    -------
    hafpipe.datasets.homogr.HomogrTruth
        ``H_ab`` the file's H scaled to ``H[2, 2] = 1``; ``xa``, ``xb`` the
        grid points of image 1 that H maps inside image k and their images;
        ``validation = "grid"``, ``grid = GRID``.

    Raises
    ------
    InputError
        H cannot be scaled, or fewer than 4 grid points fall inside image k.
    """
    from ..io.images import read_grey
    from .homogr import HomogrTruth, overlap_grid

    H = np.asarray(pair.H, dtype=np.float64)
    if not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-300:
        raise InputError(f"{pair.image1.parent}/H1to{pair.k}p: cannot scale H to H[2, 2] = 1")
    H = H / H[2, 2]
    xa, xb = overlap_grid(H, read_grey(pair.image1).shape, read_grey(pair.image2).shape,
                          GRID, f"{pair.image1.parent}/H1to{pair.k}p")
    return HomogrTruth(H_ab=H, xa=xa, xb=xb, validation="grid", grid=GRID)
