"""Model-scoring losses of :func:`hafpipe.robust.ransac`: MSAC and MAGSAC++.

Both are functions of the squared residual ``r²`` that reach their maximum
``τ_max²`` at a cut-off residual ``τ_max`` (a point beyond it costs ``τ_max²``,
so ``N·τ_max²`` means "nothing fits"). Both also carry the inlier threshold
``τ`` of the caller: a point is an *inlier* when ``r < τ`` (the reported
inlier set, the minimum support and the adaptive stopping use it). For MSAC
``τ_max = τ``.

* **MSAC** (Torr & Zisserman 2000): ``ρ(r) = min(r², τ²)``; the local and
  final fits are least squares on the inliers ``r < τ``.
* **MAGSAC++** (Barath, Noskova, Ivashechkin & Matas, CVPR 2020): the noise
  σ of the inliers is not fixed but marginalised over ``[0, σ_max]``, with
  ``σ_max = τ_max / k`` and ``k² = χ²_0.99(ν)`` (ν: degrees of freedom of one
  residual, 4 for a point correspondence, as in the paper). Marginalising the
  χ_ν density of ``r/σ`` over σ gives the IRLS weight

      w(r) ∝ Q(a, r²/2σ_max²) − Q(a, k²/2),   a = (ν − 1)/2,   r < τ_max

  (Q the regularised upper incomplete gamma function; the constant makes
  w(τ_max) = 0), and its loss ``ρ' = w·r`` integrates in closed form, with
  ``u = r²/2σ_max²``:

      ρ(r) ∝ σ_max² [u Q(a, u) + a P(a + 1, u) − u Q(a, k²/2)],   r < τ_max,

  constant beyond. Points close to the model count almost fully and points
  near the cut-off hardly, so the cut-off can be generous: the authors'
  default "maximum threshold" is 10 px, 5× a usual inlier threshold (and
  :data:`DEFAULT_MAX_THRESHOLD_RATIO` here). The local optimisation is
  σ-consensus++: weighted least squares with ``w`` re-computed from each
  fit; the inlier threshold τ only decides which points are reported as
  inliers and when to stop sampling (their "reference threshold").

The MAGSAC++ loss and weight are tabulated once over ``r²/τ_max² ∈ [0, 1]``
and linearly interpolated by direct indexing (the authors' implementation
also reads its gamma values from tables), which keeps scoring a batch of
models a few vectorised operations on the points below the cut-off.
"""
from __future__ import annotations

from functools import cached_property, lru_cache

import numpy as np

from ..errors import InputError
from ..types import MAX_MAGNITUDE, check_name, check_positive

__all__ = ["LOSSES", "Loss", "MsacLoss", "MagsacLoss", "make_loss",
           "DEFAULT_MAX_THRESHOLD_RATIO"]

#: MAGSAC++ cut-off τ_max as a multiple of the inlier threshold τ, when not given.
DEFAULT_MAX_THRESHOLD_RATIO = 5.0

#: Entries of the MAGSAC++ tables over r²/τ² ∈ [0, 1].
_TABLE_SIZE = 4097
_NO_TABLE = np.zeros(2)      # the table argument of the MSAC kernel (unused)


class Loss:
    """A robust loss of the squared residual (see the module docstring).

    Attributes
    ----------
    threshold : float — ``τ``; ``r² < τ²`` is an inlier.
    inlier_t2 : float — ``τ²``.
    max_threshold : float — ``τ_max`` (≥ τ), where the loss saturates.
    t2 : float — ``τ_max²``, the cost of a point at or beyond ``τ_max``.
    inlier_cost : float — the loss at ``r = τ``: on a row of losses,
        ``loss < inlier_cost`` ⇔ inlier (the loss is increasing below τ_max).
    weighted : bool — the fits use the per-point weights of :meth:`weights`
        (False: plain least squares on the inliers).
    """

    name = ""
    weighted = False

    def __init__(self, threshold: float, max_threshold: float | None = None):
        self.threshold = float(threshold)
        self.inlier_t2 = self.threshold ** 2
        self.max_threshold = self.threshold if max_threshold is None else float(max_threshold)
        self.t2 = self.max_threshold ** 2

    @cached_property
    def inlier_cost(self) -> float:
        # Computed once (the subclass's tables exist only after Loss.__init__).
        return float(self.cost_(np.array([self.inlier_t2]))[0])

    def cost_(self, r2: np.ndarray) -> np.ndarray:
        """Replace squared residuals (any shape) by their loss, in place; NaN → τ_max²."""
        raise NotImplementedError

    def kernel_spec(self):
        """(kind, τ_max², table) of this loss for the compiled scoring kernel
        (:func:`hafpipe.solvers.kernels.score_transfer`), or None when it has none."""
        return None

    def weights(self, r2: np.ndarray) -> np.ndarray:
        """IRLS weights in [0, 1] of squared residuals; 0 at and beyond τ_max."""
        return (r2 < self.t2).astype(np.float64)

    def kernel_tables(self):
        """(kind, τ_max², loss table, weight table) of this loss for the compiled
        evaluation of one model (:func:`hafpipe.solvers.kernels.evaluate_transfer`),
        or None when it has none."""
        spec = self.kernel_spec()
        return None if spec is None else spec + (_NO_TABLE,)


class MsacLoss(Loss):
    """``ρ(r) = min(r², τ²)`` (``max_threshold`` is ignored: τ_max = τ)."""

    name = "msac"

    def __init__(self, threshold: float, max_threshold: float | None = None):
        super().__init__(threshold)

    def kernel_spec(self):
        from ..solvers.kernels import LOSS_MSAC
        return LOSS_MSAC, self.t2, _NO_TABLE

    def cost_(self, r2):
        # r < τ ⇔ min(r², τ²) < τ², and fmin maps NaN to τ².
        np.fmin(r2, self.t2, out=r2)
        return r2


class MagsacLoss(Loss):
    """The MAGSAC++ loss and weights for residuals of ``dof`` degrees of freedom;
    ``max_threshold`` defaults to :data:`DEFAULT_MAX_THRESHOLD_RATIO` × ``threshold``."""

    name = "magsac"
    weighted = True

    def __init__(self, threshold: float, max_threshold: float | None = None, dof: int = 4):
        if max_threshold is None:
            max_threshold = DEFAULT_MAX_THRESHOLD_RATIO * float(threshold)
        if not max_threshold >= threshold:
            raise InputError(f"the MAGSAC++ maximum threshold ({max_threshold}) must be at "
                             f"least the inlier threshold ({threshold})")
        super().__init__(threshold, max_threshold)
        self.dof = int(dof)
        self._grid, self._rho, self._w = _magsac_tables(self.dof)

    def kernel_spec(self):
        from ..solvers.kernels import LOSS_TABLE
        return LOSS_TABLE, self.t2, self._rho

    def kernel_tables(self):
        from ..solvers.kernels import LOSS_TABLE
        return LOSS_TABLE, self.t2, self._rho, self._w

    def cost_(self, r2):
        # Tables are over s = r²/τ_max² ∈ [0, 1]; beyond 1 (and NaN) the loss is τ_max².
        # Only the entries below the cut-off are interpolated (most are outliers).
        near = r2 < self.t2                     # False for NaN
        vals = _lookup(self._rho, r2[near] * (1.0 / self.t2))
        r2.fill(self.t2)
        r2[near] = vals * self.t2
        return r2

    def weights(self, r2):
        r2 = np.asarray(r2, np.float64)
        near = r2 < self.t2
        w = np.zeros(r2.shape)
        w[near] = _lookup(self._w, r2[near] * (1.0 / self.t2))
        return w


def _lookup(table, s):
    """Linear interpolation of a table over the uniform grid of [0, 1] at s ∈ [0, 1)
    (a direct index: several times faster than ``np.interp``'s search)."""
    m = len(table) - 1
    x = s * m
    i = np.minimum(x.astype(np.intp), m - 1)
    x -= i
    lo = table[i]
    return lo + x * (table[i + 1] - lo)


@lru_cache(maxsize=8)
def _magsac_tables(dof: int):
    """(grid s = r²/τ_max², loss/τ_max², weight) over s ∈ [0, 1]; loss(1) = 1, weight(0) = 1."""
    from scipy.special import gammainc, gammaincc, gammaincinv

    a = (dof - 1) / 2.0
    k2 = 2.0 * float(gammaincinv(dof / 2.0, 0.99))   # χ²_0.99(ν); τ_max = k σ_max
    K = k2 / 2.0
    s = np.linspace(0.0, 1.0, _TABLE_SIZE)
    u = s * K                              # r²/(2σ_max²) = (r²/τ_max²)·k²/2
    qk = gammaincc(a, K)
    w = gammaincc(a, u) - qk
    rho = u * gammaincc(a, u) + a * gammainc(a + 1.0, u) - u * qk
    return s, rho / rho[-1], w / w[0]


LOSSES = {"msac": MsacLoss, "magsac": MagsacLoss}
"""Loss names accepted by :func:`hafpipe.robust.ransac` (``scoring=``)."""


def make_loss(scoring: str, threshold: float, max_threshold: float | None = None) -> Loss:
    """The loss named ``scoring`` (:data:`LOSSES`) for the given thresholds."""
    cls = LOSSES[check_name(scoring, "scoring", LOSSES)]
    check_positive(threshold, "threshold", MAX_MAGNITUDE)
    check_positive(max_threshold, "max_threshold", MAX_MAGNITUDE, optional=True)
    return cls(threshold, max_threshold)
