"""Geometry of ``hafpipe bench normals``: angles, plane matching and naming.

Pure functions, tested on synthetic inputs: the angles between normals and
reference directions, the matching of found planes to true planes by a label
image, the vertical and the long edges of a reconstruction from its 3D line
segments, and the naming of planes (ground, walls, roof) by their normals.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry.normals import angle_between
from ..metrics import rms_transfer_error

__all__ = ["CLASS_TOL_DEG", "deg", "angle_deg", "axis_angle_deg", "labels_at", "PlaneMatch",
           "match_planes", "rms_transfer", "vertical_from_lines", "long_horizontal_from_lines",
           "classify_planes"]

#: Angular tolerance of the plane classification (degrees).
CLASS_TOL_DEG = 25.0


# ---------------------------------------------------------------------------
# Geometry helpers (pure, tested on synthetic inputs)
# ---------------------------------------------------------------------------

def deg(rad) -> float:
    """Radians to degrees, as a float."""
    return float(np.degrees(rad))


def angle_deg(a, b) -> float:
    """Angle in degrees between two directions (signs matter); NaN if either is missing."""
    if a is None or b is None:
        return float("nan")
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return float("nan")
    return deg(angle_between(a, b))


def axis_angle_deg(a, b) -> float:
    """Angle in degrees between two lines (0–90°: the sign of either is ignored)."""
    x = angle_deg(a, b)
    return min(x, 180.0 - x) if np.isfinite(x) else x


def labels_at(label_image: np.ndarray, x: np.ndarray, outside: int = -1) -> np.ndarray:
    """Value of a label image at the pixel nearest each point (``outside`` off the image)."""
    x = np.asarray(x, float)
    h, w = label_image.shape[:2]
    col = np.rint(x[:, 0]).astype(np.int64)
    row = np.rint(x[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.full(len(x), outside, np.int64)
    out[inside] = label_image[row[inside], col[inside]]
    return out


@dataclass(frozen=True)
class PlaneMatch:
    """A found plane matched to a true plane.

    Attributes
    ----------
    true_id, found_id : plane ids (label image / segmentation).
    n_points : points of the found plane.
    n_on_true : of them, points whose true label is ``true_id``.
    purity : ``n_on_true / n_points``.
    """

    true_id: int
    found_id: int
    n_points: int
    n_on_true: int

    @property
    def purity(self) -> float:
        """``n_on_true / n_points`` (NaN for an empty found plane)."""
        return self.n_on_true / self.n_points if self.n_points else float("nan")


def match_planes(found: np.ndarray, true: np.ndarray, ignore=(255, -1)):
    """Match found planes to true planes by the true label under their points.

    Each found plane is assigned the true label held by most of its points
    (labels in ``ignore`` — sky, off-image — never count); each true plane
    gets the found plane assigned to it with the most points of that label.

    Parameters
    ----------
    found : (N,) found plane id per match (−1: no plane).
    true : (N,) true label per match.
    ignore : true labels that are no plane.

    Returns
    -------
    matches : dict true id → :class:`PlaneMatch`.
    unmatched : list of (found id, majority true id or None, n points) of the
        found planes that are not the match of any true plane (duplicates of
        a true plane, or planes on the background).
    """
    found = np.asarray(found, np.int64)
    true = np.asarray(true, np.int64)
    if found.shape != true.shape:
        raise InputError(f"found and true labels differ in shape: {found.shape} vs {true.shape}")
    best: dict[int, PlaneMatch] = {}
    majority = {}
    for k in np.unique(found[found >= 0]):
        sel = found == k
        lab = true[sel]
        lab = lab[~np.isin(lab, ignore)]
        if len(lab) == 0:
            majority[int(k)] = (None, int(sel.sum()))
            continue
        ids, counts = np.unique(lab, return_counts=True)
        tid = int(ids[np.argmax(counts)])
        pm = PlaneMatch(tid, int(k), int(sel.sum()), int(counts.max()))
        majority[int(k)] = (tid, int(sel.sum()))
        if tid not in best or pm.n_on_true > best[tid].n_on_true:
            best[tid] = pm
    chosen = {pm.found_id for pm in best.values()}
    unmatched = [(k, tid, n) for k, (tid, n) in majority.items() if k not in chosen]
    return best, unmatched


def rms_transfer(H, x1, x2) -> float:
    """RMS transfer error (px) of H on measured correspondences."""
    if H is None or len(x1) == 0:
        return float("nan")
    return rms_transfer_error(H, x1, x2)


def _segment_directions(lines):
    """Unit directions (M, 3) and lengths (M,) of the non-degenerate 3D segments (N, 6)."""
    L = np.asarray(lines, float).reshape(-1, 6)
    d = L[:, 3:] - L[:, :3]
    length = np.linalg.norm(d, axis=1)
    ok = length > 0
    return d[ok] / length[ok, None], length[ok]


def vertical_from_lines(lines: np.ndarray, up_hint, max_angle_deg: float = 30.0) -> np.ndarray:
    """The vertical of a reconstruction from its 3D line segments.

    The segments within ``max_angle_deg`` of ``up_hint`` (e.g. the image-up
    direction of a camera without roll) are the vertical edges; their
    length-weighted mean direction (each oriented along ``up_hint``) is the
    vertical.

    Parameters
    ----------
    lines : (L, 6) segments ``x0 y0 z0 x1 y1 z1``.
    up_hint : (3,) rough up direction, same frame.
    max_angle_deg : largest angle of a vertical segment to ``up_hint``.

    Returns
    -------
    (3,) unit vector pointing up (``· up_hint > 0``).

    Raises
    ------
    InputError
        No segment within ``max_angle_deg`` of the hint.
    """
    u, length = _segment_directions(lines)
    hint = np.asarray(up_hint, float) / np.linalg.norm(up_hint)
    c = u @ hint
    sel = np.abs(c) >= np.cos(np.radians(max_angle_deg))
    if not sel.any():
        raise InputError(f"no 3D line within {max_angle_deg}° of the up direction")
    v = ((u[sel] * np.sign(c[sel])[:, None]) * length[sel, None]).sum(axis=0)
    return v / np.linalg.norm(v)


def long_horizontal_from_lines(lines: np.ndarray, vertical, min_angle_deg: float = 70.0,
                               cluster_deg: float = 15.0) -> np.ndarray | None:
    """The dominant horizontal direction of 3D segments (e.g. a house's long edges).

    Starting from the longest segment at least ``min_angle_deg`` from the
    vertical, the length-weighted mean of the horizontal segments within
    ``cluster_deg`` of it, made orthogonal to the vertical. None if there is
    no horizontal segment.
    """
    u, length = _segment_directions(lines)
    v = np.asarray(vertical, float) / np.linalg.norm(vertical)
    horiz = np.abs(u @ v) <= np.cos(np.radians(min_angle_deg))
    if not horiz.any():
        return None
    u, length = u[horiz], length[horiz]
    seed = u[np.argmax(length)]
    c = u @ seed
    sel = np.abs(c) >= np.cos(np.radians(cluster_deg))
    D = ((u[sel] * np.sign(c[sel])[:, None]) * length[sel, None]).sum(axis=0)
    D = D - (D @ v) * v
    return D / np.linalg.norm(D)


def classify_planes(normals: dict, sizes: dict, vertical, long_dir=None,
                    tol_deg: float = CLASS_TOL_DEG) -> dict:
    """Name found planes by the direction of their normal relative to the vertical.

    * normal within ``tol_deg`` of the vertical (as a line): horizontal —
      the largest is ``"ground"``, the others ``"horizontal"``;
    * normal within ``tol_deg`` of horizontal: a wall — with ``long_dir``
      (the horizontal direction of the building's long edges)
      ``"front wall"`` when the normal is within ``tol_deg`` of
      ``vertical × long_dir`` and ``"side wall"`` when within ``tol_deg`` of
      ``long_dir``; without it the largest wall is ``"front wall"`` and a
      wall within ``tol_deg`` of perpendicular to it ``"side wall"``; only the
      largest of each kind keeps the name, the others are ``"wall"``;
    * otherwise slanted: the largest is ``"roof"``, the others ``"slanted"``.

    Parameters
    ----------
    normals : dict plane id → (3,) normal (or None: ``"unknown"``).
    sizes : dict plane id → number of points.
    vertical : (3,) the vertical, same frame as the normals.
    long_dir : (3,) optional, horizontal, same frame.
    tol_deg : angular tolerance.

    Returns
    -------
    dict plane id → class name.
    """
    v = np.asarray(vertical, float) / np.linalg.norm(vertical)
    out = {k: "unknown" for k in normals}
    groups = {"horizontal": [], "wall": [], "slanted": []}
    for k, n in normals.items():
        if n is None:
            continue
        a = axis_angle_deg(n, v)
        if not np.isfinite(a):
            continue
        kind = "horizontal" if a <= tol_deg else "wall" if a >= 90.0 - tol_deg else "slanted"
        groups[kind].append(k)
    by_size = {kind: sorted(ks, key=lambda k: -sizes.get(k, 0)) for kind, ks in groups.items()}
    for i, k in enumerate(by_size["horizontal"]):
        out[k] = "ground" if i == 0 else "horizontal"
    for i, k in enumerate(by_size["slanted"]):
        out[k] = "roof" if i == 0 else "slanted"
    walls = by_size["wall"]
    for k in walls:
        out[k] = "wall"
    if walls:
        if long_dir is not None:
            front_ref = np.cross(v, np.asarray(long_dir, float))
            side_ref = np.asarray(long_dir, float)
        else:
            front_ref = np.asarray(normals[walls[0]], float)
            side_ref = np.cross(v, front_ref)
        for name, ref in (("front wall", front_ref), ("side wall", side_ref)):
            for k in walls:
                if out[k] == "wall" and axis_angle_deg(normals[k], ref) <= tol_deg:
                    out[k] = name
                    break
    return out
