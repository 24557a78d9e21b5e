"""Oxford VGG multi-view sequences (e.g. Model House), in all their variants.

A sequence directory holds, per view ``NNN``:

* a projection matrix ``<name>.NNN.P`` or ``NNN.P``, in ``3D/``, ``2D/`` or
  the directory itself (3×4, x ≃ P X);
* an image ``<name>.NNN.{pgm,jpg,png,ppm}`` or ``NNN.{…}`` (any extension of
  :data:`hafpipe.io.images.IMAGE_EXTENSIONS`) in ``images/`` or the directory
  itself (views without an image are skipped);
* optionally Harris corners ``*.NNN.corners`` (``x y`` per line);

and, optionally, ``*.nview-corners`` (one row per 3D point, one column per
view: a corner index, or ``*`` / ``-1`` where unseen; the original
distribution's ``*.nview-corners~`` is used when it is the only one),
``*.p3d`` (one ``X Y Z`` per line, row k is the k-th row of nview-corners)
and ``*.l3d`` (3D line segments, ``X1 Y1 Z1 X2 Y2 Z2`` per line, world frame
of the P matrices; :meth:`Sequence.segments3d`).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.cameras import read_camera as read_P
from ..io.images import IMAGE_EXTENSIONS
_VIEW = re.compile(r"(?:^|[._-])(\d{3,})$")


def _view_id(path: Path) -> str | None:
    m = _VIEW.search(path.stem)
    return m.group(1) if m else None


@dataclass
class View:
    id: str
    image: Path | None
    P: Path | None
    corners: Path | None = None


@dataclass
class Sequence:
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

    def projection(self, view: View) -> np.ndarray:
        """(3, 4) projection matrix of ``view`` (x ≃ P X)."""
        if view.P is None:
            raise InputError(f"{self.root}: no projection matrix (.P) for view {view.id}")
        return read_P(view.P)

    def corners(self, view: View) -> np.ndarray:
        if view.corners is None:
            raise InputError(f"{self.root}: no corners for view {view.id}")
        return _read_table(view.corners, 2)

    def points3d(self) -> np.ndarray:
        if self.p3d is None:
            raise InputError(f"{self.root}: no .p3d file")
        return _read_table(self.p3d, 3)

    def segments3d(self) -> np.ndarray:
        """(M, 6) the 3D line segments of the ``.l3d`` file: endpoints
        ``X1 Y1 Z1 X2 Y2 Z2`` in the world frame of the P matrices.

        Raises
        ------
        InputError
            No ``.l3d`` file, or a malformed one.
        """
        if self.l3d is None:
            raise InputError(f"{self.root}: no .l3d file")
        return _read_table(self.l3d, 6)

    def track_table(self) -> np.ndarray:
        """(n_points, n_views_in_file) corner indices, −1 where unseen."""
        if self.nview is None:
            raise InputError(f"{self.root}: no nview-corners file")
        rows = []
        for ln, line in enumerate(self.nview.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                rows.append([-1 if tok == "*" else int(tok) for tok in line.split()])
            except ValueError:
                raise InputError(f"{self.nview}:{ln}: not a row of corner indices") from None
        if not rows:
            raise InputError(f"{self.nview}: empty nview-corners file")
        width = max(len(r) for r in rows)
        return np.array([r + [-1] * (width - len(r)) for r in rows], dtype=np.int64)

    def view_column(self, view: View) -> int:
        """Column of ``view`` in the nview table (views are numbered from 000)."""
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


def _read_table(path: Path, cols: int) -> np.ndarray:
    try:
        a = np.loadtxt(path, ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: malformed table: {exc}") from None
    if a.shape[1] < cols or not np.all(np.isfinite(a[:, :cols])):
        raise InputError(f"{path}: expected {cols} finite numbers per line")
    return a[:, :cols]


def read_sequence(root) -> Sequence:
    """Discover a VGG-style sequence in ``root`` (see the module docstring)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"sequence directory not found: {root}")
    search = [root, root / "3D", root / "2D", root / "images"]
    images, Ps, corners = {}, {}, {}
    nview = nview_backup = p3d = l3d = None
    for d in search:
        if not d.is_dir():
            continue
        for p in sorted(d.iterdir()):
            vid = _view_id(p)
            if p.suffix.lower() in IMAGE_EXTENSIONS and vid:
                images.setdefault(vid, p)
            elif p.suffix == ".P" and vid:
                Ps.setdefault(vid, p)
            elif p.suffix == ".corners" and vid:
                corners.setdefault(vid, p)
            elif p.name.endswith(".nview-corners"):
                nview = nview or p
            elif p.name.endswith(".nview-corners~"):
                nview_backup = nview_backup or p
            elif p.suffix == ".p3d":
                p3d = p3d or p
            elif p.suffix == ".l3d":
                l3d = l3d or p
    if not images:
        raise InputError(f"{root}: no images ({', '.join(IMAGE_EXTENSIONS)}) found")
    nview = nview or nview_backup
    ids = sorted(set(images) | set(Ps), key=int)
    views = [View(i, images.get(i), Ps.get(i), corners.get(i)) for i in ids]
    seq = Sequence(root, root.name, views, nview, p3d, l3d)
    for v in views:  # validate the cameras once, with a clear error
        if v.P is not None and v.image is not None:
            read_P(v.P)
    return seq
