"""Oxford VGG multi-view sequences (Model House, Corridor, Merton College
I–III, University Library, Wadham College, …), in every variant of the layout
their authors publish.

A sequence directory holds, per view ``NNN`` (three or more digits; the
views are numbered from their smallest id, e.g. 000 for Model House, 001
for the college sets):

* a projection matrix ``<name>.NNN.P`` or ``NNN.P``, in ``3D/``, ``2D/`` or
  the directory itself (3×4, x ≃ P X);
* an image ``<name>.NNN.<ext>`` or ``NNN.<ext>`` (any extension of
  :data:`hafpipe.io.images.IMAGE_EXTENSIONS`: pgm, jpg, png, …) in
  ``images/`` or the directory itself (views without an image are skipped);
* optionally Harris corners ``<name>.NNN.corners`` or ``NNN.corners``
  (``x y`` per line), in ``2D/`` or the directory itself;

and, with or without the ``<name>.`` prefix, optionally ``nview-corners``
(one row per 3D point, one column per view: a corner index, or ``*`` /
``-1`` where unseen; the original distribution's ``nview-corners~`` is used
when it is the only one), ``p3d`` (one ``X Y Z`` per line, row k is the k-th
row of nview-corners) and ``l3d`` (3D line segments, ``X1 Y1 Z1 X2 Y2 Z2``
per line, world frame of the P matrices; :meth:`Sequence.segments3d`), in
``2D/``, ``3D/`` or the directory itself. ``<name>`` is any prefix (``house``
in Model House, ``bt`` in Corridor), not necessarily the folder's name.

Every folder is searched in the order: the directory, ``3D/``, ``2D/``,
``images/``; of two files of one kind (``house.p3d`` and ``p3d``, or the
same ``.P`` in ``2D/`` and ``3D/``) the first found wins. What a sequence
lacks is reported by :meth:`Sequence.missing` and the accessors, naming the
files looked for (:data:`LOOKED_FOR`).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.cameras import read_camera as read_P
from ..io.images import IMAGE_EXTENSIONS

__all__ = ["View", "Sequence", "read_sequence", "LOOKED_FOR", "SEARCH_DIRS"]

_VIEW = re.compile(r"(?:^|[._-])(\d{3,})$")

#: The folders searched, in this order ("." is the sequence directory).
SEARCH_DIRS = (".", "3D", "2D", "images")

#: What each kind of file is called, for the messages about a missing one.
LOOKED_FOR = {
    "image": "NNN.<ext> or <name>.NNN.<ext> (ext: "
             + ", ".join(e.lstrip(".") for e in IMAGE_EXTENSIONS) + ") in images/ or the folder",
    "P": "NNN.P or <name>.NNN.P in 3D/, 2D/ or the folder",
    "corners": "NNN.corners or <name>.NNN.corners in 2D/ or the folder",
    "nview": "nview-corners or <name>.nview-corners (or its ~ backup) in 2D/, 3D/ or the folder",
    "p3d": "p3d or <name>.p3d in 3D/, 2D/ or the folder",
    "l3d": "l3d or <name>.l3d in 3D/, 2D/ or the folder",
}

#: Whole-sequence files: kind → the file name without prefix.
_NAMED = {"nview": "nview-corners", "nview~": "nview-corners~", "p3d": "p3d", "l3d": "l3d"}


def _view_id(path: Path) -> str | None:
    m = _VIEW.search(path.stem)
    return m.group(1) if m else None


def _named_kind(name: str) -> str | None:
    """The kind of a whole-sequence file: ``p3d`` and ``house.p3d`` are both "p3d"."""
    for kind, base in _NAMED.items():
        if name == base or name.endswith("." + base):
            return kind
    return None


@dataclass
class View:
    """One view of a sequence: its id (``"000"``) and its files (None if absent)."""

    id: str
    image: Path | None
    P: Path | None
    corners: Path | None = None


@dataclass
class Sequence:
    """The files of a VGG sequence (:func:`read_sequence`)."""

    root: Path
    name: str
    views: list[View] = field(default_factory=list)
    nview: Path | None = None
    p3d: Path | None = None
    l3d: Path | None = None

    def pairs(self):
        """Consecutive view pairs that both have an image (and P if any view has one)."""
        need_P = any(v.P is not None for v in self.views)
        usable = [v for v in self.views
                  if v.image is not None and (v.P is not None or not need_P)]
        return list(zip(usable[:-1], usable[1:]))

    def _absent(self, what: str, view: View | None = None) -> InputError:
        of = f" for view {view.id}" if view is not None else ""
        return InputError(f"{self.root}: no {what}{of} (looked for "
                          f"{LOOKED_FOR[_KIND_OF[what]]})")

    def projection(self, view: View) -> np.ndarray:
        """(3, 4) projection matrix of ``view`` (x ≃ P X)."""
        if view.P is None:
            raise self._absent("projection matrix", view)
        return read_P(view.P)

    def corners(self, view: View) -> np.ndarray:
        """(M, 2) the Harris corners of ``view`` (``x y`` per line)."""
        if view.corners is None:
            raise self._absent("corners", view)
        return _read_table(view.corners, 2)

    def points3d(self) -> np.ndarray:
        """(N, 3) the 3D points of the ``p3d`` file."""
        if self.p3d is None:
            raise self._absent("3D points")
        return _read_table(self.p3d, 3)

    def segments3d(self) -> np.ndarray:
        """(M, 6) the 3D line segments of the ``l3d`` file: endpoints
        ``X1 Y1 Z1 X2 Y2 Z2`` in the world frame of the P matrices.

        Raises
        ------
        InputError
            No ``l3d`` file, or a malformed one.
        """
        if self.l3d is None:
            raise self._absent("3D line segments")
        return _read_table(self.l3d, 6)

    def track_table(self) -> np.ndarray:
        """(n_points, n_views_in_file) corner indices, −1 where unseen
        (``*`` or ``-1`` in the file)."""
        if self.nview is None:
            raise self._absent("corner matches")
        rows = []
        for ln, line in enumerate(self.nview.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                rows.append([-1 if tok == "*" else int(tok) for tok in line.split()])
            except ValueError:
                raise InputError(f"{self.nview}:{ln}: not a row of corner indices "
                                 f"(integers, * or -1 where unseen)") from None
        if not rows:
            raise InputError(f"{self.nview}: empty nview-corners file")
        width = max(len(r) for r in rows)
        return np.array([r + [-1] * (width - len(r)) for r in rows], dtype=np.int64)

    def view_column(self, view: View) -> int:
        """Column of ``view`` in the nview table (the smallest view id is column 0)."""
        return int(view.id) - min(int(v.id) for v in self.views)

    def corner_tracks(self, view: View, table: np.ndarray | None = None,
                      corners: np.ndarray | None = None) -> np.ndarray:
        """(n_points,) corner index of every 3D point in ``view``, −1 where unseen.

        ``table`` and ``corners`` (the view's :meth:`corners`) are read when
        not given. Raises :class:`InputError` when the nview table has no
        column for the view or names a corner that the view's ``.corners``
        file lacks.
        """
        table = self.track_table() if table is None else table
        col = self.view_column(view)
        if col >= table.shape[1]:
            raise InputError(f"{self.nview}: {table.shape[1]} columns, none for view {view.id}")
        idx = table[:, col]
        n = len(self.corners(view) if corners is None else corners)
        if idx.max(initial=-1) >= n:
            raise InputError(f"{self.nview}: corner {int(idx.max())} of view {view.id} "
                             f"is beyond the {n} corners of {view.corners}")
        return idx

    def missing(self, views=None) -> list[str]:
        """What a calibrated evaluation needs and the sequence lacks.

        Parameters
        ----------
        views : the views that must have a P and corners (default: those
            of :meth:`pairs`).

        Returns
        -------
        list of str, each naming the missing file(s) and what was looked for
        (empty when the layout is complete).
        """
        views = [v for pair in self.pairs() for v in pair] if views is None else list(views)
        views = list({v.id: v for v in views}.values())
        out = []
        for what, attr in (("projection matrix", "P"), ("corners", "corners")):
            ids = [v.id for v in views if getattr(v, attr) is None]
            if ids:
                out.append(f"no {what} for view{'s' if len(ids) > 1 else ''} {', '.join(ids)} "
                           f"(looked for {LOOKED_FOR[_KIND_OF[what]]})")
        for what, attr in (("3D points", "p3d"), ("corner matches", "nview")):
            if getattr(self, attr) is None:
                out.append(f"no {what} (looked for {LOOKED_FOR[_KIND_OF[what]]})")
        return out


#: Message wording → key of LOOKED_FOR.
_KIND_OF = {"projection matrix": "P", "corners": "corners", "3D points": "p3d",
            "3D line segments": "l3d", "corner matches": "nview", "images": "image"}


def _read_table(path: Path, cols: int) -> np.ndarray:
    try:
        a = np.loadtxt(path, ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: malformed table: {exc}") from None
    if a.shape[1] < cols or not np.all(np.isfinite(a[:, :cols])):
        raise InputError(f"{path}: expected {cols} finite numbers per line")
    return a[:, :cols]


def read_sequence(root) -> Sequence:
    """Discover a VGG-style sequence in ``root`` (see the module docstring).

    Returns
    -------
    Sequence

    Raises
    ------
    InputError
        No such folder, no image in it (the names looked for are given), or
        an unreadable/invalid ``.P`` file of a view with an image.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"sequence directory not found: {root}")
    images, Ps, corners, named = {}, {}, {}, {}
    for sub in SEARCH_DIRS:
        d = root / sub if sub != "." else root
        if not d.is_dir():
            continue
        for p in sorted(d.iterdir()):
            if not p.is_file():
                continue
            vid = _view_id(p)
            if p.suffix.lower() in IMAGE_EXTENSIONS and vid:
                images.setdefault(vid, p)
            elif p.suffix == ".P" and vid:
                Ps.setdefault(vid, p)
            elif p.suffix == ".corners" and vid:
                corners.setdefault(vid, p)
            else:
                kind = _named_kind(p.name)
                if kind is not None:
                    named.setdefault(kind, p)
    if not images:
        raise InputError(f"{root}: no images (looked for {LOOKED_FOR['image']})")
    ids = sorted(set(images) | set(Ps), key=int)
    views = [View(i, images.get(i), Ps.get(i), corners.get(i)) for i in ids]
    seq = Sequence(root, root.name, views, named.get("nview") or named.get("nview~"),
                   named.get("p3d"), named.get("l3d"))
    for v in views:  # validate the cameras once, with a clear error
        if v.P is not None and v.image is not None:
            read_P(v.P)
    return seq
