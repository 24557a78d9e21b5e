"""Versioned containers for hafpipe's own files (``.npz`` arrays, ``.json``).

Every file hafpipe writes for itself carries two fields:

``kind``
    What the file holds, e.g. ``"hafpipe.matches"``; a reader refuses a file
    of another kind (a matches file passed where planes are expected).
``format_version``
    A positive integer, raised whenever the layout changes. A reader states
    the newest version it understands (``max_version``) and refuses newer
    files with a message instead of misreading them.

In ``.npz`` files both are 0-d arrays (a unicode string and an int64) beside
the data arrays; in ``.json`` files they are the first two keys of the
top-level object. Files are written atomically (:mod:`hafpipe.io.atomic`)
and never pickled. Every problem a user can cause — a missing, empty,
truncated or foreign file — raises :class:`~hafpipe.errors.InputError` naming
the file, never a traceback from zipfile, zlib or numpy.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ..errors import InputError
from .atomic import write_json_atomic, write_npz_atomic

RESERVED = ("kind", "format_version")
"""Field names used by the container itself."""


@dataclass(frozen=True, eq=False)
class Document(Mapping):
    """The content of a versioned file.

    Attributes
    ----------
    kind : str
    format_version : int
    data : dict
        The payload: arrays (``.npz``) or JSON values, without the two
        reserved fields. The document is also a read-only mapping over
        ``data``: ``doc["H"]`` (a missing field raises :class:`InputError`
        naming the file), ``doc.get("H")``, ``"H" in doc``, ``list(doc)``.
    path : Path or None
        The file it was read from.
    """

    kind: str
    format_version: int
    data: dict = field(repr=False)
    path: Path | None = None

    def __getitem__(self, key: str) -> Any:
        try:
            return self.data[key]
        except KeyError:
            where = f" in {self.path}" if self.path else ""
            raise InputError(f"field {key!r} missing{where} (a {self.kind} "
                             f"file, format version {self.format_version})") from None

    # Mapping's get/__contains__ catch only KeyError; __getitem__ raises InputError.
    def get(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def __contains__(self, key: object) -> bool:
        return key in self.data

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)


def _check_header(kind: str, format_version: int) -> None:
    if not isinstance(kind, str) or not kind:
        raise InputError(f"kind must be a non-empty string, got {kind!r}")
    if isinstance(format_version, bool) or not isinstance(format_version, (int, np.integer)) \
            or format_version < 1:
        raise InputError(f"format_version must be a positive integer, got {format_version!r}")


def _check_payload(path, names) -> None:
    clash = sorted(set(names) & set(RESERVED))
    if clash:
        raise InputError(f"cannot write {path}: field names {clash} are reserved")


def require_file(path: Path, what: str) -> None:
    """One-line InputError unless ``path`` is an existing, non-empty file
    (``what`` names it in the message: "image", "MAT file", …)."""
    if not path.exists():
        raise InputError(f"{what} {path} does not exist")
    if path.is_dir():
        raise InputError(f"{what} {path} is a folder, not a file")
    if path.stat().st_size == 0:
        raise InputError(f"{what} {path} is empty (0 bytes)")


def _validate(path: Path, found_kind, found_version, kind: str, max_version: int,
              min_version: int) -> int:
    """Check the two header fields read from ``path``; return the version."""
    if found_kind is None or found_version is None:
        raise InputError(f"{path} is not a hafpipe file: no 'kind'/'format_version' "
                         f"fields (expected a {kind} file)")
    if found_kind != kind:
        raise InputError(f"{path} holds {found_kind!r}, expected {kind!r}")
    try:
        version = int(found_version)
        if version != found_version:
            raise ValueError
    except (TypeError, ValueError):
        raise InputError(f"{path}: format_version must be an integer, "
                         f"got {found_version!r}") from None
    if version > max_version:
        raise InputError(f"{path} has format version {version}, newer than this hafpipe "
                         f"reads (≤ {max_version}): upgrade hafpipe or regenerate the file")
    if version < min_version:
        raise InputError(f"{path} has format version {version}, older than supported "
                         f"(≥ {min_version}): regenerate the file")
    return version


def save_npz(path, kind: str, format_version: int, /, **arrays) -> Path:
    """Write a versioned ``.npz`` container atomically.

    Parameters
    ----------
    path : str or Path
        (``path``, ``kind`` and ``format_version`` are positional-only, so
        any name can be given to an array.)
    kind : str
        Content type, e.g. ``"hafpipe.matches"``.
    format_version : int
        Layout version (≥ 1).
    **arrays : array_like
        The data; names ``kind`` and ``format_version`` are reserved, object
        arrays are refused (no pickle).

    Returns
    -------
    Path
    """
    _check_header(kind, format_version)
    _check_payload(path, arrays)
    return write_npz_atomic(path, kind=np.array(kind), format_version=np.int64(format_version),
                            **arrays)


def load_npz(path, kind: str, max_version: int, min_version: int = 1) -> Document:
    """Read a ``.npz`` container written by :func:`save_npz` and check it.

    All arrays are read into memory (the file is closed on return) with
    ``allow_pickle=False``.

    Parameters
    ----------
    path : str or Path
    kind : str
        The expected content type.
    max_version : int
        Newest ``format_version`` the caller understands.
    min_version : int, optional
        Oldest one it still understands (default 1).

    Returns
    -------
    Document
        ``data`` maps names to arrays.

    Raises
    ------
    InputError
        Missing, empty, corrupt or truncated file; not an ``.npz``; no or
        wrong ``kind``; ``format_version`` outside ``[min_version,
        max_version]``.
    """
    path = Path(path)
    require_file(path, "file")
    try:
        z = np.load(path, allow_pickle=False)
        if isinstance(z, np.ndarray):
            raise InputError(f"{path} is a single .npy array, not an .npz container")
        with z:
            data = {name: z[name] for name in z.files}
    except InputError:
        raise
    except Exception as exc:  # zipfile/zlib/numpy raise many types on bad bytes
        raise InputError(f"cannot read {path}: not a valid .npz file "
                         f"({type(exc).__name__}: {exc})") from None
    found_kind = data.pop("kind", None)
    found_version = data.pop("format_version", None)
    if found_kind is not None:
        if found_kind.shape != () or found_kind.dtype.kind != "U":
            raise InputError(f"{path}: field 'kind' is not a string")
        found_kind = str(found_kind)
    if found_version is not None:
        if found_version.shape != () or found_version.dtype.kind not in "iu":
            raise InputError(f"{path}: field 'format_version' is not an integer")
        found_version = int(found_version)
    version = _validate(path, found_kind, found_version, kind, max_version, min_version)
    return Document(kind=kind, format_version=version, data=data, path=path)


def save_json(path, kind: str, format_version: int, data: Mapping[str, Any]) -> Path:
    """Write a versioned JSON document atomically.

    The file is one indented JSON object ``{"kind": …, "format_version": …,
    **data}``; numpy arrays are stored as nested lists.

    Parameters
    ----------
    path : str or Path
    kind : str
    format_version : int
    data : mapping
        JSON-serializable payload (dicts, lists, str, finite numbers, bool,
        None, numpy arrays). Keys ``kind``/``format_version`` are reserved.

    Raises
    ------
    InputError
        Reserved key, NaN/inf or an unsupported value, unwritable folder.
    """
    _check_header(kind, format_version)
    _check_payload(path, data)
    return write_json_atomic(path, {"kind": kind, "format_version": int(format_version),
                                    **dict(data)})


def _reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


def read_json(path) -> Any:
    """Parse a strict JSON file (no NaN/Infinity) with clear errors.

    Raises
    ------
    InputError
        Missing, empty, not UTF-8 or not valid JSON (with line and column).
    """
    path = Path(path)
    require_file(path, "file")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"cannot read {path}: not UTF-8 text") from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(f"cannot read {path}: invalid JSON at line {exc.lineno}, "
                         f"column {exc.colno}: {exc.msg}") from None
    except ValueError as exc:
        raise InputError(f"cannot read {path}: {exc}") from None


def load_json(path, kind: str, max_version: int, min_version: int = 1) -> Document:
    """Read a JSON document written by :func:`save_json` and check its header.

    Parameters
    ----------
    path : str or Path
    kind : str
    max_version : int
    min_version : int, optional

    Returns
    -------
    Document
        ``data`` is the top-level object without ``kind``/``format_version``.

    Raises
    ------
    InputError
        As :func:`load_npz`, and for a top level that is not an object.
    """
    path = Path(path)
    obj = read_json(path)
    if not isinstance(obj, dict):
        raise InputError(f"{path}: expected a JSON object at the top level, "
                         f"got {type(obj).__name__}")
    data = dict(obj)
    found_kind = data.pop("kind", None)
    found_version = data.pop("format_version", None)
    if isinstance(found_version, bool):
        found_version = repr(found_version)
    version = _validate(path, found_kind, found_version, kind, max_version, min_version)
    return Document(kind=kind, format_version=version, data=data, path=path)
