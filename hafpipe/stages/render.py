"""Stage ``render``: pictures and 3D files a user looks at.

Writes into ``DIR/render/``:

Overlays are drawn at a display size: an image whose longer side exceeds
``render.overlay_max_side`` is first resized (area averaging) so that it is
that long, and the points, meshes and camera matrices follow it
(``x' = (x + ½)·s − ½``); the data files stay in the original pixels.

* ``matches.png`` — the two images side by side, matches coloured by plane;
* ``planes.png`` — each plane's Delaunay mesh in its colour on image 1
  (the paper's Fig. 4, top);
* ``normals.png`` — calibrated runs: the plane normals as arrows at the
  plane points in both images (Figs. 4–6);
* ``uncertainty.png`` — image 2 with the predicted 1σ transfer ellipses of
  each plane's H (the method of its normal, else the default one) at a
  thinned subset of its points, magnified by the factor in the legend;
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
    from ..threads import threads

    ws, section = job.ws, job.cfg["render"]
    folder = ws.path("render").parent
    inputs = match_stage.load_inputs(ws)
    max_side = section["overlay_max_side"]
    shapes = [display_shape(s, max_side) for s in match_stage.image_shapes(inputs)]
    workers = max(1, min(threads(), len(PICTURES)))
    if section["overlays"]:
        from ..memory import check_memory, overlay_bytes

        at_once = min(workers, len(PICTURES) - 1)   # the overlays (not the 3D scene)
        check_memory("render", match_stage.decode_need(inputs)
                     + at_once * overlay_bytes(shapes),
                     job.cfg, "drawing the overlays at " + " and ".join(
                         f"{w}×{h}" for h, w in shapes) + " px"
                     + (f", {at_once} at a time" if at_once > 1 else ""),
                     "render.overlay_max_side (or set render.overlays = false)")
    c1, T1 = _display_image(inputs.image_path(1), max_side)
    c2, T2 = _display_image(inputs.image_path(2), max_side)
    m = match_stage.load(ws)
    f = fundamental_stage.load(ws)
    labels = segment_stage.load(ws).labels
    aff = affine_stage.load(ws)
    x1, x2 = _map_points(T1, m.x1), _map_points(T2, m.x2)
    normals = _plane_normals(job)
    tasks = {}   # name → a function that writes it and returns the names written
    built_scene = []   # the 3D scene, once built

    def picture(name, draw):
        def task():
            image = draw()
            if image is None:
                return []
            write_image_atomic(folder / name, image, png_compression=PNG_COMPRESSION)
            return [name]
        tasks[name] = task

    if section["overlays"]:
        picture("matches.png", lambda: viz.draw_matches(c1, c2, x1, x2, labels))
        picture("planes.png", lambda: viz.draw_plane_meshes(c1, x1, labels,
                                                             aff.plane_triangles()))

        def uncertainty():
            ellipses = transfer_ellipses(job, m.x1, labels)
            if ellipses is None:
                return None
            pts, covs, lab = ellipses
            # display coordinates: x' = s·x + c, Σ' = s² Σ
            return viz.draw_transfer_ellipses(c2, _map_points(T2, pts),
                                              covs * T2[0, 0] ** 2, lab)[0]
        picture("uncertainty.png", uncertainty)
    if f.calibrated and normals:
        from ..geometry.cameras import triangulate_optimal

        K1, K2, R, t = f.calibration
        on = labels >= 0
        X = np.full((len(labels), 3), np.nan)
        X[on] = triangulate_optimal(K1, K2, R, t, m.x1[on], m.x2[on])[0]
        good = on & np.all(np.isfinite(X), axis=1)
        if section["overlays"]:
            picture("normals.png", lambda: viz.normals_overlay_pair(
                c1, c2, x1[good], x2[good], normals, T1 @ K1, R, t=t, X=X[good],
                labels=labels[good], K2=T2 @ K2))
        if section["export_3d"] or section["render_3d"]:
            def scene():
                from . import normals as normals_stage

                pn = normals_stage.load_points(ws).normals[good].copy()
                # Points without their own AC normal show their plane's.
                for k, nk in normals.items():
                    missing = (labels[good] == k) & ~np.all(np.isfinite(pn), axis=1)
                    pn[missing] = nk
                pn[~np.all(np.isfinite(pn), axis=1)] = 0.0
                built = viz.build_scene(X[good], labels[good], normals, point_normals=pn,
                                        cameras=[(K1, np.eye(3), np.zeros(3)), (K2, R, t)])
                built_scene.append(built)
                written = []
                if section["export_3d"]:
                    for name in ("scene.ply", "scene.glb"):
                        viz.export_scene(built, folder / name)
                        written.append(name)
                return written
            tasks["scene"] = scene
    order = [name for name in PICTURES if name in tasks]
    if workers == 1:
        results = [tasks[name]() for name in order]
    else:
        from concurrent.futures import ThreadPoolExecutor

        # OpenCV's drawing and PNG encoding release the GIL, so the pictures
        # and the scene's build can overlap (docs/bench/speed.md, Render).
        with ThreadPoolExecutor(workers, thread_name_prefix="hafpipe-render") as pool:
            results = [future.result() for future in [pool.submit(tasks[name])
                                                      for name in order]]
    files = [name for names in results for name in names]
    if section["render_3d"] and built_scene:  # VTK's off-screen render: on this thread
        viz.render_scene_png(built_scene[0], folder / "scene.png",
                             size=tuple(section["image_size"]))
        files.append("scene.png")
    files.sort(key=_FILE_ORDER.index)
    log.info("render: %s", ", ".join(files))
    return RenderFiles(files=files)


#: The render tasks, longest first ("scene": the 3D scene's build and exports).
PICTURES = ("scene", "normals.png", "matches.png", "planes.png", "uncertainty.png")
#: The order of ``render.json``'s files (the order of the one-thread code).
_FILE_ORDER = ("matches.png", "planes.png", "uncertainty.png", "normals.png",
               "scene.ply", "scene.glb", "scene.png")


def display_shape(shape: tuple[int, int], max_side: int) -> tuple[int, int]:
    """(height, width) an image of ``shape`` is drawn at (``render.overlay_max_side``)."""
    from ..features.asift import working_scale

    (w, h), _, _ = working_scale(shape, max_side)
    return h, w


def _display_image(path, max_side: int):
    """The colour image at display size, and the 3×3 map of its pixel coordinates."""
    import cv2

    from ..features.asift import working_scale

    _, colour = img_io.read_image(path)
    size, sx, sy = working_scale(colour.shape[:2], max_side)
    T = np.array([[sx, 0.0, 0.5 * (sx - 1.0)], [0.0, sy, 0.5 * (sy - 1.0)], [0.0, 0.0, 1.0]])
    if (sx, sy) != (1.0, 1.0):
        colour = cv2.resize(colour, size, interpolation=cv2.INTER_AREA)
    return colour, T


def _map_points(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Points mapped by the diagonal resampling ``T`` (identity: unchanged)."""
    if np.array_equal(T, np.eye(3)):
        return x
    return x * np.diag(T)[:2] + T[:2, 2]


#: Grid (px of image 1) the points of :func:`transfer_ellipses` are thinned on.
ELLIPSE_GRID_PX = 48.0


def transfer_ellipses(job, x1, labels):
    """The points and covariances of ``uncertainty.png``, or None.

    For each plane, the method its normal came from (``normals.json``), else
    the default one (:func:`hafpipe.stages.estimate.best_method`), when its
    estimate has a covariance: its ``H(x1)`` at the plane's points thinned
    to one per :data:`ELLIPSE_GRID_PX` square, with their 2 × 2 transfer
    covariance (px² of image 2).

    Returns
    -------
    (points (M, 2) in image 2, covariances (M, 2, 2), plane ids (M,)) or None
    (no estimates, or no plane with a covariance).
    """
    if not job.has("estimate"):
        return None
    from ..features.delaunay import grid_thin
    from ..geometry import apply_homography
    from ..solvers.covariance import transfer_covariance
    from . import estimate as estimate_stage

    methods = {}
    if job.has("normals"):
        from . import normals as normals_stage

        methods = {p["id"]: p.get("method") for p in normals_stage.load(job.ws).planes}
    pts, covs, labs = [], [], []
    for rec in estimate_stage.load(job.ws).planes:
        spec = methods.get(rec["id"]) or estimate_stage.best_method(rec)
        e = rec["methods"].get(spec) if spec is not None else None
        if e is None or e.get("cov") is None:
            continue
        H = np.array(e["H"])
        idx = np.asarray(rec["inliers"], dtype=np.int64)
        keep = idx[grid_thin(x1[idx], ELLIPSE_GRID_PX, origin=(0.0, 0.0), pick="centre")]
        pts.append(apply_homography(H, x1[keep]))
        covs.append(transfer_covariance(H, e["cov"], x1[keep]))
        labs.append(np.full(len(keep), rec["id"], dtype=np.int64))
    if not pts:
        return None
    return np.concatenate(pts), np.concatenate(covs), np.concatenate(labs)


def _plane_normals(job) -> dict:
    if not job.has("normals"):   # absent, or not usable (another run's)
        return {}
    from . import normals as normals_stage

    return normals_stage.load(job.ws).by_id()


def load(ws) -> RenderFiles:
    """``render/render.json`` of the run folder ``ws``."""
    return RenderFiles.load(ws.verified("render"))
