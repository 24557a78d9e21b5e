"""Typed containers, validated on construction, and the validators of the
public API's arguments (arrays and scalars).

Every validator returns the value the code used before validation existed
(``np.asarray(x, dtype=np.float64)`` for arrays, the value itself for
scalars), so that valid input gives bit-identical results, and raises
:class:`~hafpipe.errors.InputError` with a message that names the argument.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from .errors import InputError

#: Largest magnitude accepted for pixel coordinates, affine entries and
#: pixel thresholds: far beyond any image, and small enough that the
#: solvers' products and squares cannot overflow float64.
MAX_MAGNITUDE = 1e15


def _real_dtype_error(x, name: str):
    """InputError for complex or boolean input (NumPy would cast it silently), or None."""
    kind = getattr(x, "dtype", None)
    if kind is None:
        try:
            kind = np.asarray(x).dtype
        except (TypeError, ValueError):
            return None
    if kind.kind == "c":
        return InputError(f"{name} must be real numbers, got a complex array")
    if kind.kind == "b":
        return InputError(f"{name} must be numbers, got a boolean array")
    return None


def _float64_array(x, name: str, what: str, detail: bool = True) -> np.ndarray:
    """``np.asarray(x, dtype=np.float64)`` for real, non-boolean input, else
    InputError "``name`` must be ``what``" (with NumPy's reason if ``detail``)."""
    err = _real_dtype_error(x, name)
    if err is not None:
        raise err
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be {what}" + (f": {exc}" if detail else "")) from None


def as_finite_array(x, name: str, shape: tuple, what: str | None = None,
                    max_abs: float | None = None) -> np.ndarray:
    """Return ``x`` as a finite float64 array of ``shape`` (``None``: any size).

    ``what`` names the expected value in the message of a non-numeric input
    (default "a numeric (…) array" with ``shape``'s text, N for None).
    Complex and boolean arrays are refused (not cast). ``max_abs``: refuse
    entries larger in magnitude.
    """
    text = "(" + ", ".join("N" if d is None else str(d) for d in shape) + ")"
    a = _float64_array(x, name, what or f"a numeric {text} array")
    if a.ndim != len(shape) or any(d is not None and d != s for d, s in zip(shape, a.shape)):
        raise InputError(f"{name} must have shape {text}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf")
    if max_abs is not None and a.size and np.abs(a).max() > max_abs:
        raise InputError(f"{name} has entries of magnitude {np.abs(a).max():.3g}, "
                         f"more than {max_abs:.0e}")
    return a


def _number(value, name: str, what: str) -> float:
    """``float(value)`` for a real, non-boolean number, else InputError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be {what}, got {value!r}")
    return float(value)


def check_positive(value, name: str, max_value: float | None = None, optional=False):
    """Check that ``value`` is a finite number > 0 (≤ ``max_value`` if given).

    ``optional``: None is accepted too. Returns ``value`` unchanged.
    """
    if optional and value is None:
        return value
    what = "a positive number" + ("" if max_value is None else f" ≤ {max_value:.0e}")
    v = _number(value, name, what)
    if not (np.isfinite(v) and v > 0) or (max_value is not None and v > max_value):
        raise InputError(f"{name} must be {what}, got {value!r}")
    return value


def check_probability(value, name: str):
    """Check that ``value`` is a number in (0, 1]; returns it unchanged."""
    v = _number(value, name, "a number in (0, 1]")
    if not (0.0 < v <= 1.0):
        raise InputError(f"{name} must be in (0, 1], got {value!r}")
    return value


def check_count(value, name: str, minimum: int = 1, optional=False):
    """Check that ``value`` is a whole number ≥ ``minimum`` (an int, or a
    float with an integer value); returns it unchanged."""
    if optional and value is None:
        return value
    what = {0: "a non-negative integer", 1: "a positive integer"}.get(
        minimum, f"an integer ≥ {minimum}")
    v = _number(value, name, what)
    if not (np.isfinite(v) and v == int(v) and v >= minimum):
        raise InputError(f"{name} must be {what}, got {value!r}")
    return value


def check_seed(seed, name: str = "seed"):
    """Check a seed of ``np.random.default_rng``: None, an integer ≥ 0 (not a
    bool), a sequence of them, a SeedSequence or a Generator; returns it."""
    if seed is None or isinstance(seed, (np.random.SeedSequence, np.random.Generator,
                                         np.random.BitGenerator)):
        return seed
    items = seed if isinstance(seed, (list, tuple)) else [seed]
    if not items or not all(isinstance(s, numbers.Integral) and not isinstance(s, (bool, np.bool_))
                            and s >= 0 for s in items):
        raise InputError(f"{name} must be a non-negative integer, a SeedSequence or a "
                         f"numpy Generator, got {seed!r}")
    return seed


def check_name(value, name: str, choices) -> str:
    """Check that ``value`` is one of the strings ``choices``; returns it."""
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")
    return value


def as_weights(w, n: int, name: str) -> np.ndarray:
    """Return ``w`` as a finite, non-negative float64 array of shape (n,)."""
    a = _float64_array(w, name, f"a finite ({n},) array", detail=False)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be a finite ({n},) array")
    if np.any(a < 0):
        raise InputError(f"{name} must be non-negative, got {a.min():.3g}")
    return a


def as_array(M, shape: tuple, name: str) -> np.ndarray:
    """Return ``M`` as a finite float64 array of exactly ``shape``, or raise.

    :func:`as_finite_array` for fixed shapes (the matrices and vectors of
    :mod:`hafpipe.geometry`: K, R, t, P, H), accepting a ``(3, 1)`` column
    where ``(3,)`` is meant; messages give ``shape`` as a tuple.

    Parameters
    ----------
    M : array-like
        The value.
    shape : tuple of int
        The shape it must have, e.g. ``(3, 3)`` for K or R, ``(3,)`` for t.
    name : str
        Used in error messages.

    Returns
    -------
    numpy.ndarray
        ``M`` as float64 with ``shape``, finite.

    Raises
    ------
    InputError
        Not numeric, wrong shape, or not finite.
    """
    a = _float64_array(M, name, f"a numeric {shape} array")
    if a.shape != shape and len(shape) == 1 and a.size == shape[0]:
        a = a.reshape(shape)              # a (3, 1) column where (3,) is meant
    if a.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {a.shape}")
    return as_finite_array(a, name, shape)


def as_points(x, name: str, n: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float64 array of shape (N, 2)."""
    a = as_finite_array(x, name, (None, 2), max_abs=MAX_MAGNITUDE)
    if n is not None and a.shape[0] != n:
        raise InputError(f"{name} has {a.shape[0]} rows, expected {n}")
    return a


def as_affines(A, n: int, name: str = "affines") -> np.ndarray:
    """Return ``A`` as a finite float64 array of shape (N, 2, 2)."""
    return as_finite_array(A, name, (n, 2, 2), what="a numeric (N, 2, 2) array",
                           max_abs=MAX_MAGNITUDE)


def as_stack(x, name: str, tail: tuple, text: str) -> np.ndarray:
    """Return ``x`` as a float64 array whose last axes are ``tail`` (any
    leading batch axes; ``text`` describes the shape in messages, e.g.
    "(..., 3, 3)").

    The cheap checks of batched functions (:func:`hafpipe.affine_from_homography`):
    numeric, real, not boolean, the trailing shape; values are not scanned
    (non-finite input gives non-finite output).
    """
    a = _float64_array(x, name, f"a numeric {text} array")
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail):] != tail:
        raise InputError(f"{name} must have shape {text}, got {a.shape}")
    return a


def as_matrix3(M, name: str) -> np.ndarray:
    """Return ``M`` as a finite, non-zero float64 (3, 3) array."""
    a = as_finite_array(M, name, (3, 3))
    if not np.any(a):
        raise InputError(f"{name} is all zeros")
    return a


@dataclass(frozen=True)
class AffineCorrespondences:
    """N point correspondences, optionally with their local affine frames.

    Attributes
    ----------
    x1, x2 : (N, 2) float64
        Pixel coordinates in image 1 and image 2 (x2 ≃ H x1 on a plane).
    A : (N, 2, 2) float64 or None
        Local affine transformation at each correspondence, the Jacobian of
        the map x1 → x2: ``A[i, r, c] = ∂x2_r / ∂x1_c``.
    """

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray | None = None

    def __post_init__(self):
        x1 = as_points(self.x1, "x1")
        x2 = as_points(self.x2, "x2", n=x1.shape[0])
        object.__setattr__(self, "x1", x1)
        object.__setattr__(self, "x2", x2)
        if self.A is not None:
            object.__setattr__(self, "A", as_affines(self.A, x1.shape[0]))

    def __len__(self) -> int:
        return self.x1.shape[0]

    @property
    def has_affines(self) -> bool:
        return self.A is not None

    def subset(self, idx) -> "AffineCorrespondences":
        return AffineCorrespondences(
            self.x1[idx], self.x2[idx], None if self.A is None else self.A[idx]
        )
