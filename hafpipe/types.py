"""Typed containers, validated on construction."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError


def as_finite_array(x, name: str, shape: tuple, what: str | None = None) -> np.ndarray:
    """Return ``x`` as a finite float64 array of ``shape`` (``None``: any size).

    ``what`` names the expected value in the message of a non-numeric input
    (default "a numeric (…) array" with ``shape``'s text, N for None).
    """
    text = "(" + ", ".join("N" if d is None else str(d) for d in shape) + ")"
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be {what or f'a numeric {text} array'}: {exc}") from None
    if a.ndim != len(shape) or any(d is not None and d != s for d, s in zip(shape, a.shape)):
        raise InputError(f"{name} must have shape {text}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf")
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
    try:
        a = np.asarray(M, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric {shape} array: {exc}") from None
    if a.shape != shape and len(shape) == 1 and a.size == shape[0]:
        a = a.reshape(shape)              # a (3, 1) column where (3,) is meant
    if a.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {a.shape}")
    return as_finite_array(a, name, shape)


def as_points(x, name: str, n: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float64 array of shape (N, 2)."""
    a = as_finite_array(x, name, (None, 2))
    if n is not None and a.shape[0] != n:
        raise InputError(f"{name} has {a.shape[0]} rows, expected {n}")
    return a


def as_affines(A, n: int, name: str = "affines") -> np.ndarray:
    """Return ``A`` as a finite float64 array of shape (N, 2, 2)."""
    return as_finite_array(A, name, (n, 2, 2), what="a numeric (N, 2, 2) array")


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
