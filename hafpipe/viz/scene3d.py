"""The reconstructed planes in 3D as a trimesh scene.

The scene is in camera-1 coordinates (camera 1 at the origin looking along
+z, image x to the right, image y down; camera 2 at ``−Rᵀ t`` for
``X2 = R X1 + t``). It holds, by node/geometry name:

``points``
    the triangulated points, a ``trimesh.PointCloud`` with per-vertex RGBA
    colours (plane colour, grey outliers, or the caller's colours);
``patch_<k>``
    plane ``k``: its points projected onto the fitted plane ``nᵀ X = d``,
    Delaunay-triangulated in the plane's own 2D coordinates (slivers with
    edges long as seen from camera 1 dropped, see
    :func:`hafpipe.features.delaunay.delaunay_triangles`),
    coloured, with every vertex normal equal to the plane normal ``n``
    (oriented toward camera 1) and faces wound to agree with it;
``normal_<k>``
    an arrow mesh (shaft + cone) along ``n`` from the patch centroid;
``point_normals``
    optional short line segments ``X → X + l·nᵢ`` for a subsample of points;
``camera_<i>``
    optional camera frusta as line sets.

``scene.metadata["hafpipe"]`` records each plane's normal, offset and size
(written to the GLB's ``extras``); the point cloud's
``metadata["hafpipe_labels"]`` holds the plane id of each point (in memory
only: used by the PLY export to give points their plane's normal).

This module builds the scene; :mod:`.scene_export` writes it as PLY/GLB and
:mod:`.scene_png` renders it off-screen. trimesh is imported only when a
function needs it; at module level this imports numpy, the viz helpers and
hafpipe's own input checks and Delaunay triangulation
(:mod:`hafpipe.features.delaunay`).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..features.delaunay import delaunay_triangles
from ..types import as_matrix3
from .colors import darker, label_colors_rgb, plane_color_rgb
from .drawing import _as_labels, _as_points3, _as_vector3

__all__ = ["build_scene"]

_CAMERA_RGBA = ((25, 25, 25, 255), (60, 60, 150, 255), (20, 110, 110, 255))


# --------------------------------------------------------------------------- build
def _fit_plane_normal(P: np.ndarray) -> np.ndarray:
    """Unit normal of the total-least-squares plane of (M, 3) points."""
    _, _, vt = np.linalg.svd(P - P.mean(axis=0), full_matrices=False)
    return vt[-1]


def _plane_basis(n: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal in-plane axes ``b1, b2`` with ``b1 × b2 = n``."""
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(n, b1)])


def _line_set(segments, rgba):
    """A Path3D of separate segments, entity ``i`` = segment ``i`` (colours kept in order).

    ``trimesh.load_path`` would merge and reorder them, which scrambles colours.
    """
    import trimesh
    from trimesh.path.entities import Line

    segs = np.asarray(segments, float).reshape(-1, 2, 3)
    rgba = np.asarray(rgba, np.uint8)
    if rgba.ndim == 1:
        rgba = np.tile(rgba, (len(segs), 1))
    return trimesh.path.Path3D(entities=[Line([2 * i, 2 * i + 1]) for i in range(len(segs))],
                               vertices=segs.reshape(-1, 3), colors=rgba, process=False)


def _arrow_mesh(origin: np.ndarray, direction: np.ndarray, length: float, rgba):
    """A closed arrow mesh (cylinder shaft + cone head) from ``origin``."""
    import trimesh

    d = direction / np.linalg.norm(direction)
    head = 0.28 * length
    shaft_end = origin + (length - head) * d
    shaft = trimesh.creation.cylinder(radius=0.035 * length, sections=24,
                                      segment=np.stack([origin, shaft_end]))
    T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d)
    T[:3, 3] = shaft_end
    cone = trimesh.creation.cone(radius=0.09 * length, height=head, sections=24, transform=T)
    m = trimesh.util.concatenate([shaft, cone])
    m.visual.vertex_colors = np.tile(np.asarray(rgba, np.uint8), (len(m.vertices), 1))
    return m


def _as_camera(spec, i: int):
    """(K, R, t, (w, h)) from a mapping ``{K, R, t, image_size}`` or a tuple."""
    if isinstance(spec, Mapping):
        K, R, t, size = spec.get("K"), spec.get("R"), spec.get("t"), spec.get("image_size")
    elif isinstance(spec, Sequence) and len(spec) in (3, 4):
        K, R, t = spec[:3]
        size = spec[3] if len(spec) == 4 else None
    else:
        raise InputError(f"cameras[{i}] must be a mapping {{K, R, t, image_size}} or a "
                         f"tuple (K, R, t[, (w, h)])")
    K = as_matrix3(K, f"cameras[{i}].K")
    R = np.eye(3) if R is None else as_matrix3(R, f"cameras[{i}].R")
    t = np.zeros(3) if t is None else _as_vector3(t, f"cameras[{i}].t")
    if size is None:
        size = (2.0 * K[0, 2], 2.0 * K[1, 2])
    size = np.asarray(size, float).reshape(-1)
    if size.shape != (2,) or not np.all(size > 0):
        raise InputError(f"cameras[{i}].image_size must be (w, h) > 0")
    return K, R, t, size


def _frustum(K, R, t, size, depth: float, rgba):
    """Line set: the camera centre joined to the image corners at ``depth``."""
    w, h = size
    corners = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1.0]]) @ np.linalg.inv(K).T
    corners *= depth / corners[:, 2:3]                           # camera frame, z = depth
    C = -R.T @ t
    world = (corners - t) @ R                                    # Rᵀ (Xc − t), row-wise
    segs = [(C, c) for c in world] + [(world[j], world[(j + 1) % 4]) for j in range(4)]
    # a small tick on the top edge marks the image's "up" side
    top = 0.5 * (world[0] + world[1])
    segs.append((top, top + 0.15 * (world[0] - world[3])))
    return _line_set(segs, rgba)


def build_scene(points3d, labels, normals_per_plane: Mapping[int, np.ndarray] | None = None,
                point_normals=None, colors=None, cameras: Sequence | None = None,
                arrow_length: float | None = None, max_edge_factor: float = 4.0,
                max_point_normals: int = 400):
    """A trimesh scene of the planes: points, plane patches, normals, cameras.

    Parameters
    ----------
    points3d : (N, 3) float
        Triangulated points, camera-1 coordinates.
    labels : (N,) int
        Plane id per point, negative for outliers.
    normals_per_plane : mapping id → (3,), optional
        Plane normals (camera-1 frame). Planes missing here get the normal of
        their points' total-least-squares plane. Every normal is oriented
        toward camera 1 (``nᵀ c < 0`` at the patch centroid ``c``).
    point_normals : (N, 3) float, optional
        Per-point normals, drawn as short segments for up to
        ``max_point_normals`` points of planes (evenly spaced per plane).
    colors : (N, 3) or (N, 4) uint8 RGB(A), optional
        Point colours, 0–255 (e.g. sampled from image 1 — mind cv2's BGR
        order); default: plane colours, grey outliers.
    cameras : sequence, optional
        Each a mapping ``{"K", "R", "t", "image_size"}`` or a tuple
        ``(K, R, t[, (w, h)])`` with ``X_cam = R X1 + t`` (camera 1 is
        ``(K, I, 0)``); drawn as frusta of depth 0.08 × the median depth.
    arrow_length : float, optional
        Length of the plane-normal arrows; default 0.15 × the median distance
        of the points from camera 1.
    max_edge_factor : float
        Patch sliver filter, see :func:`hafpipe.features.delaunay.delaunay_triangles`;
        edges are measured in camera 1's normalized image (``X/Z, Y/Z``).
    max_point_normals : int

    Returns
    -------
    trimesh.Scene
        Geometry names as in the module docstring.
    """
    import trimesh

    X = np.asarray(points3d, dtype=np.float64) if points3d is not None else None
    if X is None or X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"points3d must have shape (N, 3), got {np.shape(points3d)}")
    n = len(X)
    if n == 0:
        raise InputError("points3d is empty")
    X = _as_points3(X, n, "points3d")
    lab = _as_labels(labels, n)
    pn = None if point_normals is None else _as_points3(point_normals, n, "point_normals")
    normals = {} if normals_per_plane is None else {
        int(k): _as_vector3(v, f"normals_per_plane[{k}]") for k, v in normals_per_plane.items()}
    for k, v in normals.items():
        if np.linalg.norm(v) < 1e-12:
            raise InputError(f"normals_per_plane[{k}] has zero length")
    if colors is None:
        rgba = label_colors_rgb(lab, alpha=255)
    else:
        c = np.asarray(colors)
        if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
            raise InputError(f"colors must have shape ({n}, 3) or ({n}, 4), got {c.shape}")
        c = np.clip(c, 0, 255).astype(np.uint8)
        rgba = c if c.shape[1] == 4 else np.hstack([c, np.full((n, 1), 255, np.uint8)])

    dist = np.linalg.norm(X, axis=1)
    scale = float(np.median(dist)) if np.median(dist) > 0 else 1.0
    L = 0.15 * scale if arrow_length is None else float(arrow_length)
    if not (np.isfinite(L) and L > 0):
        raise InputError(f"arrow_length must be positive, got {arrow_length}")

    scene = trimesh.Scene()
    cloud = trimesh.PointCloud(X, colors=rgba)
    cloud.metadata["hafpipe_labels"] = lab.tolist()       # plane id per point (kept in GLB)
    scene.add_geometry(cloud, node_name="points", geom_name="points")
    planes_meta: dict[str, dict] = {}
    for k in (int(v) for v in np.unique(lab[lab >= 0])):
        P = X[lab == k]
        if len(P) < 3:
            continue
        nk = normals.get(k)
        nk = _fit_plane_normal(P) if nk is None else nk / np.linalg.norm(nk)
        if nk @ P.mean(axis=0) > 0:                  # face camera 1 (at the origin)
            nk = -nk
        d = float(np.median(P @ nk))                  # plane nᵀ X = d, robust offset
        Q = P - (P @ nk - d)[:, None] * nk            # orthogonal projection on the plane
        basis = _plane_basis(nk)
        uv = (Q - Q.mean(axis=0)) @ basis.T
        # triangulate in the plane, judge edge lengths as seen from camera 1 (points are
        # image features: their density is even in the image, not on the plane)
        seen = P[:, :2] / P[:, 2:3] if np.all(P[:, 2] > 0) else None
        faces = delaunay_triangles(uv, max_edge_factor, measure=seen,
                                   drop_degenerate=True)
        if not len(faces):
            continue
        # wind every face counter-clockwise about n (b1 × b2 = n, so ccw in uv)
        e1, e2 = uv[faces[:, 1]] - uv[faces[:, 0]], uv[faces[:, 2]] - uv[faces[:, 0]]
        cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
        faces[cw] = faces[cw][:, ::-1]
        color = (*plane_color_rgb(k), 255)
        patch = trimesh.Trimesh(vertices=Q, faces=faces,
                                vertex_normals=np.tile(nk, (len(Q), 1)),
                                vertex_colors=np.tile(np.array(color, np.uint8), (len(Q), 1)),
                                process=False)
        scene.add_geometry(patch, node_name=f"patch_{k}", geom_name=f"patch_{k}")
        used = np.unique(faces)
        centre = Q[used].mean(axis=0)
        scene.add_geometry(_arrow_mesh(centre, nk, L, (*darker(plane_color_rgb(k), 0.75), 255)),
                           node_name=f"normal_{k}", geom_name=f"normal_{k}")
        planes_meta[str(k)] = {"normal": nk.tolist(), "d": d, "n_points": int(len(P)),
                               "n_triangles": int(len(faces)), "centroid": centre.tolist()}
    if pn is not None and max_point_normals > 0:
        segs, cols = [], []
        ids = np.unique(lab[lab >= 0])
        per = max(1, max_point_normals // max(1, len(ids)))
        for k in ids:
            idx = np.flatnonzero(lab == k)
            idx = idx[np.linspace(0, len(idx) - 1, min(per, len(idx))).round().astype(int)]
            nn = pn[idx] / np.maximum(np.linalg.norm(pn[idx], axis=1, keepdims=True), 1e-12)
            towards = np.where(np.einsum("ij,ij->i", nn, X[idx]) > 0, -1.0, 1.0)[:, None]
            for p, v in zip(X[idx], nn * towards):
                segs.append((p, p + 0.35 * L * v))
                cols.append((*darker(plane_color_rgb(int(k)), 0.6), 255))
        if segs:
            scene.add_geometry(_line_set(segs, cols), node_name="point_normals",
                               geom_name="point_normals")
    if cameras:
        depth = 0.08 * float(np.median(X[:, 2])) if np.median(X[:, 2]) > 0 else 0.08 * scale
        for i, spec in enumerate(cameras):
            K, R, t, size = _as_camera(spec, i)
            scene.add_geometry(_frustum(K, R, t, size, depth, _CAMERA_RGBA[i % len(_CAMERA_RGBA)]),
                               node_name=f"camera_{i}", geom_name=f"camera_{i}")
    scene.metadata["hafpipe"] = {"frame": "camera 1 (X2 = R X1 + t)", "planes": planes_meta,
                                 "n_points": n, "n_outliers": int(np.sum(lab < 0))}
    return scene
