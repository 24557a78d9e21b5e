"""Stage ``render``: pictures and 3D files a user looks at.

Writes into ``DIR/render/``:

* ``matches.png`` — the two images side by side, matches coloured by plane;
* ``planes.png`` — each plane's Delaunay mesh in its colour on image 1
  (the paper's Fig. 4, top);
* ``normals.png`` — calibrated runs: the plane normals as arrows at the
  plane points in both images (Figs. 4–6);
* ``scene.ply``, ``scene.glb`` — calibrated runs: the triangulated plane
  points, per-plane patches with their normals (camera-1 coordinates);
* ``scene.png`` — an off-screen rendering of that scene;
* ``render.json`` — the list of files written (and the stage fingerprint).
"""
from __future__ import annotations

import logging

import numpy as np

from ..io import images as img_io
from ..io.atomic import write_image_atomic
from ..io.results import RenderFiles
from . import affine as affine_stage
from . import fundamental as fundamental_stage
from . import match as match_stage
from . import segment as segment_stage

log = logging.getLogger(__name__)
PNG_COMPRESSION = 2  # fast: these pictures are for looking at, not for committing


def run(job) -> RenderFiles:
    """Write the pictures and 3D files into ``DIR/render/``.

    Parameters
    ----------
    job : hafpipe.pipeline.runner.StageJob
        ``cfg["render"]``; reads ``inputs.json`` (the images), the matches,
        F (and calibration), planes, ACs (meshes) and, when present, normals.

    Returns
    -------
    RenderFiles
        For ``render/render.json``: the names of the files written.
    """
    from .. import viz

    ws, section = job.ws, job.cfg["render"]
    folder = ws.path("render").parent
    inputs = match_stage.load_inputs(ws)
    _, c1 = img_io.read_image(inputs.image_path(1))
    _, c2 = img_io.read_image(inputs.image_path(2))
    m = match_stage.load(ws)
    f = fundamental_stage.load(ws)
    labels = segment_stage.load(ws).labels
    aff = affine_stage.load(ws)
    files = []

    def save(name, image):
        write_image_atomic(folder / name, image, png_compression=PNG_COMPRESSION)
        files.append(name)

    if section["overlays"]:
        save("matches.png", viz.draw_matches(c1, c2, m.x1, m.x2, labels))
        save("planes.png", viz.draw_plane_meshes(c1, m.x1, labels, aff.plane_triangles()))
    normals = _plane_normals(ws)
    if f.calibrated and normals:
        from ..geometry.cameras import triangulate_optimal

        K1, K2, R, t = f.calibration
        on = labels >= 0
        X = np.full((len(labels), 3), np.nan)
        X[on] = triangulate_optimal(K1, K2, R, t, m.x1[on], m.x2[on])[0]
        good = on & np.all(np.isfinite(X), axis=1)
        if section["overlays"]:
            save("normals.png", viz.normals_overlay_pair(
                c1, c2, m.x1[good], m.x2[good], normals, K1, R, t=t, X=X[good],
                labels=labels[good], K2=K2))
        if section["export_3d"] or section["render_3d"]:
            from . import normals as normals_stage

            pn = normals_stage.load_points(ws).normals[good].copy()
            # Points without their own AC normal show their plane's.
            for k, nk in normals.items():
                missing = (labels[good] == k) & ~np.all(np.isfinite(pn), axis=1)
                pn[missing] = nk
            pn[~np.all(np.isfinite(pn), axis=1)] = 0.0
            scene = viz.build_scene(X[good], labels[good], normals, point_normals=pn,
                                    cameras=[(K1, np.eye(3), np.zeros(3)), (K2, R, t)])
            if section["export_3d"]:
                for name in ("scene.ply", "scene.glb"):
                    viz.export_scene(scene, folder / name)
                    files.append(name)
            if section["render_3d"]:
                viz.render_scene_png(scene, folder / "scene.png",
                                     size=tuple(section["image_size"]))
                files.append("scene.png")
    log.info("render: %s", ", ".join(files))
    return RenderFiles(files=files)


def _plane_normals(ws) -> dict:
    if not ws.exists("normals"):
        return {}
    from . import normals as normals_stage

    return normals_stage.load(ws).by_id()


def load(ws) -> RenderFiles:
    """``render/render.json`` of the run folder ``ws``."""
    return RenderFiles.load(ws.require("render"))
