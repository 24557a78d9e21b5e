"""How close a point set is to a configuration that leaves H undetermined.

The one-shot fits (:func:`hafpipe.solvers.problem.estimate_homography`)
refuse DLT and 3PT point sets whose :func:`point_conditioning` is below
:data:`POINT_CONDITION_TOL`; RANSAC's minimal samples are not judged this
way (their solver returns ``ok=False``).
"""
from __future__ import annotations

import numpy as np

from ._linear import flatten_rows, point_rows


#: Smallest :func:`point_conditioning` of the points of either image that the
#: one-shot DLT and 3PT fits (:func:`estimate_homography`) accept: points
#: about 1e-5 px off a 150 px line. Measured: the exact degenerate cases of
#: the tests give ≤ 1e-15; the valid configurations ≥ 8e-6 (the VGG sparse
#: protocol's 480 DLT draws of 4 and 3PT draws of 3 points on Model House),
#: ≥ 1e-5 (minimal samples of 1000 synthetic scenes), ≥ 1e-2 (the test suite).
POINT_CONDITION_TOL = 1e-7


def point_conditioning(x, method: str) -> float:
    """How far the points ``x`` (N, 2) are from a configuration that leaves
    H undetermined for the point solver ``method``; 0 for a degenerate one.

    "dlt": the design matrix of DLT for the identity map of the
    Hartley-normalized points (the rows of ``x ↦ x``): its null space is
    more than one-dimensional exactly when H is not determined by the
    configuration (all points on a line, or three of four), so the ratio of
    its second-smallest to its largest singular value measures the
    distance to that, whatever the data of image 2 (noise never makes a
    degenerate configuration determine H). "3pt" (F fixes the rest): the
    thickness of the point set, the ratio of the singular values of the
    centred points (0 when collinear). Independent of translation and scale
    of the image, so large coordinates are judged like small ones.
    Other methods: 1 (their affines determine H even on a line).
    """
    if method not in ("dlt", "3pt"):
        return 1.0
    c = x - x.mean(axis=0)
    dist = np.linalg.norm(c, axis=1).mean()
    if not dist > 0:
        return 0.0
    if method == "3pt":
        sv = np.linalg.svd(c, compute_uv=False)
        return float(sv[-1] / sv[0])
    xn = c * (np.sqrt(2.0) / dist)
    B = flatten_rows(point_rows(xn, xn))
    if B.shape[0] < 9:
        B = np.vstack([B, np.zeros((9 - B.shape[0], 9))])
    elif B.shape[0] > 64:
        B = np.linalg.qr(B, mode="r")      # the same singular values, 9 × 9
    sv = np.linalg.svd(B, compute_uv=False)
    return float(sv[-2] / sv[0])
