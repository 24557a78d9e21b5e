"""Export of a :func:`~hafpipe.viz.scene3d.build_scene` scene: PLY (one mesh) or GLB (all of it)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .colors import OUTLIER_RGB

__all__ = ["export_scene", "PLY_KEEPS"]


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
