"""The base of the run folder's containers (:mod:`hafpipe.io.runfiles`,
:mod:`hafpipe.io.results`): mapping access to a dataclass's fields, and the
save / load / validation helpers every container uses (a stage file is its
``KIND``, ``FORMAT_VERSION``, fingerprint, fields and ``seconds``, written
through :mod:`hafpipe.io.schema`)."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .schema import save_json, save_npz

__all__ = ["FieldAccess"]


class FieldAccess:
    """Read-only mapping access to a dataclass's fields (``c["x1"]`` is ``c.x1``)."""

    def keys(self):
        """Names of the fields that hold a value (not None)."""
        return [f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None]

    def __getitem__(self, key: str) -> Any:
        if key not in self.keys():
            raise InputError(f"field {key!r} missing in a {type(self).__name__}")
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        """The field ``key``, or ``default`` when absent or None."""
        value = getattr(self, key, None)
        return default if value is None else value

    def __contains__(self, key: object) -> bool:
        return key in self.keys()


def _require_fingerprint(obj, path) -> str:
    if not isinstance(obj.fingerprint, str):
        raise ValueError(f"cannot save {path}: the {type(obj).__name__} has no fingerprint")
    return obj.fingerprint


def _save_npz(obj, path, /, **arrays) -> Path:
    """``obj``'s ``.npz``: its ``KIND``/``FORMAT_VERSION``, its fingerprint
    (required), then ``arrays`` in the given order."""
    return save_npz(path, obj.KIND, obj.FORMAT_VERSION,
                    fingerprint=_require_fingerprint(obj, path), **arrays)


def _save_json(obj, path, /, **fields) -> Path:
    """``obj``'s JSON stage file: ``fingerprint`` (required), ``fields`` in
    the given order, then ``seconds``."""
    return save_json(path, obj.KIND, obj.FORMAT_VERSION, {
        "fingerprint": _require_fingerprint(obj, path), **fields, "seconds": obj.seconds})


def _vector(x, name: str, n: int, dtype) -> np.ndarray:
    a = np.asarray(x)
    if a.shape != (n,):
        raise InputError(f"{name} must have shape ({n},), got {a.shape}")
    return a.astype(dtype, copy=False)


def _array(x, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
    """``x`` as an array of ``shape`` (None: any size) and ``dtype``; NaN allowed."""
    try:
        a = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array: {exc}") from None
    if a.ndim != len(shape) or any(d is not None and d != s for d, s in zip(shape, a.shape)):
        raise InputError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _set(obj, **values):
    for k, v in values.items():
        object.__setattr__(obj, k, v)


def _meta(doc) -> dict:
    """The ``fingerprint``/``seconds`` of a loaded file; ``seconds`` None when
    it is absent or null (a container saved outside the runner)."""
    out = {"fingerprint": str(doc["fingerprint"])}
    if "seconds" in doc and doc["seconds"] is not None:
        out["seconds"] = float(doc["seconds"])
    return out


def _seconds(seconds) -> dict:
    """The ``seconds`` entry of an ``.npz`` (none when unset: npz stores no null)."""
    return {} if seconds is None else {"seconds": seconds}
