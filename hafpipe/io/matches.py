"""External point correspondences: plain text, homogeneous text, AdelaideRMF ``.mat``.

Formats (see ``shared/data/README.md`` for the data sets):

``txt`` — hafpipe's plain text
    One match per line, ``x1 y1 x2 y2`` or ``x1 y1 x2 y2 label``; ``#``
    starts a comment; blank lines are ignored; every row has the same number
    of columns. Labels are integers (0 = outlier, k ≥ 1 = plane k in the data
    sets used here).
``pts`` — ``<seq>_pts.txt`` of AdelaideRMF and homogr
    ``x1 y1 1 x2 y2 1 label`` per line (homogeneous coordinates; a third
    coordinate other than 1 is divided out, 0 is refused). The label column
    may be absent.
``adelaide-mat`` — AdelaideRMF ``<seq>.mat`` (MATLAB v5, read by
    :func:`scipy.io.loadmat`): ``data`` 6×N with rows ``x1 y1 1 x2 y2 1``,
    ``label`` 1×N (optional here), ``img1``/``img2`` H×W×3 RGB images
    (optional; :func:`read_adelaide_images`).

The homogr pairs' ``<pair>_vpts.mat`` (struct ``validation``: ``pts`` 6×N,
``model`` 3×3) is read by :func:`read_homogr_vpts`.

Coordinates are returned as stored; no 0/1-based origin shift is applied.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import InputError
from ..types import as_points
from .atomic import write_text_atomic
from .matrices import parse_number_rows
from .schema import require_file

__all__ = ["Matches", "MATCH_FORMATS", "guess_match_format", "read_matches",
           "read_matches_txt", "read_pts_txt", "read_adelaide_mat", "read_adelaide_images",
           "adelaide_mat_variables", "read_homogr_vpts", "write_matches_txt"]


@dataclass(frozen=True)
class Matches:
    """N point correspondences with optional integer labels.

    Attributes
    ----------
    x1, x2 : (N, 2) float64
        Pixel coordinates in image 1 and image 2, finite.
    labels : (N,) int64 or None
        Structure membership (in AdelaideRMF: 0 = gross outlier, k ≥ 1 =
        plane k); None when the source has no labels.
    """

    x1: np.ndarray
    x2: np.ndarray
    labels: np.ndarray | None = None

    def __post_init__(self):
        x1 = as_points(self.x1, "x1")
        x2 = as_points(self.x2, "x2", n=x1.shape[0])
        object.__setattr__(self, "x1", x1)
        object.__setattr__(self, "x2", x2)
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != (x1.shape[0],):
                raise InputError(f"labels must have shape ({x1.shape[0]},), got {lab.shape}")
            if lab.dtype.kind == "f":
                if not np.all(np.isfinite(lab)) or np.any(lab != np.round(lab)):
                    raise InputError("labels must be integers")
            elif lab.dtype.kind not in "iub":
                raise InputError(f"labels must be integers, got dtype {lab.dtype}")
            object.__setattr__(self, "labels", lab.astype(np.int64))

    def __len__(self) -> int:
        return self.x1.shape[0]


def _rows(path: Path, widths: tuple[int, ...], layout: str) -> tuple[np.ndarray, list[int]]:
    """Numeric rows of a text file, all of one width among ``widths``."""
    rows = parse_number_rows(path, "matches")
    first_line, first = rows[0]
    if len(first) not in widths:
        raise InputError(f"{path}, line {first_line}: expected {layout} "
                         f"({' or '.join(map(str, widths))} numbers), found {len(first)}")
    for lineno, values in rows:
        if len(values) != len(first):
            raise InputError(f"{path}, line {lineno}: {len(values)} numbers, but line "
                             f"{first_line} has {len(first)} (expected {layout})")
    table = np.array([values for _, values in rows], dtype=np.float64)
    lines = [lineno for lineno, _ in rows]
    bad = ~np.all(np.isfinite(table), axis=1)
    if bad.any():
        raise InputError(f"{path}, line {lines[int(np.argmax(bad))]}: NaN or inf")
    return table, lines


def _labels_column(path: Path, column: np.ndarray, lines: list[int]) -> np.ndarray:
    bad = column != np.round(column)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}, line {lines[i]}: label {column[i]:g} is not an integer")
    return column.astype(np.int64)


def read_matches_txt(path) -> Matches:
    """Read plain-text matches ``x1 y1 x2 y2 [label]``, one per line.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Matches

    Raises
    ------
    InputError
        Missing/empty file, rows with other than 4 or 5 numbers or with a
        different width than the first row, non-numeric tokens, NaN/inf,
        non-integer labels (file and line named).
    """
    path = Path(path)
    table, lines = _rows(path, (4, 5), "x1 y1 x2 y2 [label]")
    labels = _labels_column(path, table[:, 4], lines) if table.shape[1] == 5 else None
    return Matches(table[:, 0:2], table[:, 2:4], labels)


def _dehomogenize(path: Path, xh: np.ndarray, where: Callable[[int], str]) -> np.ndarray:
    w = xh[:, 2]
    zero = w == 0
    if zero.any():
        raise InputError(f"{path}, {where(int(np.argmax(zero)))}: homogeneous coordinate is 0 "
                         f"(point at infinity)")
    return xh[:, :2] / w[:, None]


def read_pts_txt(path) -> Matches:
    """Read ``<seq>_pts.txt`` matches: ``x1 y1 1 x2 y2 1 [label]`` per line.

    Used by AdelaideRMF and the homogr pairs (whose label 1 marks the few
    annotated ground-truth points, 0 the tentative matches).

    Raises
    ------
    InputError
        As :func:`read_matches_txt`, for rows of other than 6 or 7 numbers,
        and for a zero homogeneous coordinate.
    """
    path = Path(path)
    table, lines = _rows(path, (6, 7), "x1 y1 1 x2 y2 1 [label]")
    where = lambda i: f"line {lines[i]}"  # noqa: E731
    x1 = _dehomogenize(path, table[:, 0:3], where)
    x2 = _dehomogenize(path, table[:, 3:6], where)
    labels = _labels_column(path, table[:, 6], lines) if table.shape[1] == 7 else None
    return Matches(x1, x2, labels)


def _loadmat(path: Path) -> dict:
    from scipy.io import loadmat

    return _read_matlab(path, loadmat)


def _read_matlab(path: Path, reader):
    """``reader(path)`` (scipy.io's ``loadmat``/``whosmat``) with one-line errors."""
    require_file(path, "MAT file")
    try:
        return reader(path)
    except NotImplementedError:
        raise InputError(f"cannot read {path}: MATLAB v7.3 (HDF5) files are not "
                         f"supported, save it with -v7") from None
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError, … on bad bytes
        raise InputError(f"cannot read {path}: not a valid MATLAB file "
                         f"({type(exc).__name__}: {exc})") from None


def adelaide_mat_variables(path) -> dict[str, tuple[int, ...]]:
    """The variables of a MATLAB v5 file and their shapes, without reading them.

    Used to tell an AdelaideRMF ``<seq>.mat`` (``data``, ``label``, and the
    images ``img1``/``img2`` in the full files) from other ``.mat`` files,
    and whether it holds the images, without loading them.

    Returns
    -------
    dict
        name → shape.

    Raises
    ------
    InputError
        Missing, empty, corrupt or MATLAB v7.3 file.
    """
    from scipy.io import whosmat

    return {name: tuple(int(n) for n in shape)
            for name, shape, _ in _read_matlab(Path(path), whosmat)}


def read_homogr_vpts(path) -> tuple[Matches, np.ndarray | None]:
    """The validation points (and model) of a homogr ``<pair>_vpts.mat``.

    The file holds a struct ``validation`` with ``pts`` (6×N homogeneous
    ``xA yA 1 xB yB 1``, image A first: the manually annotated,
    bundle-adjusted points), and in most pairs ``model`` (3×3, the
    ground-truth H mapping B to A, as ``<pair>_model.txt``) and ``imsize``.

    Returns
    -------
    points : Matches — x1 in image A, x2 in image B, no labels.
    model : (3, 3) float64 or None when the struct has no ``model``.

    Raises
    ------
    InputError
        Unreadable file, no ``validation`` struct, ``pts`` not 6×N (N ≥ 1)
        with finite values, zero homogeneous coordinates, or a ``model``
        that is not a finite 3×3 matrix.
    """
    path = Path(path)
    mat = _loadmat(path)
    v = mat.get("validation")
    names = getattr(getattr(v, "dtype", None), "names", None) or ()
    if v is None or "pts" not in names or v.size < 1:
        keys = sorted(k for k in mat if not k.startswith("__"))
        raise InputError(f"{path}: no struct 'validation' with a field 'pts' (found {keys})")
    rec = v.flat[0]
    try:
        pts = np.asarray(rec["pts"], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{path}: 'validation.pts' is not numeric") from None
    if pts.ndim != 2 or pts.shape[0] != 6 or pts.shape[1] < 1 or not np.isfinite(pts).all():
        raise InputError(f"{path}: 'validation.pts' must be 6×N finite numbers "
                         f"(rows xA yA 1 xB yB 1), got {'×'.join(map(str, pts.shape))}")
    table = pts.T
    where = lambda i: f"'validation.pts' column {i}"  # noqa: E731
    x1 = _dehomogenize(path, table[:, 0:3], where)
    x2 = _dehomogenize(path, table[:, 3:6], where)
    model = None
    if "model" in names and np.asarray(rec["model"]).size:
        try:
            model = np.asarray(rec["model"], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{path}: 'validation.model' is not numeric") from None
        if model.shape != (3, 3) or not np.isfinite(model).all():
            raise InputError(f"{path}: 'validation.model' must be a finite 3×3 matrix, "
                             f"got shape {model.shape}")
    return Matches(x1, x2), model


def _mat_array(path: Path, mat: dict, key: str) -> np.ndarray:
    if key not in mat:
        keys = sorted(k for k in mat if not k.startswith("__"))
        raise InputError(f"{path}: no variable {key!r} (found {keys})")
    value = mat[key]
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "biuf":
        raise InputError(f"{path}: variable {key!r} is not a numeric array")
    return value


def read_adelaide_mat(path) -> Matches:
    """Read the matches of an AdelaideRMF ``<seq>.mat`` file.

    Parameters
    ----------
    path : str or Path
        MATLAB v5 file with ``data`` (6×N: rows ``x1 y1 1 x2 y2 1``) and,
        optionally, ``label`` (1×N or N×1 integers).

    Returns
    -------
    Matches

    Raises
    ------
    InputError
        Missing/empty/corrupt file, no ``data``, wrong shapes, NaN/inf, zero
        homogeneous coordinates, non-integer labels (column index named).
    """
    path = Path(path)
    mat = _loadmat(path)
    data = _mat_array(path, mat, "data").astype(np.float64)
    if data.ndim != 2 or data.shape[0] != 6:
        raise InputError(f"{path}: 'data' must be 6×N (rows x1 y1 1 x2 y2 1), "
                         f"got {'×'.join(map(str, data.shape))}")
    table = data.T
    bad = ~np.all(np.isfinite(table), axis=1)
    if bad.any():
        raise InputError(f"{path}: 'data' column {int(np.argmax(bad))} contains NaN or inf")
    where = lambda i: f"'data' column {i}"  # noqa: E731
    x1 = _dehomogenize(path, table[:, 0:3], where)
    x2 = _dehomogenize(path, table[:, 3:6], where)
    labels = None
    if "label" in mat:
        lab = _mat_array(path, mat, "label")
        if lab.ndim != 2 or 1 not in lab.shape or lab.size != table.shape[0]:
            raise InputError(f"{path}: 'label' must be 1×{table.shape[0]}, "
                             f"got {'×'.join(map(str, lab.shape))}")
        lab = lab.ravel().astype(np.float64)
        bad = ~np.isfinite(lab) | (lab != np.round(lab))
        if bad.any():
            raise InputError(f"{path}: 'label' entry {int(np.argmax(bad))} is not an integer")
        labels = lab.astype(np.int64)
    return Matches(x1, x2, labels)


def read_adelaide_images(path) -> tuple[np.ndarray, np.ndarray]:
    """The two images stored in an AdelaideRMF ``.mat`` file.

    Returns
    -------
    img1, img2 : (H, W, 3) uint8
        BGR (converted from MATLAB's RGB), like :func:`hafpipe.io.read_image`.

    Raises
    ------
    InputError
        Unreadable file, missing ``img1``/``img2``, or not H×W×3 uint8.
    """
    path = Path(path)
    mat = _loadmat(path)
    out = []
    for key in ("img1", "img2"):
        img = _mat_array(path, mat, key)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3 or img.size == 0:
            raise InputError(f"{path}: {key!r} must be an H×W×3 uint8 image, "
                             f"got {img.shape} {img.dtype}")
        out.append(np.ascontiguousarray(img[:, :, ::-1]))
    return out[0], out[1]


MATCH_FORMATS: dict[str, Callable[[Path], Matches]] = {
    "txt": read_matches_txt,
    "pts": read_pts_txt,
    "adelaide-mat": read_adelaide_mat,
}
"""Readers by format name (``--matches-format`` choices)."""


def guess_match_format(path) -> str:
    """Format name of a matches file from its name.

    ``*.mat`` → ``adelaide-mat``, ``*_pts.txt`` → ``pts``, other ``*.txt`` /
    ``*.dat`` / ``*.csv`` → ``txt``.

    Raises
    ------
    InputError
        Unknown extension.
    """
    name = Path(path).name.lower()
    if name.endswith(".mat"):
        return "adelaide-mat"
    if name.endswith("_pts.txt"):
        return "pts"
    if name.endswith((".txt", ".dat", ".csv")):
        return "txt"
    raise InputError(f"cannot tell the format of matches file {path} from its name: "
                     f"pass one of {sorted(MATCH_FORMATS)}")


def read_matches(path, fmt: str | None = None) -> Matches:
    """Read correspondences in any supported format.

    Parameters
    ----------
    path : str or Path
    fmt : str, optional
        A key of :data:`MATCH_FORMATS`; guessed from the file name when None
        (:func:`guess_match_format`).

    Returns
    -------
    Matches
    """
    if fmt is None:
        fmt = guess_match_format(path)
    try:
        reader = MATCH_FORMATS[fmt]
    except KeyError:
        raise InputError(f"unknown matches format {fmt!r} "
                         f"(expected one of {sorted(MATCH_FORMATS)})") from None
    return reader(Path(path))


def write_matches_txt(path, matches: Matches, header: str | None = None) -> Path:
    """Write matches in the plain ``txt`` format, atomically (exact numbers).

    Parameters
    ----------
    path : str or Path
    matches : Matches
    header : str, optional
        Comment lines written first (``# `` prefixed).
    """
    lines = []
    if header:
        lines += [f"# {line}" for line in header.splitlines()]
    lines.append("# x1 y1 x2 y2" + (" label" if matches.labels is not None else ""))
    for i in range(len(matches)):
        row = [repr(float(v)) for v in (*matches.x1[i], *matches.x2[i])]
        if matches.labels is not None:
            row.append(str(int(matches.labels[i])))
        lines.append(" ".join(row))
    return write_text_atomic(path, "\n".join(lines) + "\n")
