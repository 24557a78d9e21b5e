"""Every data set the evaluations and benchmarks use: one reader module per
layout (directories, not single files), with its ground truth.

* :mod:`~hafpipe.datasets.vgg` — Oxford VGG multi-view sequences (views, P,
  corners, tracks, 3D points); :mod:`~hafpipe.datasets.vgg_truth` — their
  ground-truth planes, pair homographies and corner matches;
* :mod:`~hafpipe.datasets.homogr` — the homogr pairs and their H;
* :mod:`~hafpipe.datasets.adelaide` — AdelaideRMF labelled matches;
* :mod:`~hafpipe.datasets.oxford` — the Oxford affine sequences (e.g. graf)
  and their homographies 1 → k;
* :mod:`~hafpipe.datasets.sample` — the bundled rendered sample
  (``data_samples/``) and its exact truth.

Adding a data set is one module here: a ``find_*``/``read_*`` pair built on
:func:`discover` and :func:`find_image`, returning the items with their
truth. File formats are read by :mod:`hafpipe.io`.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..io.images import IMAGE_EXTENSIONS


def find_image(folder: Path, stem: str) -> Path | None:
    """The image ``<stem>.<ext>`` in ``folder``, or None.

    ``ext`` is one that :func:`hafpipe.io.images.read_image` reads
    (:data:`~hafpipe.io.images.IMAGE_EXTENSIONS`, case-insensitive); of
    several such files the first extension in that order wins (then the
    file name).
    """
    found = [p for p in sorted(Path(folder).iterdir())
             if p.stem == stem and p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file()]
    return min(found, key=lambda p: IMAGE_EXTENSIONS.index(p.suffix.lower()), default=None)


def discover(directory, probe, label: str, item: str, expected: str, names=None,
             sort_key=None) -> list:
    """The items of a data-set folder, the same way for every layout.

    ``probe(folder)`` returns the item a folder holds, a list of the items
    it holds (a flat layout: several items' files side by side, as some
    authors publish them), or None / an empty list. ``directory`` is either
    a folder that holds items itself (then its sub-folders are not looked
    into) or a folder of such folders (in the order of ``sort_key``, default
    their paths). ``names`` keeps these items, in that order.

    Raises
    ------
    InputError
        No such folder (``"<label> folder not found"``), no item in it
        (``expected`` describes the layout), or an unknown name.
    """
    root = Path(directory)
    if not root.is_dir():
        raise InputError(f"{label} folder not found: {root}")
    def held(folder):
        found = probe(folder)
        return [] if found is None else list(found) if isinstance(found, list) else [found]

    items = held(root)
    if not items:
        dirs = sorted((d for d in root.iterdir() if d.is_dir()), key=sort_key)
        items = [x for d in dirs for x in held(d)]
    if not items:
        raise InputError(f"{root}: no {label} {item} (expected {expected})")
    if names is not None:
        known = {x.name: x for x in items}
        wanted = list(names)
        missing = [n for n in wanted if n not in known]
        if missing:
            raise InputError(f"{root}: no {item} {', '.join(missing)} "
                             f"(found: {', '.join(known)})")
        items = [known[n] for n in wanted]
    return items
