"""Pair-list files: the image pairs of a ``hafpipe batch``, one per line.

A pair list is a UTF-8 text file::

    # hafpipe pair list: IMAGE1 IMAGE2 [P1 P2] [name=NAME]
    left.jpg right.jpg
    house/house.000.pgm house/house.001.pgm house/house.000.P house/house.001.P
    "my photos/IMG 1.jpg" "my photos/IMG 2.jpg" name=garden

* one pair per line: two images, optionally the two views' ``.P`` projection
  matrices, optionally ``name=NAME`` (the pair's run folder in the batch's
  output folder; default ``<stem1>-<stem2>`` of the image file names, with
  characters other than letters, digits, ``.``, ``_`` and ``-`` replaced by
  ``_``);
* fields are split as a POSIX shell splits words: quote a path with spaces
  (``"a b.jpg"`` or ``'a b.jpg'``); ``#`` starts a comment, blank lines are
  skipped;
* relative paths are relative to the folder of the list file, not to the
  current directory (so a list moves with its images);
* every line is checked before any pair runs (:func:`read_pair_list`): the
  images (of a known extension) and ``.P`` files exist, every ``.P`` file
  is a valid camera, names are valid and unique (whether an image decodes
  is found out when its pair runs: a failed pair). An error is one line naming the file and line
  (``pairs.txt:7: no such image: a.jpg``), with the count of the other bad
  lines. A field ``KEY=VALUE`` other than ``name=`` is refused (a path that
  holds ``=`` before any ``/`` is written ``./a=b.jpg``).
"""
from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from .cameras import read_camera
from .images import IMAGE_EXTENSIONS

__all__ = ["PairEntry", "read_pair_list", "parse_pair_line", "pair_name", "check_pair_name",
           "FORMAT_HINT", "RESERVED_SUFFIXES"]

#: What a line holds, for the messages.
FORMAT_HINT = "IMAGE1 IMAGE2 [P1 P2] [name=NAME]"

_NAME = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9._-]*$")
_BAD_CHARS = re.compile(r"[^A-Za-z0-9._-]+")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclass(frozen=True)
class PairEntry:
    """One pair of a batch.

    Attributes
    ----------
    name : str
        Its run folder's name in the batch's output folder.
    image1, image2 : Path
        The images (absolute when read from a list file).
    cameras : (Path, Path) or None
        The ``.P`` files of the two views.
    line : int or None
        Line of the list file it came from (None: from a sequence).
    """

    name: str
    image1: Path
    image2: Path
    cameras: tuple[Path, Path] | None = None
    line: int | None = None


def pair_name(image1, image2) -> str:
    """The default name of a pair: ``<stem1>-<stem2>`` made safe for a folder name.

    >>> pair_name("a/IMG 1.jpg", "b/IMG_2.jpg")
    'IMG_1-IMG_2'
    """
    stems = [_BAD_CHARS.sub("_", Path(p).stem) for p in (image1, image2)]
    return "-".join(stems).lstrip(".") or "pair"


#: Name endings a pair may not have: the batch's own files live beside the
#: run folders (``batch.json``, ``batch.mk``, its report).
RESERVED_SUFFIXES = (".json", ".mk", ".html", ".csv", ".md", ".png", ".txt")


def check_pair_name(name: str) -> str:
    """``name`` if it can be a run folder's name, else an :class:`InputError`.

    Letters, digits, ``.``, ``_`` and ``-``, not starting with ``.`` (no
    hidden folders, no ``..``), at most 200 characters, not ending in one of
    :data:`RESERVED_SUFFIXES`.
    """
    if not _NAME.match(name) or len(name) > 200:
        raise InputError(f"bad pair name {name!r}: use letters, digits, '.', '_' and '-' "
                         "(not first '.'), at most 200 characters")
    if name.lower().endswith(RESERVED_SUFFIXES):
        raise InputError(f"bad pair name {name!r}: names ending in "
                         f"{', '.join(RESERVED_SUFFIXES)} are kept for the batch's own files")
    return name


def _resolve(base: Path, token: str) -> Path:
    p = Path(token).expanduser()
    return (p if p.is_absolute() else base / p).resolve()


def parse_pair_line(text: str, base: Path, lineno: int | None = None) -> PairEntry | None:
    """One line of a pair list as a :class:`PairEntry` (None: blank or comment).

    Checks the form only (field count, ``name=``); the files are checked by
    :func:`read_pair_list`.

    Parameters
    ----------
    text : str
        The line.
    base : Path
        Folder relative paths are relative to.
    lineno : int, optional
        Recorded in the entry.

    Raises
    ------
    InputError
        Unbalanced quotes, an unknown ``key=value`` field, not 2 or 4 paths,
        a bad or repeated ``name=`` (message without the file and line).
    """
    try:
        tokens = shlex.split(text, comments=True, posix=True)
    except ValueError as exc:   # "No closing quotation"
        raise InputError(f"{str(exc).lower()}") from None
    if not tokens:
        return None
    name = None
    paths = []
    for tok in tokens:
        key, eq, value = tok.partition("=")
        if eq and key == "name":
            if name is not None:
                raise InputError("name= given twice")
            name = check_pair_name(value)
        elif eq and _KEY.fullmatch(key):
            raise InputError(f"unknown field {key}= (a line is {FORMAT_HINT}; "
                             f"write a path holding '=' as ./{tok})")
        else:
            paths.append(tok)
    if len(paths) not in (2, 4):
        raise InputError(f"expected {FORMAT_HINT}, got {len(paths)} "
                         f"path{'s' if len(paths) != 1 else ''}")
    files = [_resolve(base, p) for p in paths]
    cameras = (files[2], files[3]) if len(files) == 4 else None
    return PairEntry(name or pair_name(files[0], files[1]), files[0], files[1], cameras, lineno)


def _check_files(entry: PairEntry) -> None:
    for what, path in (("image", entry.image1), ("image", entry.image2)):
        if not path.is_file():
            raise InputError(f"no such {what}: {path}" if not path.exists()
                             else f"{what} {path} is not a file")
        if path.suffix.lower() not in IMAGE_EXTENSIONS:
            raise InputError(f"image {path}: unsupported extension {path.suffix!r} "
                             f"(expected one of {', '.join(IMAGE_EXTENSIONS)})")
    if entry.cameras is not None:
        for path in entry.cameras:
            if not path.is_file():
                raise InputError(f"no such camera file: {path}")
            read_camera(path)


def read_pair_list(path) -> list[PairEntry]:
    """Read and check a pair-list file (format: this module's docstring).

    Every line is checked before the function returns — form, existing
    images and ``.P`` files, valid cameras, unique names — so a batch with a
    bad line does no work at all.

    Parameters
    ----------
    path : path-like
        The list file.

    Returns
    -------
    list of PairEntry
        In file order, with absolute paths.

    Raises
    ------
    InputError
        One line: ``FILE:LINE: what is wrong``, plus how many other lines are
        bad; or a file that is missing, not UTF-8 or lists no pair.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no such pair list: {path}" if not path.exists()
                         else f"pair list {path} is not a file")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"cannot read pair list {path}: not UTF-8 text "
                         f"(byte {exc.start})") from None
    except OSError as exc:
        raise InputError(f"cannot read pair list {path}: {exc.strerror}") from None
    base = path.resolve().parent
    entries: list[PairEntry] = []
    errors: list[str] = []
    seen: dict[str, int] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        try:
            entry = parse_pair_line(line, base, lineno)
            if entry is None:
                continue
            if entry.name in seen:
                raise InputError(f"pair name {entry.name!r} repeats line {seen[entry.name]} "
                                 "(give one of them name=NAME)")
            seen[entry.name] = lineno
            _check_files(entry)
        except InputError as exc:
            errors.append(f"{path}:{lineno}: {exc}")
            continue
        entries.append(entry)
    if errors:
        more = len(errors) - 1
        raise InputError(errors[0] + (f" (and {more} more bad line{'s' if more > 1 else ''})"
                                      if more else ""))
    if not entries:
        raise InputError(f"pair list {path} lists no pair (a line is {FORMAT_HINT})")
    return entries
