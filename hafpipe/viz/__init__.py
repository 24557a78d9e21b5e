"""Pictures of the reconstructed planes, as functions of arrays.

* :mod:`.colors` — the plane-id palette (BGR for cv2, RGB for 3D; outliers grey);
* cv2 drawings on the images, each on a copy of its input:
  :mod:`.matches` (correspondences side by side), :mod:`.meshes` (per-plane
  Delaunay meshes, paper Fig. 4 top), :mod:`.normals` (surface normals as
  arrows, Fig. 4 bottom, Figs. 5–6), :mod:`.uncertainty` (the predicted
  transfer σ of each plane as magnified ellipses), with :mod:`.captions` (layout, legends,
  caption strips) and :mod:`.drawing` (input checks, sub-pixel points);
* 3D: :mod:`.scene3d` (a trimesh scene of points, plane patches and
  normals), :mod:`.scene_export` (PLY/GLB), :mod:`.scene_png` (an off-screen
  pyvista PNG).

Meshes and the thinning of the arrows come from :mod:`hafpipe.features.delaunay`.
Importing this package loads numpy, scipy and cv2; trimesh and pyvista are
imported by the functions that need them.
"""
from .captions import caption_strip, draw_legend, plane_caption, side_by_side
from .colors import (OUTLIER_RGB, PALETTE_RGB, label_colors_bgr, label_colors_rgb,
                     plane_color_bgr, plane_color_rgb)
from .drawing import as_bgr_image
from .matches import draw_matches
from .meshes import draw_plane_meshes
from .normals import draw_normals, normals_overlay_pair, project_normal_arrows
from .uncertainty import draw_transfer_ellipses, ellipse_magnification
from .scene3d import build_scene
from .scene_export import PLY_KEEPS, export_scene
from .scene_png import VIEWS, render_scene_png

__all__ = [
    "PALETTE_RGB", "OUTLIER_RGB", "plane_color_rgb", "plane_color_bgr",
    "label_colors_rgb", "label_colors_bgr", "as_bgr_image",
    "side_by_side", "draw_legend", "caption_strip", "plane_caption", "draw_matches",
    "draw_plane_meshes", "project_normal_arrows", "draw_normals", "normals_overlay_pair",
    "draw_transfer_ellipses", "ellipse_magnification", "build_scene", "export_scene", "render_scene_png", "PLY_KEEPS", "VIEWS",
]
