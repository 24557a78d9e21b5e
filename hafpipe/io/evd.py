"""The EVD correspondence file ``<pair>_pts.txt`` (Mishkin, Matas, Perdoch,
MODS, CVIU 2015: the extreme-view data set published with it).

One correspondence per line, 9 whitespace-separated columns::

    x1 y1 x2 y2 s1 s2 detector descriptor label

image A first; ``s1``, ``s2`` region scales; ``detector`` e.g.
``HessianAffine`` or ``MSER``, ``descriptor`` e.g. ``RootSIFT``; ``label``
1 = verified correct (the ground truth), 0 = not. Blank lines and lines
starting with ``#`` are skipped.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .matches import Matches

__all__ = ["EVDPoints", "read_evd_pts"]


@dataclass(frozen=True)
class EVDPoints:
    """The rows of an EVD ``_pts.txt`` file.

    Attributes
    ----------
    matches : :class:`~hafpipe.io.matches.Matches` — x1 (image A), x2
        (image B), labels (1 verified, 0 not).
    scales : (N, 2) float64 — region scales ``s1, s2``.
    detectors, descriptors : tuples of str, one per row.
    """

    matches: Matches
    scales: np.ndarray
    detectors: tuple
    descriptors: tuple

    @property
    def verified(self) -> np.ndarray:
        """(N,) bool: the label-1 rows."""
        return self.matches.labels == 1


def read_evd_pts(path) -> EVDPoints:
    """Read an EVD ``<pair>_pts.txt`` file (see the module docstring).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    EVDPoints

    Raises
    ------
    InputError
        Missing file, a row of other than 9 columns, a non-numeric or
        non-finite coordinate or scale, a label other than 0 or 1 (the line
        is named), or no row at all.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"EVD points file not found: {path}")
    nums, dets, descs = [], [], []
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    for k, line in enumerate(text.splitlines(), 1):
        cols = line.split()
        if not cols or cols[0].startswith("#"):
            continue
        if len(cols) != 9:
            raise InputError(f"{path}, line {k}: expected 9 columns "
                             f"'x1 y1 x2 y2 s1 s2 detector descriptor label', got {len(cols)}")
        try:
            row = [float(c) for c in cols[:6]] + [int(cols[8])]
        except ValueError:
            raise InputError(f"{path}, line {k}: x1 y1 x2 y2 s1 s2 must be numbers and the "
                             f"label 0 or 1") from None
        if not np.all(np.isfinite(row[:6])) or row[6] not in (0, 1):
            raise InputError(f"{path}, line {k}: non-finite value or a label other than 0/1")
        nums.append(row)
        dets.append(cols[6])
        descs.append(cols[7])
    if not nums:
        raise InputError(f"{path}: no correspondence rows")
    t = np.array(nums, dtype=np.float64)
    return EVDPoints(matches=Matches(t[:, 0:2], t[:, 2:4], t[:, 6].astype(np.int64)),
                     scales=t[:, 4:6].copy(), detectors=tuple(dets), descriptors=tuple(descs))
