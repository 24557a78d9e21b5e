"""Row builders and batched least-squares shared by the linear solvers.

The unknown is ``h = [h11 h12 h13 h21 h22 h23 h31 h32 h33]`` (row-major H).
Every builder broadcasts over leading batch dimensions, so one call solves a
single over-determined system or thousands of RANSAC samples at once.

Both kinds of row are the model's error multiplied by the projective depth
``s = h3ᵀ x1``: a point row is ``s·(û2 − u2)`` and an affine row is
``s·(â_rc − a_rc)``. Dividing a row by the expected noise of what it measures
(pixels for points, affine units for ACs) therefore makes the algebraic
least-squares problem a first-order approximation of the weighted geometric
one, which is what lets HA fall back to DLT when its affines are poor.
"""
from __future__ import annotations

import numpy as np

# Relative size of a singular value under which a system is called singular.
RANK_TOL = 1e-10


def point_rows(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """DLT rows (the paper's eq. 6), shape (..., N, 2, 9)."""
    u1, v1 = x1[..., 0], x1[..., 1]
    u2, v2 = x2[..., 0], x2[..., 1]
    z, o = np.zeros_like(u1), np.ones_like(u1)
    r1 = np.stack([u1, v1, o, z, z, z, -u1 * u2, -v1 * u2, -u2], axis=-1)
    r2 = np.stack([z, z, z, u1, v1, o, -u1 * v2, -v1 * v2, -v2], axis=-1)
    return np.stack([r1, r2], axis=-2)


def affine_rows(x1: np.ndarray, x2: np.ndarray, A: np.ndarray) -> np.ndarray:
    """HA's affine rows (eq. 5 / the corrected matrix of eq. 7), (..., N, 4, 9).

    Row (r, c) is ``h_rc − h3c·x2_r − a_rc·(h31 u1 + h32 v1 + h33) = 0``, the
    Jacobian relation of eqs. 9–13 multiplied by ``s``. Rows are ordered
    a11, a12, a21, a22.
    """
    shape = A.shape[:-2]
    rows = np.zeros(shape + (4, 9))
    u1, v1 = x1[..., 0], x1[..., 1]
    for k, (r, c) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        a = A[..., r, c]
        rows[..., k, 3 * r + c] = 1.0
        rows[..., k, 6] = -a * u1
        rows[..., k, 7] = -a * v1
        rows[..., k, 8] = -a
        rows[..., k, 6 + c] -= x2[..., r]
    return rows


def weighted(rows: np.ndarray, weight) -> np.ndarray:
    """Multiply the rows of each correspondence (..., N, R, 9) by weight (..., N)."""
    if weight is None:
        return rows
    w = np.asarray(weight, dtype=np.float64)
    return rows * w[..., None, None]


def flatten_rows(*blocks: np.ndarray) -> np.ndarray:
    """Stack (..., N, R, 9) blocks into one (..., ΣN·R, 9) design matrix."""
    mats = [b.reshape(b.shape[:-3] + (-1, b.shape[-1])) for b in blocks]
    return np.concatenate(mats, axis=-2)


#: Row count above which :func:`homogeneous_solve` reduces the system by QR first.
QR_FIRST_ROWS = 64


def homogeneous_solve(B: np.ndarray, x1: np.ndarray | None = None):
    """Minimise ‖B h‖ subject to ‖h‖ = 1 (the smallest right singular vector).

    Parameters
    ----------
    B : (..., M, 9) design matrix.
    x1 : (..., N, 2), optional — the image-1 points of the system; when given,
        singularity of the result is judged where the data are (see
        :func:`_nonsingular`), independently of the coordinate frame.

    Returns
    -------
    H : (..., 3, 3)
    ok : (..., ) bool — False where the null space is more than one-dimensional
        (the data do not determine H) or the result is a singular matrix.
    """
    # Pad to at least 9 rows so the SVD always yields 9 right singular vectors.
    m = B.shape[-2]
    if m < 9:
        pad = np.zeros(B.shape[:-2] + (9 - m, 9))
        B = np.concatenate([B, pad], axis=-2)
    elif m > QR_FIRST_ROWS:
        # Tall systems: B = QR has the singular values and right singular
        # vectors of the 9×9 R, without forming Q or U (m·81 work, not m·9²·…).
        B = np.linalg.qr(B, mode="r")
    _, sv, vt = np.linalg.svd(B, full_matrices=False)
    h = vt[..., -1, :]
    H = h.reshape(h.shape[:-1] + (3, 3))
    ok = sv[..., -2] > RANK_TOL * sv[..., 0]
    ok &= _nonsingular(H, x1)
    return H, ok


def constrained_solve(B: np.ndarray, M: np.ndarray, e: np.ndarray,
                      x1: np.ndarray | None = None):
    """Least squares over the homographies compatible with F: ``H = M + e vᵀ``.

    Substituting ``h = vec(M) + E v`` (with ``E[3i+j, j] = e_i``) into the
    homogeneous rows ``B h = 0`` gives the inhomogeneous system
    ``(B E) v = −B vec(M)`` in the three unknowns ``v`` (the paper's eq. 8 for
    the affine rows, and 3PT for the point rows). ``x1`` (..., N, 2), optional,
    as in :func:`homogeneous_solve`.

    Returns
    -------
    H : (..., 3, 3), ok : (...,) bool
    """
    E = np.zeros((9, 3))
    for i in range(3):
        E[3 * i: 3 * i + 3, :] = np.eye(3) * e[i]
    C = B @ E
    d = -(B @ M.reshape(9))
    U, sv, vt = np.linalg.svd(C, full_matrices=False)
    ok = sv[..., -1] > RANK_TOL * sv[..., 0]
    inv = np.where(ok[..., None], 1.0 / np.where(sv > 0, sv, 1.0), 0.0)
    coef = np.einsum("...mi,...m->...i", U, d) * inv
    v = np.einsum("...ij,...i->...j", vt, coef)
    H = M + e[:, None] * v[..., None, :]
    ok &= _nonsingular(H, x1)
    return H, ok


def _nonsingular(H: np.ndarray, x1: np.ndarray | None = None) -> np.ndarray:
    """False where H is (numerically) singular, shape (...,).

    With the points ``x1`` (..., N, 2) the test is on the local affine
    ``J`` of H at their centroid: ``|det J| / ‖J‖_F²`` (= σ1σ2/(σ1²+σ2²) of J),
    which does not change when either image is translated or scaled. Since
    ``J = N / s²`` with ``s = h3ᵀx̃`` and ``N = s·H[:2, :2] − H(x̃)[:2] h3[:2]ᵀ``,
    and ``det J = det H / s³``, it equals ``|det H|·|s| / ‖N‖_F²``. Without
    points, ``|det H| / ‖H‖_F³``, which is only meaningful in normalized
    coordinates (large pixel offsets make any H look singular).
    """
    if x1 is not None:
        c = np.asarray(x1, dtype=np.float64).mean(axis=-2)  # (..., 2)
        y = np.einsum("...ij,...j->...i", H[..., :, :2], c) + H[..., :, 2]
        s = y[..., 2]
        N = s[..., None, None] * H[..., :2, :2] - y[..., :2, None] * H[..., None, 2, :2]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            q = np.abs(np.linalg.det(H)) * np.abs(s) / np.sum(N ** 2, axis=(-2, -1))
        return np.isfinite(q) & (q > 1e-12)
    fro = np.linalg.norm(H, axis=(-2, -1))
    with np.errstate(invalid="ignore", divide="ignore"):
        det = np.abs(np.linalg.det(H)) / np.where(fro > 0, fro, 1.0) ** 3
    return np.isfinite(det) & (det > 1e-12)
