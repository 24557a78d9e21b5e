"""Evaluation metrics (used by the benchmarks and ``hafpipe eval``).

Homography errors, each with its own rule for what is missing:

* :func:`rms_transfer_error`, :func:`mean_transfer_error` — of a given H on
  point pairs (NaN/inf propagate as numpy does);
* :func:`mean_transfer_error_or_nan` — the mean, NaN when there is no H or
  any point's error is not finite (the synthetic benchmark's score);
* :func:`mean_transfer_vs_truth` — ``mean ‖H(x1) − H_true(x1)‖`` against the
  true H (no second image's points), NaN without H or points.

AC error: :func:`relative_affine_error`. Segmentation: :func:`misclassification`.
"""
from __future__ import annotations

import numpy as np

from .errors import InputError
from .geometry import apply_homography, transfer_error

__all__ = ["misclassification", "rms_transfer_error", "mean_transfer_error",
           "mean_transfer_error_or_nan", "mean_transfer_vs_truth", "relative_affine_error"]


def misclassification(true_labels, found_labels) -> float:
    """Share of points whose label differs after the best matching of labels.

    The literature's multi-model fitting metric (e.g. Progressive-X): true
    structures are matched one-to-one to found ones so as to maximise the
    points they share (Hungarian algorithm); outliers (label ≤ 0 in the truth,
    < 0 in the result … or any label given as ``outlier``) form a class of
    their own that is always matched to itself.

    Parameters
    ----------
    true_labels : (N,) int, 0 = outlier, k ≥ 1 = structure k (AdelaideRMF).
    found_labels : (N,) int, −1 = outlier, k ≥ 0 = found plane k.

    Returns
    -------
    float in [0, 1].
    """
    t = np.asarray(true_labels).ravel()
    f = np.asarray(found_labels).ravel()
    if t.shape != f.shape or t.size == 0:
        raise InputError(f"label arrays must have the same non-zero length, got {t.shape} and {f.shape}")
    t_out = t <= 0
    f_out = f < 0
    t_ids = np.unique(t[~t_out])
    f_ids = np.unique(f[~f_out])
    # Overlap matrix between true structures and found planes.
    C = np.zeros((len(t_ids), len(f_ids)), dtype=np.int64)
    ti = np.searchsorted(t_ids, t)
    fi = np.searchsorted(f_ids, f)
    both = ~t_out & ~f_out
    np.add.at(C, (ti[both], fi[both]), 1)
    correct = int(np.sum(t_out & f_out))
    if C.size:
        from scipy.optimize import linear_sum_assignment  # here: a 0.5 s import

        r, c = linear_sum_assignment(-C)
        correct += int(C[r, c].sum())
    return 1.0 - correct / t.size


def rms_transfer_error(H, x1, x2) -> float:
    """RMS of the forward transfer errors ‖x2 − H(x1)‖ (pixels)."""
    e = transfer_error(np.asarray(H, float), np.asarray(x1, float), np.asarray(x2, float))
    return float(np.sqrt(np.mean(e ** 2)))


def mean_transfer_error(H, x1, x2) -> float:
    """Mean forward transfer error (pixels)."""
    return float(np.mean(transfer_error(np.asarray(H, float), np.asarray(x1, float),
                                        np.asarray(x2, float))))


def mean_transfer_error_or_nan(H, x1, x2) -> float:
    """Mean ‖H(x1) − x2‖ (pixels); NaN when H is None or any error is not finite.

    Unlike :func:`mean_transfer_error`, a missing H or one point mapped to
    infinity gives NaN (a failed estimate), never inf or an error.
    """
    if H is None:
        return float("nan")
    e = np.linalg.norm(apply_homography(H, x1) - x2, axis=-1)
    return float(e.mean()) if np.all(np.isfinite(e)) else float("nan")


def mean_transfer_vs_truth(H, H_true, x1) -> float:
    """Mean distance (px) between the points mapped by H and by the true H.

    ``mean ‖H(x1) − H_true(x1)‖``; NaN when there is no H or no point.
    """
    if H is None or len(x1) == 0:
        return float("nan")
    d = np.linalg.norm(apply_homography(np.asarray(H, float), x1)
                       - apply_homography(np.asarray(H_true, float), x1), axis=1)
    return float(np.mean(d))


def relative_affine_error(A: np.ndarray, A_true: np.ndarray) -> np.ndarray:
    """``‖A − A_true‖_F / ‖A_true‖_F`` per AC, shape (N,)."""
    return np.linalg.norm(A - A_true, axis=(1, 2)) / np.linalg.norm(A_true, axis=(1, 2))
