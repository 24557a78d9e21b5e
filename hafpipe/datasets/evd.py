"""EVD, the extreme-view planar pairs published with MODS (Mishkin, Matas,
Perdoch, CVIU 2015).

A pair ``<pair>`` is ``<pair>A.*`` and ``<pair>B.*`` (the two images; png,
jpg, …) and ``<pair>_pts.txt`` (:func:`hafpipe.io.evd.read_evd_pts`:
tentative correspondences, label 1 = verified correct). No ground-truth H
is distributed with this copy: the verified correspondences (7–77 per pair
in ``../shared/data/evd``) are the ground truth, and a pair counts as
*solved* when an estimated H maps them (A → B) with a mean error of at most
5 px (:data:`SOLVED_PX`).

Layouts of a data-set folder ``D``: one folder per pair (``D/<pair>/…``,
the copy in ``../shared/data``), or every pair's files side by side in
``D``; a pair is found by its ``_pts.txt``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.evd import read_evd_pts
from . import discover, find_image

__all__ = ["EVDPair", "EVDTruth", "SOLVED_PX", "find_pairs", "read_truth"]

#: Mean error (px) on the verified correspondences at or under which a pair is solved.
SOLVED_PX = 5.0


@dataclass(frozen=True)
class EVDPair:
    """The files of one pair (image A = image 1, image B = image 2)."""

    name: str
    root: Path
    image_a: Path
    image_b: Path
    points: Path


@dataclass(frozen=True)
class EVDTruth:
    """The verified correspondences of a pair: ``xa`` (M, 2) in A, ``xb`` in B,
    and ``n_tentative``, the rows of the file (verified or not)."""

    xa: np.ndarray
    xb: np.ndarray
    n_tentative: int


def _pairs(folder: Path) -> list[EVDPair]:
    suffix = "_pts.txt"
    out = []
    for p in sorted(folder.glob(f"*{suffix}"), key=lambda p: p.name.lower()):
        if not p.is_file() or len(p.name) <= len(suffix):
            continue
        name = p.name[:-len(suffix)]
        a, b = find_image(folder, f"{name}A"), find_image(folder, f"{name}B")
        missing = [what for what, q in (("image A", a), ("image B", b)) if q is None]
        if missing:
            raise InputError(f"{folder}: EVD pair {name!r} lacks its {', '.join(missing)} "
                             f"(looked for {name}A.*, {name}B.* beside {p.name})")
        out.append(EVDPair(name=name, root=folder, image_a=a, image_b=b, points=p))
    return out


def find_pairs(directory, names=None) -> list[EVDPair]:
    """The pairs of an EVD folder in either layout (case-insensitive name order).

    Parameters
    ----------
    directory : a folder of pair folders, a folder of pairs side by side, or
        one pair folder.
    names : optional subset of pair names (all must exist), in that order.

    Returns
    -------
    list of EVDPair

    Raises
    ------
    InputError
        No such folder, no pair in it, a pair without its images, or an
        unknown name.
    """
    return discover(directory, _pairs, "EVD", "pair",
                    "<pair>A.*, <pair>B.* and <pair>_pts.txt per pair", names,
                    sort_key=lambda d: d.name.lower())


def read_truth(pair: EVDPair) -> EVDTruth:
    """The verified (label 1) correspondences of a pair.

    Raises
    ------
    InputError
        A bad points file, or fewer than 4 verified rows (no score).
    """
    pts = read_evd_pts(pair.points)
    ok = pts.verified
    if ok.sum() < 4:
        raise InputError(f"{pair.points}: {int(ok.sum())} verified (label 1) rows; "
                         "an EVD pair needs at least 4 to be scored")
    return EVDTruth(xa=pts.matches.x1[ok], xb=pts.matches.x2[ok], n_tentative=len(pts.matches))
