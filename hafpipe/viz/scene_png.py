"""Off-screen PNG of a :func:`~hafpipe.viz.scene3d.build_scene` scene (pyvista, EGL)."""
from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import HafpipeError, InputError
from .colors import darker
from .scene3d import build_scene
from .scene_export import _world_geometries

__all__ = ["render_scene_png", "VIEWS"]

_EGL = "vtkEGLRenderWindow"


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
