"""AdelaideRMF multi-homography sequences (Wong et al., ICCV 2011), in the
layouts they are published in.

A sequence ``<seq>`` is its matches file

* ``<seq>.mat`` (MATLAB v5: ``data`` 6×N rows ``x1 y1 1 x2 y2 1``,
  ``label`` 1×N with 0 = gross outlier and k ≥ 1 = plane k, optionally
  ``img1``/``img2`` H×W×3 and ``score``) and/or
* ``<seq>_pts.txt`` (one ``x1 y1 1 x2 y2 1 label`` row per match),

and, optionally, its two images. Accepted layouts of a data-set folder ``D``:

* one folder per sequence, ``D/<seq>/<seq>.mat`` and/or ``<seq>_pts.txt``
  (the copy in ``../shared/data``);
* the authors' distribution: the ``.mat`` files side by side, ``D/<seq>.mat``
  (their ``adelaidermf/``, or ``H/`` and ``F/`` in later copies), the
  original images, if at all, in a sibling folder ``D_images/<seq>/img1.*``,
  ``img2.*`` (their ``adelaidermf_images/``, ``H_images/``);
* the ``_pts.txt`` files side by side in one folder, likewise.

A folder that is itself a sequence folder is a data set of one. A
``<name>_pts.txt`` beside ``<name>_model.txt`` or ``<name>_vpts.mat`` (and
no ``<name>.mat``) is a homogr pair (:mod:`hafpipe.datasets.homogr`, the
same text format, whose labels mark validation points), not a sequence. The images of
a sequence are looked for, in this order, as ``<seq>A.*`` / ``<seq>B.*``,
``<seq>1.*`` / ``<seq>2.*`` and (in the sequence's own folder only)
``img1.*`` / ``img2.*`` — any extension :func:`hafpipe.io.images.read_image`
reads (png, jpg, …) — in the folder of its matches file, then in
``D_images/<seq>/``; else the ``.mat`` file's ``img1``/``img2``. A sequence
with none of them has points only (:attr:`AdelaideSequence.has_images`):
``hafpipe eval adelaide`` then runs the methods that need no image.

The ``.mat`` file is preferred for the matches (full precision; the text
file is rounded to 3 decimals). Image files are preferred for the images,
unless the ``.mat`` holds images of another size (then the ``.mat``'s, whose
pixel frame the matches are in, with a warning); matches outside the image
files used are an error (not the images they were made on).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.matches import Matches, adelaide_mat_variables, read_adelaide_images, read_matches
from . import discover, find_image

log = logging.getLogger(__name__)

__all__ = ["AdelaideSequence", "IMAGE_NAMES", "find_sequences", "read_sequence"]

#: The image names tried, in order (``{seq}`` is the sequence name).
IMAGE_NAMES = (("{seq}A", "{seq}B"), ("{seq}1", "{seq}2"), ("img1", "img2"))


@dataclass(frozen=True)
class AdelaideSequence:
    """Where the files of one sequence are.

    Attributes
    ----------
    name : str — the sequence name (the stem of its matches file).
    root : Path — the folder of its matches file.
    matches : Path — ``<seq>.mat`` if present, else ``<seq>_pts.txt``.
    image1, image2 : Path or None — the image files (:data:`IMAGE_NAMES`);
        None when absent.
    mat : Path or None — ``<seq>.mat`` if present.
    mat_images : bool — the ``.mat`` file holds ``img1`` and ``img2``.
    """

    name: str
    root: Path
    matches: Path
    image1: Path | None
    image2: Path | None
    mat: Path | None
    mat_images: bool = False

    @property
    def has_images(self) -> bool:
        """True when the two images are available (files or in the ``.mat``)."""
        return (self.image1 is not None and self.image2 is not None) or self.mat_images


def _images(name: str, folders) -> tuple[Path | None, Path | None]:
    for a, b in IMAGE_NAMES:
        for folder, own in folders:
            if not folder.is_dir() or (a == "img1" and not own):
                continue
            p1, p2 = (find_image(folder, n.format(seq=name)) for n in (a, b))
            if p1 is not None and p2 is not None:
                return p1, p2
    return None, None


def _sequences(folder: Path, images_root: Path | None) -> list[AdelaideSequence]:
    """The sequences whose matches files are in ``folder``, by name."""
    mats = {p.stem: p for p in folder.glob("*.mat") if p.is_file()}
    pts = {p.name[:-len("_pts.txt")]: p for p in folder.glob("*_pts.txt") if p.is_file()}
    out = []
    for name in sorted(set(mats) | set(pts)):
        mat = mats.get(name)
        if mat is None and any((folder / f"{name}{x}").is_file()
                               for x in ("_model.txt", "_vpts.mat")):
            continue   # a homogr pair: its _pts.txt labels are validation flags, not planes
        variables = adelaide_mat_variables(mat) if mat is not None else {}
        if mat is not None and "data" not in variables:
            if name == folder.name or name in pts:
                raise InputError(f"{mat}: no variable 'data' (not an AdelaideRMF file; "
                                 f"found {sorted(variables)})")
            continue                       # some other .mat beside the sequences
        folders = [(folder, folder.name == name)]
        if images_root is not None:
            folders.append((images_root / name, True))
        im1, im2 = _images(name, folders)
        out.append(AdelaideSequence(name=name, root=folder, matches=mat or pts[name],
                                    image1=im1, image2=im2, mat=mat,
                                    mat_images={"img1", "img2"} <= set(variables)))
    return out


def find_sequences(directory, names=None) -> list[AdelaideSequence]:
    """The sequences of an AdelaideRMF folder in any layout of the module
    docstring, sorted by name.

    Parameters
    ----------
    directory : str or Path
        A folder of sequence folders, a folder of ``<seq>.mat`` /
        ``<seq>_pts.txt`` files, or one sequence folder.
    names : iterable of str, optional
        Keep only these sequences (all must exist).

    Returns
    -------
    list of AdelaideSequence (some may lack images: see ``has_images``)

    Raises
    ------
    InputError
        Missing folder, no sequence in it, an unknown name in ``names``, or
        a ``<seq>.mat`` that is not an AdelaideRMF file.
    """
    root = Path(directory)
    images_root = root.parent / f"{root.name}_images"
    images_root = images_root if images_root.is_dir() else None
    return discover(directory, lambda d: _sequences(d, images_root), "AdelaideRMF",
                    "sequence", "<seq>/<seq>.mat, <seq>/<seq>_pts.txt, or <seq>.mat / "
                    "<seq>_pts.txt files side by side; a <pair>_pts.txt beside "
                    "<pair>_model.txt or <pair>_vpts.mat is a homogr pair", names)


def _check_inside(seq: AdelaideSequence, m: Matches, greys, paths) -> None:
    """InputError when the matches leave the images (wrong images for them)."""
    for x, g, p in ((m.x1, greys[0], paths[0]), (m.x2, greys[1], paths[1])):
        h, w = g.shape[:2]
        out = (x[:, 0] < -1) | (x[:, 0] > w + 1) | (x[:, 1] < -1) | (x[:, 1] > h + 1)
        if out.any():
            i = int(np.argmax(out))
            raise InputError(f"{seq.matches}: match {i} at ({x[i, 0]:.1f}, {x[i, 1]:.1f}) is "
                             f"outside {p} ({w}×{h}): not the images the matches were made on")


def read_sequence(seq: AdelaideSequence
                  ) -> tuple[Matches, np.ndarray | None, np.ndarray | None]:
    """Labelled matches and the two grey images of a sequence.

    Returns
    -------
    matches : Matches — x1, x2 (N, 2) and labels (N,) (0 = outlier,
        k ≥ 1 = plane k).
    grey1, grey2 : (H, W) uint8 images, or None, None for a sequence with
        points only (``seq.has_images`` False).

    Raises
    ------
    InputError
        Unreadable files, matches without labels, or matches outside the
        image files.
    """
    import cv2

    from ..io.images import read_image

    m = read_matches(seq.matches)
    if m.labels is None:
        raise InputError(f"{seq.matches}: no labels (the ground truth is needed)")
    if np.any(m.labels < 0):
        raise InputError(f"{seq.matches}: labels must be ≥ 0 (0 = outlier, k ≥ 1 = plane)")
    if not seq.has_images:
        return m, None, None
    greys = None
    if seq.image1 is not None and seq.image2 is not None:
        greys = (read_image(seq.image1)[0], read_image(seq.image2)[0])
        if seq.mat_images:
            shapes = adelaide_mat_variables(seq.mat)
            want = tuple(tuple(shapes[k][:2]) for k in ("img1", "img2"))
            if tuple(g.shape[:2] for g in greys) != want:
                log.warning("%s: the image files %s, %s differ in size from the images in "
                            "%s (%s): using the .mat's", seq.name, seq.image1.name,
                            seq.image2.name, seq.mat.name,
                            ", ".join(f"{w}×{h}" for h, w in want))
                greys = None
        if greys is not None:
            _check_inside(seq, m, greys, (seq.image1, seq.image2))
    if greys is None:
        b1, b2 = read_adelaide_images(seq.mat)
        greys = tuple(cv2.cvtColor(b, cv2.COLOR_BGR2GRAY) for b in (b1, b2))
    return m, greys[0], greys[1]
