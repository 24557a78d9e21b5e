"""Pictures of the reconstructed planes, as functions of arrays.

* :mod:`.colors` — the plane-id palette (BGR for cv2, RGB for 3D; outliers grey);
* :mod:`.overlay` — cv2 drawings on the images: matches, per-plane Delaunay
  meshes (paper Fig. 4 top), surface normals as arrows (Fig. 4 bottom, Figs. 5–6);
* :mod:`.scene3d` — a trimesh scene of points, plane patches and normals, its
  PLY/GLB export and an off-screen pyvista PNG.

Importing this package loads numpy and cv2 only; trimesh and pyvista are
imported by the functions that need them.
"""
from .colors import (OUTLIER_RGB, PALETTE_RGB, label_colors_bgr, label_colors_rgb,
                     plane_color_bgr, plane_color_rgb)
from .overlay import (caption_strip, delaunay_triangles, draw_legend, draw_matches, draw_normals,
                      draw_plane_meshes, grid_thin, normals_overlay_pair, plane_caption,
                      project_normal_arrows, side_by_side)
from .scene3d import PLY_KEEPS, VIEWS, build_scene, export_scene, render_scene_png

__all__ = [
    "PALETTE_RGB", "OUTLIER_RGB", "plane_color_rgb", "plane_color_bgr",
    "label_colors_rgb", "label_colors_bgr",
    "side_by_side", "draw_legend", "caption_strip", "plane_caption", "draw_matches", "delaunay_triangles",
    "draw_plane_meshes", "grid_thin", "project_normal_arrows", "draw_normals",
    "normals_overlay_pair",
    "build_scene", "export_scene", "render_scene_png", "PLY_KEEPS", "VIEWS",
]
