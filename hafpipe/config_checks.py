"""The value checks of the configuration's options (:data:`hafpipe.config.OPTIONS`).

Each check has ``check(value) -> str | None`` (None: accepted; else why not,
e.g. ``"must be in (0, 1)"``) and ``text``, the accepted values in words as
docs/config.md states them. Numbers must be finite; a bool is never a
number, and a float (even 3.0) never an integer.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Number", "Integer", "Flag", "Choice", "Names", "Matrix", "Size", "Text",
           "MethodList", "INT32_MAX", "show"]

INT32_MAX = 2**31 - 1   # OpenCV takes iterations and seeds as a C int


def show(value) -> str:
    """A value as the user wrote it (TOML spelling)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(show(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {show(v)}" for k, v in value.items()) + "}"
    return str(value)


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Number:
    """A finite real number (an int is accepted too) in a range.

    ``low``/``high`` are bounds (None: unbounded), excluded when
    ``low_open``/``high_open``."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    @property
    def text(self) -> str:
        """The accepted values, as docs/config.md states them."""
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            return (f"{'(' if self.low_open else '['}{lo:g}, {hi:g}"
                    f"{')' if self.high_open else ']'}")
        if lo is not None:
            return f"{'>' if self.low_open else '≥'} {lo:g}"
        if hi is not None:
            return f"{'<' if self.high_open else '≤'} {hi:g}"
        return "any finite number"

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        if not is_number(v):
            return "must be a number"
        if not math.isfinite(v):
            return "must be a finite number"
        lo, hi = self.low, self.high
        if (lo is not None and (v <= lo if self.low_open else v < lo)) or \
                (hi is not None and (v >= hi if self.high_open else v > hi)):
            return f"must be {'in ' if lo is not None and hi is not None else ''}{self.text}"
        return None


@dataclass(frozen=True)
class Integer:
    """An integer (not a bool, not 3.0) in ``[low, high]``; ``or_zero``: 0 is
    accepted too (the option's "off")."""

    low: int = 0
    high: int | None = None
    or_zero: bool = False

    @property
    def text(self) -> str:
        """The accepted values, as docs/config.md states them."""
        r = f"integer in [{self.low}, {self.high}]" if self.high is not None \
            else f"integer ≥ {self.low}"
        return f"0 or {r}" if self.or_zero else r

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        if isinstance(v, bool) or not isinstance(v, int):
            return "must be an integer"
        if self.or_zero and v == 0:
            return None
        if v < self.low or (self.high is not None and v > self.high):
            return f"must be {'an ' if not self.or_zero else ''}{self.text}"
        return None


@dataclass(frozen=True)
class Flag:
    """``true`` or ``false``."""

    text: str = "true, false"

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        return None if isinstance(v, bool) else "must be true or false"


@dataclass(frozen=True)
class Choice:
    """One of the strings ``names``."""

    names: tuple

    @property
    def text(self) -> str:
        """The accepted values, as docs/config.md states them."""
        return ", ".join(self.names)

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        if not isinstance(v, str) or v not in self.names:
            return f"must be one of {', '.join(self.names)}"
        return None


@dataclass(frozen=True)
class Names:
    """A non-empty list of distinct strings out of ``names``."""

    names: tuple

    @property
    def text(self) -> str:
        """The accepted values, as docs/config.md states them."""
        return "non-empty list, no repeats, of: " + ", ".join(self.names)

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        if not isinstance(v, list) or not v:
            return f"must be a non-empty list out of {', '.join(self.names)}"
        bad = [x for x in v if not isinstance(x, str) or x not in self.names]
        if bad:
            return f"{show(bad[0])} is none of {', '.join(self.names)}"
        if len(set(v)) != len(v):
            return "names a source twice"
        return None


@dataclass(frozen=True)
class Matrix:
    """``[]`` (not given) or a nested list of finite numbers of ``shape``."""

    shape: tuple

    @property
    def what(self) -> str:
        """The non-empty form."""
        return "3 numbers" if self.shape == (3,) else "a 3×3 nested list of numbers"

    @property
    def text(self) -> str:
        """The accepted values, as docs/config.md states them."""
        return f"[] or {self.what}"

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        if v == [] and isinstance(v, list):
            return None
        rows = v if len(self.shape) == 2 else [v]
        if not isinstance(v, list) or not all(isinstance(r, list) for r in rows) \
                or np.shape(v) != self.shape \
                or not all(is_number(x) for r in rows for x in r):
            return f"must be [] or {self.what}"
        if not np.all(np.isfinite(np.asarray(v, dtype=np.float64))):
            return "must hold finite numbers"
        return None


@dataclass(frozen=True)
class Size:
    """``[width, height]``, integers in ``[low, high]``."""

    low: int = 16
    high: int = 8192

    @property
    def text(self) -> str:
        """The accepted values, as docs/config.md states them."""
        return f"[w, h], integers in [{self.low}, {self.high}]"

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        if not isinstance(v, list) or len(v) != 2 or \
                any(isinstance(x, bool) or not isinstance(x, int) for x in v):
            return "must be [width, height] (two integers)"
        if not all(self.low <= x <= self.high for x in v):
            return f"must be two integers in [{self.low}, {self.high}]"
        return None


@dataclass(frozen=True)
class Text:
    """A non-empty string (what it must name: a check across options)."""

    text: str = "a name"

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        return None if isinstance(v, str) and v.strip() else "must be a non-empty string"


@dataclass(frozen=True)
class MethodList:
    """A non-empty list of distinct method specs ``NAME`` or ``NAME@SOURCE``
    (:func:`hafpipe.stages.estimate.parse_methods`)."""

    text: str = "non-empty list of NAME or NAME@SOURCE (`hafpipe estimate --help`)"

    def check(self, v) -> str | None:
        """None when ``v`` is accepted, else why not."""
        if not isinstance(v, list) or not v:
            return "must be a non-empty list of method names"
        return None     # the names: _cross_check (the registry's own messages)
