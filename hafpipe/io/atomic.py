"""Atomic file writes: a killed run never leaves a half-written file.

Every file hafpipe writes goes through :func:`atomic_write`: the content is
written to a temporary file in the destination folder (named
``.hafpipe-tmp-<name>-<random>``, ignored by git), flushed and ``fsync``-ed,
then moved over the destination with :func:`os.replace`, which is atomic on
POSIX and Windows when both paths are on the same file system. If the writer
raises, the temporary file is removed and an existing file at the destination
is left untouched.

The helpers produce byte-deterministic output for identical input (sorted JSON
keys optional, fixed zip timestamps in ``.npz``), so regenerated files can be
compared byte for byte.
"""
from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import IO, Any, Callable

import numpy as np

from ..errors import InputError

TMP_PREFIX = ".hafpipe-tmp-"
"""Prefix of temporary files (listed in ``.gitignore``)."""

def _read_umask() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return umask


# Read once: os.umask can only be read by setting it, which is not thread-safe.
_UMASK = _read_umask()

# Fixed timestamp of the members of .npz files written here (the earliest a zip
# can store), so that the same arrays always give the same bytes.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)

def _check_folder(path: Path) -> Path:
    """Raise a clear :class:`InputError` when ``path`` cannot be written."""
    folder = path.parent
    if path.is_dir():
        raise InputError(f"cannot write {path}: it is a folder")
    if not folder.exists():
        raise InputError(f"cannot write {path}: folder {folder} does not exist")
    if not folder.is_dir():
        raise InputError(f"cannot write {path}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"cannot write {path}: folder {folder} is not writable")
    return folder


def _fsync_folder(folder: Path) -> None:
    """Make the rename durable (POSIX); silently skipped where unsupported."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path, writer: Callable[[IO[bytes]], Any]) -> Path:
    """Write a file atomically through a callback.

    Parameters
    ----------
    path : str or Path
        Destination. Its folder must exist and be writable.
    writer : callable
        ``writer(f)`` writes the whole content to the binary file object
        ``f`` (opened ``"wb"``). Whatever it raises propagates after the
        temporary file has been removed.

    Returns
    -------
    Path
        The destination path.

    Raises
    ------
    InputError
        The folder does not exist, is not writable, or ``path`` is a folder.
    OSError
        The system failed while writing (e.g. disk full); the destination is
        unchanged.
    """
    path = Path(path)
    folder = _check_folder(path)
    try:
        mode = path.stat().st_mode & 0o7777  # keep the permissions of a replaced file
    except OSError:
        mode = 0o666 & ~_UMASK  # those of a file made by open()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{TMP_PREFIX}{path.name}-", dir=folder)
    except PermissionError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror}") from None
    tmp = Path(tmp)
    try:
        with os.fdopen(fd, "wb") as f:
            if hasattr(os, "fchmod"):
                os.fchmod(f.fileno(), mode)  # mkstemp makes 0600 files
            writer(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    _fsync_folder(folder)
    return path


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    return atomic_write(path, lambda f: f.write(data))


def write_text_atomic(path, text: str) -> Path:
    """Write UTF-8 ``text`` (``\\n`` line ends) to ``path`` atomically."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def _json_default(obj):
    """Convert numpy values for :func:`json.dumps`."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return obj.as_posix()
    raise TypeError(f"cannot store a {type(obj).__name__} in JSON")


def _plain(obj):
    """Recursively convert numpy values, paths and tuples to JSON-native types."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"JSON object keys must be strings, got {k!r}")
            out[k] = _plain(v)
        return out
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic, Path)):
        return _plain(_json_default(obj))
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"cannot store a {type(obj).__name__} in JSON")


def _format(obj, level: int, sort_keys: bool) -> str:
    """Indented JSON; a list of scalars (a vector, a matrix row) stays on one line."""
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        keys = sorted(obj) if sort_keys else list(obj)
        items = [f"{inner}{json.dumps(k, ensure_ascii=False)}: "
                 f"{_format(obj[k], level + 1, sort_keys)}" for k in keys]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list):
        if all(not isinstance(v, (dict, list)) for v in obj):  # one call: the same text
            return json.dumps(obj, allow_nan=False, ensure_ascii=False)
        items = [inner + _format(v, level + 1, sort_keys) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False, ensure_ascii=False)


def dumps_json(obj, *, sort_keys: bool = False) -> str:
    """Serialize ``obj`` as indented, strict JSON text.

    Numpy arrays become (nested) lists; a list of scalars is written on one
    line, so a matrix reads as one row per line. Numbers use Python's
    shortest round-trip representation: the output is deterministic.

    Raises
    ------
    InputError
        ``obj`` contains NaN/inf (not valid JSON) or an unsupported type.
    """
    try:
        return _format(_plain(obj), 0, sort_keys) + "\n"
    except ValueError as exc:  # allow_nan=False
        raise InputError(f"cannot write JSON: {exc} (NaN/inf are not valid JSON)") from None
    except TypeError as exc:
        raise InputError(f"cannot write JSON: {exc}") from None


def write_json_atomic(path, obj, *, sort_keys: bool = False) -> Path:
    """Write ``obj`` as indented UTF-8 JSON, atomically.

    Numpy arrays and scalars are converted to lists and numbers; NaN and
    infinities are refused (:class:`InputError`) since JSON has no such values.
    """
    try:
        text = dumps_json(obj, sort_keys=sort_keys)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    return write_text_atomic(path, text)


#: zlib level of the ``.npz`` members: 1 deflates a run's arrays ≈ 2× faster than
#: numpy's 6 (demo: 0.29 → 0.16 s) for files ≈ 3 % larger.
NPZ_COMPRESSLEVEL = 1


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """The bytes of ``np.savez_compressed(**arrays)`` with fixed timestamps.

    Same container as :func:`numpy.savez_compressed` (a deflated zip of
    ``<name>.npy`` members, readable by :func:`numpy.load`) but deterministic
    (numpy stamps members with the current time) and deflated at
    :data:`NPZ_COMPRESSLEVEL`.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            # The member's level: zipfile streams with ZipInfo._compresslevel
            # (Python 3.7–3.12; 3.13 names it compress_level, keeping the alias).
            info._compresslevel = NPZ_COMPRESSLEVEL
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:   # streamed: no copy
                np.lib.format.write_array(member, arr, allow_pickle=False)
    return buf.getvalue()


def write_npz_atomic(path, /, **arrays) -> Path:
    """Write arrays to a compressed ``.npz`` file atomically.

    Parameters
    ----------
    path : str or Path
        Destination (conventionally ending in ``.npz``).
    **arrays : array_like
        Named arrays. Object arrays are refused: files are read back with
        ``allow_pickle=False``, so they could never be loaded.

    Raises
    ------
    InputError
        An array has dtype object, or the folder is not writable.
    """
    clean = {}
    for name, value in arrays.items():
        arr = np.asanyarray(value)
        if arr.dtype.hasobject:
            raise InputError(f"cannot store {name!r} in {path}: object arrays need pickle")
        clean[name] = np.asarray(arr)  # (not ascontiguousarray: it makes 0-d arrays 1-d)
    return write_bytes_atomic(path, _npz_bytes(clean))


def encode_image(image: np.ndarray, ext: str = ".png", png_compression: int = 9) -> bytes:
    """Encode an 8-bit image (H, W) or BGR (H, W, 3) with OpenCV.

    PNG is lossless and deterministic; ``png_compression`` 0–9 trades size
    for time (9, the default, for committed data; pictures a run writes use
    a faster level).

    Raises
    ------
    InputError
        Wrong dtype/shape or the encoder failed.
    """
    import cv2

    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError(f"images must be uint8 or uint16, got {image.dtype}")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)) \
            or image.size == 0:
        raise InputError(f"images must have shape (H, W) or (H, W, 3), got {image.shape}")
    params = {".png": [cv2.IMWRITE_PNG_COMPRESSION, int(png_compression)],
              ".jpg": [cv2.IMWRITE_JPEG_QUALITY, 95],
              ".jpeg": [cv2.IMWRITE_JPEG_QUALITY, 95],
              ".pgm": [], ".ppm": []}
    ext = ext.lower()
    if ext not in params:
        raise InputError(f"unsupported image extension {ext!r} (use one of {sorted(params)})")
    ok, buf = cv2.imencode(ext, np.ascontiguousarray(image), params[ext])
    if not ok:
        raise InputError(f"OpenCV could not encode a {image.shape} {image.dtype} image as {ext}")
    return buf.tobytes()


def write_image_atomic(path, image: np.ndarray, png_compression: int = 9) -> Path:
    """Write an image atomically; the format follows the extension of ``path``.

    Parameters
    ----------
    path : str or Path
        ``.png`` (lossless, preferred), ``.jpg``/``.jpeg``, ``.pgm``, ``.ppm``.
    image : (H, W) or (H, W, 3) uint8 (BGR, OpenCV's channel order)

    Raises
    ------
    InputError
        Unsupported extension, bad image array, or unwritable folder.
    """
    path = Path(path)
    return write_bytes_atomic(path, encode_image(image, path.suffix, png_compression))
