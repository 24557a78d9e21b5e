"""The reconstructed planes in 3D: a trimesh scene, its export, an off-screen PNG.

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
    :func:`hafpipe.viz.overlay.delaunay_triangles`),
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

Only ``numpy`` and the viz helpers are imported at module level; trimesh and
pyvista are imported when a function needs them.
"""
from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import HafpipeError, InputError
from ..types import as_matrix3
from .colors import OUTLIER_RGB, darker, label_colors_rgb, plane_color_rgb
from .overlay import _as_labels, _as_points3, _as_vector3, delaunay_triangles

__all__ = ["build_scene", "export_scene", "render_scene_png", "PLY_KEEPS", "VIEWS"]

_EGL = "vtkEGLRenderWindow"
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
        Patch sliver filter, see :func:`hafpipe.viz.overlay.delaunay_triangles`;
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
        faces = delaunay_triangles(uv, max_edge_factor, measure=seen)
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


# --------------------------------------------------------------------------- export
#: What the merged PLY keeps (``export_scene(scene, "x.ply")``).
PLY_KEEPS = (
    "One triangle mesh: vertices 0…N−1 are the scene's points in input order "
    "(unreferenced by faces), then every patch and normal-arrow mesh; RGBA vertex "
    "colours; vertex normals (a point gets its plane's normal, outliers zero). "
    "Dropped: line sets (point normals, camera frusta), names and metadata. "
    "Use .glb for the full scene."
)


def _write(path: Path, data: bytes) -> None:
    """Atomic write (temp file in the same folder + os.replace) via :mod:`hafpipe.io`."""
    from ..io.atomic import write_bytes_atomic

    write_bytes_atomic(path, data)


def _world_geometries(scene):
    """(name, geometry in scene coordinates) for every node with geometry."""
    out = []
    for node in scene.graph.nodes_geometry:
        T, gname = scene.graph[node]
        g = scene.geometry[gname].copy()
        if not np.allclose(T, np.eye(4)):
            g.apply_transform(T)
        out.append((gname, g))
    return out


def _merged_ply_mesh(scene):
    import trimesh

    plane_normal = {int(k): np.array(v["normal"]) for k, v in
                    scene.metadata.get("hafpipe", {}).get("planes", {}).items()}
    verts, cols, norms, faces = [], [], [], []
    offset = 0
    geoms = _world_geometries(scene)
    # points first, so PLY vertex i is input point i
    geoms.sort(key=lambda ng: not isinstance(ng[1], trimesh.PointCloud))
    for name, g in geoms:
        if isinstance(g, trimesh.PointCloud):
            v = np.asarray(g.vertices, float)
            c = np.asarray(g.colors, np.uint8) if len(g.colors) else \
                np.tile(np.array((*OUTLIER_RGB, 255), np.uint8), (len(v), 1))
            nv = np.zeros_like(v)
            if plane_normal:
                lab = g.metadata.get("hafpipe_labels")
                if lab is not None and len(lab) == len(v):
                    for k, nk in plane_normal.items():
                        nv[np.asarray(lab) == k] = nk
            verts.append(v), cols.append(c), norms.append(nv)
        elif isinstance(g, trimesh.Trimesh):
            verts.append(np.asarray(g.vertices, float))
            cols.append(np.asarray(g.visual.vertex_colors, np.uint8))
            norms.append(np.asarray(g.vertex_normals, float))
            faces.append(np.asarray(g.faces, np.int64) + offset)
        else:
            continue
        offset += len(verts[-1])
    if not verts:
        raise InputError("the scene has no points or meshes to write as PLY")
    F = np.vstack(faces) if faces else np.zeros((0, 3), np.int64)
    return trimesh.Trimesh(vertices=np.vstack(verts), faces=F, vertex_colors=np.vstack(cols),
                           vertex_normals=np.vstack(norms), process=False)


def _export_ply(scene) -> bytes:
    from trimesh.exchange.ply import export_ply

    return export_ply(_merged_ply_mesh(scene), encoding="binary", vertex_normal=True)


def _export_glb(scene) -> bytes:
    return scene.export(file_type="glb")


_EXPORTERS = {".ply": _export_ply, ".glb": _export_glb}


def export_scene(scene, path) -> Path:
    """Write a scene from :func:`build_scene` as ``.ply`` or ``.glb``, atomically.

    ``.glb`` keeps the full scene (named nodes, point cloud, meshes with
    vertex colours and normals, line sets). ``.ply`` is a single vertex-
    coloured mesh, see :data:`PLY_KEEPS`. Either reloads with
    ``trimesh.load(path, process=False)`` with the vertex count intact.

    Parameters
    ----------
    scene : trimesh.Scene
    path : str or Path
        Its suffix chooses the format; the folder must exist.

    Returns
    -------
    Path
    """
    import trimesh

    if not isinstance(scene, trimesh.Scene):
        raise InputError(f"scene must be a trimesh.Scene, got {type(scene).__name__}")
    path = Path(path)
    fmt = path.suffix.lower()
    if fmt not in _EXPORTERS:
        raise InputError(f"cannot export a scene as {fmt or 'no suffix'!r}: "
                         f"use one of {sorted(_EXPORTERS)}")
    if not path.parent.is_dir():
        raise InputError(f"folder {path.parent} does not exist")
    _write(path, _EXPORTERS[fmt](scene))
    return path


# --------------------------------------------------------------------------- render
def _import_pyvista():
    # VTK picks its window class at creation; EGL avoids a failed X attempt headless.
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", _EGL)
    import pyvista as pv

    return pv


@functools.lru_cache(maxsize=1)
def _render_context_error() -> str | None:
    """None if VTK can open an off-screen OpenGL context, else a one-line reason.

    VTK reports no failure to Python: when the requested window class cannot
    start (e.g. ``VTK_DEFAULT_OPENGL_WINDOW=vtkXOpenGLRenderWindow`` without
    a display) it silently falls back to OSMesa, whose ``SupportsOpenGL()``
    says yes even without libOSMesa, and the first render segfaults. So the
    probe checks the window class it actually got as well.
    """
    import ctypes.util

    try:
        _import_pyvista()
        import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL factory)
        from vtkmodules.vtkRenderingCore import vtkRenderWindow

        win = vtkRenderWindow()
        kind = type(win).__name__
        osmesa = "OSOpenGL" in kind or "OSMesa" in kind
        if osmesa and ctypes.util.find_library("OSMesa") is None:
            return (f"VTK fell back to {kind} but libOSMesa is not installed: no off-screen "
                    f"OpenGL context (VTK_DEFAULT_OPENGL_WINDOW="
                    f"{os.environ.get('VTK_DEFAULT_OPENGL_WINDOW', '')}; "
                    f"use {_EGL} with libegl1 libegl-mesa0 libgl1-mesa-dri)")
        win.SetOffScreenRendering(1)
        win.SetSize(8, 8)
        ok = bool(win.SupportsOpenGL())
    except Exception as exc:  # pragma: no cover - depends on the machine
        return f"cannot load VTK for off-screen rendering: {exc}".replace("\n", " ")
    if not ok:
        return (f"VTK cannot create an off-screen OpenGL context ({kind}); install EGL and "
                f"Mesa (libegl1 libegl-mesa0 libgl1-mesa-dri) or skip the 3D render")
    return None


def _scene_centre_and_scale(scene) -> tuple[np.ndarray, float]:
    pts = scene.geometry["points"].vertices if "points" in scene.geometry else \
        np.vstack([g.vertices for g in scene.geometry.values() if len(g.vertices)])
    c = np.median(np.asarray(pts, float), axis=0)
    return c, max(float(np.linalg.norm(c)), 1e-9)


def _content_bounds(scene, cameras: bool) -> tuple[float, ...]:
    """(xmin, xmax, ymin, ymax, zmin, zmax) to fit the view to.

    The plane patches (and the frusta, if shown); without patches the central
    96 % of the points, so that a few far outliers do not shrink the picture.
    """
    geo = scene.geometry
    pts = [np.asarray(g.vertices, float) for name, g in geo.items()
           if name.startswith("patch_") or (cameras and name.startswith("camera_"))]
    if not any(name.startswith("patch_") for name in geo) and "points" in geo:
        P = np.asarray(geo["points"].vertices, float)
        pts.append(np.percentile(P, [2, 98], axis=0))
    if not pts:
        pts = [np.asarray(g.vertices, float) for g in geo.values() if len(g.vertices)]
    P = np.vstack(pts)
    lo, hi = P.min(axis=0), P.max(axis=0)
    return (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])


def _view_camera1(c, D):
    """From just behind and above camera 1 (origin), looking at the points.

    The frusta are left out: the viewer stands beside them.
    """
    return {"position": (0.0, -0.45 * D, -0.5 * D), "focal_point": tuple(c),
            "view_up": (0.0, -1.0, 0.0), "cameras": False}


def _view_oblique(c, D):
    """From the right of camera 1 and above, at 40° about the image's up axis."""
    a = np.radians(40.0)
    return {"position": tuple(c + D * np.array([np.sin(a), -0.6, -np.cos(a)])),
            "focal_point": tuple(c), "view_up": (0.0, -1.0, 0.0), "cameras": True}


def _view_top(c, D):
    """From above (−y in camera 1), camera 1's viewing direction pointing up."""
    return {"position": tuple(c + np.array([0.0, -1.2 * D, 0.0])), "focal_point": tuple(c),
            "view_up": (0.0, 0.0, 1.0), "cameras": True}


#: Named viewpoints of :func:`render_scene_png`.
VIEWS = {"camera1": _view_camera1, "oblique": _view_oblique, "top": _view_top}


def _to_polydata(pv, g):
    import trimesh

    if isinstance(g, trimesh.PointCloud):
        return pv.PolyData(np.asarray(g.vertices, float))
    if isinstance(g, trimesh.Trimesh):
        return pv.PolyData.from_regular_faces(np.asarray(g.vertices, float),
                                              np.asarray(g.faces, np.int64))
    if isinstance(g, trimesh.path.Path3D):
        v = np.asarray(g.vertices, float)
        cols = getattr(g, "colors", None)
        lines, rgb = [], []
        for i, e in enumerate(g.entities):
            pts = np.asarray(e.points)
            for a, b in zip(pts[:-1], pts[1:]):
                lines += [2, int(a), int(b)]
                rgb.append(cols[i][:3] if cols is not None and len(cols) > i else (50, 50, 50))
        mesh = pv.PolyData(v, lines=np.asarray(lines, np.int64))
        mesh.cell_data["rgb"] = np.asarray(rgb, np.uint8)      # one colour per segment
        return mesh
    return None


def _plane_caption_lines(scene) -> str:
    planes = scene.metadata.get("hafpipe", {}).get("planes", {})
    lines = []
    for k, p in sorted(planes.items(), key=lambda kv: int(kv[0])):
        n = p["normal"]
        lines.append(f"plane {k}: {p['n_points']} pts  n=({n[0]:+.2f},{n[1]:+.2f},{n[2]:+.2f})")
    return "\n".join(lines)


def render_scene_png(scene_or_arrays, path, size=(1024, 768), view="camera1",
                     background=("white", "lightgray"), point_size: float | None = None,
                     patch_opacity: float = 0.55, caption: bool = True) -> Path:
    """Render the scene off-screen with pyvista and write a PNG, atomically.

    Points (spheres), translucent plane patches with their Delaunay edges,
    normal arrows, point-normal segments and camera frusta, on a white-to-
    grey background. Headless it uses EGL (Mesa llvmpipe when there is no GPU).

    Parameters
    ----------
    scene_or_arrays : trimesh.Scene or mapping
        A scene from :func:`build_scene`, or the keyword arguments of
        :func:`build_scene` (``{"points3d": …, "labels": …, …}``).
    path : str or Path
        ``.png`` file; its folder must exist.
    size : (int, int)
        Width, height in pixels.
    view : str or mapping
        A name in :data:`VIEWS` (default ``"camera1"``: from just behind and
        above camera 1, looking at the points, without the camera frusta;
        ``"oblique"`` and ``"top"`` show the frusta) or an explicit
        ``{"position", "focal_point", "view_up"[, "cameras": bool]}`` in
        camera-1 coordinates. The distance is then adjusted so that the
        points, patches (and frusta) fill the picture.
    background : colour or (bottom, top) pair of colours
    point_size : float, optional
        Pixels; default from the image size.
    patch_opacity : float
    caption : bool
        Small text with each plane's size and normal.

    Returns
    -------
    Path

    Raises
    ------
    HafpipeError
        One line, when VTK cannot create an off-screen OpenGL context or the
        render fails (e.g. comes back blank).
    """
    import trimesh

    if isinstance(scene_or_arrays, trimesh.Scene):
        scene = scene_or_arrays
    elif isinstance(scene_or_arrays, Mapping):
        try:
            scene = build_scene(**scene_or_arrays)
        except TypeError as exc:
            raise InputError(f"scene_or_arrays: not build_scene arguments ({exc})") from None
    else:
        raise InputError("scene_or_arrays must be a trimesh.Scene or a mapping of "
                         "build_scene arguments, got " + type(scene_or_arrays).__name__)
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"render_scene_png writes .png files, got {path.name!r}")
    if not path.parent.is_dir():
        raise InputError(f"folder {path.parent} does not exist")
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise InputError(f"size must be (width, height), got {size!r}") from None
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise InputError(f"size must be within 16…8192 pixels, got {size!r}")
    if isinstance(view, Mapping):
        try:
            cam = {k: tuple(float(v) for v in view[k])
                   for k in ("position", "focal_point", "view_up")}
        except (KeyError, TypeError, ValueError):
            raise InputError("an explicit view needs 3-vectors 'position', 'focal_point' "
                             "and 'view_up'") from None
        cam["cameras"] = bool(view.get("cameras", True))
        view_fn = None
    elif view in VIEWS:
        view_fn = VIEWS[view]
    else:
        raise InputError(f"view must be one of {sorted(VIEWS)} or a mapping, got {view!r}")
    if not scene.geometry:
        raise InputError("the scene is empty")

    reason = _render_context_error()
    if reason is not None:
        raise HafpipeError(reason)
    pv = _import_pyvista()
    import cv2

    c, D = _scene_centre_and_scale(scene)
    if view_fn is not None:
        cam = view_fn(c, D)
    ps = float(point_size) if point_size is not None else max(4.0, min(w, h) / 110.0)
    plotter = None
    try:
        plotter = pv.Plotter(off_screen=True, window_size=(w, h))
        if isinstance(background, (tuple, list)) and len(background) == 2 \
                and not isinstance(background[0], (int, float)):
            plotter.set_background(background[0], top=background[1])
        else:
            plotter.set_background(background)
        for name, g in _world_geometries(scene):
            if name.startswith("camera_") and not cam["cameras"]:
                continue
            mesh = _to_polydata(pv, g)
            if mesh is None or mesh.n_points == 0:
                continue
            if isinstance(g, trimesh.PointCloud):
                rgb = np.asarray(g.colors, np.uint8)[:, :3] if len(g.colors) else None
                if rgb is not None:
                    mesh.point_data["rgb"] = rgb
                plotter.add_mesh(mesh, scalars="rgb" if rgb is not None else None, rgb=True,
                                 render_points_as_spheres=True, point_size=ps,
                                 color=None if rgb is not None else "gray")
            elif isinstance(g, trimesh.Trimesh):
                rgb = np.asarray(g.visual.vertex_colors, np.uint8)[0, :3] / 255.0
                if name.startswith("patch_"):
                    plotter.add_mesh(mesh, color=rgb, opacity=patch_opacity, show_edges=True,
                                     edge_color=np.array(darker(rgb * 255, 0.6)) / 255.0,
                                     line_width=1, smooth_shading=False)
                else:
                    plotter.add_mesh(mesh, color=rgb, smooth_shading=True)
            else:
                plotter.add_mesh(mesh, scalars="rgb", rgb=True, line_width=2)
        if caption:
            text = _plane_caption_lines(scene)
            if text:
                plotter.add_text(text, position="upper_left", font_size=10, color="black")
        plotter.enable_anti_aliasing("ssaa")   # FXAA is not supported with EGL/OSMesa
        plotter.camera_position = [cam["position"], cam["focal_point"], cam["view_up"]]
        # keep the direction, fit the content (not the arrows: they may stick out)
        plotter.reset_camera(bounds=_content_bounds(scene, cam["cameras"]))
        plotter.camera.zoom(1.3)
        plotter.reset_camera_clipping_range()
        img = plotter.screenshot(return_img=True)
    except HafpipeError:
        raise
    except Exception as exc:
        raise HafpipeError(f"3D rendering failed: {exc}".replace("\n", " ")) from None
    finally:
        if plotter is not None:
            plotter.close()
    if img is None or img.ndim != 3 or float(np.asarray(img).std()) == 0.0:
        raise HafpipeError("3D rendering failed: the off-screen render came back blank")
    from ..io.atomic import write_image_atomic

    write_image_atomic(path, cv2.cvtColor(np.ascontiguousarray(img[:, :, :3]), cv2.COLOR_RGB2BGR),
                       png_compression=2)
    return path
