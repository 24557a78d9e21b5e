"""The values of a :class:`~hafpipe.solvers.problem.Problem`'s affine weighting.

A Problem never changes; what a fit learns about the affine noise — σ_rel,
the outlier gate, the heavy-tail weights — is one of these values, passed in
and returned (see :mod:`hafpipe.solvers.problem` for the model).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["AffineWeighting", "SigmaEstimate", "VarianceComponents"]


@dataclass(frozen=True, eq=False)
class AffineWeighting:
    """How a :class:`Problem`'s affine rows are weighted: a value, never changed.

    Attributes
    ----------
    sigma : σ_rel, the relative affine noise the weights assume.
    gate : (N,) 1, or 0 for ACs whose affine contradicts the points (their
        point rows stay; :meth:`Problem.gate_affine_outliers`).
    t_weight : (N,) EM weights of the heavy-tailed affine error model
        (:meth:`Problem.variance_component_sigma`), 1 until estimated.
    row_w : (N,) the resulting affine row weights in normalized units (None
        when the solver uses no affines): ``w_i · gate_i · √t_weight_i`` with
        ``w_i = quality_i / (σ_rel · ‖A_i‖_F / 2)``.
    """

    sigma: float
    gate: np.ndarray
    t_weight: np.ndarray
    row_w: np.ndarray | None

    def __post_init__(self):
        # Read-only views: the weighting cannot be changed through them, and
        # the caller's own arrays stay writable.
        for name in ("gate", "t_weight", "row_w"):
            a = getattr(self, name)
            if a is not None:
                v = np.asarray(a).view()
                v.setflags(write=False)
                object.__setattr__(self, name, v)


@dataclass(frozen=True, eq=False)
class SigmaEstimate:
    """The outcome of :meth:`Problem.estimate_affine_sigma`.

    Attributes
    ----------
    weighting : the weighting after the step: the outlier gate applied
        (even when σ could not be estimated) and, when ``estimated``, the
        new σ_rel (times ``affine_sigma_scale``) and t weights.
    estimated : σ_rel was estimated from the data.
    fit : the estimate's own LM fit of the set at ``weighting`` (normalized H)
        when ``affine_sigma_scale`` is 1 and the estimate used the whole set,
        else None (refit at ``weighting`` then).
    """

    weighting: AffineWeighting
    estimated: bool
    fit: np.ndarray | None = None


class VarianceComponents(NamedTuple):
    """Result of :meth:`Problem.variance_component_sigma`."""

    sigma: float            # σ_rel (before affine_sigma_scale)
    H: np.ndarray | None    # LM fit at the last step (None: estimated on a subset)
    t_weight: np.ndarray    # (N,) the t weights after the estimate
