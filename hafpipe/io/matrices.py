"""Small matrices in plain text: one row per line, whitespace-separated numbers.

This is the layout of Oxford VGG camera files (``house.000.P``, 3×4), of the
Oxford affine homographies (``H1to2p``, 3×3) and of the homogr
``<pair>_model.txt`` files. Blank lines and ``#`` comments are ignored.
Numbers are written with the shortest representation that reads back exactly
(Python's ``repr``), so a round trip is lossless and the bytes deterministic.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .atomic import write_text_atomic
from .schema import require_file


def _read_text(path: Path, what: str) -> str:
    require_file(path, f"{what} file")
    data = path.read_bytes()
    if not data.strip():
        raise InputError(f"{what} file {path} is empty")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{what} file {path} is not a text file") from None


def parse_number_rows(path, what: str = "text") -> list[tuple[int, list[float]]]:
    """Read a text file of whitespace-separated numbers, row by row.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file holds, for error messages (``"camera"``, ``"matches"``).

    Returns
    -------
    list of (line_number, values)
        One entry per non-blank, non-comment line (1-based line numbers);
        text after ``#`` is a comment.

    Raises
    ------
    InputError
        Missing/empty/binary file, or a token that is not a number (message
        names file and line).
    """
    path = Path(path)
    text = _read_text(path, what)
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        try:
            values = [float(tok) for tok in body.replace(",", " ").split()]
        except ValueError:
            bad = next(tok for tok in body.replace(",", " ").split() if not _is_float(tok))
            raise InputError(f"{path}, line {lineno}: {bad!r} is not a number") from None
        rows.append((lineno, values))
    if not rows:
        raise InputError(f"{what} file {path} holds no numbers")
    return rows


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def read_matrix(path, shape: tuple[int, int], what: str = "matrix") -> np.ndarray:
    """Read a ``rows × cols`` matrix written one row per line.

    Parameters
    ----------
    path : str or Path
    shape : (rows, cols)
    what : str
        Name used in error messages.

    Returns
    -------
    (rows, cols) float64, finite.

    Raises
    ------
    InputError
        Wrong number of rows or of numbers in a row (file and line named),
        non-numeric tokens, NaN or inf.
    """
    path = Path(path)
    rows = parse_number_rows(path, what)
    n_rows, n_cols = shape
    for lineno, values in rows:
        if len(values) != n_cols:
            raise InputError(f"{path}, line {lineno}: expected {n_cols} numbers per row of "
                             f"a {n_rows}×{n_cols} {what}, found {len(values)}")
    if len(rows) != n_rows:
        raise InputError(f"{path}: expected {n_rows} rows of a {n_rows}×{n_cols} {what}, "
                         f"found {len(rows)}")
    M = np.array([values for _, values in rows], dtype=np.float64)
    if not np.all(np.isfinite(M)):
        lineno = rows[int(np.argwhere(~np.isfinite(M))[0, 0])][0]
        raise InputError(f"{path}, line {lineno}: {what} contains NaN or inf")
    return M


def format_matrix(M: np.ndarray) -> str:
    """One row per line, numbers as ``repr`` (exact round trip)."""
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in np.asarray(M))


def write_matrix(path, M, header: str | None = None) -> Path:
    """Write a 2-D matrix as text atomically (see :func:`format_matrix`).

    Parameters
    ----------
    path : str or Path
    M : (rows, cols) array_like, finite
    header : str, optional
        Written first as ``#`` comment lines (other readers of the Oxford
        format may not accept comments; leave it out for those files).
    """
    M = np.asarray(M, dtype=np.float64)
    if M.ndim != 2 or M.size == 0:
        raise InputError(f"cannot write {path}: expected a 2-D matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InputError(f"cannot write {path}: matrix contains NaN or inf")
    text = format_matrix(M)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    return write_text_atomic(path, text)


def read_homography(path) -> np.ndarray:
    """Read a 3×3 homography (text, one row per line), as stored (no rescaling).

    No direction is implied: the Oxford affine ``H1to2p`` maps image 1 to
    image 2 (x2 ≃ H x1), while homogr's ``<pair>_model.txt`` maps B to A
    (x_A ≃ H x_B; see ``shared/data/README.md``).

    Raises
    ------
    InputError
        Malformed file, non-finite entries or a singular matrix.
    """
    H = read_matrix(path, (3, 3), "homography")
    s = np.linalg.svd(H, compute_uv=False)
    if s[0] == 0 or s[-1] <= 1e-12 * s[0]:
        raise InputError(f"{path}: homography is singular")
    return H
