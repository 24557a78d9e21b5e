"""The Lebeda–Matas–Chum "homogr" single-homography pairs (BMVC 2012).

A data-set folder holds one folder per pair ``<pair>/`` with

* ``<pair>A.*`` and ``<pair>B.*`` — the two images (png, jpg, …);
* ``<pair>_model.txt`` — the ground-truth 3×3 homography. **Direction:** it
  maps image B to image A, ``x_A ≃ H_model · x_B`` (measured: the annotated
  points agree to 1e-13 px that way);
* ``<pair>_pts.txt`` — ``xA yA 1 xB yB 1 label`` rows, image A first; label
  1 rows are the manually annotated, bundle-adjusted validation points, label
  0 rows tentative matches (not used here).

hafpipe matches A (image 1) to B (image 2), so its homographies map A to B:
:attr:`HomogrPair.H_ab` is ``H_model⁻¹``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.matches import read_pts_txt
from ..io.matrices import read_homography
from . import discover, find_image

__all__ = ["HomogrPair", "HomogrTruth", "find_pairs", "read_truth"]


@dataclass(frozen=True)
class HomogrPair:
    """The files of one pair (image A = image 1, image B = image 2)."""

    name: str
    root: Path
    image_a: Path
    image_b: Path
    model: Path
    points: Path


@dataclass(frozen=True)
class HomogrTruth:
    """Ground truth of a pair in hafpipe's direction (image A → image B).

    Attributes
    ----------
    H_ab : (3, 3) ``x_B ≃ H_ab x_A``, ``H_ab[2, 2] = 1`` (inverse of the file's).
    xa, xb : (M, 2) the annotated validation points (label 1) in A and B.
    """

    H_ab: np.ndarray
    xa: np.ndarray
    xb: np.ndarray


def _pair(root: Path) -> HomogrPair | None:
    name = root.name
    model = root / f"{name}_model.txt"
    if not model.is_file():
        return None
    a, b = find_image(root, f"{name}A"), find_image(root, f"{name}B")
    points = root / f"{name}_pts.txt"
    missing = [what for what, p in (("image A", a), ("image B", b), ("points", points))
               if p is None or not p.is_file()]
    if missing:
        raise InputError(f"{root}: homogr pair {name!r} lacks its {', '.join(missing)} "
                         f"({name}A.*, {name}B.*, {name}_pts.txt)")
    return HomogrPair(name=name, root=root, image_a=a, image_b=b, model=model, points=points)


def find_pairs(directory, names=None, on_incomplete=None) -> list[HomogrPair]:
    """The pairs of a homogr-layout folder (case-insensitive name order).

    Parameters
    ----------
    directory : a folder of pair folders, or one pair folder.
    names : optional subset of pair names (all must exist).
    on_incomplete : None (an incomplete pair is an error), or a callable
        taking the message: the incomplete pair is then reported to it and
        left out (a benchmark skipping only that pair).

    Raises
    ------
    InputError
        Missing folder, no pair in it, incomplete pair (``on_incomplete``
        None), unknown name.
    """
    probe = _pair
    if on_incomplete is not None:
        def probe(root):
            try:
                return _pair(root)
            except InputError as exc:
                on_incomplete(str(exc))
                return None
    return discover(directory, probe, "homogr", "pair",
                    "<pair>/<pair>_model.txt, <pair>A.*, <pair>B.*, <pair>_pts.txt", names,
                    sort_key=lambda d: d.name.lower())


def read_truth(pair: HomogrPair) -> HomogrTruth:
    """The ground-truth homography A → B and the annotated validation points.

    Raises
    ------
    InputError
        Unreadable or singular model, points file without labels or without
        any label-1 row.
    """
    H_ba = read_homography(pair.model)
    try:
        H_ab = np.linalg.inv(H_ba)
    except np.linalg.LinAlgError:
        raise InputError(f"{pair.model}: singular homography") from None
    if not np.isfinite(H_ab).all() or abs(H_ab[2, 2]) < 1e-300:
        raise InputError(f"{pair.model}: cannot normalise the inverse homography")
    H_ab = H_ab / H_ab[2, 2]
    m = read_pts_txt(pair.points)
    if m.labels is None:
        raise InputError(f"{pair.points}: no label column (label 1 marks the validation points)")
    val = m.labels == 1
    if not val.any():
        raise InputError(f"{pair.points}: no annotated validation point (label 1)")
    return HomogrTruth(H_ab=H_ab, xa=m.x1[val], xb=m.x2[val])
