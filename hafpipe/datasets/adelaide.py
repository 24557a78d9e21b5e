"""AdelaideRMF multi-homography sequences (Wong et al., ICCV 2011).

A data-set folder holds one folder per sequence ``<seq>/`` with

* ``<seq>.mat`` (MATLAB v5: ``data`` 6×N rows ``x1 y1 1 x2 y2 1``,
  ``label`` 1×N with 0 = gross outlier and k ≥ 1 = plane k, ``img1``/``img2``)
  and/or ``<seq>_pts.txt`` (one ``x1 y1 1 x2 y2 1 label`` row per match);
* ``<seq>A.png`` and ``<seq>B.png``, the two images (optional when the
  ``.mat`` file holds them).

The ``.mat`` file is preferred for the matches (full precision; the text
file is rounded to 3 decimals); the PNG files are preferred for the images.
A folder that is itself a sequence folder is accepted as a data set of one.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.matches import Matches, read_adelaide_images, read_matches
from . import discover, find_image

__all__ = ["AdelaideSequence", "find_sequences", "read_sequence"]


@dataclass(frozen=True)
class AdelaideSequence:
    """Where the files of one sequence are.

    Attributes
    ----------
    name : str — the sequence name (its folder name).
    root : Path — the sequence folder.
    matches : Path — ``<seq>.mat`` if present, else ``<seq>_pts.txt``.
    image1, image2 : Path or None — ``<seq>A.*`` / ``<seq>B.*``; None when
        absent (the images are then read from the ``.mat`` file).
    mat : Path or None — ``<seq>.mat`` if present.
    """

    name: str
    root: Path
    matches: Path
    image1: Path | None
    image2: Path | None
    mat: Path | None


def _sequence(root: Path) -> AdelaideSequence | None:
    name = root.name
    mat = root / f"{name}.mat"
    pts = root / f"{name}_pts.txt"
    mat = mat if mat.is_file() else None
    if mat is None and not pts.is_file():
        return None
    return AdelaideSequence(name=name, root=root, matches=mat or pts,
                            image1=find_image(root, f"{name}A"),
                            image2=find_image(root, f"{name}B"), mat=mat)


def find_sequences(directory, names=None) -> list[AdelaideSequence]:
    """The sequences of an AdelaideRMF-layout folder, sorted by name.

    Parameters
    ----------
    directory : str or Path
        A folder of sequence folders, or one sequence folder.
    names : iterable of str, optional
        Keep only these sequences (all must exist).

    Returns
    -------
    list of AdelaideSequence

    Raises
    ------
    InputError
        Missing folder, no sequence in it, an unknown name in ``names``, or a
        sequence without its images (neither PNG files nor a ``.mat``).
    """
    seqs = discover(directory, _sequence, "AdelaideRMF", "sequence",
                    "<seq>/<seq>.mat or <seq>/<seq>_pts.txt", names)
    for s in seqs:
        if (s.image1 is None or s.image2 is None) and s.mat is None:
            raise InputError(f"{s.root}: images {s.name}A.png / {s.name}B.png not found "
                             f"(and no {s.name}.mat holding them)")
    return seqs


def read_sequence(seq: AdelaideSequence) -> tuple[Matches, np.ndarray, np.ndarray]:
    """Labelled matches and the two grey images of a sequence.

    Returns
    -------
    matches : Matches — x1, x2 (N, 2) and labels (N,) (0 = outlier,
        k ≥ 1 = plane k).
    grey1, grey2 : (H, W) uint8 images.

    Raises
    ------
    InputError
        Unreadable files or matches without labels.
    """
    import cv2

    from ..io.images import read_image

    m = read_matches(seq.matches)
    if m.labels is None:
        raise InputError(f"{seq.matches}: no labels (the ground truth is needed)")
    if np.any(m.labels < 0):
        raise InputError(f"{seq.matches}: labels must be ≥ 0 (0 = outlier, k ≥ 1 = plane)")
    if seq.image1 is not None and seq.image2 is not None:
        g1, g2 = read_image(seq.image1)[0], read_image(seq.image2)[0]
    else:
        b1, b2 = read_adelaide_images(seq.mat)
        g1, g2 = (cv2.cvtColor(b, cv2.COLOR_BGR2GRAY) for b in (b1, b2))
    return m, g1, g2
